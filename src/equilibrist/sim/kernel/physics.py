"""The physics of the compiled core, each written once: the coefficients of (1.4), the
accelerations of (1.6) with the drive (4.1), the contact forces, the voltage rule (4.5),
the law (4.3) and the outcome checks; and a branch-free sin/cos that vectorizes.

Its physics is *not* an independent definition: it is a scalar transcription of
:func:`equilibrist.model.dynamics.rhs` and :func:`equilibrist.model.contact.contact_forces`
(the numpy oracle), verified against them to 1e-12 by ``tests/test_sim_core.py``.
sin and cos come from one branch-free :func:`sincos` (fdlibm's kernels and Cody-Waite
reduction, < 1 ulp in tests) that vectorizes where libm's scalar calls cannot; the rare
argument beyond ``SINCOS_FAST_MAX`` falls back to libm.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from .jit import kernel_jit
from .layout import (
    DIVERGED,
    F_DIVERGE,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_MU_BOARD,
    F_MU_FLOOR,
    FALLEN,
    FLOOR,
    LIFT,
    P_A,
    P_C1,
    P_C2,
    P_G,
    P_GAMMA,
    P_J,
    P_J0,
    P_JM,
    P_JU,
    P_L,
    P_M,
    P_M0,
    P_MF,
    P_R,
    ROLLED_OFF,
    SLIP,
    TIMEOUT,
)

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


@kernel_jit()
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


@kernel_jit()
def sincos(x):
    """(sin x, cos x): :func:`sincos_fast`, or libm for |x| > SINCOS_FAST_MAX or non-finite x."""
    if abs(x) <= SINCOS_FAST_MAX:
        return sincos_fast(x)
    return math.sin(x), math.cos(x)


@kernel_jit()
def sincos_batch(X, OUT):
    """:func:`sincos` over an array (test entry point): OUT[:, 0] = sin, OUT[:, 1] = cos."""
    for j in range(X.shape[0]):
        s, c = sincos(X[j])
        OUT[j, 0] = s
        OUT[j, 1] = c


@kernel_jit()
def coefficients(P, i):
    """Derived coefficients of (1.4) for row ``i`` of the parameter matrix.

    Returns b, c, d, e, k, g/R, c1, c2 and, hoisted for :func:`accelerations_sc`,
    a_alphaphi/a_phiphi, a_alphaphi^2/a_phiphi, 1/a_phiphi, a_alphaphi; then z'_c and
    M + m for :func:`forces`.  The only compiled place where (1.4) is written.
    """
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
    s1 = a_ap / a_pp
    s2 = a_ap * s1
    i_pp = 1.0 / a_pp
    return b, c, d, e, k, gR, P[i, P_C1], P[i, P_C2], s1, s2, i_pp, a_ap, z_c, mm


@kernel_jit()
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


@kernel_jit()
def accelerations(al, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """:func:`accelerations_sc` at angle ``al``; also returns sin(alpha), cos(alpha)."""
    sa, ca = sincos(al)
    dda, ddb, ddp = accelerations_sc(
        sa, ca, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    return dda, ddb, ddp, sa, ca


@kernel_jit()
def forces(be, da, db, dda, ddb, sa, ca, R, z_c, mm, m0, g):
    """Contact forces (N_board, T_board, N_floor, T_floor) from Newton's second law.

    Transcription of :func:`equilibrist.model.contact.contact_forces`.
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


@kernel_jit()
def rhs_single(P, i, x, u, out):
    """x' for one state ``x`` (6,) and voltage ``u`` with the parameters of row ``i``."""
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, _, _ = coefficients(P, i)
    dda, ddb, ddp, _, _ = accelerations(
        x[0], x[1], x[3], x[4], x[5], u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = dda
    out[4] = ddb
    out[5] = ddp


@kernel_jit(parallel=True)
def rhs_batch(P, X, U, OUT):
    """:func:`rhs_single` over a batch (entry point of :func:`~.core.compiled_rhs`)."""
    for i in prange(X.shape[0]):
        rhs_single(P, i, X[i], U[i], OUT[i])


@kernel_jit(parallel=True)
def forces_batch(P, X, U, OUT):
    """Contact forces over a batch (entry point of :func:`~.core.compiled_contact_forces`)."""
    for i in prange(X.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
        x = X[i]
        dda, ddb, _, sa, ca = accelerations(
            x[0], x[1], x[3], x[4], x[5], U[i], b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        nb, tb, nf, tf = forces(
            x[1], x[3], x[4], dda, ddb, sa, ca, P[i, P_R], z_c, mm, P[i, P_M0], P[i, P_G]
        )
        OUT[i, 0] = nb
        OUT[i, 1] = tb
        OUT[i, 2] = nf
        OUT[i, 3] = tf


# ---------------------------------------------------------------- the voltage rule (4.5)
@kernel_jit()
def limit(v, u0, quant):
    """The drive's voltage rule: saturation (4.5) to [-u0, u0], then rounding to
    multiples of ``quant`` (ties up), moved one step inwards if that left [-u0, u0].

    Written without branches, so it vectorizes; ``quant`` = 0 means no rounding.  The
    only place the rule is written: the engine's law, the Python loop, the observer,
    MPC, the Gymnasium environment and the python-control adapter all use it.
    """
    v = u0 if v > u0 else v
    v = -u0 if v < -u0 else v
    vq = quant * np.floor(v / quant + 0.5)
    vq = vq - quant if vq > u0 else (vq + quant if vq < -u0 else vq)
    return vq if quant > 0.0 else v


@kernel_jit()
def limit_array(V, u0, quant, OUT):
    """:func:`limit` over an array; ``u0`` has one value per element."""
    for j in range(V.shape[0]):
        OUT[j] = limit(V[j], u0[j], quant)


@kernel_jit()
def law(al, be, da, db, dp, v0, k1, k2, k3, k4, k5, u0, quant):
    """The paper's law V = k . x (4.3) on the measured state, through :func:`limit`.

    The measurement errors of section 6 are folded into the gains by the caller:
    k . (bias + (1 + scale) x) = v0 + (k (1 + scale)) . x.
    """
    return limit(v0 + k1 * al + k2 * be + k3 * da + k4 * db + k5 * dp, u0, quant)


# ---------------------------------------------------------------- the outcome checks
@kernel_jit()
def event_code(
    x0, x1, x3, x4, x5, s, sa, ca, nb, tb, nf, tf, R, check_floor, half_len, fall, mu_b, mu_f, big
):
    """Outcome code of one state, as a float: :data:`TIMEOUT` (no event) or the most
    severe event (a float so that the lane loop stays in one type and vectorizes).

    Checked in order of severity, the most severe assigned last so that it wins, as
    listed in :class:`~equilibrist.sim.results.Outcome`: slip, lift, rolled off, floor,
    fallen, diverged.  ``s`` is any sum of the state and its derivative (non-finite if
    any term is).  Written without branches (it vectorizes across lanes).
    """
    code = float(TIMEOUT)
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
    return code


@kernel_jit(parallel=True)
def events_batch(P, X, U, fopt, OUT):
    """:func:`event_code` of a batch of states under voltages ``U`` (test entry point)."""
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    check_floor = math.isfinite(half_len)
    for i in prange(X.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
        x = X[i]
        dda, ddb, ddp, sa, ca = accelerations(
            x[0], x[1], x[3], x[4], x[5], U[i], b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        R = P[i, P_R]
        nb, tb, nf, tf = forces(
            x[1], x[3], x[4], dda, ddb, sa, ca, R, z_c, mm, P[i, P_M0], P[i, P_G]
        )
        s = x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + dda + ddb + ddp
        OUT[i] = event_code(
            x[0],
            x[1],
            x[3],
            x[4],
            x[5],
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
            fopt[F_MU_BOARD],
            fopt[F_MU_FLOOR],
            fopt[F_DIVERGE],
        )
