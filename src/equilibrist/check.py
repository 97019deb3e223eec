"""Sign and zero check of a built robot from a held-robot run (:mod:`equilibrist.held`).

The run: the board held level in a soft clamp, the drive off, then on at 0 V, then a
voltage doublet.  What the model says each signal must do:

* at rest with the drive off, every sensor reads its zero: phi' = 0, alpha = beta = 0,
  and the camera's markers sit where (6.2) puts them at alpha = beta = 0 for an aligned
  camera;
* with the drive on at 0 V the flywheel stays at rest; a flywheel speed is a voltage
  offset u_b of the bridge (it settles at c1 u_b / c2 by (4.1));
* during the doublet the encoder's phi' follows c1 u, the board reacts through
  a_alphaphi (1.6) and the camera sees the board move.

:func:`check_log` simulates the run of the model robot under the logged voltage
(:func:`equilibrist.held.held_states`) and, for each sensor channel, fits
measured - rest = g x predicted response over the doublet: g near +1 agrees, g near -1
is a reversed sign, |g| / s.e. below :data:`MIN_SNR` means the run did not excite it.
A reversed voltage (motor leads) reverses every channel at once; a mirrored camera
reverses the image x'' and the angle estimates made from it; otherwise each reversed
channel is named.  The zeros are the rest means (encoder, angles) and the camera's
misalignment from the rest images (:func:`equilibrist.analysis.camera.calibrate`),
reported when they exceed both :data:`MIN_SNR` standard errors and a practical floor
(:data:`FLOORS`); the angle offsets the camera's misalignment explains (when the
angles come from the camera) are attributed to the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis.camera import CameraSetup, calibrate, estimate_angles, image_points
from .errors import ParameterError
from .held import HeldRun, held_states
from .params import RobotParams
from .runlog import IMAGE_COLUMNS, RunLog

__all__ = ["FLOORS", "MIN_SNR", "CheckReport", "Finding", "check_log"]

#: A sign or an offset counts only beyond this many standard errors.
MIN_SNR = 5.0
#: Offsets below these are accepted as zero (practical tolerances of a built robot).
FLOORS: dict[str, float] = {
    "voltage": 0.05,  # V
    "encoder": 0.02,  # rad/s
    "alpha": 1e-3,  # rad (a spirit level is good to 5e-4)
    "beta": 5e-3,  # rad (2 R beta = 0.5 mm of the board off centre for R = 5 cm)
    "camera": 1e-3,  # rad (each delta)
}
#: The encoder's gain must lie in this range (the true robot is not the model: +-20 %
#: parameters change the flywheel's response by a comparable factor).  The board's
#: channels depend on the clamp too: outside it they are noted, not failed.
GAIN_RANGE = (0.4, 2.5)


@dataclass(frozen=True)
class Finding:
    """One disagreement with the model.

    Attributes
    ----------
    channel
        ``voltage``, ``encoder``, ``alpha``, ``beta`` or ``camera``.
    kind
        ``sign``, ``offset``, ``misalignment``, ``gain`` or ``unexcited``.
    value
        The sign (-1), the offset in the channel's unit, the delta (rad), the gain.
    fix
        What to do, one sentence.
    """

    channel: str
    kind: str
    value: float
    fix: str


@dataclass(frozen=True, eq=False)
class CheckReport:
    """The result of :func:`check_log`.

    Attributes
    ----------
    findings
        The disagreements (empty: the signs and zeros agree with the model).
    gains
        ``{channel: (gain, standard error)}`` of the doublet's response.
    offsets
        ``{name: (value, standard error)}`` of the zeros.
    camera
        The camera's misalignment estimated from the rest images (None without images).
    zeros
        ``(alpha_zero, beta_zero)``, rad: the camera's angle readings at the level pose,
        the zero calibration of a camera suite (``[sensors.camera]`` of the robot file,
        :class:`~equilibrist.sensors.Camera`); None when the angles do not come from
        the camera or a sign of alpha, beta or the camera is wrong (fix that first).
    """

    findings: tuple[Finding, ...]
    gains: dict[str, tuple[float, float]]
    offsets: dict[str, tuple[float, float]]
    camera: CameraSetup | None = None
    notes: tuple[str, ...] = field(default=())
    zeros: tuple[float, float] | None = None

    @property
    def passed(self) -> bool:
        return not self.findings

    def named(self) -> set[tuple[str, str]]:
        """``{(channel, kind)}`` of the findings."""
        return {(f.channel, f.kind) for f in self.findings}

    def to_dict(self) -> dict[str, Any]:
        return {
            "passed": self.passed,
            "findings": [f.__dict__ for f in self.findings],
            "gains": {k: {"gain": g, "se": s} for k, (g, s) in self.gains.items()},
            "offsets": {k: {"value": v, "se": s} for k, (v, s) in self.offsets.items()},
            "camera_deltas": None
            if self.camera is None
            else [self.camera.delta1, self.camera.delta2, self.camera.delta3],
            "notes": list(self.notes),
            "zero_calibration": None
            if self.zeros is None
            else {"alpha_zero": self.zeros[0], "beta_zero": self.zeros[1]},
        }

    def lines(self) -> list[str]:
        """The report as text lines."""
        out = [f"{'channel':>10} {'gain':>8} {'s.e.':>8}   (doublet response / model; +1 agrees)"]
        for k, (g, s) in self.gains.items():
            out.append(f"{k:>10} {g:8.3f} {s:8.3f}")
        out.append(f"{'zero':>16} {'value':>11} {'s.e.':>9}")
        for k, (v, s) in self.offsets.items():
            out.append(f"{k:>16} {v:11.4g} {s:9.2g}")
        out.extend(self.notes)
        if self.zeros is not None:
            out.append(
                f"zero calibration of the camera ([sensors.camera] of the robot file): "
                f"alpha_zero = {self.zeros[0]:.4g}, beta_zero = {self.zeros[1]:.4g} (rad; "
                "subtracted from its angles, it removes the misalignment's biases at the "
                "level pose; docs/sensors.md)"
            )
        if self.passed:
            out.append(
                "PASS: the voltage, encoder, camera and angle signs and zeros agree with the model"
            )
        else:
            out.append(f"FAIL: {len(self.findings)} disagreement(s) with the model:")
            out.extend(f"  - {f.channel} {f.kind}: {f.fix}" for f in self.findings)
        return out


def _meta_float(log: RunLog, key: str) -> float:
    if key not in log.meta:
        raise ParameterError(
            f"{log.source}: the held-robot run must say `{key}` (s) in its metadata "
            f"('# {key} = ...'; equilibrist check --simulate writes it)",
            field=key,
        )
    v = log.meta[key]
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{log.source}: `{key}` must be a number: {v!r}", field=key) from None
    if not math.isfinite(v) or not 0.0 < v < float(log["t"][-1]):
        raise ParameterError(
            f"{log.source}: `{key}` = {v!r} must lie inside the run (0, {log['t'][-1]!r}) s",
            field=key,
        )
    return v


def _run_of(log: RunLog) -> HeldRun:
    kw = {}
    for name in ("stiffness", "damping"):
        if f"held_{name}" in log.meta:
            kw[name] = float(log.meta[f"held_{name}"])
    return HeldRun(rate=log.rate, off=_meta_float(log, "bridge_on"), **kw)


def _fit(measured: NDArray, predicted: NDArray) -> tuple[float, float]:
    pp = float(predicted @ predicted)
    if pp == 0.0:
        return 0.0, math.inf
    g = float(measured @ predicted) / pp
    res = measured - g * predicted
    s = float(np.std(res)) / math.sqrt(pp)
    return g, s


def check_log(log: RunLog, params: RobotParams) -> CheckReport:
    """Check the signs and zeros of a held-robot run against the model ``params``.

    Parameters
    ----------
    log
        The run (:func:`equilibrist.held.simulate_held` writes one): t, u, phi_dot,
        alpha, beta and optionally the image points (with the camera geometry ``z1``,
        ``z2``, ``h``, ``k``), metadata ``bridge_on`` and ``pulse_start`` (s);
        ``angles = "camera"`` when the angle estimates are computed from these images.
    params
        The model robot (the build sheet's or the prior's nominal values).

    Returns
    -------
    CheckReport

    Raises
    ------
    ParameterError
        If the log lacks the schedule's metadata or the doublet.
    """
    t = log["t"]
    bridge_on = _meta_float(log, "bridge_on")
    pulse_start = _meta_float(log, "pulse_start")
    if not bridge_on < pulse_start:
        raise ParameterError(
            f"{log.source}: `pulse_start` = {pulse_start!r} must come after `bridge_on` = "
            f"{bridge_on!r}",
            field="pulse_start",
        )
    run = _run_of(log)
    u = log["u"]
    if not np.any(u[t >= pulse_start] != 0.0):
        raise ParameterError(
            f"{log.source}: no voltage after `pulse_start` = {pulse_start!r} s: nothing to check "
            "the signs with",
            field="u",
        )
    off = (t >= 0.1 * bridge_on) & (t < bridge_on)
    rest = (t >= 0.5 * (bridge_on + pulse_start)) & (t < pulse_start)
    resp = t >= pulse_start
    if off.sum() < 10 or rest.sum() < 10:
        raise ParameterError(
            f"{log.source}: the drive-off and 0 V phases must last at least 10 samples each "
            f"before `pulse_start`",
            field="bridge_on",
        )
    u_model = np.where(t >= bridge_on - 1e-12, u, 0.0)
    x = held_states(params, run, u_model)
    images = all(c in log.columns for c in IMAGE_COLUMNS)
    from_camera = images and str(log.meta.get("angles", "")) == "camera"
    geo = None
    if images:
        m = log.meta
        geo = CameraSetup(z1=float(m["z1"]), z2=float(m["z2"]), h=float(m["h"]), k=float(m["k"]))
        im_pred = image_points(params, geo, x[:, 0], x[:, 1])
    pred = {"encoder": x[:, 5], "alpha": x[:, 0], "beta": x[:, 1]}
    meas = {"encoder": log["phi_dot"], "alpha": log["alpha"], "beta": log["beta"]}
    gains: dict[str, tuple[float, float]] = {}
    for ch in pred:
        m_ = meas[ch][resp] - meas[ch][rest].mean()
        p_ = pred[ch][resp] - pred[ch][rest].mean()
        gains[ch] = _fit(m_, p_)
    if images:
        m_ = np.concatenate([log[c][resp] - log[c][rest].mean() for c in ("x1", "x2")])
        p_ = np.concatenate([im_pred[resp, i, 0] - im_pred[rest, i, 0].mean() for i in (0, 1)])
        gains["camera"] = _fit(m_, p_)
    findings: list[Finding] = []
    notes: list[str] = []
    excited = {ch: abs(g) > MIN_SNR * s for ch, (g, s) in gains.items()}
    flipped = {ch for ch, (g, _) in gains.items() if excited[ch] and g < 0}
    for ch, ok in excited.items():
        if not ok:
            findings.append(
                Finding(
                    ch,
                    "unexcited",
                    gains[ch][0],
                    f"the doublet moved {ch} by less than {MIN_SNR:g} standard errors of its "
                    "noise: check it is connected and logged, or raise the pulse",
                )
            )
    sign = {ch: -1.0 if ch in flipped else 1.0 for ch in gains}
    checked = [ch for ch in gains if excited[ch]]
    if len(checked) >= 2 and flipped == set(checked):
        findings.append(
            Finding(
                "voltage",
                "sign",
                -1.0,
                "every sensor responds against the model: the motor gets -u; swap the motor "
                "leads (or negate the command)",
            )
        )
        sign = {ch: 1.0 for ch in gains}
        sign_u = -1.0
    else:
        sign_u = 1.0
        if from_camera and "camera" in flipped and {"alpha", "beta"} <= flipped:
            findings.append(
                Finding(
                    "camera",
                    "sign",
                    -1.0,
                    "the image's x'' runs the wrong way (a mirrored camera): negate x'' "
                    "(alpha and beta, estimated from it, follow)",
                )
            )
        else:
            for ch in sorted(flipped, key=list(gains).index):
                what = {
                    "encoder": "the encoder counts the flywheel the wrong way: negate phi' "
                    "(swap the encoder channels A and B)",
                    "alpha": "alpha has the wrong sign: negate the alpha estimate",
                    "beta": "beta has the wrong sign: negate the beta estimate",
                    "camera": "the image's x'' runs the wrong way (a mirrored camera): negate x''",
                }[ch]
                findings.append(Finding(ch, "sign", -1.0, what))
        if len(checked) >= 2 and 2 * len(flipped) == len(checked):
            notes.append(
                "note: half the channels are reversed; reversing the voltage and the others "
                "explains the run equally well"
            )
    for ch, (g, _) in gains.items():
        if excited[ch] and not GAIN_RANGE[0] <= abs(g) <= GAIN_RANGE[1]:
            if ch == "encoder":  # the flywheel's own response: a scale error
                findings.append(
                    Finding(
                        ch,
                        "gain",
                        g,
                        f"phi' responds {abs(g):.3g} times the model's response (allowed "
                        f"{GAIN_RANGE[0]:g}-{GAIN_RANGE[1]:g}): check the encoder's counts per "
                        "turn, the gear ratio and c1, c2 of the robot file",
                    )
                )
            else:  # the board's response depends on the clamp, which the model guesses
                notes.append(
                    f"note: {ch} responds {abs(g):.3g} times the model's response; the board's "
                    "response depends on the clamp's stiffness (held_stiffness, held_damping "
                    "in the log's metadata set the model's), the sign does not"
                )
    offsets: dict[str, tuple[float, float]] = {}

    def zero(name: str, v: NDArray) -> tuple[float, float]:
        return float(v.mean()), float(v.std()) / math.sqrt(v.size)

    offsets["encoder"] = zero("encoder", log["phi_dot"][off])
    # flywheel speed at 0 V, in the encoder's corrected sign, against its zero
    d_on, s_on = zero("voltage", log["phi_dot"][rest])
    speed = sign.get("encoder", 1.0) * (d_on - offsets["encoder"][0])
    ub = speed * params.c2 / params.c1
    offsets["voltage"] = (ub, math.hypot(s_on, offsets["encoder"][1]) * abs(params.c2 / params.c1))
    explained = {"alpha": 0.0, "beta": 0.0}
    cam = None
    if images:
        assert geo is not None
        mirror = -1.0 if any(f.channel == "camera" and f.kind == "sign" for f in findings) else 1.0
        pts = np.stack(
            [
                np.stack([mirror * log["x1"][off], log["z1"][off]], axis=-1),
                np.stack([mirror * log["x2"][off], log["z2"][off]], axis=-1),
            ],
            axis=1,
        )
        cam = calibrate(params, geo, 0.0, 0.0, pts.mean(axis=0))
        n_off = int(off.sum())
        frames = [
            calibrate(params, geo, 0.0, 0.0, pts[j]) for j in range(0, n_off, max(1, n_off // 20))
        ]
        for name in ("delta1", "delta2", "delta3"):
            # standard error of the mean over the frames from the spread of single frames
            spread = float(np.std([getattr(c, name) for c in frames])) / math.sqrt(n_off)
            offsets[f"camera {name}"] = (getattr(cam, name), spread)
        if from_camera:
            a_b, b_b = estimate_angles(
                params, geo, image_points(params, cam, np.zeros(1), np.zeros(1))
            )
            explained = {"alpha": float(a_b[0]), "beta": float(b_b[0])}
    for ch in ("alpha", "beta"):
        v, s = zero(ch, log[ch][off])
        offsets[ch] = (v, s)
    # the findings on the zeros
    v, s = offsets["encoder"]
    if abs(v) > max(MIN_SNR * s, FLOORS["encoder"]):
        findings.append(
            Finding(
                "encoder", "offset", v, f"phi' reads {v:.4g} rad/s at rest: subtract {v:.4g} rad/s"
            )
        )
    v, s = offsets["voltage"]
    if abs(v) > max(MIN_SNR * s, FLOORS["voltage"]):
        findings.append(
            Finding(
                "voltage",
                "offset",
                v,
                f"the motor gets {v:.3g} V at 0 V commanded (the flywheel turns at "
                f"{speed:.3g} rad/s): subtract {sign_u * v:.3g} V from every command",
            )
        )
    if cam is not None:
        for name in ("delta1", "delta2", "delta3"):
            v, s = offsets[f"camera {name}"]
            if abs(v) > max(MIN_SNR * s, FLOORS["camera"]):
                findings.append(
                    Finding(
                        "camera",
                        "misalignment",
                        v,
                        f"the camera is misaligned, {name} = {v:.4g} rad (section 6): realign "
                        f"it or calibrate (analysis.camera.calibrate at the level pose)",
                    )
                )
    for ch in ("alpha", "beta"):
        v, s = offsets[ch]
        rest_v = v - sign.get(ch, 1.0) * explained[ch]
        if abs(rest_v) > max(MIN_SNR * s, FLOORS[ch]):
            extra = (
                f" ({explained[ch]:.4g} of it is the camera's misalignment)"
                if explained[ch] and abs(explained[ch]) > FLOORS[ch]
                else ""
            )
            findings.append(
                Finding(
                    ch,
                    "offset",
                    rest_v,
                    f"{ch} reads {v:.4g} rad at the level pose{extra}: subtract {rest_v:.4g} rad",
                )
            )
    signs = {f.channel for f in findings if f.kind == "sign"}
    zeros = None
    if from_camera and not signs & {"alpha", "beta", "camera"}:
        zeros = (offsets["alpha"][0], offsets["beta"][0])
    return CheckReport(tuple(findings), gains, offsets, cam, tuple(notes), zeros)
