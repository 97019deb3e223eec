"""Compiled (numba) kernels of the batched engine: a transcription of (1.4)-(1.6), (4.1),
(4.5) and of the contact forces of :mod:`equilibrist.sim.contact`.

This module is private.  Its right-hand side is *not* an independent physics definition:
it is a scalar transcription of :func:`equilibrist.model.dynamics.rhs` and of
:func:`equilibrist.sim.contact.contact_forces`, verified against them to 1e-12 by
``tests/test_sim_engine.py``.  Everything a trajectory needs is hoisted out of the time
loop (derived coefficients, gains), the loop allocates nothing, and the 3x3 solve of
(1.6) is done in closed form using the zero pattern of the mass matrix.

Speed.  One trajectory is a chain of dependent RK4 stages, each waiting on sin/cos and
two divisions, so a scalar loop over one trajectory is latency-bound.  :func:`run`
therefore advances ``LANES`` trajectories of one worker together, stage by stage, in
short loops over a ``(rows, LANES)`` scratch array that LLVM vectorizes (AVX2/AVX-512)
and whose lanes are independent, so their latencies overlap.  sin and cos come from one
branch-free :func:`sincos` (fdlibm's kernels and Cody-Waite reduction, < 1 ulp in
tests) that vectorizes where libm's scalar calls cannot; the rare argument beyond
``SINCOS_FAST_MAX`` falls back to libm.  Lane arithmetic does not depend on the lane or
on the other lanes, so results are the same for any thread count, batch composition or
lane placement.  A lane whose trajectory stops (any event) is refilled with the worker's
next trajectory at the next step, and trajectories are dealt to workers round-robin,
so clustered early stops (a region sweep) neither idle a lane nor a thread.  Events and
contact forces are still checked at every step.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

# Column order of the per-trajectory parameter matrix: equilibrist.params.PARAM_FIELDS.
P_L, P_A, P_JU, P_JM, P_R, P_M, P_C1, P_J, P_M0, P_U0, P_C2, P_J0, P_GAMMA, P_MF, P_G = range(15)

# Outcome codes (mirrored by equilibrist.sim.engine.Outcome).
TIMEOUT, CONVERGED, FALLEN, FLOOR, ROLLED_OFF, LIFT, SLIP, DIVERGED = range(8)

# Float options vector.
(
    F_DT,
    F_CONV_TOL,
    F_CONV_TOL_PHI_DOT,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_MU_BOARD,
    F_MU_FLOOR,
    F_DIVERGE,
    F_QUANT,
) = range(9)
N_FOPT = 9

# Integer options vector.
I_N_STEPS, I_CTRL_EVERY, I_DELAY, I_HOLD_STEPS, I_SAVE_EVERY, I_N_SAVE = range(6)
N_IOPT = 6

# Columns of the recorded trajectories.
N_REC = 12

#: Trajectories advanced together by one worker (see the module docstring).
LANES = 32

# Rows of a worker's float scratch array, shape (N_ROWS, LANES): per-lane coefficients,
# state, voltage, stage values, RK4 sums, convergence bookkeeping.
(
    L_B,
    L_C,
    L_D,
    L_E,
    L_K,
    L_GR,
    L_C1,
    L_C2,
    L_S1,
    L_S2,
    L_IPP,
    L_AAP,
    L_R,
    L_U0,
    L_G,
    L_M0,
    L_MM,
    L_ZC,
    L_K1,
    L_K2,
    L_K3,
    L_K4,
    L_K5,
    L_V0,
    L_X0,
    L_X1,
    L_X2,
    L_X3,
    L_X4,
    L_X5,
    L_U,
    L_SA,
    L_CA,
    L_Y0,
    L_Y1,
    L_Y3,
    L_Y4,
    L_Y5,
    L_S0X,
    L_S1X,
    L_S2X,
    L_S3X,
    L_S4X,
    L_S5X,
    L_NB,
    L_TB,
    L_NF,
    L_TF,
    L_CODE,
    L_T,
    L_INSIDE,
    L_TENTER,
) = range(52)
N_ROWS = 52
# L is flat, L[row * LANES + lane], so that every row offset is a compile-time constant
# and LLVM sees that rows do not overlap (it then vectorizes across lanes).
O_B = L_B * LANES
O_C = L_C * LANES
O_D = L_D * LANES
O_E = L_E * LANES
O_K = L_K * LANES
O_GR = L_GR * LANES
O_C1 = L_C1 * LANES
O_C2 = L_C2 * LANES
O_S1 = L_S1 * LANES
O_S2 = L_S2 * LANES
O_IPP = L_IPP * LANES
O_AAP = L_AAP * LANES
O_R = L_R * LANES
O_U0 = L_U0 * LANES
O_G = L_G * LANES
O_M0 = L_M0 * LANES
O_MM = L_MM * LANES
O_ZC = L_ZC * LANES
O_K1 = L_K1 * LANES
O_K2 = L_K2 * LANES
O_K3 = L_K3 * LANES
O_K4 = L_K4 * LANES
O_K5 = L_K5 * LANES
O_V0 = L_V0 * LANES
O_X0 = L_X0 * LANES
O_X1 = L_X1 * LANES
O_X2 = L_X2 * LANES
O_X3 = L_X3 * LANES
O_X4 = L_X4 * LANES
O_X5 = L_X5 * LANES
O_U = L_U * LANES
O_SA = L_SA * LANES
O_CA = L_CA * LANES
O_Y0 = L_Y0 * LANES
O_Y1 = L_Y1 * LANES
O_Y3 = L_Y3 * LANES
O_Y4 = L_Y4 * LANES
O_Y5 = L_Y5 * LANES
O_S0X = L_S0X * LANES
O_S1X = L_S1X * LANES
O_S2X = L_S2X * LANES
O_S3X = L_S3X * LANES
O_S4X = L_S4X * LANES
O_S5X = L_S5X * LANES
O_NB = L_NB * LANES
O_TB = L_TB * LANES
O_NF = L_NF * LANES
O_TF = L_TF * LANES
O_CODE = L_CODE * LANES
O_T = L_T * LANES
O_INSIDE = L_INSIDE * LANES
O_TENTER = L_TENTER * LANES

# Rows of a worker's integer scratch array (scalar bookkeeping only).
J_TRAJ, J_STEP, J_CTRL, J_NSAMP, J_SAVE, J_JSAVE = range(6)
N_JROWS = 6

# sin/cos: Cody-Waite reduction by pi/2 in three parts (pi/2 = PIO2_1 + PIO2_2 + PIO2_3,
# the first two with 33 significant bits, so n * PIO2_{1,2} is exact for |n| < 2**20),
# then the fdlibm (FreeBSD k_sin.c, k_cos.c) minimax kernels on [-pi/4, pi/4].
TWO_OVER_PI = 6.36619772367581382433e-01
PIO2_1 = 1.57079632673412561417e00
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624871116645580e-21
#: Largest |x| given to the branch-free reduction; beyond it (and for non-finite x) libm.
SINCOS_FAST_MAX = 1.0e5
S1 = -1.66666666666666324348e-01
S2 = 8.33333333332248946124e-03
S3 = -1.98412698298579493134e-04
S4 = 2.75573137070700676789e-06
S5 = -2.50507602534068634195e-08
S6 = 1.58969099521155010221e-10
C1 = 4.16666666666666019037e-02
C2 = -1.38888888888741095749e-03
C3 = 2.48015872894767294178e-05
C4 = -2.75573143513906633035e-07
C5 = 2.08757232129817482790e-09
C6 = -1.13596475577881948265e-11

_JIT = {"cache": True, "fastmath": False, "error_model": "numpy"}


@njit(**_JIT)
def sincos_fast(x):
    """(sin x, cos x) without branches, accurate for |x| <= SINCOS_FAST_MAX."""
    n = np.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3
    z = r * r
    v = z * r
    s = r + v * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    w = z * z
    q = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * q)
    # quadrant n mod 4 in floating point (exact): rotate (s, c) by n quarter turns
    quad = n - 4.0 * np.floor(n * 0.25)
    odd = (quad == 1.0) | (quad == 3.0)
    sn = c if odd else s
    cs = s if odd else c
    sn = -sn if quad >= 2.0 else sn
    cs = -cs if (quad == 1.0) | (quad == 2.0) else cs
    return sn, cs


@njit(**_JIT)
def sincos(x):
    """(sin x, cos x): :func:`sincos_fast`, or libm for |x| > SINCOS_FAST_MAX or non-finite x."""
    if abs(x) <= SINCOS_FAST_MAX:
        return sincos_fast(x)
    return math.sin(x), math.cos(x)


@njit(**_JIT)
def sincos_batch(X, OUT):
    """:func:`sincos` over an array (test entry point): OUT[:, 0] = sin, OUT[:, 1] = cos."""
    for j in range(X.shape[0]):
        s, c = sincos(X[j])
        OUT[j, 0] = s
        OUT[j, 1] = c


@njit(**_JIT)
def coefficients(P, i):
    """Derived coefficients of (1.4) for row ``i`` of the parameter matrix."""
    R = P[i, P_R]
    M = P[i, P_M]
    m = P[i, P_MF]
    mm = M + m
    z_c = (P[i, P_A] * M + P[i, P_L] * m) / mm
    b = R * mm * (R + z_c)
    c = mm * R * R
    e = P[i, P_J0] + P[i, P_M0] * R * R
    d = M * P[i, P_A] ** 2 + m * P[i, P_L] ** 2 + P[i, P_J] + P[i, P_JM] + P[i, P_JU] + e
    k = R * mm * (2.0 * R + z_c)
    gam = P[i, P_GAMMA]
    a_pp = P[i, P_JM] + gam * gam * P[i, P_JU]
    a_ap = P[i, P_JM] + gam * P[i, P_JU]
    gR = P[i, P_G] / R
    # hoisted for the closed-form solve in accelerations()
    s1 = a_ap / a_pp
    s2 = a_ap * s1
    i_pp = 1.0 / a_pp
    return b, c, d, e, k, gR, P[i, P_C1], P[i, P_C2], s1, s2, i_pp, a_ap


@njit(**_JIT)
def accelerations_sc(sa, ca, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """(alpha'', beta'', phi'') of (1.6) with Q = c1 u - c2 phi' (4.1), closed-form solve.

    ``sa``, ``ca`` are sin(alpha), cos(alpha).  The mass matrix [[A, -B, P], [-B, C, 0],
    [P, 0, F]] (P = a_alphaphi, F = a_phiphi) is eliminated row by row:
    phi'' = (Q - P alpha'')/F, beta'' = (f2 + B alpha'')/C, then the first row gives
    alpha'' = (C f1 + B f2 - C Q P/F) / (C (A - P^2/F) - B^2).  One division serves both
    1/C and 1/D.  ``s1 = P/F``, ``s2 = P^2/F``, ``i_pp = 1/F`` are hoisted by the caller.
    """
    one_ca = 1.0 + ca
    c_be = c * be
    A = 2.0 * b * one_ca + c_be * (be + 2.0 * sa) + d
    Cbb = 2.0 * c * one_ca + e
    Bab = k * one_ca + c_be * sa + e
    inertia = b * sa - c_be * ca
    da2 = da * da
    cdadb = 2.0 * c * da * db
    f1 = inertia * (da2 + gR) - cdadb * (be + sa)
    f2 = (c_be - inertia) * da2 + cdadb * sa - gR * c * sa
    Q = c1 * u - c2 * dp
    D = Cbb * (A - s2) - Bab * Bab
    r = 1.0 / (D * Cbb)
    dda = (Cbb * (f1 - s1 * Q) + Bab * f2) * Cbb * r
    ddb = (f2 + Bab * dda) * D * r
    ddp = (Q - a_ap * dda) * i_pp
    return dda, ddb, ddp


@njit(**_JIT)
def accelerations(al, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """:func:`accelerations_sc` at angle ``al``; also returns sin(alpha), cos(alpha)."""
    sa, ca = sincos(al)
    dda, ddb, ddp = accelerations_sc(
        sa, ca, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    return dda, ddb, ddp, sa, ca


@njit(**_JIT)
def forces(be, da, db, dda, ddb, sa, ca, R, z_c, mm, m0, g):
    """Contact forces (N_board, T_board, N_floor, T_floor) from Newton's second law.

    Transcription of :func:`equilibrist.sim.contact.contact_forces`.
    """
    one_ca = 1.0 + ca
    Rz = R + z_c
    dadb2 = 2.0 * da * db
    da2 = da * da
    ax = (
        (-R * one_ca - R * be * sa - z_c * ca) * dda
        + R * one_ca * ddb
        + (Rz * sa - R * be * ca) * da2
        - R * sa * dadb2
    )
    az = (-Rz * sa + R * be * ca) * dda + R * sa * ddb + (-Rz * ca - R * be * sa) * da2
    az += R * ca * dadb2
    fx = mm * ax
    fz = mm * (az + g)
    n_board = -sa * fx + ca * fz
    t_board = ca * fx + sa * fz
    n_floor = fz + m0 * g
    t_floor = fx - m0 * R * (dda - ddb)
    return n_board, t_board, n_floor, t_floor


@njit(**_JIT)
def rhs_single(P, i, x, u, out):
    """x' for one state ``x`` (6,) and voltage ``u`` with the parameters of row ``i``."""
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap = coefficients(P, i)
    dda, ddb, ddp, _, _ = accelerations(
        x[0], x[1], x[3], x[4], x[5], u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = dda
    out[4] = ddb
    out[5] = ddp


@njit(parallel=True, **_JIT)
def rhs_batch(P, X, U, OUT):
    """:func:`rhs_single` over a batch (test entry point)."""
    for i in prange(X.shape[0]):
        rhs_single(P, i, X[i], U[i], OUT[i])


@njit(parallel=True, **_JIT)
def forces_batch(P, X, U, OUT):
    """Contact forces over a batch of states and voltages (test entry point)."""
    for i in prange(X.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap = coefficients(P, i)
        x = X[i]
        dda, ddb, _, sa, ca = accelerations(
            x[0], x[1], x[3], x[4], x[5], U[i], b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        R = P[i, P_R]
        mm = P[i, P_M] + P[i, P_MF]
        z_c = (P[i, P_A] * P[i, P_M] + P[i, P_L] * P[i, P_MF]) / mm
        nb, tb, nf, tf = forces(
            x[1], x[3], x[4], dda, ddb, sa, ca, R, z_c, mm, P[i, P_M0], P[i, P_G]
        )
        OUT[i, 0] = nb
        OUT[i, 1] = tb
        OUT[i, 2] = nf
        OUT[i, 3] = tf


@njit(**_JIT)
def _voltage(al, be, da, db, dp, v0, k1, k2, k3, k4, k5, u0, quant):
    """Saturated law (4.5), then quantization (written without branches: it vectorizes).

    The measurement errors of section 6 are folded into the gains by the caller:
    k . (bias + scale x) = v0 + (k scale) . x.
    """
    v = v0 + k1 * al + k2 * be + k3 * da + k4 * db + k5 * dp
    v = u0 if v > u0 else v
    v = -u0 if v < -u0 else v
    vq = quant * np.floor(v / quant + 0.5)
    vq = vq - quant if vq > u0 else (vq + quant if vq < -u0 else vq)
    return vq if quant > 0.0 else v


@njit(inline="always", **_JIT)
def _lane_voltage(L, l, al, be, da, db, dp, quant):
    return _voltage(
        al,
        be,
        da,
        db,
        dp,
        L[O_V0 + l],
        L[O_K1 + l],
        L[O_K2 + l],
        L[O_K3 + l],
        L[O_K4 + l],
        L[O_K5 + l],
        L[O_U0 + l],
        quant,
    )


@njit(inline="always", **_JIT)
def _lane_accelerations(L, l, be, da, db, dp, u):
    return accelerations_sc(
        L[O_SA + l],
        L[O_CA + l],
        be,
        da,
        db,
        dp,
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


@njit(**_JIT)
def _lane_sincos(L, off, nl):
    """sin/cos of the row at offset ``off`` of every lane into rows L_SA, L_CA."""
    n_slow = 0
    for l in range(nl):
        s, c = sincos_fast(L[off + l])
        L[O_SA + l] = s
        L[O_CA + l] = c
        n_slow += not (abs(L[off + l]) <= SINCOS_FAST_MAX)
    if n_slow:
        for l in range(nl):
            x = L[off + l]
            if not (abs(x) <= SINCOS_FAST_MAX):
                L[O_SA + l] = math.sin(x)
                L[O_CA + l] = math.cos(x)


@njit(**_JIT)
def _load_lane(L, J, l, i, X0, P, K, bias, scale):
    """Start trajectory ``i`` in lane ``l``."""
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap = coefficients(P, i)
    L[O_B + l] = b
    L[O_C + l] = c
    L[O_D + l] = d
    L[O_E + l] = e
    L[O_K + l] = k
    L[O_GR + l] = gR
    L[O_C1 + l] = c1
    L[O_C2 + l] = c2
    L[O_S1 + l] = s1
    L[O_S2 + l] = s2
    L[O_IPP + l] = i_pp
    L[O_AAP + l] = a_ap
    mm = P[i, P_M] + P[i, P_MF]
    L[O_R + l] = P[i, P_R]
    L[O_U0 + l] = P[i, P_U0]
    L[O_G + l] = P[i, P_G]
    L[O_M0 + l] = P[i, P_M0]
    L[O_MM + l] = mm
    L[O_ZC + l] = (P[i, P_A] * P[i, P_M] + P[i, P_L] * P[i, P_MF]) / mm
    L[O_K1 + l] = K[i, 0] * scale[0]
    L[O_K2 + l] = K[i, 1] * scale[1]
    L[O_K3 + l] = K[i, 2] * scale[2]
    L[O_K4 + l] = K[i, 3] * scale[3]
    L[O_K5 + l] = K[i, 4] * scale[4]
    L[O_V0 + l] = (
        K[i, 0] * bias[0]
        + K[i, 1] * bias[1]
        + K[i, 2] * bias[2]
        + K[i, 3] * bias[3]
        + K[i, 4] * bias[4]
    )
    for j in range(6):
        L[O_X0 + j * LANES + l] = X0[i, j]
    L[O_U + l] = 0.0
    L[O_T + l] = 0.0
    L[O_INSIDE + l] = 0.0
    L[O_TENTER + l] = 0.0
    J[J_TRAJ, l] = i
    J[J_STEP, l] = 0
    J[J_CTRL, l] = 0  # steps until the next control sample
    J[J_NSAMP, l] = 0
    J[J_SAVE, l] = 0  # steps until the next record
    J[J_JSAVE, l] = 0


@njit(**_JIT)
def _stage_first(
    L,
    nl,
    quant,
    cont,
    h2,
    conv_tol,
    conv_tol_dp,
    fall,
    check_floor,
    half_len,
    mu_b,
    mu_f,
    big,
    hold,
):
    """RK4 stage 1 at x for every lane, with the contact forces and the event code.

    Events are checked in order of severity (most severe assigned last, so it wins),
    exactly as listed in :class:`equilibrist.sim.engine.Outcome`.
    """
    _lane_sincos(L, O_X0, nl)
    for l in range(nl):
        x0 = L[O_X0 + l]
        x1 = L[O_X1 + l]
        x2 = L[O_X2 + l]
        x3 = L[O_X3 + l]
        x4 = L[O_X4 + l]
        x5 = L[O_X5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, x0, x1, x3, x4, x5, quant) if cont else u_held
        L[O_U + l] = u
        a1, b1, p1 = _lane_accelerations(L, l, x1, x3, x4, x5, u)
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            x1, x3, x4, a1, b1, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        L[O_NB + l] = nb
        L[O_TB + l] = tb
        L[O_NF + l] = nf
        L[O_TF + l] = tf
        # events, most severe last so that it wins
        s = x0 + x1 + x2 + x3 + x4 + x5 + a1 + b1 + p1
        code = 0.0
        if (abs(tb) > mu_b * nb) | (abs(tf) > mu_f * nf):
            code = float(SLIP)
        if (nb <= 0.0) | (nf <= 0.0):
            code = float(LIFT)
        if check_floor & (R * abs(x1) >= half_len):
            code = float(ROLLED_OFF)
        if check_floor & (R * (1.0 + ca + x1 * sa) - half_len * abs(sa) <= 0.0):
            code = float(FLOOR)
        if abs(x0) >= fall:
            code = float(FALLEN)
        big_rate = (abs(x3) > big) | (abs(x4) > big) | (abs(x5) > big)
        if (not (abs(s) < math.inf)) | big_rate:
            code = float(DIVERGED)
        in_ball = (
            (abs(x0) <= conv_tol)
            & (abs(x1) <= conv_tol)
            & (abs(x3) <= conv_tol)
            & (abs(x4) <= conv_tol)
            & (abs(x5) <= conv_tol_dp)
        )
        inside = L[O_INSIDE + l]
        t = L[O_T + l]
        t_enter = L[O_TENTER + l]
        L[O_TENTER + l] = t if in_ball & (inside == 0.0) else t_enter
        inside = inside + 1.0 if in_ball else 0.0
        L[O_INSIDE + l] = inside
        if (code == 0.0) & (inside > hold):
            code = float(CONVERGED)
        L[O_CODE + l] = code
        # RK4 sums and the argument of stage 2
        L[O_S0X + l] = x3
        L[O_S1X + l] = x4
        L[O_S2X + l] = x5
        L[O_S3X + l] = a1
        L[O_S4X + l] = b1
        L[O_S5X + l] = p1
        L[O_Y0 + l] = x0 + h2 * x3
        L[O_Y1 + l] = x1 + h2 * x4
        L[O_Y3 + l] = x3 + h2 * a1
        L[O_Y4 + l] = x4 + h2 * b1
        L[O_Y5 + l] = x5 + h2 * p1


@njit(**_JIT)
def _stage_mid(L, nl, quant, cont, hk):
    """RK4 stage 2 (``hk = dt/2``) or 3 (``hk = dt``) at y; writes the next stage's y."""
    _lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = _lane_accelerations(L, l, y1, y3, y4, y5, u)
        L[O_S0X + l] = L[O_S0X + l] + 2.0 * y3
        L[O_S1X + l] = L[O_S1X + l] + 2.0 * y4
        L[O_S2X + l] = L[O_S2X + l] + 2.0 * y5
        L[O_S3X + l] = L[O_S3X + l] + 2.0 * ak
        L[O_S4X + l] = L[O_S4X + l] + 2.0 * bk
        L[O_S5X + l] = L[O_S5X + l] + 2.0 * pk
        L[O_Y0 + l] = L[O_X0 + l] + hk * y3
        L[O_Y1 + l] = L[O_X1 + l] + hk * y4
        L[O_Y3 + l] = L[O_X3 + l] + hk * ak
        L[O_Y4 + l] = L[O_X4 + l] + hk * bk
        L[O_Y5 + l] = L[O_X5 + l] + hk * pk


@njit(**_JIT)
def _stage_last(L, nl, quant, cont, h6):
    """RK4 stage 4 at y and the update x += dt/6 (k1 + 2 k2 + 2 k3 + k4)."""
    _lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = _lane_accelerations(L, l, y1, y3, y4, y5, u)
        L[O_X0 + l] = L[O_X0 + l] + h6 * (L[O_S0X + l] + y3)
        L[O_X1 + l] = L[O_X1 + l] + h6 * (L[O_S1X + l] + y4)
        L[O_X2 + l] = L[O_X2 + l] + h6 * (L[O_S2X + l] + y5)
        L[O_X3 + l] = L[O_X3 + l] + h6 * (L[O_S3X + l] + ak)
        L[O_X4 + l] = L[O_X4 + l] + h6 * (L[O_S4X + l] + bk)
        L[O_X5 + l] = L[O_X5 + l] + h6 * (L[O_S5X + l] + pk)


@njit(**_JIT)
def _worker(
    w, n_workers, nl, X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf
):
    """Trajectories w, w + n_workers, ... of :func:`run`, ``LANES`` at a time."""
    n = X0.shape[0]
    n_mine = (n - w + n_workers - 1) // n_workers
    nl = min(nl, n_mine)  # a small batch does not pay for idle lanes
    dt = fopt[F_DT]
    conv_tol = fopt[F_CONV_TOL]
    conv_tol_dp = fopt[F_CONV_TOL_PHI_DOT]
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    mu_b = fopt[F_MU_BOARD]
    mu_f = fopt[F_MU_FLOOR]
    big = fopt[F_DIVERGE]
    quant = fopt[F_QUANT]
    n_steps = iopt[I_N_STEPS]
    ctrl_every = iopt[I_CTRL_EVERY]
    delay = iopt[I_DELAY]
    hold = float(iopt[I_HOLD_STEPS])
    save_every = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    nbuf = delay + 1
    cont = ctrl_every == 0
    check_floor = math.isfinite(half_len)  # an infinite board never ends
    h2 = 0.5 * dt
    h6 = dt / 6.0
    L = np.zeros(N_ROWS * LANES)
    J = np.full((N_JROWS, LANES), -1, dtype=np.int64)
    n_next = 0  # trajectories of this worker started so far
    n_active = 0
    while True:
        # (re)fill free lanes; an idle lane keeps the state x = 0, which stays 0
        if n_active < nl and n_next < n_mine:
            for l in range(nl):
                if J[J_TRAJ, l] < 0 and n_next < n_mine:
                    _load_lane(L, J, l, w + n_next * n_workers, X0, P, K, bias, scale)
                    n_next += 1
                    n_active += 1
        if n_active == 0:
            break
        if not cont:
            # sampled-data control: zero-order hold with `delay` samples of latency
            for l in range(nl):
                i = J[J_TRAJ, l]
                if i >= 0 and J[J_CTRL, l] == 0:
                    J[J_CTRL, l] = ctrl_every
                    ns = J[J_NSAMP, l]
                    ubuf[i, ns % nbuf] = _lane_voltage(
                        L, l, L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], quant
                    )
                    if ns >= delay:
                        L[O_U + l] = ubuf[i, (ns - delay) % nbuf]
                    J[J_NSAMP, l] = ns + 1
                J[J_CTRL, l] -= 1

        # stage 1 at x: accelerations, contact forces, events
        _stage_first(
            L,
            nl,
            quant,
            cont,
            h2,
            conv_tol,
            conv_tol_dp,
            fall,
            check_floor,
            half_len,
            mu_b,
            mu_f,
            big,
            hold,
        )

        # records, then stop lanes with an event or at the end
        for l in range(nl):
            i = J[J_TRAJ, l]
            if i < 0:
                continue
            step = J[J_STEP, l]
            if save_every > 0:
                if J[J_SAVE, l] == 0:
                    J[J_SAVE, l] = save_every
                    j = J[J_JSAVE, l]
                    J[J_JSAVE, l] = j + 1
                    if j < n_save:
                        rec[i, j, 0] = L[O_T + l]
                        for col in range(6):
                            rec[i, j, 1 + col] = L[O_X0 + col * LANES + l]
                        rec[i, j, 7] = L[O_U + l]
                        rec[i, j, 8] = L[O_NB + l]
                        rec[i, j, 9] = L[O_TB + l]
                        rec[i, j, 10] = L[O_NF + l]
                        rec[i, j, 11] = L[O_TF + l]
                J[J_SAVE, l] -= 1
            code = int(L[O_CODE + l])
            if code != TIMEOUT or step == n_steps:
                for col in range(6):
                    X_out[i, col] = L[O_X0 + col * LANES + l]
                outcome[i] = code
                if code == TIMEOUT:
                    t_event[i] = n_steps * dt
                elif code == CONVERGED:
                    t_event[i] = L[O_TENTER + l]
                else:
                    t_event[i] = L[O_T + l]
                if save_every > 0:
                    # rows after the stop are NaN: the trajectory ended there
                    for j in range(J[J_JSAVE, l], n_save):
                        for col in range(N_REC):
                            rec[i, j, col] = np.nan
                J[J_TRAJ, l] = -1
                n_active -= 1
                # the rest of this step then maps x = 0 to x = 0 in this lane
                for row in range(L_X0, L_S5X + 1):
                    L[row * LANES + l] = 0.0
            else:
                J[J_STEP, l] = step + 1
                L[O_T + l] = (step + 1) * dt

        # stages 2 to 4; the voltage is held over the step when sampled, re-evaluated
        # per stage when continuous
        _stage_mid(L, nl, quant, cont, h2)
        _stage_mid(L, nl, quant, cont, dt)
        _stage_last(L, nl, quant, cont, h6)


@njit(parallel=True, **_JIT)
def run_workers(
    n_workers, nl, X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf
):
    """The parallel part of :func:`run`: one :func:`_worker` per thread."""
    for w in prange(n_workers):
        _worker(
            w, n_workers, nl, X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf
        )


def run(X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf):
    """Advance every trajectory with fixed-step RK4 until an event or the end.

    Parameters are documented in :func:`equilibrist.sim.engine.simulate`; this kernel
    writes the final states, outcome codes, event times and (if ``iopt[I_SAVE_EVERY]``
    > 0) the decimated records ``rec[i, j, :] = (t, x[6], u, N_b, T_b, N_f, T_f)``.
    ``ubuf`` (N, delay + 1) holds each trajectory's delayed voltages.  Trajectory i is
    advanced by worker i mod (number of threads); results do not depend on that.
    """
    n_workers = min(numba.get_num_threads(), X0.shape[0])
    # LANES is passed at run time on purpose: with a compile-time trip count LLVM fully
    # unrolls the lane loops, and numba leaves the SLP vectorizer off, so nothing would
    # vectorize; with an opaque count the loop vectorizer takes them
    run_workers(
        n_workers, LANES, X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf
    )
