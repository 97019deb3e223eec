"""Compiled (numba) kernels of the batched engine: a transcription of (1.4)-(1.6), (4.1),
(4.5) and of the contact forces of :mod:`equilibrist.sim.contact`.

This module is private.  Its right-hand side is *not* an independent physics definition:
it is a scalar transcription of :func:`equilibrist.model.dynamics.rhs` and of
:func:`equilibrist.sim.contact.contact_forces`, verified against them to 1e-12 by
``tests/test_sim_engine.py``.  Everything a trajectory needs is hoisted out of the time
loop (derived coefficients, gains), the loop allocates nothing, and the 3x3 solve of
(1.6) is done in closed form using the zero pattern of the mass matrix.
"""

from __future__ import annotations

import math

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


@njit(cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
def accelerations(al, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """(alpha'', beta'', phi'') of (1.6) with Q = c1 u - c2 phi' (4.1), closed-form solve.

    The mass matrix [[A, -B, P], [-B, C, 0], [P, 0, F]] (P = a_alphaphi, F = a_phiphi)
    is eliminated row by row: phi'' = (Q - P alpha'')/F, beta'' = (f2 + B alpha'')/C,
    then the first row gives alpha'' = (C f1 + B f2 - C Q P/F) / (C (A - P^2/F) - B^2).
    One division serves both 1/C and 1/D.  ``s1 = P/F``, ``s2 = P^2/F``, ``i_pp = 1/F``
    are hoisted by the caller.  Also returns sin(alpha), cos(alpha) for reuse.
    """
    sa = math.sin(al)
    ca = math.cos(al)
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
    return dda, ddb, ddp, sa, ca


@njit(cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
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


@njit(parallel=True, cache=True, fastmath=False)
def rhs_batch(P, X, U, OUT):
    """:func:`rhs_single` over a batch (test entry point)."""
    for i in prange(X.shape[0]):
        rhs_single(P, i, X[i], U[i], OUT[i])


@njit(parallel=True, cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
def _voltage(al, be, da, db, dp, v0, k1, k2, k3, k4, k5, u0, quant):
    """Saturated law (4.5), then quantization.

    The measurement errors of section 6 are folded into the gains by the caller:
    k . (bias + scale x) = v0 + (k scale) . x.
    """
    v = v0 + k1 * al + k2 * be + k3 * da + k4 * db + k5 * dp
    if v > u0:
        v = u0
    elif v < -u0:
        v = -u0
    if quant > 0.0:
        v = quant * math.floor(v / quant + 0.5)
        if v > u0:
            v -= quant
        elif v < -u0:
            v += quant
    return v


@njit(parallel=True, cache=True, fastmath=False)
def run(X0, P, K, fopt, iopt, bias, scale, X_out, outcome, t_event, rec, ubuf):
    """Advance every trajectory with fixed-step RK4 until an event or the end.

    Parameters are documented in :func:`equilibrist.sim.engine.simulate`; this kernel
    writes the final states, outcome codes, event times and (if ``iopt[I_SAVE_EVERY]``
    > 0) the decimated records ``rec[i, j, :] = (t, x[6], u, N_b, T_b, N_f, T_f)``.
    """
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
    hold = iopt[I_HOLD_STEPS]
    save_every = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    nbuf = delay + 1
    check_floor = math.isfinite(half_len)  # an infinite board never ends
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for i in prange(X0.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap = coefficients(P, i)
        R = P[i, P_R]
        u0 = P[i, P_U0]
        g = P[i, P_G]
        m0 = P[i, P_M0]
        mm = P[i, P_M] + P[i, P_MF]
        z_c = (P[i, P_A] * P[i, P_M] + P[i, P_L] * P[i, P_MF]) / mm
        k1 = K[i, 0] * scale[0]
        k2 = K[i, 1] * scale[1]
        k3 = K[i, 2] * scale[2]
        k4 = K[i, 3] * scale[3]
        k5 = K[i, 4] * scale[4]
        v0 = (
            K[i, 0] * bias[0]
            + K[i, 1] * bias[1]
            + K[i, 2] * bias[2]
            + K[i, 3] * bias[3]
            + K[i, 4] * bias[4]
        )
        x0 = X0[i, 0]
        x1 = X0[i, 1]
        x2 = X0[i, 2]
        x3 = X0[i, 3]
        x4 = X0[i, 4]
        x5 = X0[i, 5]
        u = 0.0
        code = TIMEOUT
        t_hit = n_steps * dt
        inside = 0
        t_enter = 0.0
        n_samples = 0
        ctrl_count = 0  # steps until the next control sample
        save_count = 0  # steps until the next record
        j_save = 0
        for step in range(n_steps + 1):
            t = step * dt
            if ctrl_every > 0 and ctrl_count == 0:
                ctrl_count = ctrl_every
                un = _voltage(x0, x1, x3, x4, x5, v0, k1, k2, k3, k4, k5, u0, quant)
                ubuf[i, n_samples % nbuf] = un
                if n_samples >= delay:
                    u = ubuf[i, (n_samples - delay) % nbuf]
                n_samples += 1
            elif ctrl_every == 0:
                u = _voltage(x0, x1, x3, x4, x5, v0, k1, k2, k3, k4, k5, u0, quant)
            a1, b1, p1, sa, ca = accelerations(
                x0, x1, x3, x4, x5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
            )
            nb, tb, nf, tf = forces(x1, x3, x4, a1, b1, sa, ca, R, z_c, mm, m0, g)
            if ctrl_every > 0:
                ctrl_count -= 1
            if save_every > 0 and save_count == 0:
                save_count = save_every
                j = j_save
                j_save += 1
                if j < n_save:
                    rec[i, j, 0] = t
                    rec[i, j, 1] = x0
                    rec[i, j, 2] = x1
                    rec[i, j, 3] = x2
                    rec[i, j, 4] = x3
                    rec[i, j, 5] = x4
                    rec[i, j, 6] = x5
                    rec[i, j, 7] = u
                    rec[i, j, 8] = nb
                    rec[i, j, 9] = tb
                    rec[i, j, 10] = nf
                    rec[i, j, 11] = tf
            if save_every > 0:
                save_count -= 1
            # events, most severe first; a trajectory stops at its first event
            s = x0 + x1 + x2 + x3 + x4 + x5 + a1 + b1 + p1
            if not math.isfinite(s) or max(abs(x3), abs(x4), abs(x5)) > big:
                code = DIVERGED
            elif abs(x0) >= fall:
                code = FALLEN
            elif check_floor and R * (1.0 + ca + x1 * sa) - half_len * abs(sa) <= 0.0:
                code = FLOOR
            elif check_floor and R * abs(x1) >= half_len:
                code = ROLLED_OFF
            elif nb <= 0.0 or nf <= 0.0:
                code = LIFT
            elif abs(tb) > mu_b * nb or abs(tf) > mu_f * nf:
                code = SLIP
            else:
                if (
                    abs(x0) <= conv_tol
                    and abs(x1) <= conv_tol
                    and abs(x3) <= conv_tol
                    and abs(x4) <= conv_tol
                    and abs(x5) <= conv_tol_dp
                ):
                    if inside == 0:
                        t_enter = t
                    inside += 1
                    if inside > hold:
                        code = CONVERGED
                else:
                    inside = 0
            if code != TIMEOUT:
                t_hit = t_enter if code == CONVERGED else t
                break
            if step == n_steps:
                break
            # RK4; the voltage is held over the step when sampled, re-evaluated per
            # stage when continuous
            y0 = x0 + h2 * x3
            y1 = x1 + h2 * x4
            y3 = x3 + h2 * a1
            y4 = x4 + h2 * b1
            y5 = x5 + h2 * p1
            if ctrl_every == 0:
                u = _voltage(y0, y1, y3, y4, y5, v0, k1, k2, k3, k4, k5, u0, quant)
            a2, b2, p2, _, _ = accelerations(
                y0, y1, y3, y4, y5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
            )
            z0 = x0 + h2 * y3
            z1 = x1 + h2 * y4
            z3 = x3 + h2 * a2
            z4 = x4 + h2 * b2
            z5 = x5 + h2 * p2
            if ctrl_every == 0:
                u = _voltage(z0, z1, z3, z4, z5, v0, k1, k2, k3, k4, k5, u0, quant)
            a3, b3, p3, _, _ = accelerations(
                z0, z1, z3, z4, z5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
            )
            w0 = x0 + dt * z3
            w1 = x1 + dt * z4
            w3 = x3 + dt * a3
            w4 = x4 + dt * b3
            w5 = x5 + dt * p3
            if ctrl_every == 0:
                u = _voltage(w0, w1, w3, w4, w5, v0, k1, k2, k3, k4, k5, u0, quant)
            a4, b4, p4, _, _ = accelerations(
                w0, w1, w3, w4, w5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
            )
            x0 += h6 * (x3 + 2.0 * y3 + 2.0 * z3 + w3)
            x1 += h6 * (x4 + 2.0 * y4 + 2.0 * z4 + w4)
            x2 += h6 * (x5 + 2.0 * y5 + 2.0 * z5 + w5)
            x3 += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            x4 += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            x5 += h6 * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
        X_out[i, 0] = x0
        X_out[i, 1] = x1
        X_out[i, 2] = x2
        X_out[i, 3] = x3
        X_out[i, 4] = x4
        X_out[i, 5] = x5
        outcome[i] = code
        t_event[i] = t_hit
        if save_every > 0:
            # rows after the stop are NaN: the trajectory ended there
            for j in range(j_save, n_save):
                for col in range(N_REC):
                    rec[i, j, col] = np.nan
