"""Identify a robot from a recorded run: equation error, then output error.

:func:`identify` takes a log (:class:`~equilibrist.runlog.RunLog`), a prior robot and
the names of the parameters to estimate (the rest are known: weighed, measured, or
from the gear's datasheet), and returns an :class:`Identification`:

1. the structure is checked (:func:`~.structure.identifiability`): unknowns that the
   motion cannot tell apart are refused, naming the combination;
2. the signals are filtered and differentiated by a state-variable filter and the
   equation-error fit of (1.6) + (4.1) in linear-in-parameters form gives a first
   estimate (:mod:`.equation_error`);
3. from it, the output-error fit simulates the recorded voltage on the compiled core
   by multiple shooting (:mod:`.output_error`); its Fisher information is checked
   *before* the fit, so that a run that does not excite a parameter is refused with
   what it failed to excite, not answered with absurd error bars;
4. the sensor noise covariance is re-estimated from the output-error residuals and the
   fit repeated with it (the camera's alpha and beta errors are correlated through
   (6.3)-(6.4); the first guess, from second differences, holds signal for phi');
5. standard errors, correlations and intervals come from the final fit's Gauss-Newton
   covariance.

Known or estimated: the prior file says it.  A parameter named in the prior's
``[tolerance]`` table is estimated (its tolerance is the prior's uncertainty, which
the experiment design uses to stay safe); a parameter not named is known exactly.  A
prior without a table estimates :data:`DEFAULT_UNKNOWN`, the inertias and drive
constants no scale or ruler measures.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..names import IDENTIFY_SEGMENT, IDENTIFY_UNKNOWN
from ..params import PARAM_FIELDS, RobotParams
from ..progress import Stages
from ..runlog import RunLog
from ..tolerance import ParamTolerance, Tolerances
from .equation_error import EquationErrorFit, fit_equation_error
from .output_error import ShootingProblem, fit_shooting, information, whitening
from .regressor import filtered, noise_covariance
from .structure import check_free, identifiability, with_values

__all__ = [
    "DEFAULT_UNKNOWN",
    "MAX_RELATIVE_ERROR",
    "Identification",
    "identify",
]

#: What a prior without a ``[tolerance]`` table leaves to the run: the inertias and
#: drive constants (masses, lengths, the gear ratio, u0 and g are taken as known).
DEFAULT_UNKNOWN: tuple[str, ...] = IDENTIFY_UNKNOWN
#: Largest expected relative standard error of an estimate before the run counts as
#: not exciting it (then :func:`identify` refuses instead of reporting it).
MAX_RELATIVE_ERROR = 0.25
#: What each parameter needs the run to excite (for the refusal message).
_EXCITES = {
    "J": "the board's tilt acceleration alpha''",
    "J0": "the cylinder's rolling acceleration beta''",
    "m0": "the cylinder's rolling acceleration beta''",
    "J_m": "the flywheel's acceleration phi'' against the board's",
    "J_u": "the flywheel's acceleration phi'' against the board's (J_u enters as "
    "gamma J_u and gamma^2 J_u)",
    "gamma": "the flywheel's acceleration phi'' against the board's",
    "c1": "the voltage: a varied drive torque",
    "c2": "the flywheel speed phi' (back-EMF torque) separately from the voltage",
    "M": "gravity against inertia: tilt alpha and rolling beta",
    "m": "gravity against inertia: tilt alpha and rolling beta",
    "a": "gravity against inertia: tilt alpha and rolling beta",
    "l": "gravity against inertia: tilt alpha and rolling beta",
    "R": "gravity against inertia: tilt alpha and rolling beta",
    "g": "gravity against inertia: tilt alpha and rolling beta",
}
#: The stages of :func:`identify` with their shares of the run (measured: the two
#: shooting passes take nearly all of it).
IDENTIFY_STAGES: dict[str, float] = {
    "equation error": 0.5,
    "output error, pass 1": 5.0,
    "output error, pass 2": 4.0,
}
#: Default segment length of the multiple shooting, s.
DEFAULT_SEGMENT = IDENTIFY_SEGMENT
#: Default corner of the equation-error stage's state-variable filter, rad/s (1 Hz):
#: on simulated 200 Hz camera runs its errors-in-variables bias was a few per cent, at
#: 4 Hz tens of per cent (docs/identification.md).
DEFAULT_CUTOFF = 2.0 * math.pi
#: Largest RK4 step used to simulate a sample period, s.
MAX_DT = 1e-3


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify`.

    Attributes
    ----------
    prior, params
        The prior robot and the identified one (the prior with the estimates).
    free
        The estimated parameters.
    values, std_errors, covariance, correlation
        Output-error estimates, their standard errors, covariance and correlation.
    equation_error
        The first stage (:class:`~.equation_error.EquationErrorFit`), for comparison.
    noise_std, noise_correlation
        Sensor noise of (alpha, beta, phi') and the alpha-beta correlation, estimated
        from the residuals.
    offsets
        Estimated constant sensor offsets of (alpha, beta, phi').
    s2
        Residual variance in units of the estimated noise (1 by construction after
        re-whitening; the first pass's value is in :attr:`info`).
    whiteness
        Lag-one autocorrelation of the residuals of alpha, beta, phi' (0 for white
        noise; large values mean model error the intervals do not cover).
    t, measured, simulated
        Sample times and measured and simulated (alpha, beta, phi') of the fitted
        samples (segment starts included), for plots and the residual file.
    info
        Counts, times and options (JSON-ready).
    warnings
        Lines to show the user (e.g. coloured residuals).
    doubt
        Standard deviation, per estimated parameter, that :meth:`tolerances` writes
        instead of the standard error when the fit is in doubt (coloured residuals,
        an estimate outside the prior's interval); empty when it is not.
    """

    prior: RobotParams
    params: RobotParams
    free: tuple[str, ...]
    values: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    covariance: NDArray[np.float64]
    correlation: NDArray[np.float64]
    equation_error: EquationErrorFit
    noise_std: NDArray[np.float64]
    noise_correlation: float
    offsets: NDArray[np.float64]
    s2: float
    whiteness: NDArray[np.float64]
    t: NDArray[np.float64]
    measured: NDArray[np.float64]
    simulated: NDArray[np.float64]
    info: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    doubt: dict[str, float] = field(default_factory=dict)

    def interval(self, level: float = 0.95) -> NDArray[np.float64]:
        """Two-sided confidence intervals (normal approximation), shape (n_free, 2)."""
        from scipy.stats import norm

        if not 0 < level < 1:
            raise ParameterError(f"`level` must be in (0, 1): {level!r}", field="level")
        z = float(norm.ppf(0.5 + level / 2))
        return np.column_stack(
            [self.values - z * self.std_errors, self.values + z * self.std_errors]
        )

    def tolerances(self) -> Tolerances:
        """The ``[tolerance]`` table of the identified robot: each estimated parameter
        normal with its standard error (absolute), the rest exact; when the fit is in
        doubt (:attr:`doubt`), the widened standard deviation instead."""
        return Tolerances(
            tuple(
                ParamTolerance(
                    n, max(float(s), self.doubt.get(n, 0.0)), relative=False, distribution="normal"
                )
                for n, s in zip(self.free, self.std_errors, strict=True)
            )
        )

    def doubt_note(self) -> str:
        """Why the tolerances are wider than the standard errors ('' when they are not):
        the comment that heads ``identified.toml``."""
        if not self.doubt:
            return ""
        widened = ", ".join(f"{n} {v:.3g}" for n, v in self.doubt.items())
        return f"tolerances widened (standard deviations {widened}) because " + "; ".join(
            self.warnings
        )

    def residuals_csv(self) -> bytes:
        """The fitted samples: time, measured and simulated alpha, beta, phi' (CSV)."""
        import io

        buf = io.StringIO()
        buf.write("t,alpha,alpha_sim,beta,beta_sim,phi_dot,phi_dot_sim\n")
        data = np.column_stack(
            [self.t, *[c for i in range(3) for c in (self.measured[:, i], self.simulated[:, i])]]
        )
        np.savetxt(buf, data, delimiter=",", fmt="%.10g")
        return buf.getvalue().encode("utf-8")

    def to_markdown(self) -> str:
        """The fit report: estimates of both stages, intervals, correlations, residuals."""
        ci = self.interval(0.95)
        ee = self.equation_error
        ee_se = np.sqrt(np.clip(np.diag(ee.covariance), 0, np.inf))
        info = self.info
        lines = [
            "# Identification report",
            "",
            f"{info['samples']} samples at {info['rate_hz']:g} Hz; output error by multiple "
            f"shooting over {info['segments']} segments of {info['segment_samples']} samples "
            f"(RK4 step {info['rk4_step_s']:g} s), {sum(info['iterations'])} iterations, "
            f"{info['seconds']:.1f} s.",
            "",
            "| parameter | prior | equation error (naive s.e.) | output error | s.e. | "
            "95 % interval |",
            "|---|---|---|---|---|---|",
        ]
        for i, n in enumerate(self.free):
            lines.append(
                f"| {n} | {getattr(self.prior, n):.6g} | {ee.values[i]:.6g} ({ee_se[i]:.2g}) "
                f"| {self.values[i]:.6g} | {self.std_errors[i]:.2g} "
                f"({self.std_errors[i] / abs(self.values[i]):.2%}) "
                f"| [{ci[i, 0]:.6g}, {ci[i, 1]:.6g}] |"
            )
        known = [n for n in PARAM_FIELDS if n not in self.free]
        lines += [
            "",
            "Known (held at the prior): "
            + ", ".join(f"{n} = {getattr(self.prior, n):.6g}" for n in known)
            + ".",
            "",
            "## Correlations of the estimates",
            "",
            "| | " + " | ".join(self.free) + " |",
            "|---|" + "---|" * len(self.free),
        ]
        for i, n in enumerate(self.free):
            lines.append(f"| {n} | " + " | ".join(f"{c:+.2f}" for c in self.correlation[i]) + " |")
        lines += [
            "",
            "## Residuals",
            "",
            "| sensor | noise s.d. (from residuals) | offset | lag-1 autocorrelation |",
            "|---|---|---|---|",
        ]
        for j, (name, unit) in enumerate((("alpha", "rad"), ("beta", "rad"), ("phi'", "rad/s"))):
            lines.append(
                f"| {name} | {self.noise_std[j]:.3g} {unit} | {self.offsets[j]:+.3g} {unit} "
                f"| {self.whiteness[j]:+.3f} |"
            )
        lines += [
            "",
            f"Correlation of the alpha and beta noise: {self.noise_correlation:+.3f} (the "
            "camera's inversion (6.3)-(6.4) couples them).  Residual variance in units of "
            f"that noise: s^2 = {self.s2:.4f}.  Equation-error stage: RMS acceleration "
            "errors " + ", ".join(f"{v:.3g}" for v in ee.row_rms) + " rad/s^2 (alpha, beta, "
            "phi rows).",
        ]
        for w in self.warnings:
            lines += ["", f"**Warning:** {w}"]
        return "\n".join(lines) + "\n"

    def to_json(self) -> dict[str, Any]:
        """Estimates, standard errors, correlations, both stages and the fit's figures."""
        ci = self.interval(0.95)
        ee = self.equation_error
        ee_se = np.sqrt(np.clip(np.diag(ee.covariance), 0, np.inf))
        return {
            "estimated": list(self.free),
            "known": {n: getattr(self.prior, n) for n in PARAM_FIELDS if n not in self.free},
            "parameters": {
                n: {
                    "prior": getattr(self.prior, n),
                    "equation_error": float(ee.values[i]),
                    "equation_error_std_naive": float(ee_se[i]),
                    "value": float(self.values[i]),
                    "std_error": float(self.std_errors[i]),
                    "relative_std_error": float(self.std_errors[i] / abs(self.values[i])),
                    "ci95": [float(ci[i, 0]), float(ci[i, 1])],
                }
                for i, n in enumerate(self.free)
            },
            "correlation": {
                "names": list(self.free),
                "matrix": np.round(self.correlation, 6).tolist(),
            },
            "covariance": self.covariance.tolist(),
            "sensor_noise_std": dict(
                zip(("alpha", "beta", "phi_dot"), self.noise_std.tolist(), strict=True)
            ),
            "sensor_noise_correlation_alpha_beta": self.noise_correlation,
            "sensor_offsets": dict(
                zip(("alpha", "beta", "phi_dot"), self.offsets.tolist(), strict=True)
            ),
            "residual_variance_s2": self.s2,
            "residual_lag1_autocorrelation": dict(
                zip(("alpha", "beta", "phi_dot"), self.whiteness.tolist(), strict=True)
            ),
            "equation_error_row_rms": dict(
                zip(("alpha", "beta", "phi"), ee.row_rms.tolist(), strict=True)
            ),
            "info": self.info,
            "warnings": list(self.warnings),
            "widened_std": dict(self.doubt),
        }


def _angles(log: RunLog, prior: RobotParams) -> tuple[NDArray, NDArray]:
    """alpha, beta of the log: the columns, or the camera's estimate (6.3)-(6.4) from
    image points with the geometry in the metadata (camera assumed aligned)."""
    if log.sensors == "angles":
        return log["alpha"], log["beta"]
    from ..analysis.camera import CameraSetup, estimate_angles

    m = log.meta
    cam = CameraSetup(z1=float(m["z1"]), z2=float(m["z2"]), h=float(m["h"]), k=float(m["k"]))
    images = np.stack(
        [np.column_stack([log["x1"], log["z1"]]), np.column_stack([log["x2"], log["z2"]])],
        axis=1,
    )
    return estimate_angles(prior, cam, images)


def _steps(log: RunLog, dt: float | None) -> tuple[float, int]:
    period = 1.0 / log.rate
    if dt is None:
        dt = float(log.meta.get("dt", 0.0)) or period
        if dt > MAX_DT:
            dt = period / math.ceil(period / MAX_DT)
    every = round(period / dt)
    if not (dt > 0 and every >= 1 and abs(every * dt - period) <= 1e-9 * period):
        raise ParameterError(
            f"`dt` must divide the log's sample period {period!r} s: {dt!r}", field="dt"
        )
    return period / every, every


def _weakest(F: NDArray, free: tuple[str, ...]) -> tuple[NDArray, str]:
    """Expected relative standard errors and the least determined combination."""
    try:
        cov = np.linalg.inv(F)
        rel = np.sqrt(np.clip(np.diag(cov), 0, np.inf))
    except np.linalg.LinAlgError:
        cov, rel = None, np.full(len(free), np.inf)
    _, vecs = np.linalg.eigh(F)
    v = vecs[:, 0]
    order = np.argsort(-np.abs(v))
    combo = " ".join(f"{v[i]:+.2f} {free[i]}" for i in order if abs(v[i]) > 0.05)
    return rel, combo


def _refuse_unexcited(rel: NDArray, combo: str, free: tuple[str, ...]) -> None:
    bad = [i for i in range(len(free)) if not rel[i] <= MAX_RELATIVE_ERROR]
    if not bad:
        return
    parts = [
        f"{free[i]} ({'no information' if not math.isfinite(rel[i]) else f'{rel[i]:.0%}'})"
        for i in bad
    ]
    needs = sorted({_EXCITES.get(free[i], "its effect on the motion") for i in bad})
    raise ParameterError(
        f"the log does not determine {', '.join(parts)}: relative standard error above "
        f"{MAX_RELATIVE_ERROR:.0%}; the run does not excite {'; '.join(needs)} (least "
        f"determined combination of relative changes: {combo}); record a longer run with a "
        "larger excitation (equilibrist experiment) or fix these parameters in the prior",
        field="log",
    )


def identify(
    log: RunLog,
    prior: RobotParams,
    *,
    free: tuple[str, ...] | list[str] = DEFAULT_UNKNOWN,
    segment: float = DEFAULT_SEGMENT,
    cutoff: float = DEFAULT_CUTOFF,
    offsets: bool = True,
    dt: float | None = None,
    max_nfev: int = 30,
    progress: bool | Stages = False,
    prior_tolerances: Tolerances | None = None,
) -> Identification:
    """Estimate the parameters ``free`` of ``prior`` from the recorded run ``log``.

    Parameters
    ----------
    log
        The recorded run (:func:`equilibrist.runlog.load_log`).
    prior
        The robot as known before: the known parameters' values and the start of the
        unknowns.
    free
        The parameters to estimate; the others are held at the prior's values.
    segment
        Length of a multiple-shooting segment, s (a few times 1/lam: long enough to
        carry information, short enough that the open-loop instability does not
        amplify the initial state beyond e^(lam segment)).
    cutoff
        Corner of the equation-error stage's state-variable filter, rad/s.
    offsets
        Estimate constant sensor offsets of (alpha, beta, phi') (a misaligned camera, an
        encoder bias); proportional errors cannot be told from the parameters and must
        be calibrated.
    dt
        RK4 step of the simulation (default: the log's ``dt`` metadata, else the sample
        period split into steps of at most 1 ms).
    max_nfev
        Most iterations of each output-error pass.
    progress
        Show a progress bar through :data:`IDENTIFY_STAGES` on stderr (or a
        :class:`~equilibrist.progress.Stages` of those stages to report to).
    prior_tolerances
        The prior's ``[tolerance]`` table: an estimate outside its interval (nominal
        +- bound, +- 3 bounds for a normal entry) is flagged, and so is an estimate of
        the other sign than the prior's.

    Returns
    -------
    Identification

    Raises
    ------
    ParameterError
        For unknowns the structure cannot determine (naming the null combination), a
        run that does not excite them (naming what it fails to excite), or bad
        options.
    """
    t_start = time.perf_counter()
    free = tuple(free)
    check_free(free)
    structure = identifiability(prior, free)
    if not structure.identifiable:
        raise ParameterError(
            f"the motion cannot determine {', '.join(free)} together: "
            f"{'; '.join(structure.describe())} (relative changes) leave(s) every motion "
            "unchanged; fix at least one parameter of each combination in the prior",
            field="free",
        )
    u = log["u"]
    _check_voltage(log, prior)
    if np.ptp(u) <= 1e-6 * prior.u0:
        raise ParameterError(
            f"the log's voltage is constant ({float(u[0])!r} V): nothing excites the drive; "
            "record a run with an excitation (equilibrist experiment)",
            field="log",
        )
    rate = log.rate
    T = 1.0 / rate
    for name, value in (("segment", segment), ("cutoff", cutoff)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ParameterError(f"`{name}` must be a number > 0: {value!r}", field=name)
    L = round(segment * rate) + 1
    n = len(log)
    if L < 10 or L > n:
        raise ParameterError(
            f"`segment` must be between {9 * T:g} s and the log's length {(n - 1) * T:g} s: "
            f"{segment!r}",
            field="segment",
        )
    dt, every = _steps(log, dt)
    alpha, beta = _angles(log, prior)
    phi_dot = log["phi_dot"]
    sig = filtered(alpha, beta, phi_dot, u, rate=rate, cutoff=cutoff)
    y_all = np.column_stack([alpha, beta, phi_dot])
    noise0 = noise_covariance(y_all)
    stages = (
        progress
        if isinstance(progress, Stages)
        else Stages(bool(progress), "identify", IDENTIFY_STAGES)
    )
    with stages:
        # stage 1: equation error
        stages.start("equation error")
        ee = fit_equation_error(sig, prior, free)
        start = ee.values if ee.physical else np.array([getattr(prior, f) for f in free])
        # stage 2: output error by multiple shooting
        stages.start("output error, pass 1")
        K = (n - 1) // (L - 1)
        starts = np.arange(K) * (L - 1)
        idx = starts[:, None] + np.arange(L)[None, :]
        y = y_all[idx]
        U = u[idx[:, :-1]]
        smooth_state = _states(alpha, beta, phi_dot, rate)
        spread = np.std(smooth_state, axis=0)
        floor = np.sqrt(np.diag(noise0))[[0, 1, 0, 1, 2]]
        problem = ShootingProblem(
            y=y,
            U=U,
            prior=np.array([getattr(prior, f) for f in PARAM_FIELDS]),
            free=free,
            dt=dt,
            every=every,
            W=whitening(noise0),
            x0=smooth_state[starts].copy(),
            state_scale=np.maximum(spread, np.maximum(floor, 1e-9)),
            offsets=offsets,
        )
        z = np.concatenate([problem.delta_of(start), np.zeros(3 if offsets else 0)])
        # pass 1 with the noise guessed from second differences (for phi' it holds signal:
        # phi' follows each voltage step within a sample, no filter separates the two)
        fit1 = fit_shooting(problem, z, max_nfev=max_nfev)
        E = _unwhiten(fit1.residuals, problem.W)
        dof = E.shape[0] - problem.n_unknowns / 3
        sigma = (E.T @ E) / max(dof, 1.0)
        problem.set_noise(sigma)
        rel, combo = _weakest(information(problem, fit1.z), free)
        _refuse_unexcited(rel, combo, free)
        stages.start("output error, pass 2")
        fit = fit_shooting(problem, fit1.z, max_nfev=max_nfev)
        std = np.sqrt(np.clip(np.diag(fit.covariance), 0, np.inf))
        rel_final = std / np.abs(fit.values)
        rel_cov = fit.covariance / np.outer(np.abs(fit.values), np.abs(fit.values))
        _refuse_unexcited(rel_final, _weakest(np.linalg.pinv(rel_cov), free)[1], free)
        try:
            params = with_values(prior, free, fit.values)
        except ParameterError as err:
            raise ParameterError(
                f"the fit leaves the physical range ({err}); the model (1.6) does not describe "
                "this log",
                field="log",
            ) from None
        corr = fit.covariance / np.outer(std, std)
        noise_std = np.sqrt(np.diag(sigma))
        white = _lag1(_unwhiten(fit.residuals, problem.W).reshape(K, L, 3))
        warnings = []
        doubt: dict[str, float] = {}
        coloured = np.max(np.abs(white)) > 0.2
        if coloured:
            warnings.append(
                "residuals are not white (lag-1 autocorrelation "
                + ", ".join(
                    f"{n} {v:+.2f}" for n, v in zip(("alpha", "beta", "phi'"), white, strict=True)
                )
                + "): model error or disturbances the intervals do not cover"
            )
        outside = _outside_prior(prior, free, fit.values, prior_tolerances)
        warnings += [line for _, line in outside]
        if coloured or outside:
            doubt = _widened(prior, free, fit.values, std, white, prior_tolerances)
        simulated = problem.y - _unwhiten(fit.residuals, problem.W).reshape(K, L, 3)
        info = {
            "samples": n,
            "rate_hz": rate,
            "rk4_step_s": dt,
            "segments": K,
            "segment_samples": L,
            "svf_cutoff_rad_s": cutoff,
            "offsets_estimated": offsets,
            "first_pass_s2": fit1.s2,
            "first_guess_noise_std": np.sqrt(np.diag(noise0)).tolist(),
            "iterations": [fit1.nfev, fit.nfev],
            "simulations": fit.simulations,
            "status": fit.message,
            "expected_relative_std_error_after_first_pass": dict(
                zip(free, rel.tolist(), strict=True)
            ),
            "seconds": time.perf_counter() - t_start,
        }
        return Identification(
            prior=prior,
            params=params,
            free=free,
            values=fit.values,
            std_errors=std,
            covariance=fit.covariance,
            correlation=corr,
            equation_error=ee,
            noise_std=noise_std,
            noise_correlation=float(sigma[0, 1] / math.sqrt(sigma[0, 0] * sigma[1, 1])),
            offsets=fit.offsets,
            s2=fit.s2,
            whiteness=white,
            t=log["t"][idx].ravel(),
            measured=problem.y.reshape(-1, 3),
            simulated=simulated.reshape(-1, 3),
            info=info,
            warnings=tuple(warnings),
            doubt=doubt,
        )


#: Relative excess over u0 a logged voltage may show (rounding in a CSV).
_U_SLACK = 1e-6


def _check_voltage(log: RunLog, prior: RobotParams) -> None:
    """Refuse a logged voltage the drive cannot apply (|u| > u0) or that is not the
    command it was given (``u`` against ``u_command`` saturated at u0, (4.5))."""
    u = log["u"]
    peak = float(np.max(np.abs(u)))
    if peak > prior.u0 * (1 + _U_SLACK):
        raise ParameterError(
            f"the log's `u` reaches {peak:.6g} V, beyond the robot's u0 = {prior.u0:g} V: the "
            "drive cannot apply it (a column scaled or in other units?); the applied voltage "
            "is needed, |u| <= u0",
            field="u",
            value=peak,
        )
    if "u_command" not in log.columns:
        return
    expected = np.clip(log["u_command"], -prior.u0, prior.u0)
    scale = float(np.sqrt(np.mean(expected**2)))
    if scale == 0:
        return
    # quantization of the drive moves u by a step at most; a sign flip or a scale
    # moves it by the signal itself
    mismatch = float(np.sqrt(np.mean((u - expected) ** 2))) / scale
    if mismatch > 0.1:
        raise ParameterError(
            f"the log's `u` is not the command `u_command` saturated at u0 = {prior.u0:g} V: "
            f"they differ by {mismatch:.3g} of the command's RMS (allowed 0.1; "
            f"correlation {float(np.corrcoef(u, expected)[0, 1]):+.3f}): a flipped sign or a "
            "wrong column?",
            field="u",
            value=mismatch,
        )


def _prior_interval(prior: RobotParams, name: str, tol: Tolerances | None):
    """The prior's interval of ``name``, or None without a [tolerance] entry."""
    if tol is None or name not in tol.names:
        return None
    e = tol[name]
    x = getattr(prior, name)
    h = e.half_width(x) * (3.0 if e.distribution == "normal" else 1.0)
    return x - h, x + h


def _outside_prior(prior, free, values, tol) -> list[tuple[str, str]]:
    """(name, warning) for every estimate outside the prior's interval or of the other
    sign than the prior's value."""
    out = []
    for n, v in zip(free, values, strict=True):
        x = getattr(prior, n)
        span = _prior_interval(prior, n, tol)
        if span is not None and not span[0] <= v <= span[1]:
            out.append(
                (n, f"{n} = {v:.6g} is outside the prior's interval [{span[0]:.6g}, {span[1]:.6g}]")
            )
        elif x != 0 and v * x < 0:
            out.append((n, f"{n} = {v:.6g} has the other sign than the prior's {x:.6g}"))
    return out


def _widened(prior, free, values, std, white, tol) -> dict[str, float]:
    """Standard deviations that carry the doubt of a fit whose residuals are coloured
    or whose estimates leave the prior: the standard error inflated by the residuals'
    correlation (an AR(1) of lag-one rho has (1 - rho) / (1 + rho) as many independent
    samples), and never narrower than the distance from the prior's value or than the
    prior's own uncertainty (the data did not confirm the model, so it narrows
    nothing)."""
    rho = float(min(np.max(np.abs(white)), 0.99))
    inflate = math.sqrt((1 + rho) / (1 - rho))
    out = {}
    for n, v, s in zip(free, values, std, strict=True):
        x = getattr(prior, n)
        span = _prior_interval(prior, n, tol)
        own = 0.0 if span is None else (span[1] - span[0]) / 2
        if tol is not None and n in tol.names and tol[n].distribution == "normal":
            own /= 3.0
        out[n] = float(max(s * inflate, abs(v - x), own))
    return out


def _states(alpha: NDArray, beta: NDArray, phi_dot: NDArray, rate: float) -> NDArray:
    """Rough (alpha, beta, alpha', beta', phi') at every sample, (n, 5): local cubic fits
    over 0.1 s (Savitzky-Golay), to start the segments' initial states (the inner
    Gauss-Newton solve of the output-error fit refines them)."""
    from scipy.signal import savgol_filter

    w = max(5, 2 * round(0.05 * rate) + 1)
    T = 1.0 / rate
    return np.column_stack(
        [
            savgol_filter(alpha, w, 3),
            savgol_filter(beta, w, 3),
            savgol_filter(alpha, w, 3, deriv=1, delta=T),
            savgol_filter(beta, w, 3, deriv=1, delta=T),
            savgol_filter(phi_dot, w, 3),
        ]
    )


def _unwhiten(r: NDArray[np.float64], W: NDArray[np.float64]) -> NDArray[np.float64]:
    return r.reshape(-1, 3) @ np.linalg.inv(W).T


def _lag1(E: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lag-one autocorrelation per channel within segments, (3,)."""
    e = E - E.mean(axis=(0, 1))
    num = np.sum(e[:, 1:] * e[:, :-1], axis=(0, 1))
    den = np.sum(e * e, axis=(0, 1))
    return num / np.where(den > 0, den, 1.0)
