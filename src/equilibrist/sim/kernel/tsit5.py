"""The error-controlled path: Tsitouras' 5(4) pair "Tsit5" (Ch. Tsitouras, Comput. Math.
Appl. 62 (2011) 770-775), its step of every lane (:func:`tsit5_step`) and the worker
that drives it.

The tableau is data (:data:`TS_A`, :data:`TS_E`), the coefficients as diffrax and
OrdinaryDiffEq print them; FSAL: stage 7 is f at the new state.  The lanes, the
physics, the voltage rule and the outcome checks are those of the RK4 path; only the
step differs, and each lane has its own time and step.  Control samples, pauses and the
end are grid points every step lands on, records are interpolated at grid points, and
outcomes, the entry into the convergence ball and convergence are located inside the
step by bisection on Tsit5's interpolant, to ``rtol`` of the step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from .jit import kernel_jit
from .lanes import (
    free_lane,
    lane_accelerations,
    lane_sincos,
    lane_voltage,
    load_lane,
    stop_lane,
    store_lane,
    write_record,
)
from .layout import (
    C0,
    C1_,
    C2_,
    C3_,
    C4_,
    C5_,
    CONVERGED,
    DIVERGED,
    F_ATOL,
    F_CONV_TOL,
    F_CONV_TOL_PHI_DOT,
    F_DIVERGE,
    F_DT,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_HOLD_TIME,
    F_MU_BOARD,
    F_MU_FLOOR,
    F_QUANT,
    F_RTOL,
    I_CTRL_EVERY,
    I_DELAY,
    I_MODE,
    I_N_END,
    I_N_SAVE,
    I_PAUSE_AT,
    I_SAVE_EVERY,
    J_BOUND,
    J_JSAVE,
    J_NSAMP,
    J_STEP,
    J_TRAJ,
    LANES,
    MODE_CONTINUOUS,
    MODE_SAMPLED,
    N_AROWS,
    N_JROWS_A,
    O_AAP,
    O_B,
    O_BKIND,
    O_C,
    O_C1,
    O_C2,
    O_CA,
    O_CODE,
    O_CODE1,
    O_D,
    O_E,
    O_ERR,
    O_FAC,
    O_FASTB,
    O_G,
    O_GR,
    O_H,
    O_HP,
    O_INB1,
    O_INSIDE,
    O_IPP,
    O_K,
    O_K1,
    O_K2,
    O_K3,
    O_K4,
    O_K5,
    O_KS1,
    O_KS2,
    O_KS3,
    O_KS4,
    O_KS5,
    O_KS6,
    O_KS7,
    O_LE,
    O_LEP,
    O_M0,
    O_MM,
    O_NACC,
    O_NB,
    O_NB1,
    O_NF,
    O_NF1,
    O_NREJ,
    O_R,
    O_REACH,
    O_S1,
    O_S2,
    O_SA,
    O_SPECIAL,
    O_T,
    O_TB,
    O_TB1,
    O_TENTER,
    O_TF,
    O_TF1,
    O_TREC,
    O_TSEG,
    O_U,
    O_U0,
    O_U1,
    O_V0,
    O_X0,
    O_X1,
    O_X2,
    O_X3,
    O_X4,
    O_X5,
    O_Y0,
    O_Y1,
    O_Y3,
    O_Y4,
    O_Y5,
    O_Z0,
    O_ZC,
    TIMEOUT,
)
from .physics import (
    accelerations_sc,
    event_code,
    forces,
    sincos,
)

# Stage j + 2 (j = 0..4) takes the argument x + h sum_q TS_A[j][q] k_{q+1}; row 5 is b,
# the 5th-order solution (the new state, stage 7's argument).  Tuples: numba makes a
# global tuple a constant of the compiled code (its entries immediates).
TS_A = (
    (0.161, 0.0, 0.0, 0.0, 0.0, 0.0),
    (-0.008480655492356988544, 0.3354806554923569885, 0.0, 0.0, 0.0, 0.0),
    (2.897153057105493432, -6.359448489975074843, 4.362295432869581411, 0.0, 0.0, 0.0),
    (
        5.325864828439256604,
        -11.74888356406282788,
        7.495539342889836208,
        -0.09249506636175524926,
        0.0,
        0.0,
    ),
    (
        5.861455442946420029,
        -12.92096931784710929,
        8.159367898576158643,
        -0.07158497328140099722,
        -0.02826905039406838291,
        0.0,
    ),
    (
        0.09646076681806522952,
        0.01,
        0.4798896504144995748,
        1.379008574103741893,
        -3.290069515436080680,
        2.324710524099773982,
    ),
)
#: b of the 7 stages (FSAL: 0 for stage 7).
TS_B = (*TS_A[5], 0.0)
#: b_hat, the embedded 4th-order solution.
TS_BHAT = (
    0.09468075576583945807,
    0.009183565540343253097,
    0.4877705284247615708,
    1.234297566930478986,
    -2.707712349983525455,
    1.866628418170587036,
    1.0 / 66.0,
)
#: b - b_hat: the error estimate's weights of the 7 stages.
TS_E = tuple(b - bh for b, bh in zip(TS_B, TS_BHAT, strict=True))
#: Stage j (1-based) of component c is row A_KS1 + 6 (j - 1) + c: offset of stage j + 1.
STAGE = 6 * LANES

# Step control as diffrax's PIDController (integral and proportional terms; the error
# estimate is of local order 5): after a step with scaled error err <= 1 the next step is
# h * clip(SAFETY err^-(I+P)/5 err_prev^(P/5), 1, FACTOR_MAX); a rejected step is retried
# with h * clip(..., FACTOR_MIN, SAFETY).
SAFETY = 0.9
FACTOR_MIN = 0.2
FACTOR_MAX = 10.0
PCOEFF = 0.0
ICOEFF = 1.0
CTRL_B1 = (ICOEFF + PCOEFF) / 5.0
CTRL_B2 = PCOEFF / 5.0
#: A step proposal within this fraction of the distance to the next grid boundary (control
#: sample, pause, end) is stretched to reach it, instead of leaving a sliver of a step.
REACH_STRETCH = 1.01
#: A step below HMIN_REL * max(1 s, t) ends the trajectory as diverged.
HMIN_REL = 1e-12


@kernel_jit()
def dense_weights(th):
    """Tsit5's dense-output weights b_1..b_7 at theta in [0, 1] (as diffrax writes them)."""
    t2 = th * th
    w1 = (
        -1.0530884977290216
        * th
        * (th - 1.3299890189751412)
        * (t2 - 1.4364028541716351 * th + 0.7139816917074209)
    )
    w2 = 0.1017 * t2 * (t2 - 2.1966568338249754 * th + 1.2949852507374631)
    w3 = 2.490627285651252793 * t2 * (t2 - 2.38535645472061657 * th + 1.57803468208092486)
    w4 = -16.54810288924490272 * (th - 1.21712927295533244) * (th - 0.61620406037800089) * t2
    w5 = 47.37952196281928122 * (th - 1.203071208372362603) * (th - 0.658047292653547382) * t2
    w6 = -34.87065786149660974 * (th - 1.2) * (th - 0.666666666666666667) * t2
    w7 = 2.5 * (th - 1.0) * (th - 0.6) * t2
    return w1, w2, w3, w4, w5, w6, w7


@kernel_jit()
def _put6(L, off, l, f0, f1, f2, f3, f4, f5):
    L[off + l] = f0
    L[off + C1_ + l] = f1
    L[off + C2_ + l] = f2
    L[off + C3_ + l] = f3
    L[off + C4_ + l] = f4
    L[off + C5_ + l] = f5


@kernel_jit()
def _ts_rates(L, nl, quant, cont, out):
    """f(y) of the stage argument y (at ``O_Y*``, sines and cosines done) into the stage
    slope at offset ``out``: the law (4.5) (``cont``) or the held voltage, then (1.6)."""
    for l in range(nl):
        # written out, not a helper returning the six values: such a helper keeps LLVM
        # from vectorizing the loop (6x slower, measured)
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u = lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else L[O_U + l]
        a, b, p = lane_accelerations(L, l, y1, y3, y4, y5, u)
        _put6(L, out, l, y3, y4, y5, a, b, p)


# The stage sums are written out, one function per stage, with the tableau's entries at
# constant indices: the data form (one loop over each stage's entries, or one function
# for every stage with the stage as an argument) ran 1.6x-2.3x slower (measured in one
# process against the unrolled form, 4096 trajectories x 2 s, paper-slow: continuous
# 0.108 s against 0.060 s, sampled at 1 kHz 4.69 s against 2.04 s), so this is the
# fastest form, as numba compiles it.
@kernel_jit()
def _arg2(L, c, l, h):
    return L[O_X0 + c + l] + h * (TS_A[0][0] * L[O_KS1 + c + l])


@kernel_jit()
def _arg3(L, c, l, h):
    return L[O_X0 + c + l] + h * (TS_A[1][0] * L[O_KS1 + c + l] + TS_A[1][1] * L[O_KS2 + c + l])


@kernel_jit()
def _arg4(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A[2][0] * L[O_KS1 + c + l]
        + TS_A[2][1] * L[O_KS2 + c + l]
        + TS_A[2][2] * L[O_KS3 + c + l]
    )


@kernel_jit()
def _arg5(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A[3][0] * L[O_KS1 + c + l]
        + TS_A[3][1] * L[O_KS2 + c + l]
        + TS_A[3][2] * L[O_KS3 + c + l]
        + TS_A[3][3] * L[O_KS4 + c + l]
    )


@kernel_jit()
def _arg6(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A[4][0] * L[O_KS1 + c + l]
        + TS_A[4][1] * L[O_KS2 + c + l]
        + TS_A[4][2] * L[O_KS3 + c + l]
        + TS_A[4][3] * L[O_KS4 + c + l]
        + TS_A[4][4] * L[O_KS5 + c + l]
    )


@kernel_jit()
def _arg7(L, c, l, h):
    """Component ``c`` of the new state (the 5th-order solution, also stage 7's argument)."""
    return L[O_X0 + c + l] + h * (
        TS_A[5][0] * L[O_KS1 + c + l]
        + TS_A[5][1] * L[O_KS2 + c + l]
        + TS_A[5][2] * L[O_KS3 + c + l]
        + TS_A[5][3] * L[O_KS4 + c + l]
        + TS_A[5][4] * L[O_KS5 + c + l]
        + TS_A[5][5] * L[O_KS6 + c + l]
    )


@kernel_jit()
def _ts_stage2(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg2(L, C0, l, h)
        L[O_Y1 + l] = _arg2(L, C1_, l, h)
        L[O_Y3 + l] = _arg2(L, C3_, l, h)
        L[O_Y4 + l] = _arg2(L, C4_, l, h)
        L[O_Y5 + l] = _arg2(L, C5_, l, h)
    lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS2)


@kernel_jit()
def _ts_stage3(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg3(L, C0, l, h)
        L[O_Y1 + l] = _arg3(L, C1_, l, h)
        L[O_Y3 + l] = _arg3(L, C3_, l, h)
        L[O_Y4 + l] = _arg3(L, C4_, l, h)
        L[O_Y5 + l] = _arg3(L, C5_, l, h)
    lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS3)


@kernel_jit()
def _ts_stage4(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg4(L, C0, l, h)
        L[O_Y1 + l] = _arg4(L, C1_, l, h)
        L[O_Y3 + l] = _arg4(L, C3_, l, h)
        L[O_Y4 + l] = _arg4(L, C4_, l, h)
        L[O_Y5 + l] = _arg4(L, C5_, l, h)
    lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS4)


@kernel_jit()
def _ts_stage5(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg5(L, C0, l, h)
        L[O_Y1 + l] = _arg5(L, C1_, l, h)
        L[O_Y3 + l] = _arg5(L, C3_, l, h)
        L[O_Y4 + l] = _arg5(L, C4_, l, h)
        L[O_Y5 + l] = _arg5(L, C5_, l, h)
    lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS5)


@kernel_jit()
def _ts_stage6(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg6(L, C0, l, h)
        L[O_Y1 + l] = _arg6(L, C1_, l, h)
        L[O_Y3 + l] = _arg6(L, C3_, l, h)
        L[O_Y4 + l] = _arg6(L, C4_, l, h)
        L[O_Y5 + l] = _arg6(L, C5_, l, h)
    lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS6)


@kernel_jit()
def tsit5_step(L, nl, quant, cont, rtol, atol, conv_tol, conv_tol_dp, ev):
    """The Tsit5 step of every lane (its own step h, row H): stages 2-6, the new state z
    (rows Z) with f(z) (stage 7, FSAL), the checks at z and the scaled error (row ERR),
    each stage's voltage that of row U (held) or the law at the stage (``cont``)."""
    _ts_stage2(L, nl, quant, cont)
    _ts_stage3(L, nl, quant, cont)
    _ts_stage4(L, nl, quant, cont)
    _ts_stage5(L, nl, quant, cont)
    _ts_stage6(L, nl, quant, cont)
    for l in range(nl):
        h = L[O_H + l]
        L[O_Z0 + l] = _arg7(L, C0, l, h)
        L[O_Z0 + C1_ + l] = _arg7(L, C1_, l, h)
        L[O_Z0 + C2_ + l] = _arg7(L, C2_, l, h)
        L[O_Z0 + C3_ + l] = _arg7(L, C3_, l, h)
        L[O_Z0 + C4_ + l] = _arg7(L, C4_, l, h)
        L[O_Z0 + C5_ + l] = _arg7(L, C5_, l, h)
    _stage7(L, nl, quant, cont, rtol, atol, conv_tol, conv_tol_dp, ev)


@kernel_jit()
def _stage7(L, nl, quant, cont, rtol, atol, conv_tol, conv_tol_dp, ev):
    """f(z) (stage 7, FSAL), the checks at z and the scaled error of the step."""
    fall, check_floor, half_len, mu_b, mu_f, big = ev
    lane_sincos(L, O_Z0, nl)
    for l in range(nl):
        h = L[O_H + l]
        z0 = L[O_Z0 + l]
        z1 = L[O_Z0 + C1_ + l]
        z2 = L[O_Z0 + C2_ + l]
        z3 = L[O_Z0 + C3_ + l]
        z4 = L[O_Z0 + C4_ + l]
        z5 = L[O_Z0 + C5_ + l]
        u = lane_voltage(L, l, z0, z1, z3, z4, z5, quant) if cont else L[O_U + l]
        a, b, p = lane_accelerations(L, l, z1, z3, z4, z5, u)
        _put6(L, O_KS7, l, z3, z4, z5, a, b, p)
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            z1, z3, z4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        L[O_U1 + l] = u
        L[O_NB1 + l] = nb
        L[O_TB1 + l] = tb
        L[O_NF1 + l] = nf
        L[O_TF1 + l] = tf
        s = z0 + z1 + z2 + z3 + z4 + z5 + a + b + p
        L[O_CODE1 + l] = event_code(
            z0,
            z1,
            z3,
            z4,
            z5,
            s,
            sa,
            ca,
            nb,
            tb,
            nf,
            tf,
            R,
            check_floor,
            half_len,
            fall,
            mu_b,
            mu_f,
            big,
        )
        in_ball = (
            (abs(z0) <= conv_tol)
            & (abs(z1) <= conv_tol)
            & (abs(z3) <= conv_tol)
            & (abs(z4) <= conv_tol)
            & (abs(z5) <= conv_tol_dp)
        )
        L[O_INB1 + l] = 1.0 if in_ball else 0.0
        acc = _err_term(L, 0, l, h, z0, rtol, atol)
        acc += _err_term(L, C1_, l, h, z1, rtol, atol)
        acc += _err_term(L, C2_, l, h, z2, rtol, atol)
        acc += _err_term(L, C3_, l, h, z3, rtol, atol)
        acc += _err_term(L, C4_, l, h, z4, rtol, atol)
        acc += _err_term(L, C5_, l, h, z5, rtol, atol)
        L[O_ERR + l] = math.sqrt(acc / 6.0)


@kernel_jit()
def _err_term(L, c, l, h, z, rtol, atol):
    """(error / scale)^2 of component ``c``: the embedded estimate over atol + rtol |y|."""
    e = h * (
        TS_E[0] * L[O_KS1 + c + l]
        + TS_E[1] * L[O_KS2 + c + l]
        + TS_E[2] * L[O_KS3 + c + l]
        + TS_E[3] * L[O_KS4 + c + l]
        + TS_E[4] * L[O_KS5 + c + l]
        + TS_E[5] * L[O_KS6 + c + l]
        + TS_E[6] * L[O_KS7 + c + l]
    )
    q = e / (atol + rtol * max(abs(L[O_X0 + c + l]), abs(z)))
    return q * q


@kernel_jit()
def _ts_prepare(L, nl):
    """Each lane's step: its proposal, or what is left to the next boundary if that is
    within :data:`REACH_STRETCH` of it."""
    for l in range(nl):
        t = L[O_T + l]
        hp = L[O_HP + l]
        tseg = L[O_TSEG + l]
        reach = t + REACH_STRETCH * hp >= tseg
        L[O_H + l] = tseg - t if reach else hp
        L[O_REACH + l] = 1.0 if reach else 0.0


@kernel_jit()
def _dense(L, l, th, h):
    """The state at theta in [0, 1] of the current step (Tsit5's interpolant; z at 1)."""
    if th >= 1.0:
        return (
            L[O_Z0 + l],
            L[O_Z0 + C1_ + l],
            L[O_Z0 + C2_ + l],
            L[O_Z0 + C3_ + l],
            L[O_Z0 + C4_ + l],
            L[O_Z0 + C5_ + l],
        )
    w1, w2, w3, w4, w5, w6, w7 = dense_weights(th)
    out0 = L[O_X0 + l] + h * (
        w1 * L[O_KS1 + l]
        + w2 * L[O_KS2 + l]
        + w3 * L[O_KS3 + l]
        + w4 * L[O_KS4 + l]
        + w5 * L[O_KS5 + l]
        + w6 * L[O_KS6 + l]
        + w7 * L[O_KS7 + l]
    )
    out1 = _dense_c(L, C1_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out2 = _dense_c(L, C2_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out3 = _dense_c(L, C3_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out4 = _dense_c(L, C4_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out5 = _dense_c(L, C5_, l, h, w1, w2, w3, w4, w5, w6, w7)
    return out0, out1, out2, out3, out4, out5


@kernel_jit()
def _dense_c(L, c, l, h, w1, w2, w3, w4, w5, w6, w7):
    return L[O_X0 + c + l] + h * (
        w1 * L[O_KS1 + c + l]
        + w2 * L[O_KS2 + c + l]
        + w3 * L[O_KS3 + c + l]
        + w4 * L[O_KS4 + c + l]
        + w5 * L[O_KS5 + c + l]
        + w6 * L[O_KS6 + c + l]
        + w7 * L[O_KS7 + c + l]
    )


@kernel_jit()
def _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt):
    """Voltage, accelerations, contact forces and outcome check at a state of lane ``l``.

    The scalar twin of a stage of the lane loops (same operations, so the same numbers).
    """
    sa, ca = sincos(y0)
    u = lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else L[O_U + l]
    a, b, p = accelerations_sc(
        sa,
        ca,
        y1,
        y3,
        y4,
        y5,
        u,
        L[O_B + l],
        L[O_C + l],
        L[O_D + l],
        L[O_E + l],
        L[O_K + l],
        L[O_GR + l],
        L[O_C1 + l],
        L[O_C2 + l],
        L[O_S1 + l],
        L[O_S2 + l],
        L[O_IPP + l],
        L[O_AAP + l],
    )
    R = L[O_R + l]
    nb, tb, nf, tf = forces(
        y1, y3, y4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
    )
    half_len = fopt[F_HALF_LENGTH]
    s = y0 + y1 + y2 + y3 + y4 + y5 + a + b + p
    code = event_code(
        y0,
        y1,
        y3,
        y4,
        y5,
        s,
        sa,
        ca,
        nb,
        tb,
        nf,
        tf,
        R,
        math.isfinite(half_len),
        half_len,
        fopt[F_FALL_ANGLE],
        fopt[F_MU_BOARD],
        fopt[F_MU_FLOOR],
        fopt[F_DIVERGE],
    )
    return u, a, b, p, nb, tb, nf, tf, code


@kernel_jit()
def _in_ball(y0, y1, y3, y4, y5, fopt):
    tol = fopt[F_CONV_TOL]
    return (
        (abs(y0) <= tol)
        & (abs(y1) <= tol)
        & (abs(y3) <= tol)
        & (abs(y4) <= tol)
        & (abs(y5) <= fopt[F_CONV_TOL_PHI_DOT])
    )


@kernel_jit()
def _locate_event(L, l, h, quant, cont, fopt, lo, hi):
    """Theta (to rtol of the step) at which the interpolant has an outcome, by bisection
    between ``lo`` (none) and ``hi`` (one)."""
    tol = fopt[F_RTOL]
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        y0, y1, y2, y3, y4, y5 = _dense(L, l, mid, h)
        code = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)[8]
        if code != float(TIMEOUT):
            hi = mid
        else:
            lo = mid
    return hi


@kernel_jit()
def _locate_ball(L, l, h, fopt, entering):
    """Theta (to rtol of the step) at which the interpolant enters (``entering``) or
    leaves the convergence ball, by bisection."""
    lo = 0.0
    hi = 1.0
    tol = fopt[F_RTOL]
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        y0, y1, _, y3, y4, y5 = _dense(L, l, mid, h)
        if _in_ball(y0, y1, y3, y4, y5, fopt) == entering:
            hi = mid
        else:
            lo = mid
    return hi


@kernel_jit()
def _set_point(L, l, th, h, quant, cont, fopt):
    """Make the state at theta of the current step the lane's current point (rows X, U
    and the forces), e.g. where the trajectory stops."""
    if th >= 1.0:
        for c in range(6):
            L[O_X0 + c * LANES + l] = L[O_Z0 + c * LANES + l]
        L[O_U + l] = L[O_U1 + l]
        L[O_NB + l] = L[O_NB1 + l]
        L[O_TB + l] = L[O_TB1 + l]
        L[O_NF + l] = L[O_NF1 + l]
        L[O_TF + l] = L[O_TF1 + l]
        return L[O_CODE1 + l]
    y0, y1, y2, y3, y4, y5 = _dense(L, l, th, h)
    u, _, _, _, nb, tb, nf, tf, code = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
    L[O_X0 + l] = y0
    L[O_X1 + l] = y1
    L[O_X2 + l] = y2
    L[O_X3 + l] = y3
    L[O_X4 + l] = y4
    L[O_X5 + l] = y5
    L[O_U + l] = u
    L[O_NB + l] = nb
    L[O_TB + l] = tb
    L[O_NF + l] = nf
    L[O_TF + l] = tf
    return code


@kernel_jit()
def _records_in_step(L, J, l, i, t0, h, t_lim, bound, rec, quant, cont, fopt, iopt):
    """Records at the grid times in (t0, t_lim] of the current step (those before grid
    index ``bound`` when that is >= 0), from the interpolant."""
    se = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    dt = fopt[F_DT]
    while J[J_JSAVE, l] < n_save:
        j = J[J_JSAVE, l]
        g = j * se
        tj = g * dt
        if (bound >= 0 and g >= bound) or tj > t_lim:
            break
        th = (tj - t0) / h
        y0, y1, y2, y3, y4, y5 = _dense(L, l, th, h)
        u, _, _, _, nb, tb, nf, tf, _ = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
        write_record(rec, i, j, tj, y0, y1, y2, y3, y4, y5, u, nb, tb, nf, tf)
        J[J_JSAVE, l] = j + 1


@kernel_jit()
def _initial_step(L, l, quant, cont, fopt):
    """First step of a trajectory: Hairer, Norsett and Wanner's estimate (as scipy's
    ``select_initial_step`` and diffrax), from f at the start (rows KS1)."""
    rtol = fopt[F_RTOL]
    atol = fopt[F_ATOL]
    d0 = 0.0
    d1 = 0.0
    for c in range(6):
        x = L[O_X0 + c * LANES + l]
        sc = atol + rtol * abs(x)
        d0 += (x / sc) ** 2
        d1 += (L[O_KS1 + c * LANES + l] / sc) ** 2
    d0 = math.sqrt(d0 / 6.0)
    d1 = math.sqrt(d1 / 6.0)
    h0 = 1e-6 if (d0 < 1e-5) | (d1 < 1e-5) else 0.01 * d0 / d1
    y0 = L[O_X0 + l] + h0 * L[O_KS1 + l]
    y1 = L[O_X1 + l] + h0 * L[O_KS1 + C1_ + l]
    y2 = L[O_X2 + l] + h0 * L[O_KS1 + C2_ + l]
    y3 = L[O_X3 + l] + h0 * L[O_KS1 + C3_ + l]
    y4 = L[O_X4 + l] + h0 * L[O_KS1 + C4_ + l]
    y5 = L[O_X5 + l] + h0 * L[O_KS1 + C5_ + l]
    _, a, b, p, _, _, _, _, _ = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
    f1 = (y3, y4, y5, a, b, p)
    d2 = 0.0
    for c in range(6):
        sc = atol + rtol * abs(L[O_X0 + c * LANES + l])
        d2 += ((f1[c] - L[O_KS1 + c * LANES + l]) / sc) ** 2
    d2 = math.sqrt(d2 / 6.0) / h0
    dmax = max(d1, d2)
    h1 = max(1e-6, h0 * 1e-3) if dmax <= 1e-15 else (0.01 / dmax) ** 0.2
    return min(100.0 * h0, h1)


@kernel_jit()
def _at_grid(L, J, l, arrived, carry, opts, out):
    """A lane at grid index J_STEP: just loaded (``arrived`` False) or reached by a step.

    In order: pause (unchecked, as the RK4 path), control sample, the check of the point
    with the voltage now held (re-evaluated after a load or a sample), its record, the end,
    and the next boundary.  Returns False if the lane was freed.
    """
    fopt, iopt = opts
    ubuf = carry[5]
    rec = out[3]
    i = J[J_TRAJ, l]
    s = J[J_STEP, l]
    dt = fopt[F_DT]
    quant = fopt[F_QUANT]
    mode = iopt[I_MODE]
    cont = mode == MODE_CONTINUOUS
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    can_pause = pause_at <= n_end
    ce = iopt[I_CTRL_EVERY]
    if arrived and can_pause and s == pause_at:
        store_lane(L, J, l, i, carry, dt, True)
        free_lane(L, J, l, True)
        return False
    fresh = not arrived
    if mode == MODE_SAMPLED and s == J[J_NSAMP, l] * ce:
        delay = iopt[I_DELAY]
        nbuf = delay + 1
        ns = J[J_NSAMP, l]
        ubuf[i, ns % nbuf] = lane_voltage(
            L, l, L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], quant
        )
        if ns >= delay:
            L[O_U + l] = ubuf[i, (ns - delay) % nbuf]
        J[J_NSAMP, l] = ns + 1
        fresh = True
    t = L[O_T + l]
    if fresh:
        y0 = L[O_X0 + l]
        y1 = L[O_X1 + l]
        y3 = L[O_X3 + l]
        y4 = L[O_X4 + l]
        y5 = L[O_X5 + l]
        u, a, b, p, nb, tb, nf, tf, code = _point(
            L, l, y0, y1, L[O_X2 + l], y3, y4, y5, quant, cont, fopt
        )
        _put6(L, O_KS1, l, y3, y4, y5, a, b, p)
        L[O_U + l] = u
        L[O_NB + l] = nb
        L[O_TB + l] = tb
        L[O_NF + l] = nf
        L[O_TF + l] = tf
        L[O_CODE + l] = code
    se = iopt[I_SAVE_EVERY]
    if se > 0:
        j = J[J_JSAVE, l]
        if j < iopt[I_N_SAVE] and j * se == s:
            write_record(
                rec,
                i,
                j,
                t,
                L[O_X0 + l],
                L[O_X1 + l],
                L[O_X2 + l],
                L[O_X3 + l],
                L[O_X4 + l],
                L[O_X5 + l],
                L[O_U + l],
                L[O_NB + l],
                L[O_TB + l],
                L[O_NF + l],
                L[O_TF + l],
            )
            J[J_JSAVE, l] = j + 1
    code = int(L[O_CODE + l])
    if code != TIMEOUT:
        stop_lane(L, J, l, code, t, carry, out, fopt[F_DT], iopt, True)
        return False
    if not arrived:
        # the ball at a loaded point (a step's end updates it in the step)
        if _in_ball(L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], fopt):
            if L[O_INSIDE + l] == 0.0:
                L[O_INSIDE + l] = 1.0
                L[O_TENTER + l] = t
            if t >= L[O_TENTER + l] + fopt[F_HOLD_TIME]:
                stop_lane(L, J, l, CONVERGED, L[O_TENTER + l], carry, out, fopt[F_DT], iopt, True)
                return False
        else:
            L[O_INSIDE + l] = 0.0
    if s == n_end:
        stop_lane(L, J, l, TIMEOUT, n_end * dt, carry, out, fopt[F_DT], iopt, True)
        return False
    bound = n_end
    if can_pause and pause_at > s:
        bound = min(bound, pause_at)
    if mode == MODE_SAMPLED:
        bound = min(bound, J[J_NSAMP, l] * ce)
    J[J_BOUND, l] = bound
    J[J_STEP, l] = -1
    L[O_TSEG + l] = bound * dt
    L[O_BKIND + l] = _bkind(J, l, bound, iopt)
    if L[O_HP + l] <= 0.0:
        L[O_HP + l] = _initial_step(L, l, quant, cont, fopt)
    _next_record(L, J, l, fopt, iopt)
    return True


@kernel_jit()
def _ts_after_step(L, J, l, carry, opts, out):
    """Accept or reject the step of lane ``l``; locate an outcome, the entry into the
    ball or convergence inside an accepted step; records; the next step.  Returns False
    if the lane was freed."""
    fopt, iopt = opts
    rec = out[3]
    h = L[O_H + l]
    err = L[O_ERR + l]
    t0 = L[O_T + l]
    quant = fopt[F_QUANT]
    cont = iopt[I_MODE] == MODE_CONTINUOUS
    fac = L[O_FAC + l]
    if not (err <= 1.0):
        L[O_NREJ + l] += 1.0
        hn = h * min(SAFETY, max(FACTOR_MIN, fac))
        L[O_HP + l] = hn
        if hn < HMIN_REL * max(1.0, t0):
            stop_lane(L, J, l, DIVERGED, t0, carry, out, fopt[F_DT], iopt, True)
            return False
        return True
    L[O_NACC + l] += 1.0
    reach = L[O_REACH + l] != 0.0
    t1 = L[O_TSEG + l] if reach else t0 + h
    hn = h * min(FACTOR_MAX, max(1.0, fac))
    if reach:
        hn = max(hn, L[O_HP + l])  # a step shortened to reach a boundary keeps its proposal
    L[O_HP + l] = hn
    L[O_LEP + l] = L[O_LE + l]
    # an outcome inside the step
    t_e = math.inf
    th_e = 2.0
    u0 = L[O_U0 + l]
    if cont and _saturation(L[O_U + l], u0) != _saturation(L[O_U1 + l], u0):
        # the forces' corners: where k . x crosses +-u0 inside the step
        for level in (u0, -u0):
            th_c = _locate_corner(L, l, h, level)
            if th_c < min(th_e, 1.0):
                y0, y1, y2, y3, y4, y5 = _dense(L, l, th_c, h)
                if _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)[8] != float(TIMEOUT):
                    th_e = _locate_event(L, l, h, quant, cont, fopt, 0.0, th_c)
    if th_e > 1.0 and L[O_CODE1 + l] != float(TIMEOUT):
        th_e = _locate_event(L, l, h, quant, cont, fopt, 0.0, 1.0)
    if th_e <= 1.0:
        t_e = t1 if th_e >= 1.0 else t0 + th_e * h
    # the convergence ball: entry, exit, and the hold time completed inside the step
    hold_t = fopt[F_HOLD_TIME]
    in1 = L[O_INB1 + l] != 0.0
    t_c = math.inf
    if L[O_INSIDE + l] != 0.0:
        t_x = math.inf if in1 else t0 + _locate_ball(L, l, h, fopt, False) * h
        tc = L[O_TENTER + l] + hold_t
        if tc <= t1 and tc <= t_x:
            t_c = tc
        elif not in1:
            L[O_INSIDE + l] = 0.0
    elif in1:
        th_b = _locate_ball(L, l, h, fopt, True)
        t_b = t1 if th_b >= 1.0 else t0 + th_b * h
        if t_b < t_e:
            L[O_INSIDE + l] = 1.0
            L[O_TENTER + l] = t_b
            if t_b + hold_t <= t1:
                t_c = t_b + hold_t
    save = iopt[I_SAVE_EVERY] > 0
    if t_c < t_e:
        if save:
            _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t_c, -1, rec, quant, cont, fopt, iopt)
        th = 1.0 if t_c >= t1 else max(0.0, (t_c - t0) / h)
        _set_point(L, l, th, h, quant, cont, fopt)
        stop_lane(L, J, l, CONVERGED, L[O_TENTER + l], carry, out, fopt[F_DT], iopt, True)
        return False
    if t_e < math.inf:
        if save:
            _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t_e, -1, rec, quant, cont, fopt, iopt)
        th = 1.0 if t_e >= t1 else (t_e - t0) / h
        code = int(_set_point(L, l, th, h, quant, cont, fopt))
        stop_lane(L, J, l, code, t_e, carry, out, fopt[F_DT], iopt, True)
        return False
    if save:
        bound = J[J_BOUND, l] if reach else -1
        _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t1, bound, rec, quant, cont, fopt, iopt)
    # accept: the new state becomes the current point; stage 7 is the next stage 1 (FSAL)
    for c in range(6):
        L[O_X0 + c * LANES + l] = L[O_Z0 + c * LANES + l]
        L[O_KS1 + c * LANES + l] = L[O_KS7 + c * LANES + l]
    L[O_U + l] = L[O_U1 + l]
    L[O_NB + l] = L[O_NB1 + l]
    L[O_TB + l] = L[O_TB1 + l]
    L[O_NF + l] = L[O_NF1 + l]
    L[O_TF + l] = L[O_TF1 + l]
    L[O_CODE + l] = L[O_CODE1 + l]
    L[O_T + l] = t1
    if reach:
        J[J_STEP, l] = J[J_BOUND, l]
        return _at_grid(L, J, l, True, carry, opts, out)
    _next_record(L, J, l, fopt, iopt)
    return True


@kernel_jit()
def _next_record(L, J, l, fopt, iopt):
    """Time of lane ``l``'s next record (inf: none), for :func:`_ts_commit`."""
    j = J[J_JSAVE, l]
    se = iopt[I_SAVE_EVERY]
    L[O_TREC + l] = j * se * fopt[F_DT] if se > 0 and j < iopt[I_N_SAVE] else math.inf


@kernel_jit()
def _saturation(u, u0):
    """+1 or -1 where the voltage (4.5) is saturated at +u0 or -u0, else 0."""
    return (1.0 if u >= u0 else 0.0) - (1.0 if u <= -u0 else 0.0)


@kernel_jit()
def _law_raw(L, l, y0, y1, y3, y4, y5):
    """The law k . x (4.3) of lane ``l`` before the saturation (4.5)."""
    return (
        L[O_V0 + l]
        + L[O_K1 + l] * y0
        + L[O_K2 + l] * y1
        + L[O_K3 + l] * y3
        + L[O_K4 + l] * y4
        + L[O_K5 + l] * y5
    )


@kernel_jit()
def _locate_corner(L, l, h, level):
    """Theta (to rtol of the step... bisection) where k . x crosses ``level`` inside the
    step, or 2 if it does not change sides between the step's ends."""
    y0, y1, _, y3, y4, y5 = _dense(L, l, 0.0, h)
    below0 = _law_raw(L, l, y0, y1, y3, y4, y5) < level
    y0, y1, _, y3, y4, y5 = _dense(L, l, 1.0, h)
    if (_law_raw(L, l, y0, y1, y3, y4, y5) < level) == below0:
        return 2.0
    lo = 0.0
    hi = 1.0
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        y0, y1, _, y3, y4, y5 = _dense(L, l, mid, h)
        if (_law_raw(L, l, y0, y1, y3, y4, y5) < level) == below0:
            lo = mid
        else:
            hi = mid
    return hi


@kernel_jit()
def _ts_factor(L, nl):
    """The step controller's factor and the log of each lane's error (this loop stays
    scalar: libm's log and exp)."""
    for l in range(nl):
        err = L[O_ERR + l]
        le = 0.0
        if err == 0.0:
            fac = FACTOR_MAX
        elif err < math.inf:
            le = math.log(err)
            fac = SAFETY * math.exp(-CTRL_B1 * le + CTRL_B2 * L[O_LEP + l])
        else:  # inf or NaN: the step left the region where f is finite
            fac = FACTOR_MIN
        L[O_LE + l] = le
        L[O_FAC + l] = fac


@kernel_jit()
def _ts_commit(L, nl, hold_t, cont):
    """The common case of every lane, vectorized: a rejected step shrinks, an accepted
    one with nothing to locate or record becomes the current point (stage 7 the next
    stage 1, FSAL).  Lanes with anything else are marked for :func:`_ts_after_step`:
    an outcome, a change of the convergence ball, convergence, a record, a boundary,
    and, under continuous control, a change of the voltage's saturation (4.5) - the
    contact forces have a corner there, where a brief lift or slip can peak between
    the step's ends."""
    for l in range(nl):
        err = L[O_ERR + l]
        h = L[O_H + l]
        fac = L[O_FAC + l]
        t0 = L[O_T + l]
        acc = err <= 1.0
        rej = not acc
        reach = L[O_REACH + l] != 0.0
        t1 = L[O_TSEG + l] if reach else t0 + h
        inside = L[O_INSIDE + l]
        hp = L[O_HP + l]
        hn = h * (min(FACTOR_MAX, max(1.0, fac)) if acc else min(SAFETY, max(FACTOR_MIN, fac)))
        # a step shortened to reach a boundary keeps its proposal
        hn = max(hn, hp) if acc & reach else hn
        special = acc & (
            (reach & (L[O_BKIND + l] == 0.0))
            | (L[O_CODE1 + l] != float(TIMEOUT))
            | (L[O_INB1 + l] != inside)
            | ((inside != 0.0) & (L[O_TENTER + l] + hold_t <= t1))
            | (L[O_TREC + l] <= t1)
            | (
                cont
                & (_saturation(L[O_U + l], L[O_U0 + l]) != _saturation(L[O_U1 + l], L[O_U0 + l]))
            )
        )
        special = special | (rej & (hn < HMIN_REL * max(1.0, t0)))
        c = acc & (not special)
        r = rej & (not special)
        L[O_SPECIAL + l] = 1.0 if special else 0.0
        L[O_X0 + l] = L[O_Z0 + l] if c else L[O_X0 + l]
        L[O_X1 + l] = L[O_Z0 + C1_ + l] if c else L[O_X1 + l]
        L[O_X2 + l] = L[O_Z0 + C2_ + l] if c else L[O_X2 + l]
        L[O_X3 + l] = L[O_Z0 + C3_ + l] if c else L[O_X3 + l]
        L[O_X4 + l] = L[O_Z0 + C4_ + l] if c else L[O_X4 + l]
        L[O_X5 + l] = L[O_Z0 + C5_ + l] if c else L[O_X5 + l]
        L[O_KS1 + l] = L[O_KS7 + l] if c else L[O_KS1 + l]
        L[O_KS1 + C1_ + l] = L[O_KS7 + C1_ + l] if c else L[O_KS1 + C1_ + l]
        L[O_KS1 + C2_ + l] = L[O_KS7 + C2_ + l] if c else L[O_KS1 + C2_ + l]
        L[O_KS1 + C3_ + l] = L[O_KS7 + C3_ + l] if c else L[O_KS1 + C3_ + l]
        L[O_KS1 + C4_ + l] = L[O_KS7 + C4_ + l] if c else L[O_KS1 + C4_ + l]
        L[O_KS1 + C5_ + l] = L[O_KS7 + C5_ + l] if c else L[O_KS1 + C5_ + l]
        L[O_U + l] = L[O_U1 + l] if c else L[O_U + l]
        L[O_NB + l] = L[O_NB1 + l] if c else L[O_NB + l]
        L[O_TB + l] = L[O_TB1 + l] if c else L[O_TB + l]
        L[O_NF + l] = L[O_NF1 + l] if c else L[O_NF + l]
        L[O_TF + l] = L[O_TF1 + l] if c else L[O_TF + l]
        L[O_T + l] = t1 if c else t0
        L[O_LEP + l] = L[O_LE + l] if c else L[O_LEP + l]
        L[O_HP + l] = hn if c | r else hp
        L[O_NACC + l] = L[O_NACC + l] + (1.0 if c else 0.0)
        L[O_NREJ + l] = L[O_NREJ + l] + (1.0 if r else 0.0)
        L[O_FASTB + l] = 1.0 if c & reach else 0.0


@kernel_jit()
def _bkind(J, l, bound, iopt):
    """1.0 if grid index ``bound`` is a plain control sample of an undelayed sampled law
    (not the end, no pause, no record there): :func:`_ts_samples` then takes it in the
    lane loops instead of :func:`_at_grid`."""
    if iopt[I_MODE] != MODE_SAMPLED or iopt[I_DELAY] != 0:
        return 0.0
    if bound >= iopt[I_N_END] or bound != J[J_NSAMP, l] * iopt[I_CTRL_EVERY]:
        return 0.0
    if iopt[I_PAUSE_AT] <= iopt[I_N_END] and bound == iopt[I_PAUSE_AT]:
        return 0.0
    se = iopt[I_SAVE_EVERY]
    if se > 0 and J[J_JSAVE, l] < iopt[I_N_SAVE] and J[J_JSAVE, l] * se == bound:
        return 0.0
    return 1.0


@kernel_jit()
def _ts_samples(L, J, nl, quant, fopt, iopt, ev):
    """Control samples of the lanes whose step just reached one (:func:`_bkind`), in
    the lane loops: the law (4.5) at the new state, f, the contact forces and the
    outcome check there under the new voltage, and the next boundary - what
    :func:`_at_grid` does, with the same operations.  Returns True if some lane has an
    outcome at its sample (for :func:`_at_grid`'s caller to stop)."""
    dt = fopt[F_DT]
    ce = iopt[I_CTRL_EVERY]
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    can_pause = pause_at <= n_end
    n_fast = 0
    for l in range(nl):
        if L[O_FASTB + l] != 0.0:
            n_fast += 1
            s = J[J_BOUND, l]
            ns = J[J_NSAMP, l] + 1
            J[J_NSAMP, l] = ns
            bound = min(n_end, ns * ce)
            if can_pause and pause_at > s:
                bound = min(bound, pause_at)
            J[J_BOUND, l] = bound
            L[O_TSEG + l] = bound * dt
            L[O_BKIND + l] = _bkind(J, l, bound, iopt)
    if n_fast == 0:
        return False
    for l in range(nl):
        fast = L[O_FASTB + l] != 0.0
        v = lane_voltage(
            L, l, L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], quant
        )
        L[O_U + l] = v if fast else L[O_U + l]
    fall, check_floor, half_len, mu_b, mu_f, big = ev
    lane_sincos(L, O_X0, nl)
    any_event = False
    for l in range(nl):
        fast = L[O_FASTB + l] != 0.0
        x0 = L[O_X0 + l]
        x1 = L[O_X1 + l]
        x2 = L[O_X2 + l]
        x3 = L[O_X3 + l]
        x4 = L[O_X4 + l]
        x5 = L[O_X5 + l]
        a, b, p = lane_accelerations(L, l, x1, x3, x4, x5, L[O_U + l])
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            x1, x3, x4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        sm = x0 + x1 + x2 + x3 + x4 + x5 + a + b + p
        code = event_code(
            x0, x1, x3, x4, x5, sm, sa, ca, nb, tb, nf, tf, R, check_floor, half_len, fall,
            mu_b, mu_f, big,
        )  # fmt: skip
        L[O_KS1 + C3_ + l] = a if fast else L[O_KS1 + C3_ + l]
        L[O_KS1 + C4_ + l] = b if fast else L[O_KS1 + C4_ + l]
        L[O_KS1 + C5_ + l] = p if fast else L[O_KS1 + C5_ + l]
        L[O_NB + l] = nb if fast else L[O_NB + l]
        L[O_TB + l] = tb if fast else L[O_TB + l]
        L[O_NF + l] = nf if fast else L[O_NF + l]
        L[O_TF + l] = tf if fast else L[O_TF + l]
        L[O_CODE + l] = code if fast else L[O_CODE + l]
        any_event = any_event | (fast & (code != float(TIMEOUT)))
    return any_event


@kernel_jit()
def worker(w, n_workers, nl, idx, carry, inputs, opts, out):
    """Trajectories idx[w], idx[w + n_workers], ..., ``LANES`` at a time, by Tsit5 steps,
    each lane at its own time and step."""
    fopt, iopt = opts
    hcar, lcar, nsteps = carry[6], carry[7], carry[8]
    n = idx.shape[0]
    n_mine = (n - w + n_workers - 1) // n_workers
    nl = min(nl, n_mine)
    dt = fopt[F_DT]
    conv_tol = fopt[F_CONV_TOL]
    conv_tol_dp = fopt[F_CONV_TOL_PHI_DOT]
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    mu_b = fopt[F_MU_BOARD]
    mu_f = fopt[F_MU_FLOOR]
    big = fopt[F_DIVERGE]
    quant = fopt[F_QUANT]
    rtol = fopt[F_RTOL]
    atol = fopt[F_ATOL]
    hold_t = fopt[F_HOLD_TIME]
    cont = iopt[I_MODE] == MODE_CONTINUOUS
    check_floor = math.isfinite(half_len)
    sampled = iopt[I_MODE] == MODE_SAMPLED
    ev = (fall, check_floor, half_len, mu_b, mu_f, big)
    L = np.zeros(N_AROWS * LANES)
    J = np.full((N_JROWS_A, LANES), -1, dtype=np.int64)
    n_next = 0
    n_active = 0
    while True:
        # (re)fill free lanes; a trajectory that ends at its first point frees its lane
        # again at once
        if n_active < nl and n_next < n_mine:
            for l in range(nl):
                while J[J_TRAJ, l] < 0 and n_next < n_mine:
                    i = idx[w + n_next * n_workers]
                    n_next += 1
                    load_lane(L, J, l, i, carry, inputs, dt, iopt)
                    L[O_HP + l] = hcar[i]
                    L[O_LEP + l] = lcar[i]
                    L[O_NACC + l] = nsteps[i, 0]
                    L[O_NREJ + l] = nsteps[i, 1]
                    if _at_grid(L, J, l, False, carry, opts, out):
                        n_active += 1
        if n_active == 0:
            break
        _ts_prepare(L, nl)
        tsit5_step(L, nl, quant, cont, rtol, atol, conv_tol, conv_tol_dp, ev)
        _ts_factor(L, nl)
        _ts_commit(L, nl, hold_t, cont)
        for l in range(nl):
            if J[J_TRAJ, l] >= 0 and L[O_SPECIAL + l] != 0.0:
                if not _ts_after_step(L, J, l, carry, opts, out):
                    n_active -= 1
        if sampled and _ts_samples(L, J, nl, quant, fopt, iopt, ev):
            for l in range(nl):
                code = int(L[O_CODE + l])
                if L[O_FASTB + l] != 0.0 and code != TIMEOUT:
                    # an outcome at the sample, under the new voltage: the trajectory
                    # ends there, at the grid point
                    J[J_STEP, l] = round(L[O_T + l] / dt)
                    stop_lane(L, J, l, code, L[O_T + l], carry, out, fopt[F_DT], iopt, True)
                    n_active -= 1


@kernel_jit(parallel=True)
def run_workers(n_workers, nl, idx, carry, inputs, opts, out):
    """One :func:`worker` per thread."""
    for w in prange(n_workers):
        worker(w, n_workers, nl, idx, carry, inputs, opts, out)


@kernel_jit()
def run_serial(nl, idx, carry, inputs, opts, out):
    """One :func:`worker` on the calling thread (small batches: no thread wake-up)."""
    worker(0, 1, nl, idx, carry, inputs, opts, out)
