"""A worker's lanes, for both methods: what a lane computes from its scratch rows (the
law, the accelerations, sin/cos of a row), and the bookkeeping of the trajectory in a
lane, written once: loading it, storing its carried state, a record of its current
point, and stopping it (outcome, event time, contact forces, the records after the stop
set to NaN, the lane freed).

The arrays a worker reads and writes travel in four tuples (built by
:func:`equilibrist.sim.kernel.dispatch.run`), the same for every method:

* ``carry`` = (X, U, step, inside, t_enter, ubuf, hcar, lcar, nsteps): per trajectory,
  updated in place; the last three are the Tsit5 worker's (empty for RK4);
* ``inputs`` = (P, K, bias, scale, lp, ls): parameters, gains, measurement errors and
  the self-tuning law's vector and state (empty: the law (4.3));
* ``opts`` = (fopt, iopt): the option vectors (:mod:`.layout`);
* ``out`` = (outcome, t_event, F_out, rec): written when a trajectory ends, and the
  records.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel_jit
from .layout import (
    I_CTRL_EVERY,
    I_MODE,
    I_N_SAVE,
    I_SAVE_EVERY,
    J_CTRL,
    J_JSAVE,
    J_NSAMP,
    J_SAVE,
    J_STEP,
    J_TRAJ,
    L_S5X,
    L_X0,
    LANES,
    MODE_HELD,
    N_AROWS,
    N_REC,
    N_ROWS,
    O_AAP,
    O_B,
    O_C,
    O_C1,
    O_C2,
    O_CA,
    O_D,
    O_E,
    O_G,
    O_GR,
    O_HP,
    O_INSIDE,
    O_IPP,
    O_K,
    O_K1,
    O_K2,
    O_K3,
    O_K4,
    O_K5,
    O_LEP,
    O_M0,
    O_MM,
    O_NACC,
    O_NB,
    O_NF,
    O_NREJ,
    O_R,
    O_S1,
    O_S2,
    O_SA,
    O_T,
    O_TB,
    O_TENTER,
    O_TF,
    O_U,
    O_U0,
    O_V0,
    O_X0,
    O_X1,
    O_X2,
    O_X3,
    O_X4,
    O_X5,
    O_ZC,
    P_G,
    P_M0,
    P_R,
    P_U0,
)
from .physics import SINCOS_FAST_MAX, accelerations_sc, coefficients, law, limit, sincos_fast
from .selftuning import AL_U0, AS_HIST, selftuning_step


@kernel_jit(inline="always")
def lane_voltage(L, l, al, be, da, db, dp, quant):
    """The law (4.3) with lane ``l``'s gains at the state given, through (4.5)."""
    return law(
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


@kernel_jit(inline="always")
def lane_accelerations(L, l, be, da, db, dp, u):
    """(1.6) of lane ``l`` (coefficient rows, sin/cos in rows SA, CA) under voltage ``u``."""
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


@kernel_jit()
def lane_sincos(L, off, nl):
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


@kernel_jit()
def load_lane(L, J, l, i, carry, inputs, dt, iopt):
    """Start (or resume) trajectory ``i`` in lane ``l`` from its carried state.

    Every input is read before the first write to ``L`` (interleaved, each write may
    alias the next read for the compiler).
    """
    X, U, step, inside, t_enter = carry[0], carry[1], carry[2], carry[3], carry[4]
    P, K, bias, scale = inputs[0], inputs[1], inputs[2], inputs[3]
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
    R = P[i, P_R]
    u0 = P[i, P_U0]
    g = P[i, P_G]
    m0 = P[i, P_M0]
    law = iopt[I_MODE] != MODE_HELD
    if law:
        k1 = K[i, 0] * scale[i, 0]
        k2 = K[i, 1] * scale[i, 1]
        k3 = K[i, 2] * scale[i, 2]
        k4 = K[i, 3] * scale[i, 3]
        k5 = K[i, 4] * scale[i, 4]
        v0 = (
            K[i, 0] * bias[i, 0]
            + K[i, 1] * bias[i, 1]
            + K[i, 2] * bias[i, 2]
            + K[i, 3] * bias[i, 3]
            + K[i, 4] * bias[i, 4]
        )
    else:
        k1 = k2 = k3 = k4 = k5 = v0 = 0.0
    x0 = X[i, 0]
    x1 = X[i, 1]
    x2 = X[i, 2]
    x3 = X[i, 3]
    x4 = X[i, 4]
    x5 = X[i, 5]
    s = step[i]
    u = U[i]
    ins = inside[i]
    te = t_enter[i]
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
    L[O_R + l] = R
    L[O_U0 + l] = u0
    L[O_G + l] = g
    L[O_M0 + l] = m0
    L[O_MM + l] = mm
    L[O_ZC + l] = z_c
    if law:
        L[O_K1 + l] = k1
        L[O_K2 + l] = k2
        L[O_K3 + l] = k3
        L[O_K4 + l] = k4
        L[O_K5 + l] = k5
        L[O_V0 + l] = v0
    L[O_X0 + l] = x0
    L[O_X1 + l] = x1
    L[O_X2 + l] = x2
    L[O_X3 + l] = x3
    L[O_X4 + l] = x4
    L[O_X5 + l] = x5
    L[O_U + l] = u
    L[O_T + l] = s * dt
    L[O_INSIDE + l] = ins
    L[O_TENTER + l] = te
    J[J_TRAJ, l] = i
    J[J_STEP, l] = s
    ce = iopt[I_CTRL_EVERY]
    if ce > 0:
        J[J_CTRL, l] = (ce - s % ce) % ce  # steps until the next control sample
        J[J_NSAMP, l] = (s + ce - 1) // ce  # samples taken so far
    se = iopt[I_SAVE_EVERY]
    if se > 0:
        J[J_SAVE, l] = (se - s % se) % se  # steps until the next record
        J[J_JSAVE, l] = (s + se - 1) // se  # records written so far


@kernel_jit()
def store_lane(L, J, l, i, carry, dt, adaptive):
    """Hand back the carried state of the trajectory in lane ``l`` (reads before writes,
    as in :func:`load_lane`); ``adaptive``: with the Tsit5 worker's step proposal and
    counts, and the grid index of a lane between grid points (paused runs only stop on
    grid points) from its time."""
    X, U, step, inside, t_enter = carry[0], carry[1], carry[2], carry[3], carry[4]
    x0 = L[O_X0 + l]
    x1 = L[O_X1 + l]
    x2 = L[O_X2 + l]
    x3 = L[O_X3 + l]
    x4 = L[O_X4 + l]
    x5 = L[O_X5 + l]
    u = L[O_U + l]
    s = J[J_STEP, l]
    ins = L[O_INSIDE + l]
    te = L[O_TENTER + l]
    X[i, 0] = x0
    X[i, 1] = x1
    X[i, 2] = x2
    X[i, 3] = x3
    X[i, 4] = x4
    X[i, 5] = x5
    U[i] = u
    step[i] = s if s >= 0 else int(L[O_T + l] / dt)
    inside[i] = ins
    t_enter[i] = te
    if adaptive:
        hcar, lcar, nsteps = carry[6], carry[7], carry[8]
        hcar[i] = L[O_HP + l]
        lcar[i] = L[O_LEP + l]
        nsteps[i, 0] = int(L[O_NACC + l])
        nsteps[i, 1] = int(L[O_NREJ + l])


@kernel_jit()
def free_lane(L, J, l, adaptive):
    """Mark lane ``l`` free; the rest of this step then maps x = 0 to x = 0 in it (the
    Tsit5 worker: steps x = 0 by h = 0), finite, and nothing is read from it."""
    J[J_TRAJ, l] = -1
    for row in range(L_X0, L_S5X + 1):
        L[row * LANES + l] = 0.0
    if adaptive:
        for row in range(N_ROWS, N_AROWS):
            L[row * LANES + l] = 0.0
        L[O_T + l] = 0.0


@kernel_jit()
def write_record(rec, i, j, t, y0, y1, y2, y3, y4, y5, u, nb, tb, nf, tf):
    """Record ``j`` of trajectory ``i``: (t, x[6], u, N_b, T_b, N_f, T_f)."""
    rec[i, j, 0] = t
    rec[i, j, 1] = y0
    rec[i, j, 2] = y1
    rec[i, j, 3] = y2
    rec[i, j, 4] = y3
    rec[i, j, 5] = y4
    rec[i, j, 6] = y5
    rec[i, j, 7] = u
    rec[i, j, 8] = nb
    rec[i, j, 9] = tb
    rec[i, j, 10] = nf
    rec[i, j, 11] = tf


@kernel_jit()
def record_point(rec, i, j, L, l):
    """Record ``j`` of trajectory ``i`` at lane ``l``'s current point."""
    write_record(
        rec,
        i,
        j,
        L[O_T + l],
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


@kernel_jit()
def stop_lane(L, J, l, code, t_ev, carry, out, dt, iopt, adaptive):
    """End the trajectory of lane ``l`` at its current point with ``code`` at ``t_ev``:
    its carried state, outcome, event time and contact forces; records after the stop
    are NaN (the trajectory ended there); the lane is freed."""
    outcome, t_event, F_out, rec = out
    i = J[J_TRAJ, l]
    store_lane(L, J, l, i, carry, dt, adaptive)
    outcome[i] = code
    t_event[i] = t_ev
    F_out[i, 0] = L[O_NB + l]
    F_out[i, 1] = L[O_TB + l]
    F_out[i, 2] = L[O_NF + l]
    F_out[i, 3] = L[O_TF + l]
    if iopt[I_SAVE_EVERY] > 0:
        for j in range(J[J_JSAVE, l], iopt[I_N_SAVE]):
            for col in range(N_REC):
                rec[i, j, col] = np.nan
    free_lane(L, J, l, adaptive)


@kernel_jit()
def selftuning_voltage(L, l, i, ns, lp, ls, K, bias, scale, quant, delay):
    """The self-tuning law at a control sample of lane ``l`` (trajectory ``i``), through
    :func:`limit`; the measurement errors of section 6 act on the state as
    x_m = bias + scale x (the linear law folds them into its gains instead).

    The voltage it regresses on is the one it knows it applied: its command of
    ``delay`` samples before the last, through the voltage rule with the supply voltage
    of the law vector (the drive's own u0 limits what is applied; the two agree when u0
    is known, as in the tolerances of :mod:`~equilibrist.design.robust`)."""
    nbuf = delay + 1
    j = ns - 1 - delay
    u_prev = ls[i, AS_HIST + j % nbuf] if j >= 0 else 0.0
    v = selftuning_step(
        lp,
        ls[i],
        ns,
        bias[i, 0] + scale[i, 0] * L[O_X0 + l],
        bias[i, 1] + scale[i, 1] * L[O_X1 + l],
        bias[i, 2] + scale[i, 2] * L[O_X3 + l],
        bias[i, 3] + scale[i, 3] * L[O_X4 + l],
        bias[i, 4] + scale[i, 4] * L[O_X5 + l],
        u_prev,
        K[i],
    )
    ls[i, AS_HIST + ns % nbuf] = limit(v, lp[AL_U0], quant)  # read above before written
    return limit(v, L[O_U0 + l], quant)
