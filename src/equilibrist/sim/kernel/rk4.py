"""The fixed-step path: the classical RK4 step of every lane (:func:`rk4_step`) and the
worker that drives it.

A step of a lane is: the checks at its point x (:func:`check_lanes`: the voltage, f(x),
the contact forces, the outcome and the convergence ball, which also gives k1), its
record, the stop of a lane with an outcome or at the end, then
:func:`rk4_step` x += dt/6 (k1 + 2 k2 + 2 k3 + k4).  The voltage is held over the step
when sampled or given, and re-evaluated at every stage under continuous control.

Speed.  One trajectory is a chain of dependent RK4 stages, each waiting on sin/cos and
two divisions, so a scalar loop over one trajectory is latency-bound.  A worker
therefore advances ``LANES`` trajectories together, stage by stage, in short loops over
its scratch rows that LLVM vectorizes (AVX2/AVX-512) and whose lanes are independent, so
their latencies overlap.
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
    record_point,
    selftuning_voltage,
    stop_lane,
    store_lane,
)
from .layout import (
    CONVERGED,
    F_CONV_TOL,
    F_CONV_TOL_PHI_DOT,
    F_DIVERGE,
    F_DT,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_HOLD,
    F_MU_BOARD,
    F_MU_FLOOR,
    F_QUANT,
    I_CTRL_EVERY,
    I_DELAY,
    I_MODE,
    I_N_END,
    I_N_SAVE,
    I_PAUSE_AT,
    I_SAVE_EVERY,
    J_CTRL,
    J_JSAVE,
    J_NSAMP,
    J_SAVE,
    J_STEP,
    J_TRAJ,
    LANES,
    MODE_CONTINUOUS,
    MODE_SAMPLED,
    N_JROWS,
    N_ROWS,
    O_CA,
    O_CODE,
    O_G,
    O_INSIDE,
    O_M0,
    O_MM,
    O_NB,
    O_NF,
    O_R,
    O_S0X,
    O_S1X,
    O_S2X,
    O_S3X,
    O_S4X,
    O_S5X,
    O_SA,
    O_T,
    O_TB,
    O_TENTER,
    O_TF,
    O_U,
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
    O_ZC,
    TIMEOUT,
)
from .physics import (
    event_code,
    forces,
)


@kernel_jit()
def check_lanes(
    L,
    nl,
    quant,
    cont,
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
    """The checks at every lane's point x: the voltage (continuous control), f(x) = k1 of
    the RK4 step (into rows S), the contact forces, the outcome code (row CODE) and the
    convergence ball."""
    lane_sincos(L, O_X0, nl)
    for l in range(nl):
        x0 = L[O_X0 + l]
        x1 = L[O_X1 + l]
        x2 = L[O_X2 + l]
        x3 = L[O_X3 + l]
        x4 = L[O_X4 + l]
        x5 = L[O_X5 + l]
        u_held = L[O_U + l]
        u = lane_voltage(L, l, x0, x1, x3, x4, x5, quant) if cont else u_held
        L[O_U + l] = u
        a1, b1, p1 = lane_accelerations(L, l, x1, x3, x4, x5, u)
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
        s = x0 + x1 + x2 + x3 + x4 + x5 + a1 + b1 + p1
        code = event_code(
            x0,
            x1,
            x3,
            x4,
            x5,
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
        if (code == float(TIMEOUT)) & (inside > hold):
            code = float(CONVERGED)
        L[O_CODE + l] = code
        # k1, the start of the RK4 sums
        L[O_S0X + l] = x3
        L[O_S1X + l] = x4
        L[O_S2X + l] = x5
        L[O_S3X + l] = a1
        L[O_S4X + l] = b1
        L[O_S5X + l] = p1


@kernel_jit()
def _stage_mid(L, nl, quant, cont, hk):
    """RK4 stage 2 (``hk = dt/2``) or 3 (``hk = dt``) at y; writes the next stage's y."""
    lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = lane_accelerations(L, l, y1, y3, y4, y5, u)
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


@kernel_jit()
def _stage_last(L, nl, quant, cont, h6):
    """RK4 stage 4 at y and the update x += dt/6 (k1 + 2 k2 + 2 k3 + k4)."""
    lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = lane_accelerations(L, l, y1, y3, y4, y5, u)
        L[O_X0 + l] = L[O_X0 + l] + h6 * (L[O_S0X + l] + y3)
        L[O_X1 + l] = L[O_X1 + l] + h6 * (L[O_S1X + l] + y4)
        L[O_X2 + l] = L[O_X2 + l] + h6 * (L[O_S2X + l] + y5)
        L[O_X3 + l] = L[O_X3 + l] + h6 * (L[O_S3X + l] + ak)
        L[O_X4 + l] = L[O_X4 + l] + h6 * (L[O_S4X + l] + bk)
        L[O_X5 + l] = L[O_X5 + l] + h6 * (L[O_S5X + l] + pk)


@kernel_jit()
def rk4_step(L, nl, quant, cont, dt):
    """The RK4 step of every lane: x += dt/6 (k1 + 2 k2 + 2 k3 + k4), k1 = f(x) in rows S
    (:func:`check_lanes`), each stage's voltage that of row U (held) or the law at the
    stage (``cont``)."""
    h2 = 0.5 * dt
    for l in range(nl):
        L[O_Y0 + l] = L[O_X0 + l] + h2 * L[O_S0X + l]
        L[O_Y1 + l] = L[O_X1 + l] + h2 * L[O_S1X + l]
        L[O_Y3 + l] = L[O_X3 + l] + h2 * L[O_S3X + l]
        L[O_Y4 + l] = L[O_X4 + l] + h2 * L[O_S4X + l]
        L[O_Y5 + l] = L[O_X5 + l] + h2 * L[O_S5X + l]
    _stage_mid(L, nl, quant, cont, h2)
    _stage_mid(L, nl, quant, cont, dt)
    _stage_last(L, nl, quant, cont, dt / 6.0)


@kernel_jit()
def worker(w, n_workers, nl, idx, carry, inputs, opts, out):
    """Trajectories idx[w], idx[w + n_workers], ... ``LANES`` at a time, by RK4 steps."""
    fopt, iopt = opts
    K, bias, scale, lp, ls = inputs[1], inputs[2], inputs[3], inputs[4], inputs[5]
    ubuf = carry[5]
    rec = out[3]
    n = idx.shape[0]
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
    hold = fopt[F_HOLD]
    mode = iopt[I_MODE]
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    ctrl_every = iopt[I_CTRL_EVERY]
    delay = iopt[I_DELAY]
    save_every = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    nbuf = delay + 1
    cont = mode == MODE_CONTINUOUS
    sampled = mode == MODE_SAMPLED
    tuning = lp.shape[0] > 0  # the self-tuning law instead of (4.3) at the samples
    can_pause = pause_at <= n_end
    check_floor = math.isfinite(half_len)  # an infinite board never ends
    L = np.zeros(N_ROWS * LANES)
    J = np.full((N_JROWS, LANES), -1, dtype=np.int64)
    n_next = 0  # trajectories of this worker started so far
    n_active = 0
    while True:
        if can_pause:
            # a trajectory at its pause step hands back its state, unchecked: the next
            # call checks that step with the voltage it brings
            for l in range(nl):
                i = J[J_TRAJ, l]
                if i >= 0 and J[J_STEP, l] == pause_at:
                    store_lane(L, J, l, i, carry, dt, False)
                    free_lane(L, J, l, False)
                    n_active -= 1
        # (re)fill free lanes; an idle lane keeps the state x = 0, which stays 0
        if n_active < nl and n_next < n_mine:
            for l in range(nl):
                if J[J_TRAJ, l] < 0 and n_next < n_mine:
                    i = idx[w + n_next * n_workers]
                    load_lane(L, J, l, i, carry, inputs, dt, iopt)
                    n_next += 1
                    n_active += 1
        if n_active == 0:
            break
        if sampled:
            # sampled-data control: zero-order hold with `delay` samples of latency
            for l in range(nl):
                i = J[J_TRAJ, l]
                if i >= 0 and J[J_CTRL, l] == 0:
                    J[J_CTRL, l] = ctrl_every
                    ns = J[J_NSAMP, l]
                    if tuning:
                        v = selftuning_voltage(L, l, i, ns, lp, ls, K, bias, scale, quant, delay)
                    else:
                        v = lane_voltage(
                            L,
                            l,
                            L[O_X0 + l],
                            L[O_X1 + l],
                            L[O_X3 + l],
                            L[O_X4 + l],
                            L[O_X5 + l],
                            quant,
                        )
                    ubuf[i, ns % nbuf] = v
                    if ns >= delay:
                        L[O_U + l] = ubuf[i, (ns - delay) % nbuf]
                    J[J_NSAMP, l] = ns + 1
                J[J_CTRL, l] -= 1

        check_lanes(
            L,
            nl,
            quant,
            cont,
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
            s = J[J_STEP, l]
            if save_every > 0:
                if J[J_SAVE, l] == 0:
                    J[J_SAVE, l] = save_every
                    j = J[J_JSAVE, l]
                    J[J_JSAVE, l] = j + 1
                    if j < n_save:
                        record_point(rec, i, j, L, l)
                J[J_SAVE, l] -= 1
            code = int(L[O_CODE + l])
            if code != TIMEOUT or s == n_end:
                if code == TIMEOUT:
                    t_ev = n_end * dt
                elif code == CONVERGED:
                    t_ev = L[O_TENTER + l]
                else:
                    t_ev = L[O_T + l]
                stop_lane(L, J, l, code, t_ev, carry, out, dt, iopt, False)
                n_active -= 1
            else:
                J[J_STEP, l] = s + 1
                L[O_T + l] = (s + 1) * dt

        rk4_step(L, nl, quant, cont, dt)


@kernel_jit(parallel=True)
def run_workers(n_workers, nl, idx, carry, inputs, opts, out):
    """One :func:`worker` per thread."""
    for w in prange(n_workers):
        worker(w, n_workers, nl, idx, carry, inputs, opts, out)


@kernel_jit()
def run_serial(nl, idx, carry, inputs, opts, out):
    """One :func:`worker` on the calling thread (small batches: no thread wake-up)."""
    worker(0, 1, nl, idx, carry, inputs, opts, out)
