"""Commissioning: from the drive's datasheet to a C controller that keeps the robot up.

:func:`commission` runs the whole path a builder walks, each stage through the
package's own tools, each result kept so that an interrupted run resumes:

1. **build sheet** -> the prior robot and its ``[tolerance]`` (:mod:`equilibrist.buildsheet`);
2. **sign check** of the robot (the held-robot run of :mod:`equilibrist.held`, from a
   file or simulated on the true robot, read by :func:`equilibrist.check.check_log`);
3. **experiment**: a safe identification run designed on the prior and checked on robots
   drawn from its tolerance (:func:`equilibrist.ident.experiment.design_experiment`);
4. **the recorded run**: from a file, or the schedule played on a given "true" robot
   with the section 6 camera and the encoder (:func:`equilibrist.sim.loop.simulate_loop`);
5. **identify** the parameters the sheet does not know (its tolerance's names) with
   their standard errors (:func:`equilibrist.ident.identify.identify`);
6. **design** on the identified robot: the law on its Kalman observer, the observer's
   robustness level the first of the experiment's ladder that keeps the sampled linear
   loop stable on every robot drawn from the *identified* tolerance (widened
   ``tolerance_factor`` times, the fit's standard errors being one sigma);
7. **export-c** with the Cortex-M skeleton (:mod:`equilibrist.export.c`,
   :mod:`equilibrist.export.mcu`), its operation count;
8. **the compiled C in the loop**: the exported controller, built in single precision
   as on a Cortex-M4F (:class:`equilibrist.export.compiled.CompiledController`),
   closes ``runs`` noisy runs of ``run_seconds`` on the true robot from
   alpha0 = ``alpha0`` with the camera and encoder - the offline equivalent of
   ``equilibrist hil`` (real time would take ``runs`` x ``run_seconds`` of wall clock;
   the offline loop applies the voltage at the sample it was computed for, as the
   tick of the skeleton does);
9. **verdict** with the numbers: the share of runs kept up (with its exact 95 %
   interval), the identified parameters against the truth when it is known, the
   operation count.

A run is *up* when it ends by the time limit without any failure outcome and its tilt
over the last quarter stays below ``up_alpha`` (a loop that balances under noise is a
success; one that ends tilted or chattering at the voltage limit is not: the share of
saturated samples is reported too).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .buildsheet import BuildSheet, derive
from .errors import ParameterError
from .fileio import json_bytes
from .params import RobotParams
from .rowcache import RowCache, fingerprint
from .runlog import RunLog

__all__ = ["CommissionOptions", "CommissionResult", "camera_of", "commission"]


@dataclass(frozen=True)
class CommissionOptions:
    """The settings of the chain.

    Attributes
    ----------
    controller
        The linear law of the registry (identification run and final design).
    rate
        Control rate, Hz.
    duration
        Length of the identification run, s.
    design_robots
        Robots drawn from the prior's tolerance that check the experiment.
    design_check_robots
        Robots drawn from the identified tolerance that check the final observer.
    tolerance_factor
        The identified standard errors are widened by this for that check.
    runs, run_seconds, alpha0
        The closed-loop runs of the compiled C on the true robot.
    camera_noise, encoder_noise
        Image noise (image units of the camera of :func:`camera_of`) and encoder noise
        (rad/s).
    up_alpha
        Largest |alpha| over the last quarter of a run that counts as up, rad.
    seed
        Seed of everything random (experiment, noise).
    """

    controller: str = "lqr"
    rate: float = 200.0
    duration: float = 60.0
    design_robots: int = 10
    design_check_robots: int = 200
    tolerance_factor: float = 3.0
    runs: int = 100
    run_seconds: float = 40.0
    alpha0: float = 0.01
    camera_noise: float = 1e-4
    encoder_noise: float = 1e-3
    up_alpha: float = 0.02
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rate", "duration", "run_seconds", "alpha0", "tolerance_factor", "up_alpha"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ParameterError(f"`{name}` must be a number > 0: {v!r}", field=name, value=v)
        for name in ("design_robots", "design_check_robots", "runs"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"`{name}` must be an integer >= 1: {v!r}", field=name)
        for name in ("camera_noise", "encoder_noise"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ParameterError(f"`{name}` must be a number >= 0: {v!r}", field=name)


def camera_of(params: RobotParams):
    """The camera of the chain: markers at a quarter and three quarters of the rod, 2 m
    away, scale 1 (image units are metres in the plane of motion)."""
    from .analysis.camera import CameraSetup

    return CameraSetup(z1=0.25 * params.l, z2=0.75 * params.l, h=2.0, k=1.0)


@dataclass(frozen=True, eq=False)
class CommissionResult:
    """What :func:`commission` found (see :meth:`to_dict` for the numbers)."""

    prior: RobotParams
    identified: RobotParams
    free: tuple[str, ...]
    summary: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return bool(self.summary["verdict"]["passed"])

    def to_dict(self) -> dict[str, Any]:
        return self.summary

    def report_md(self) -> str:
        """The verdict as Markdown."""
        s = self.summary
        v = s["verdict"]
        b = s["balance"]
        lines = [
            "# Commissioning report",
            "",
            f"**{'PASS' if v['passed'] else 'FAIL'}**: {v['text']}",
            "",
            "## The chain",
            "",
            f"* sign check: {s['check']['text']}",
            f"* experiment: {s['experiment']['text']}",
            f"* identified {', '.join(self.free)} from {s['run']['samples']} samples "
            f"({s['run']['source']})",
            f"* design: {s['design']['text']}",
            f"* export: {s['export']['text']}",
            f"* compiled C ({'single' if b['single'] else 'double'} precision) on the true "
            f"robot: {b['up']}/{b['runs']} runs of {b['seconds']:g} s up from alpha0 = "
            f"{b['alpha0']:g} rad (95 % interval {b['interval'][0]:.3f}-{b['interval'][1]:.3f}); "
            f"outcomes {b['outcomes']}; largest final-quarter |alpha| {b['worst_alpha']:.3g} rad; "
            f"saturated samples {b['saturated_share']:.2%}",
            "",
            "## Parameters",
            "",
            "| parameter | prior | identified | s.e. | truth | error |",
            "|---|---|---|---|---|---|",
        ]
        for row in s["parameters"]:
            truth = "" if row["truth"] is None else f"{row['truth']:.6g}"
            err = "" if row["error"] is None else f"{row['error']:+.3%}"
            lines.append(
                f"| {row['name']} | {row['prior']:.6g} | {row['identified']:.6g} | "
                f"{row['std_error']:.3%} | {truth} | {err} |"
            )
        return "\n".join(lines) + "\n"


def _clopper_pearson(k: int, n: int) -> tuple[float, float]:
    from scipy.stats import beta

    lo = float(beta.ppf(0.025, k, n - k + 1)) if k > 0 else 0.0
    hi = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class _Stages:
    """Finished stages in a folder (:class:`~equilibrist.rowcache.RowCache`), with the
    bytes of their files checked against the sha256 the row holds before reuse."""

    def __init__(self, folder: str | os.PathLike[str] | None) -> None:
        self.cache = RowCache(folder)
        self.folder = None if folder is None else Path(folder)

    def get(self, name: str, fp: str) -> dict[str, Any] | None:
        row = self.cache.load(name, fp)
        if row is None:
            return None
        for fname, digest in row.get("_files", {}).items():
            path = self.folder / fname if self.folder is not None else None
            try:
                data = path.read_bytes() if path is not None else b""
            except OSError:
                return None
            if _sha(data) != digest:
                return None  # a file changed or was damaged: recompute the stage
        return row

    def put(self, name: str, fp: str, row: dict[str, Any], files: dict[str, bytes]) -> None:
        if self.folder is not None:
            from .fileio import atomic_write_bytes, make_folder

            make_folder(self.folder)
            for fname, data in files.items():
                atomic_write_bytes(self.folder / fname, data)
        self.cache.store(name, fp, {**row, "_files": {k: _sha(v) for k, v in files.items()}})

    def read(self, fname: str) -> bytes:
        assert self.folder is not None
        return (self.folder / fname).read_bytes()


def commission(
    sheet: BuildSheet,
    *,
    truth: RobotParams | None = None,
    run_log: RunLog | None = None,
    held_log: RunLog | None = None,
    options: CommissionOptions | None = None,
    cache: str | os.PathLike[str] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> CommissionResult:
    """Run the commissioning chain (see the module docstring).

    Parameters
    ----------
    sheet
        The build sheet; the parameters its tolerance names (but u0) are identified.
    truth
        The true robot: the recorded runs are simulated on it and the final loop runs on
        it.  Without it, ``run_log`` must be given and the final loop runs on the
        identified robot (a check of the design, not of the robot).
    run_log
        A recorded identification run of the schedule (instead of simulating it).
    held_log
        A held-robot run for the sign check (default: simulated on ``truth``; none
        without it: the check is skipped).
    options
        :class:`CommissionOptions`.
    cache
        Folder of finished stages (None: keep nothing); a rerun with the same inputs
        resumes from it.
    progress
        ``progress(stage, done, total)`` after each step of work.

    Raises
    ------
    ParameterError
        For a sheet that gives an invalid robot, neither ``truth`` nor ``run_log``, or a
        stage that refuses (an experiment that is not safe, a run that does not
        determine the parameters).
    """
    from .analysis.camera import CameraSetup
    from .sim.measurement import CameraMeasurement

    o = CommissionOptions() if options is None else options
    if truth is None and run_log is None:
        raise ParameterError(
            "give the true robot (to simulate the runs on) or a recorded run (`run_log`)",
            field="truth",
        )
    say = progress or (lambda stage, done, total: None)
    stages = _Stages(cache)
    derivation = derive(sheet)
    prior, tol = derivation.params, derivation.tolerances
    free = tuple(n for n in tol.names if n not in ("u0", "gamma", "g"))
    if not free:
        raise ParameterError(
            f"{sheet.source}: the sheet gives no tolerance on any parameter the run can "
            "identify: nothing to identify",
            field="tolerance",
        )
    base = {
        "prior": prior.to_dict(),
        "tolerance": tol.to_toml(),
        "truth": None if truth is None else truth.to_dict(),
        "options": asdict(o),
    }
    camera = camera_of(prior)
    cam = CameraMeasurement(prior, camera, noise_std=o.camera_noise)
    sa, sb = cam.angle_noise_std()
    std = (sa, sb, o.encoder_noise)
    summary: dict[str, Any] = {"sheet": sheet.source, "derivation": derivation.summary()}

    # 2. the sign check
    say("sign check", 0, 1)
    if held_log is None and truth is not None:
        from .held import simulate_held

        held_log = simulate_held(truth, seed=o.seed)
    if held_log is not None:
        from .check import check_log

        report = check_log(held_log, prior)
        summary["check"] = {
            "passed": report.passed,
            "findings": [f.__dict__ for f in report.findings],
            "text": "signs and zeros agree with the model"
            if report.passed
            else "; ".join(f"{f.channel} {f.kind}: {f.fix}" for f in report.findings),
        }
        if not report.passed:
            raise ParameterError(
                "the sign and zero check fails; fix the robot first: " + summary["check"]["text"],
                field="check",
            )
    else:
        summary["check"] = {"passed": None, "text": "skipped (no held-robot run)"}
    say("sign check", 1, 1)

    # 3. experiment
    from .ident.experiment import design_experiment, load_schedule

    fp = fingerprint({**base, "stage": "experiment"})
    row = stages.get("experiment", fp)
    if row is None:
        say("experiment", 0, 1)
        schedule = design_experiment(
            prior,
            tol,
            controller=o.controller,
            rate=o.rate,
            duration=o.duration,
            sensor_std=std,
            robots=o.design_robots,
            seed=o.seed,
            free=free,
        )
        data = schedule.json_bytes()
        row = {"rms": schedule.rms}
        stages.put("experiment", fp, row, {"schedule.json": data} if cache else {})
    else:
        schedule = load_schedule(Path(cache) / "schedule.json")  # type: ignore[arg-type]
    summary["experiment"] = {
        "rms_v": schedule.rms,
        "check": schedule.check,
        "text": f"{schedule.kind} excitation of {schedule.rms:.3g} V RMS over "
        f"{schedule.duration:g} s at {schedule.rate:g} Hz, checked on "
        f"{schedule.check.get('robots', '?')} robots",
    }
    say("experiment", 1, 1)

    # 4. the recorded run
    from .runlog import load_log

    fp = fingerprint({**base, "stage": "run", "schedule": schedule.to_json()})
    if run_log is not None:
        log = run_log
        source = f"recorded: {run_log.source}"
    else:
        assert truth is not None
        row = stages.get("run", fp)
        if row is None:
            say("identification run", 0, 1)
            from .sim.loop import simulate_loop
            from .sim.options import Convergence

            meas = CameraMeasurement(
                truth,
                camera,
                noise_std=o.camera_noise,
                encoder_noise_std=o.encoder_noise,
                seed=o.seed,
            )
            batch = simulate_loop(
                truth,
                np.zeros(6),
                schedule.make_controller(),
                measurement=meas,
                duration=schedule.duration,
                sampling=schedule.sampling(),
                convergence=Convergence(tol=0.0),
                record_samples=True,
            )
            outcome = batch.outcome_names[0]
            if outcome != "timeout":
                raise ParameterError(
                    f"the identification run ended {outcome} on the true robot: the "
                    "experiment is not safe for it",
                    field="experiment",
                )
            log = batch.samples.log(source="equilibrist commission")  # type: ignore[union-attr]
            stages.put(
                "run", fp, {"outcome": outcome}, {"run.csv": log.csv_bytes()} if cache else {}
            )
        else:
            log = load_log(Path(cache) / "run.csv")  # type: ignore[arg-type]
        source = "simulated on the true robot"
    summary["run"] = {"samples": len(log), "source": source}
    say("identification run", 1, 1)

    # 5. identify
    from .ident.identify import identify
    from .tolerance import Tolerances, robot_toml

    fp = fingerprint(
        {**base, "stage": "identify", "log": _sha(log.csv_bytes()), "free": list(free)}
    )
    row = stages.get("identify", fp)
    if row is None:
        say("identify", 0, 1)
        fit = identify(log, prior, free=free)
        identified = fit.params
        se = {n: float(s) for n, s in zip(fit.free, fit.std_errors, strict=True)}
        row = {"identified": identified.to_dict(), "std_errors": se, "warnings": fit.warnings}
        stages.put("identify", fp, row, {})
    identified = RobotParams(**row["identified"])
    se = row["std_errors"]
    ident_tol = Tolerances.from_mapping(
        {n: {"absolute": se[n], "distribution": "normal"} for n in free}
    )
    say("identify", 1, 1)
    params_rows = []
    for n in free:
        true = None if truth is None else getattr(truth, n)
        est = getattr(identified, n)
        params_rows.append(
            {
                "name": n,
                "prior": getattr(prior, n),
                "identified": est,
                "std_error": se[n] / abs(est),
                "truth": true,
                "error": None if true is None else (est - true) / true,
            }
        )
    summary["parameters"] = params_rows
    summary["identify_warnings"] = row["warnings"]

    # 6. design on the identified robot with its identified tolerance
    from .ident.experiment import ACCELERATION_LADDER, PROCESS_STD
    from .ident.observer_loop import observer_loop_growth
    from .registry import design_gains
    from .sim.controllers import ObserverFeedback
    from .tolerance import sample_robots

    say("design", 0, 1)
    gains = design_gains(o.controller, identified, rate=o.rate)
    drawn = sample_robots(
        identified, ident_tol.widened(o.tolerance_factor), o.design_check_robots, seed=o.seed
    )
    controller = None
    worst = math.inf
    for q in ACCELERATION_LADDER:
        candidate = ObserverFeedback(
            identified,
            gains,
            rate=o.rate,
            measurement_std=std,
            process_std=PROCESS_STD,
            acceleration_std=q,
        )
        worst = max(observer_loop_growth(r, candidate) for r in [identified, *drawn])
        if worst < 0:
            controller, accel = candidate, q
            break
    if controller is None:
        raise ParameterError(
            f"no observer setting keeps `{o.controller}` stable on the {len(drawn)} robots "
            f"drawn from the identified tolerance (worst growth {worst:.3g} 1/s)",
            field="controller",
        )
    growth_truth = None if truth is None else observer_loop_growth(truth, controller)
    summary["design"] = {
        "gains": gains.tolist(),
        "acceleration_std": list(accel),
        "worst_growth_drawn": worst,
        "growth_on_truth": growth_truth,
        "text": f"{o.controller} at {o.rate:g} Hz on the identified robot, Kalman observer "
        f"with unmodelled accelerations {accel}; stable (linear sampled loop) on "
        f"{len(drawn)} robots drawn from {o.tolerance_factor:g}x the identified standard "
        f"errors (slowest growth {worst:.3g} 1/s)",
    }
    say("design", 1, 1)

    # 7. export-c with the MCU skeleton
    from .export.c import c_sources, tables_of
    from .export.mcu import mcu_sources, step_operations

    tables = tables_of(controller, params=identified, rate=o.rate)
    files = c_sources(tables, label=f"{o.controller} (commissioned)")
    files.update(mcu_sources(tables))
    ops = step_operations(tables)
    summary["export"] = {
        "operations": ops,
        "text": f"eq_controller.c and the Cortex-M skeleton eq_mcu.c; {ops['arithmetic']} "
        f"floating-point operations a tick ({ops['mul']} mul, {ops['add']} add, "
        f"{ops['div']} div)",
    }

    # 8. the compiled C on the true robot with the camera
    import tempfile

    from .export.compiled import CompiledController
    from .sim.loop import simulate_loop
    from .sim.measurement import CAMERA_OUTPUTS
    from .sim.options import Convergence, Sampling

    plant = truth if truth is not None else identified
    fp = fingerprint({**base, "stage": "balance", "c": _sha(files["eq_controller.c"])})
    chunk = 25
    n_chunks = -(-o.runs // chunk)
    rows = []
    with tempfile.TemporaryDirectory(prefix="eq-commission-") as tmp:
        for name, data in files.items():
            Path(tmp, name).write_bytes(data)
        compiled = None
        for i in range(n_chunks):
            say("compiled C on the robot", i, n_chunks)
            key = f"balance-{i}"
            r = stages.get(key, fp)
            if r is None:
                if compiled is None:
                    compiled = CompiledController(
                        tmp, outputs=CAMERA_OUTPUTS, rate=o.rate, single=True
                    )
                n = min(chunk, o.runs - i * chunk)
                x0 = np.zeros((n, 6))
                x0[:, 0] = o.alpha0
                meas = CameraMeasurement(
                    plant,
                    CameraSetup(z1=camera.z1, z2=camera.z2, h=camera.h, k=camera.k),
                    noise_std=o.camera_noise,
                    encoder_noise_std=o.encoder_noise,
                    seed=o.seed + 1000 + i,
                )
                b = simulate_loop(
                    plant,
                    x0,
                    compiled,
                    measurement=meas,
                    duration=o.run_seconds,
                    sampling=Sampling(dt=1e-3, rate=o.rate),
                    convergence=Convergence(tol=0.0),
                    record_samples=True,
                )
                assert b.samples is not None
                alpha = np.abs(b.samples.state[:, :, 0])
                quarter = alpha[:, -alpha.shape[1] // 4 :]
                u = np.asarray(b.samples.u)
                with np.errstate(invalid="ignore"):
                    final = np.where(
                        np.isnan(quarter).all(axis=1), np.inf, np.nanmax(quarter, axis=1)
                    )
                r = {
                    "outcomes": list(b.outcome_names),
                    "final_alpha": final.tolist(),
                    "saturated": float(np.nanmean(np.abs(u) >= plant.u0 * (1 - 1e-9))),
                    "u_rms": np.sqrt(np.nanmean(u**2, axis=1)).tolist(),
                }
                stages.put(key, fp, r, {})
            rows.append(r)
    say("compiled C on the robot", n_chunks, n_chunks)
    outcomes = [x for r in rows for x in r["outcomes"]]
    final = np.array([x for r in rows for x in r["final_alpha"]])
    u_rms = np.array([x for r in rows for x in r["u_rms"]])
    up = np.array([oc == "timeout" for oc in outcomes]) & (final < o.up_alpha)
    k, n = int(up.sum()), len(outcomes)
    counts: dict[str, int] = {}
    for oc in outcomes:
        counts[oc] = counts.get(oc, 0) + 1
    summary["balance"] = {
        "runs": n,
        "up": k,
        "share": k / n,
        "interval": list(_clopper_pearson(k, n)),
        "outcomes": counts,
        "worst_alpha": float(final.max()),
        "u_rms_median": float(np.median(u_rms)),
        "saturated_share": float(np.mean([r["saturated"] for r in rows])),
        "seconds": o.run_seconds,
        "alpha0": o.alpha0,
        "single": True,
        "plant": "true robot" if truth is not None else "identified robot",
    }
    # 9. verdict
    reasons = []
    if k / n < 0.99:
        reasons.append(f"only {k}/{n} runs up (< 99 %)")
    if truth is not None:
        for p in params_rows:
            target = 0.01 if p["name"] in ("c1", "c2") else 0.02
            if abs(p["error"]) > target:
                reasons.append(f"{p['name']} off by {p['error']:+.2%} (target {target:.0%})")
    if ops["arithmetic"] >= 2000:
        reasons.append(f"{ops['arithmetic']} operations a tick (>= 2000)")
    passed = not reasons
    worst_err = max(abs(p["error"]) for p in params_rows) if truth is not None else float("nan")
    text = (
        f"the compiled C kept the {summary['balance']['plant']} up in {k}/{n} noisy "
        f"{o.run_seconds:g} s runs from alpha0 = {o.alpha0:g} rad"
        + (f"; largest parameter error {worst_err:.3%}" if truth is not None else "")
        + ("" if passed else "; " + "; ".join(reasons))
    )
    summary["verdict"] = {"passed": passed, "text": text, "reasons": reasons}
    out_files = {
        "prior.toml": robot_toml(prior, tol),
        "identified.toml": robot_toml(identified, ident_tol),
        "schedule.json": schedule.json_bytes(),
        "commission.json": json_bytes(summary),
        **{f"c/{name}": data for name, data in files.items()},
    }
    result = CommissionResult(prior, identified, free, summary, out_files)
    result.files["report.md"] = result.report_md().encode()
    return result
