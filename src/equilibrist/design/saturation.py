"""A saturation-aware linear law: pull the unstable mode hard, damp the slow swing gently.

Derivation
----------
The voltage plant x' = A_u x + B_u u (3.1) + (4.2) of the section 7 robot has the
eigenvalues lam = 3.380 (unstable), -19.3, -3.37 and -0.0013 +- 2.693i.  Let w be the
left eigenvector of lam with w . B_u = 1; the unstable mode z = w . x obeys exactly

    z' = lam z + u,                                                            (S1)

and for |u| <= u0 the states that any admissible input returns to rest form the slab
|z| < u0 / lam (:mod:`~equilibrist.analysis.null_controllable`).  Outside it z' has the
sign of z whatever u does.

Left and right eigenvectors of distinct eigenvalues are orthogonal, so for any gain
k = sum_i g_i w_i built from the left eigenvectors w_i of a set S of modes, the right
eigenvectors v_j of the other modes satisfy (A_u + B_u k) v_j = mu_j v_j: feedback in
span{w_i, i in S} moves only the eigenvalues in S (S2).  With S = {lam} alone,
u = -kappa z gives the closed loop z' = (lam - kappa) z, and the saturated law
u = -u0 sat(kappa z / u0) (4.5) has, for kappa > lam,

    z z' = lam z^2 - kappa z^2 < 0          where |kappa z| <= u0,
    z z' = |z| (lam |z| - u0) < 0           where |kappa z| > u0 and |z| < u0 / lam,

so z returns from *every* point of the slab (S3): the whole null-controllable region,
which no other law can exceed on the linear plant.

That law leaves the oscillation -0.0013 +- 2.69i untouched: a pushed robot would swing
on the cylinder for ~10 min.  Damping it takes the modes S = {lam, mu, conj(mu)}:
with W the 3x5 matrix of rows w, Re w_mu, Im w_mu, the modal coordinates xi = W x obey
xi' = L xi + (W B_u) u with L the real 3x3 block of those eigenvalues, and a gain
g placing the eigenvalues of L + (W B_u) g at {p_u, -sigma +- i omega}
(:func:`scipy.signal.place_poles`) gives k = g W.  By (S2) the other eigenvalues (-19.3
and -3.37) stay where they are.  Writing k = -kappa w + k_s with k_s in
span{Re w_mu, Im w_mu}, u = sat(-kappa z + k_s . x); near the slab edge |z| ~ u0/lam
the law still commands -u0 sign(z) provided kappa u0 / lam - |k_s . x| >= u0, i.e.
kappa >= lam (1 + |k_s . x| / u0) (S4): the damping term must stay a fraction of the
voltage the unstable mode needs.  A small sigma keeps k_s small but takes long to
settle; a large sigma eats into (S4).
:func:`equilibrist.region.tuning.optimize_saturation_aware` picks (p_u, sigma) by
measuring the recoverable region on the nonlinear model (simulation lives above the
design layer, so the search is in :mod:`equilibrist.region`).

Notes
-----
The optimised defaults :data:`SATURATION_AWARE_UNSTABLE_POLE` and
:data:`SATURATION_AWARE_DAMPING` are for the section 7 robot at 1 kHz and a 60 s
horizon (docs/controllers.md gives the search and its results).

References
----------
T. Hu, Z. Lin, *Control Systems with Actuator Saturation*, Birkhauser 2001, ch. 2, 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import place_poles

from ..analysis.null_controllable import unstable_voltage_mode
from ..errors import DesignError
from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = [
    "SATURATION_AWARE_DAMPING",
    "SATURATION_AWARE_UNSTABLE_POLE",
    "ModalBasis",
    "SaturationAwareDesign",
    "modal_basis",
    "saturation_aware",
    "saturation_aware_gains",
]

#: Closed-loop exponent p_u of the unstable mode, 1/s (optimised for the section 7
#: robot, see :func:`equilibrist.region.tuning.optimize_saturation_aware` and
#: docs/controllers.md).
SATURATION_AWARE_UNSTABLE_POLE: float = -3.0
#: Decay rate sigma of the damped swing -sigma +- i omega, 1/s (optimised likewise).
SATURATION_AWARE_DAMPING: float = 1.0


@dataclass(frozen=True)
class ModalBasis:
    """The unstable mode and the slow swing of the voltage plant in real coordinates.

    Attributes
    ----------
    lam
        The unstable eigenvalue, 1/s.
    w
        Its left eigenvector with w . B_u = 1, shape (5,): z = w . x obeys (S1).
    mu
        The eigenvalue of the least damped complex pair (positive imaginary part).
    W
        Rows w, Re w_mu, Im w_mu, shape (3, 5): xi = W x.
    L
        The real 3x3 matrix with W A_u = L W.
    b
        W B_u, shape (3,) (b[0] = 1).
    """

    lam: float
    w: NDArray[np.float64]
    mu: complex
    W: NDArray[np.float64]
    L: NDArray[np.float64]
    b: NDArray[np.float64]


def modal_basis(params: RobotParams) -> ModalBasis:
    """The modal coordinates of the derivation (S1), (S2).

    Raises
    ------
    DesignError
        If the plant does not have exactly one real unstable eigenvalue and a complex pair.
    """
    try:
        lam, w = unstable_voltage_mode(params)
    except ValueError as err:
        raise DesignError(str(err)) from None
    A, B = voltage_state_space(params)
    vals, vecs = np.linalg.eig(A.T)
    cplx = np.flatnonzero(vals.imag > 1e-9 * np.abs(vals).max())
    if cplx.size == 0:
        raise DesignError(
            f"the plant has no oscillatory mode to damp (eigenvalues {vals.tolist()})"
        )
    i = int(cplx[np.argmax(vals.real[cplx])])  # the least damped pair
    wm = vecs[:, i]
    W = np.vstack([w, wm.real, wm.imag])
    L = W @ A @ np.linalg.pinv(W)
    return ModalBasis(lam=lam, w=w, mu=complex(vals[i]), W=W, L=L, b=W @ B[:, 0])


@dataclass(frozen=True)
class SaturationAwareDesign:
    """Result of :func:`saturation_aware`.

    Attributes
    ----------
    gains
        k1..k5 of u = clip(k . x, -u0, u0) (4.3), (4.5), shape (5,).
    kappa
        Coefficient of the unstable mode: k = -kappa w + k_s (S4), 1/s.
    stable_part
        k_s, the part of k in span{Re w_mu, Im w_mu} (damps the swing), shape (5,).
    poles
        All closed-loop eigenvalues of A_u + B_u k, 1/s.
    unstable_pole, damping, frequency
        The requested p_u, sigma and omega.
    lam
        The open-loop unstable eigenvalue, 1/s.
    """

    gains: NDArray[np.float64]
    kappa: float
    stable_part: NDArray[np.float64]
    poles: NDArray[np.complex128]
    unstable_pole: float
    damping: float
    frequency: float
    lam: float

    @property
    def slab_condition(self) -> bool:
        """kappa > lam: the saturated unstable-mode law recovers the whole slab (S3)."""
        return self.kappa > self.lam


def saturation_aware(
    params: RobotParams,
    *,
    unstable_pole: float = SATURATION_AWARE_UNSTABLE_POLE,
    damping: float = SATURATION_AWARE_DAMPING,
    frequency: float | None = None,
) -> SaturationAwareDesign:
    """Gains moving only the unstable mode and the slow swing (S2)-(S4).

    Parameters
    ----------
    params
        Robot parameters.
    unstable_pole
        Closed-loop exponent p_u < 0 for the unstable mode, 1/s.
    damping
        Decay rate sigma > 0 of the swing, placed at -sigma +- i omega, 1/s.
    frequency
        omega, rad/s (default: the open-loop |Im mu|, 2.693 rad/s for section 7).

    Returns
    -------
    SaturationAwareDesign

    Raises
    ------
    DesignError
        For a non-negative ``unstable_pole``, a non-positive ``damping`` or
        ``frequency``, poles that coincide with the untouched ones, or a plant without
        the modal structure.

    Examples
    --------
    >>> d = saturation_aware(RobotParams())
    >>> round(d.kappa, 2), d.slab_condition
    (9.03, True)
    """
    for name, value, ok, allowed in (
        ("unstable_pole", unstable_pole, unstable_pole < 0, "< 0 (1/s)"),
        ("damping", damping, damping > 0, "> 0 (1/s)"),
    ):
        if not (math.isfinite(value) and ok):
            raise DesignError(f"`{name}` must be finite and {allowed}: {value!r}")
    basis = modal_basis(params)
    omega = abs(basis.mu.imag) if frequency is None else float(frequency)
    if not (math.isfinite(omega) and omega > 0):
        raise DesignError(f"`frequency` must be > 0 (rad/s): {frequency!r}")
    targets = [unstable_pole, complex(-damping, omega), complex(-damping, -omega)]
    try:
        K = place_poles(basis.L, basis.b[:, None], targets).gain_matrix
    except ValueError as err:
        raise DesignError(f"cannot place {targets}: {err}") from None
    g = -K[0]
    k = g @ basis.W
    A, B = voltage_state_space(params)
    return SaturationAwareDesign(
        gains=k,
        kappa=float(-g[0]),
        stable_part=g[1:] @ basis.W[1:],
        poles=np.linalg.eigvals(A + B @ k[None, :]),
        unstable_pole=float(unstable_pole),
        damping=float(damping),
        frequency=omega,
        lam=basis.lam,
    )


def saturation_aware_gains(
    params: RobotParams | None = None,
    *,
    unstable_pole: float = SATURATION_AWARE_UNSTABLE_POLE,
    damping: float = SATURATION_AWARE_DAMPING,
) -> NDArray[np.float64]:
    """The gains of :func:`saturation_aware` (default: the optimised section 7 design)."""
    return saturation_aware(
        params or RobotParams(), unstable_pole=unstable_pole, damping=damping
    ).gains
