"""The self-tuning law of :mod:`equilibrist.design.selftuning` in compiled code: its
least-squares estimate, the Riccati solution by the matrix sign function, Kleinman's
iteration with its Lyapunov solves, and the small dense solvers they need (no LAPACK
call: no exception inside a worker, the same rounding on every machine).

:mod:`equilibrist.sim.selftuning` builds the law vector and state below and runs the
same step in the Python loop; the RK4 worker calls :func:`selftuning_step` at the
control samples (:func:`equilibrist.sim.kernel.lanes.selftuning_voltage`).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel_jit

# A law with memory, evaluated at the control samples of the RK4 path only
# (:mod:`equilibrist.design.selftuning` derives it; :mod:`equilibrist.sim.selftuning` builds
# the vectors below and runs the same step in the Python loop).  At every sample the
# measured reduced state m and the voltage u applied over the last period give one row
# of a least-squares problem for the accelerations of the linear plant (3.1) + (4.2):
#     (m_{j+1} - m_j)_{alpha', beta', phi'} / T = theta_r . (alpha, beta, phi', u)_{mid}
# for r = alpha'', beta'', phi'' (midpoint regressors); at the scheduled samples the
# posterior mean of theta (Gaussian prior, one 4x4 block per row) is the plant estimate
# and the gains become the LQR of that plant (the matrix sign function of its
# Hamiltonian, then Kleinman's Newton iteration, whose positive definite Lyapunov
# solutions certify that the gains stabilize the estimate).  Law vector (shared by the
# trajectories of a call):
AL_NUPD = 0  # number of scheduled updates
AL_UPD = 1  # their sample indices, ascending (ST_MAX_UPDATES slots)
ST_MAX_UPDATES = 16
AL_LAM = AL_UPD + ST_MAX_UPDATES  # prior precision, 3 row blocks of 4x4, row-major
AL_LMU = AL_LAM + 48  # prior precision times prior mean, 3 x 4
AL_W = AL_LMU + 12  # 1 / sigma^2 of each row's data
AL_Q = AL_W + 3  # diagonal of the LQR state weight
AL_R = AL_Q + 5  # LQR input weight
AL_T = AL_R + 1  # control period, s
AL_U0 = AL_T + 1  # the supply voltage the law knows, V (the nominal robot's)
AL_SV = AL_U0 + 1  # noise variances of the five measured states (0: exact sensors)
AL_D0 = AL_SV + 5  # 1: the voltage regressed on was commanded from the same sample (delay 0)
N_AL = AL_D0 + 1
# Law state, one row per trajectory (kept across calls like the delay buffer):
AS_G = 0  # Gram matrix of the regressors, 4x4
AS_BV = 16  # regressors times accelerations, 3 x 4
AS_PREV = 28  # the previous sample's measured reduced state
AS_K = 33  # the gains in use
AS_NEXT = 38  # index of the next scheduled update
AS_HIST = 39  # then delay + 1 slots: the voltages it commanded, as it knows them applied
N_AS = 39
#: Kleinman iterations at most, and the relative change of the gains that ends them.
KLEINMAN_MAX = 60
KLEINMAN_TOL = 1e-11


@kernel_jit()
def _pivot(A, c):
    """(row of the largest |A[r, c]| for r >= c, that magnitude): partial pivoting."""
    p = c
    big = abs(A[c, c])
    for r in range(c + 1, A.shape[0]):
        if abs(A[r, c]) > big:
            big = abs(A[r, c])
            p = r
    return p, big


@kernel_jit()
def small_solve(M, rhs):
    """x with M x = rhs (Gaussian elimination, partial pivoting) and whether it worked.

    For the 4x4 normal equations and the 25x25 Lyapunov systems of the self-tuning law:
    no LAPACK call (no exception inside a worker, the same rounding on every machine).
    ``M`` and ``rhs`` are overwritten.
    """
    n = rhs.shape[0]
    for c in range(n):
        p, big = _pivot(M, c)
        if not (big > 0.0) or not math.isfinite(big):
            return rhs, False
        if p != c:
            for q in range(c, n):
                tmp = M[c, q]
                M[c, q] = M[p, q]
                M[p, q] = tmp
            tmp = rhs[c]
            rhs[c] = rhs[p]
            rhs[p] = tmp
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for q in range(c, n):
                    M[r, q] -= f * M[c, q]
                rhs[r] -= f * rhs[c]
    for c in range(n - 1, -1, -1):
        s = rhs[c]
        for q in range(c + 1, n):
            s -= M[c, q] * rhs[q]
        rhs[c] = s / M[c, c]
    ok = True
    for c in range(n):
        ok = ok and math.isfinite(rhs[c])
    return rhs, ok


@kernel_jit()
def lyapunov(Acl, Mq):
    """P with Acl^T P + P Acl + Mq = 0 (5x5, via the 25x25 Kronecker system), ok flag."""
    n = Acl.shape[0]
    K = np.zeros((n * n, n * n))
    rhs = np.empty(n * n)
    for r in range(n):
        for c in range(n):
            e = r * n + c
            rhs[e] = -Mq[r, c]
            for a in range(n):
                K[e, a * n + c] += Acl[a, r]
                K[e, r * n + a] += Acl[a, c]
    x, ok = small_solve(K, rhs)
    P = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            P[r, c] = 0.5 * (x[r * n + c] + x[c * n + r])
    return P, ok


@kernel_jit()
def positive_definite(P):
    """Whether the symmetric P is positive definite (Cholesky pivots > 0)."""
    n = P.shape[0]
    Lc = np.zeros((n, n))
    for j in range(n):
        s = P[j, j]
        for q in range(j):
            s -= Lc[j, q] * Lc[j, q]
        if not (s > 0.0):
            return False
        Lc[j, j] = math.sqrt(s)
        for r in range(j + 1, n):
            t = P[r, j]
            for q in range(j):
                t -= Lc[r, q] * Lc[j, q]
            Lc[r, j] = t / Lc[j, j]
    return True


@kernel_jit()
def kleinman(A, b, qdiag, R, k0):
    """LQR gains k (u = k . x) of x' = A x + b u by Kleinman's iteration from k0.

    Each iterate solves (A + b k)^T P + P (A + b k) + Q + R k k^T = 0 and sets
    k = -b^T P / R; with Q > 0 a positive definite P certifies that A + b k is stable,
    and then every later iterate is stabilizing and the iteration converges
    (quadratically) to the stabilizing solution of the Riccati equation.  Returns
    (k, True) on convergence, (k0, False) if k0 does not stabilize A or the iteration
    does not converge in :data:`KLEINMAN_MAX` steps.
    """
    n = A.shape[0]
    k = k0.copy()
    Acl = np.empty((n, n))
    Mq = np.empty((n, n))
    kn = np.empty(n)
    for _it in range(KLEINMAN_MAX):
        for r in range(n):
            for c in range(n):
                Acl[r, c] = A[r, c] + b[r] * k[c]
                Mq[r, c] = R * k[r] * k[c] + (qdiag[r] if r == c else 0.0)
        P, ok = lyapunov(Acl, Mq)
        if not ok or not positive_definite(P):
            return k0, False
        change = 0.0
        size = 0.0
        for c in range(n):
            s = 0.0
            for r in range(n):
                s += b[r] * P[r, c]
            kn[c] = -s / R
            change = max(change, abs(kn[c] - k[c]))
            size = max(size, abs(kn[c]))
        for c in range(n):
            k[c] = kn[c]
        if change <= KLEINMAN_TOL * size:
            return k, True
    return k0, False


@kernel_jit()
def small_inverse(M):
    """(M^-1, log |det M|, ok) by Gauss-Jordan elimination with partial pivoting."""
    n = M.shape[0]
    A = M.copy()
    inv = np.eye(n)
    logdet = 0.0
    for c in range(n):
        p, big = _pivot(A, c)
        if not (big > 0.0) or not math.isfinite(big):
            return inv, 0.0, False
        if p != c:
            for q in range(n):
                tmp = A[c, q]
                A[c, q] = A[p, q]
                A[p, q] = tmp
                tmp = inv[c, q]
                inv[c, q] = inv[p, q]
                inv[p, q] = tmp
        piv = A[c, c]
        logdet += math.log(abs(piv))
        for q in range(n):
            A[c, q] /= piv
            inv[c, q] /= piv
        for r in range(n):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for q in range(n):
                        A[r, q] -= f * A[c, q]
                        inv[r, q] -= f * inv[c, q]
    return inv, logdet, True


#: Matrix sign iterations at most, and the relative change that ends them.
SIGN_MAX = 100
SIGN_TOL = 1e-13


@kernel_jit()
def care_sign(A, b, qdiag, R):
    """The stabilizing Riccati solution's LQR gains via the matrix sign function.

    W = sign(H) of the Hamiltonian H = [[A, -b b^T / R], [-Q, -A^T]] by Newton's
    iteration with determinant scaling, Z <- (Z / c + c Z^-1) / 2, c = |det Z|^(1/2n)
    (Roberts 1971, Byers 1987); the stable invariant subspace [I; P] of H solves
    (W + I) [I; P] = 0, i.e. [W12; W22 + I] P = -[W11 + I; W21] (least squares).
    Needs no stabilizing start.  Returns (k, ok).
    """
    n = A.shape[0]
    m = 2 * n
    Z = np.zeros((m, m))
    for r in range(n):
        for c in range(n):
            Z[r, c] = A[r, c]
            Z[r, n + c] = -b[r] * b[c] / R
            Z[n + r, n + c] = -A[c, r]
        Z[n + r, r] = -qdiag[r]
    ok = False
    for _it in range(SIGN_MAX):
        Zi, logdet, good = small_inverse(Z)
        if not good:
            return b.copy(), False
        cs = math.exp(logdet / m)
        change = 0.0
        size = 0.0
        for r in range(m):
            for c in range(m):
                zn = 0.5 * (Z[r, c] / cs + cs * Zi[r, c])
                change += abs(zn - Z[r, c])
                size += abs(zn)
                Z[r, c] = zn
        if change <= SIGN_TOL * size:
            ok = True
            break
    if not ok:
        return b.copy(), False
    # normal equations of [W12; W22 + I] P = -[W11 + I; W21]
    N = np.zeros((n, n))
    rhs = np.zeros((n, n))
    for r in range(n):
        for c in range(n):
            sN = 0.0
            sR = 0.0
            for q in range(m):
                mr = Z[q, n + r] + (1.0 if q == n + r else 0.0)
                mc = Z[q, n + c] + (1.0 if q == n + c else 0.0)
                sN += mr * mc
                rq = Z[q, c] + (1.0 if q == c else 0.0)
                sR -= mr * rq
            N[r, c] = sN
            rhs[r, c] = sR
    Ni, _ld, good = small_inverse(N)
    if not good:
        return b.copy(), False
    k = np.empty(n)
    for c in range(n):
        s = 0.0
        for r in range(n):
            pr = 0.0
            for q in range(n):
                pr += Ni[r, q] * rhs[q, c]
            s += b[r] * pr
        k[c] = -s / R
    fin = True
    for c in range(n):
        fin = fin and math.isfinite(k[c])
    return k, fin


@kernel_jit()
def selftuning_update(lp, s, k_start):
    """The scheduled update: the posterior-mean plant (A3), then its LQR gains.

    The gains of :func:`care_sign`, polished and certified by :func:`kleinman`; failing
    that, Kleinman's iteration from the starting gains ``k_start`` (the ``robust`` gains,
    which stabilize every robot within the tolerances), then from the gains in use; if
    none stabilizes the estimated plant, the gains in use stay.
    """
    A = np.zeros((5, 5))
    b = np.zeros(5)
    A[0, 2] = 1.0
    A[1, 3] = 1.0
    M = np.empty((4, 4))
    rhs = np.empty(4)
    for j in range(3):
        w = lp[AL_W + j]
        for p in range(4):
            rhs[p] = lp[AL_LMU + 4 * j + p] + w * s[AS_BV + 4 * j + p]
            for q in range(4):
                M[p, q] = lp[AL_LAM + 16 * j + 4 * p + q] + w * s[AS_G + 4 * p + q]
        th, ok = small_solve(M, rhs)
        if not ok:
            return
        A[2 + j, 0] = th[0]
        A[2 + j, 1] = th[1]
        A[2 + j, 4] = th[2]
        b[2 + j] = th[3]
    qd = lp[AL_Q : AL_Q + 5]
    k, ok = care_sign(A, b, qd, lp[AL_R])
    if ok:
        # Kleinman from there: polishes the gains and certifies that they stabilize
        k, ok = kleinman(A, b, qd, lp[AL_R], k)
    if not ok:
        k, ok = kleinman(A, b, qd, lp[AL_R], k_start.copy())
    if not ok:
        k0 = np.empty(5)
        for c in range(5):
            k0[c] = s[AS_K + c]
        k, ok = kleinman(A, b, qd, lp[AL_R], k0)
    if ok:
        for c in range(5):
            s[AS_K + c] = k[c]


@kernel_jit()
def noise_compensation(lp, s, T):
    """Take out of one sample's sums what the sensor noise adds on average (bias-
    compensated least squares; :mod:`equilibrist.design.selftuning`, "Noise").

    The voltage is known exactly (the law's own command), but with an unsaturated
    command u_j = k . m_j of the same sample (delay 0) it carries the noise k . n_j of
    that sample, which the differenced velocity carries as -n_j / T: E[u acc_r] gains
    -k_{2+r} v_{2+r} / T and the cross terms of u with the midpoint regressors
    k_c v_c / 2.  The midpoints of alpha, beta, phi' carry v_c / 2 (errors in variables,
    whatever the delay).  Called for the samples whose applied voltage is unsaturated.
    """
    v0 = lp[AL_SV + 0]
    v1 = lp[AL_SV + 1]
    v4 = lp[AL_SV + 4]
    s[AS_G + 0] -= 0.5 * v0
    s[AS_G + 5] -= 0.5 * v1
    s[AS_G + 10] -= 0.5 * v4
    if lp[AL_D0] > 0.0:
        c0 = 0.5 * s[AS_K + 0] * v0
        c1 = 0.5 * s[AS_K + 1] * v1
        c4 = 0.5 * s[AS_K + 4] * v4
        s[AS_G + 3] -= c0
        s[AS_G + 12] -= c0
        s[AS_G + 7] -= c1
        s[AS_G + 13] -= c1
        s[AS_G + 11] -= c4
        s[AS_G + 14] -= c4
        for j in range(3):
            s[AS_BV + 4 * j + 3] += s[AS_K + 2 + j] * lp[AL_SV + 2 + j] / T


@kernel_jit()
def selftuning_step(lp, s, ns, m0, m1, m2, m3, m4, u_prev, k_start):
    """One control sample of the self-tuning law for one trajectory: the commanded
    voltage k . m (before the voltage rule), with the law state ``s`` updated.

    ``ns`` is the sample index (0 starts the law: the gains ``k_start``, no data),
    ``m`` the measured reduced state, ``u_prev`` the voltage applied since the last
    sample.
    """
    if ns == 0:
        for j in range(AS_PREV):
            s[j] = 0.0
        for c in range(5):
            s[AS_K + c] = k_start[c]
        s[AS_NEXT] = 0.0
    else:
        T = lp[AL_T]
        r = (
            0.5 * (s[AS_PREV + 0] + m0),
            0.5 * (s[AS_PREV + 1] + m1),
            0.5 * (s[AS_PREV + 4] + m4),
            u_prev,
        )
        acc = ((m2 - s[AS_PREV + 2]) / T, (m3 - s[AS_PREV + 3]) / T, (m4 - s[AS_PREV + 4]) / T)
        for p in range(4):
            for q in range(4):
                s[AS_G + 4 * p + q] += r[p] * r[q]
            for j in range(3):
                s[AS_BV + 4 * j + p] += acc[j] * r[p]
        if lp[AL_SV + 2] + lp[AL_SV + 3] + lp[AL_SV + 4] > 0.0 and abs(u_prev) < lp[AL_U0]:
            noise_compensation(lp, s, T)
    nxt = int(s[AS_NEXT])
    if nxt < int(lp[AL_NUPD]) and ns >= lp[AL_UPD + nxt]:
        selftuning_update(lp, s, k_start)
        s[AS_NEXT] = nxt + 1.0
    s[AS_PREV + 0] = m0
    s[AS_PREV + 1] = m1
    s[AS_PREV + 2] = m2
    s[AS_PREV + 3] = m3
    s[AS_PREV + 4] = m4
    return (
        s[AS_K + 0] * m0 + s[AS_K + 1] * m1 + s[AS_K + 2] * m2 + s[AS_K + 3] * m3 + s[AS_K + 4] * m4
    )


@kernel_jit()
def selftuning_batch(lp, LS, K, Y, u_prev, ns, OUT):
    """:func:`selftuning_step` for trajectories in a batch (the Python loop's controller):
    measured states ``Y`` (n, 5), applied voltages ``u_prev`` (n,), start gains ``K``
    (n, 5); commanded voltages into ``OUT``."""
    for i in range(Y.shape[0]):
        OUT[i] = selftuning_step(
            lp, LS[i], ns, Y[i, 0], Y[i, 1], Y[i, 2], Y[i, 3], Y[i, 4], u_prev[i], K[i]
        )
