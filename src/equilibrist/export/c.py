"""A sampled controller as dependency-free C99: gains, voltage rule, estimator.

:func:`c_sources` writes the very numbers of a runtime controller of
:mod:`equilibrist.sim.controllers` into C:

* :class:`~equilibrist.sim.controllers.StateFeedback` - V = k . y (4.3) on the measured
  reduced state (alpha, beta, alpha', beta', phi');
* :class:`~equilibrist.sim.controllers.FiniteDifferenceFeedback` - (4.3) with alpha',
  beta' from backward differences of the measured angles (0 at the first sample);
* :class:`~equilibrist.sim.controllers.ObserverFeedback` - (4.3) on the estimate of the
  steady-state Kalman (or pole-placement) observer in its "current" form, with the
  voltage the motor really gets (the command ``delay`` samples earlier, saturated and
  quantized) driving the prior.

Every sample the C function ``eq_step`` returns the voltage to send to the drive: the
command through the rule (4.5) with quantization exactly as the compiled core applies
it (:func:`equilibrist.sim.kernel.physics.limit`: clip to [-u0, u0], round to the nearest
multiple of the step, ties up, one step inwards if that left [-u0, u0]).

The code has fixed-size state (one struct), no dynamic memory, no library but
``<math.h>`` (``floor``) and compiles as C99 with ``-Wall -Wextra -Werror``; it is
double precision, or single precision with ``-DEQ_SINGLE`` (all arithmetic in
``float``, for microcontrollers without a double-precision unit).  The files:

``eq_controller.h``, ``eq_controller.c``
    the controller;
``main.c``
    an example: reads one sample of measurements per line from standard input and
    prints the voltage;
``hil_client.c``
    (when the controller measures only alpha, beta, phi') a POSIX UDP client that runs
    the controller against ``equilibrist hil`` (:mod:`equilibrist.hil.protocol`).

Controllers that solve an optimization at every sample (MPC) are not written here:
:func:`exportable` refuses them with one line.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from string import Template
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..model.linear import REDUCED_STATE_NAMES
from ..names import EXPORT_ESTIMATORS
from ..params import RobotParams

__all__ = [
    "ESTIMATORS",
    "FILE_NAMES",
    "ControllerTables",
    "c_sources",
    "controller_for_export",
    "exportable",
    "tables_of",
]

#: The estimators the generator writes (names as in ``equilibrist export-c --estimator``).
ESTIMATORS: tuple[str, ...] = EXPORT_ESTIMATORS
#: The estimators that are the Kalman observer (``robust``: tuned for the model error
#: over the tolerance, :data:`~equilibrist.design.output_feedback.ROBUST_FILTER`); the
#: generator writes both as the same observer with their own gain M.
OBSERVERS: tuple[str, ...] = ("observer", "robust")
#: Every file :func:`c_sources` may write, in the order it reports them.
FILE_NAMES: tuple[str, ...] = ("eq_controller.h", "eq_controller.c", "main.c", "hil_client.c")
#: The outputs the HIL server sends with angle estimates (:data:`~.hil.protocol.ANGLE_FIELDS`).
_HIL_OUTPUTS = ("alpha", "beta", "phi_dot")


@dataclass(frozen=True, eq=False)
class ControllerTables:
    """The numbers one exported controller bakes in.

    Attributes
    ----------
    estimator
        ``"state"``, ``"fd"`` or ``"observer"``.
    outputs
        Names of the measurement columns, in order.
    gains
        k1..k5 of (4.3), V per SI unit.
    rate, period
        Control rate, Hz, and T = 1/rate, s (as the Python controller computes it).
    u0, quantization
        The voltage rule (4.5): limit, V, and step, V (0: none).
    delay
        Whole samples between a measurement and its voltage that the observer models
        (0 for the other estimators, which do not model the drive).
    A_d, B_d, C, M, C_pinv
        The observer's ZOH plant, output matrix, gain and the pseudo-inverse of C that
        initializes the prior at the first sample (None for the other estimators).
    """

    estimator: str
    outputs: tuple[str, ...]
    gains: NDArray[np.float64]
    rate: float
    period: float
    u0: float
    quantization: float
    delay: int = 0
    A_d: NDArray[np.float64] | None = None
    B_d: NDArray[np.float64] | None = None
    C: NDArray[np.float64] | None = None
    M: NDArray[np.float64] | None = None
    C_pinv: NDArray[np.float64] | None = None


def exportable(name: str, *, option: str = "controller") -> None:
    """Refuse a registered controller that has no static gains (MPC) in one line.

    Raises
    ------
    ParameterError
        For an unknown name or a runtime controller, naming it and the exportable ones.
    """
    from ..registry import controller_names, get_controller

    spec = get_controller(name, option=option)
    if not spec.linear and name != "robust-output":  # static gains on its filter's estimate
        raise ParameterError(
            f"`{option}` {name!r} cannot be exported to C: it is not a static-gain law (it "
            "keeps a state - an optimization, an integral or a plant estimate), which the "
            "generator does not write; exportable: "
            f"{', '.join(controller_names(linear_only=True))}",
            field=option,
            value=name,
        )


def _one_row(gains: ArrayLike) -> NDArray[np.float64]:
    k = np.asarray(gains, dtype=float)
    if k.ndim == 2 and k.shape[0] == 1:
        k = k[0]
    if k.shape != (5,):
        raise ParameterError(
            f"`gains` must be one row k1..k5 to export, got shape {k.shape}", field="gains"
        )
    return k


def _check_rule(rate: float, u0: float, quantization: float) -> None:
    from ..errors import require

    require("rate", rate, np.isfinite(rate) and rate > 0, "> 0 (Hz)")
    require("u0", u0, np.isfinite(u0) and u0 > 0, "> 0 (V)")
    require(
        "quantization",
        quantization,
        np.isfinite(quantization) and 0 <= quantization <= u0,
        f"in [0, u0 = {u0:g}] V",
    )


def tables_of(
    controller: object,
    *,
    params: RobotParams,
    rate: float | None = None,
    quantization: float | None = None,
) -> ControllerTables:
    """The numbers of a runtime controller, for :func:`c_sources`.

    Parameters
    ----------
    controller
        A :class:`~equilibrist.sim.controllers.StateFeedback`,
        :class:`~equilibrist.sim.controllers.FiniteDifferenceFeedback` or
        :class:`~equilibrist.sim.controllers.ObserverFeedback` with one row of gains.
    params
        The robot (its ``u0`` limits the voltage).
    rate
        Control rate, Hz: needed for :class:`StateFeedback` (which has none), checked
        against the controller's own otherwise.
    quantization
        Voltage step of the drive, V; the observer's own when None (0 for the others).

    Raises
    ------
    ParameterError
        For another kind of controller, several rows of gains, or options that
        disagree with the controller.
    """
    from ..sim.controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback

    own_rate = getattr(controller, "rate", None)
    if own_rate is not None and rate is not None and abs(rate / own_rate - 1.0) > 1e-12:
        raise ParameterError(
            f"`rate` = {rate!r} Hz disagrees with the controller's {own_rate!r} Hz",
            field="rate",
            value=rate,
        )
    rate = own_rate if own_rate is not None else rate
    if rate is None:
        raise ParameterError("`rate` must be given (Hz) for a StateFeedback", field="rate")
    if isinstance(controller, ObserverFeedback):
        if quantization is not None and quantization != controller.quantization:
            raise ParameterError(
                f"`quantization` = {quantization!r} V disagrees with the observer's "
                f"{controller.quantization!r} V (it models the voltage the motor gets)",
                field="quantization",
                value=quantization,
            )
        q = controller.quantization
    else:
        q = 0.0 if quantization is None else float(quantization)
    rate = float(rate)
    _check_rule(rate, params.u0, q)
    k = _one_row(controller.gains)  # type: ignore[attr-defined]
    common = {"gains": k, "u0": params.u0, "quantization": q, "rate": rate}
    if isinstance(controller, ObserverFeedback):
        if controller.params.u0 != params.u0:
            raise ParameterError(
                f"`params.u0` = {params.u0!r} V disagrees with the observer's robot "
                f"({controller.params.u0!r} V)",
                field="params",
            )
        return ControllerTables(
            "observer",
            controller.outputs,
            period=controller.period,
            delay=controller.delay,
            A_d=controller.A_d,
            B_d=controller.B_d,
            C=controller.C,
            M=controller.M,
            C_pinv=np.linalg.pinv(controller.C),
            **common,
        )
    if isinstance(controller, FiniteDifferenceFeedback):
        return ControllerTables("fd", controller.outputs, period=controller.period, **common)
    if isinstance(controller, StateFeedback):
        return ControllerTables("state", REDUCED_STATE_NAMES, period=1.0 / rate, **common)
    raise ParameterError(
        "`controller` must be a StateFeedback, FiniteDifferenceFeedback or ObserverFeedback "
        f"to export, got {type(controller).__name__}",
        field="controller",
    )


# ---------------------------------------------------------------- C text
def _num(x: float) -> str:
    """A double literal that reads back as exactly ``x`` (shortest round trip)."""
    text = repr(float(x))
    if not np.isfinite(x):  # pragma: no cover - the tables are checked finite
        raise ValueError(f"cannot write {text} as a C literal")
    return text if any(c in text for c in ".en") else text + ".0"


def _vector(values: NDArray[np.float64]) -> str:
    return "{" + ", ".join(f"EQ_R({_num(v)})" for v in values) + "}"


def _matrix(values: NDArray[np.float64], indent: str = "    ") -> str:
    rows = ",\n".join(indent + _vector(row) for row in values)
    return "{\n" + rows + "\n}"


_HEADER = Template(
    """\
/* eq_controller.h - generated by equilibrist $version (equilibrist export-c); do not edit.
 *
 * $label at $rate Hz (T = $period s): V = k . x (4.3) on $what,
 * sent to the drive through the voltage rule (4.5): clip to [-$u0, $u0] V$quant_text.
 *
 * Dependency-free C99, fixed-size state, no dynamic memory.  Double precision by default;
 * compile with -DEQ_SINGLE for single precision (float arithmetic throughout).
 *
 * Use: eq_controller c; eq_reset(&c); then at every sample j, with the measurements
 * y[EQ_N_Y] of that sample (columns EQ_Y_*), u = eq_step(&c, y) is the voltage to send.
 */
#ifndef EQ_CONTROLLER_H
#define EQ_CONTROLLER_H

#include <stddef.h>

#ifdef EQ_SINGLE
typedef float eq_real;
#else
typedef double eq_real;
#endif

/* Measurements per sample and their columns in y. */
#define EQ_N_Y $n_y
$columns
/* Control rate, Hz; voltage limit u0 and step, V; samples of delay the estimator models. */
#define EQ_RATE_HZ $rate
#define EQ_U0 $u0
#define EQ_QUANTIZATION $quantization
#define EQ_DELAY $delay
/* Estimator: 0 full state, 1 finite differences, 2 observer. */
#define EQ_ESTIMATOR $estimator_code

typedef struct {
    int started;                 /* a sample has been seen since eq_reset */
    eq_real prev[2];             /* finite differences: alpha, beta of the previous sample */
    eq_real xbar[5];             /* observer: prior estimate of the next sample */
    eq_real xhat[5];             /* estimate of the reduced state at the last sample */
    eq_real queue[EQ_DELAY + 1]; /* observer: limited commands not yet applied (a ring) */
    int queued;                  /* entries used in queue */
    int head;                    /* oldest entry of queue, where the next one goes */
    eq_real command;             /* last command k . xhat before the rule (4.5), V */
} eq_controller;

/* Forget every sample seen: call before a run. */
void eq_reset(eq_controller *c);

/* One sample: the voltage for the drive from the measurements y[EQ_N_Y]. */
eq_real eq_step(eq_controller *c, const eq_real y[EQ_N_Y]);

/* The voltage rule (4.5) with quantization, as the simulator applies it. */
eq_real eq_limit(eq_real v);

/* sizeof(eq_controller), for callers that cannot include this header (ctypes). */
size_t eq_controller_size(void);

#endif /* EQ_CONTROLLER_H */
"""
)

_SOURCE = Template(
    """\
/* eq_controller.c - generated by equilibrist $version (equilibrist export-c); do not edit.
 * $label at $rate Hz; estimator: $estimator.  See eq_controller.h.
 */
#include "eq_controller.h"

#include <math.h>

#ifdef EQ_SINGLE
#define EQ_FLOOR floorf
#else
#define EQ_FLOOR floor
#endif
#define EQ_R(x) ((eq_real)(x))

/* Gains k1..k5 of (4.3), V per SI unit, on (alpha, beta, alpha', beta', phi'). */
static const eq_real K[5] = $gains;
$tables
size_t eq_controller_size(void) { return sizeof(eq_controller); }

eq_real eq_limit(eq_real v)
{
    const eq_real u0 = EQ_R(EQ_U0);
    const eq_real q = EQ_R(EQ_QUANTIZATION);
    eq_real vq;
    v = v > u0 ? u0 : v;
    v = v < -u0 ? -u0 : v;
    if (!(q > EQ_R(0.0))) {
        return v;
    }
    vq = q * EQ_FLOOR(v / q + EQ_R(0.5)); /* nearest multiple, ties up */
    if (vq > u0) {
        vq = vq - q;
    } else if (vq < -u0) {
        vq = vq + q;
    }
    return vq;
}

void eq_reset(eq_controller *c)
{
    int i;
    c->started = 0;
    c->queued = 0;
    c->head = 0;
    c->command = EQ_R(0.0);
    c->prev[0] = c->prev[1] = EQ_R(0.0);
    for (i = 0; i < 5; ++i) {
        c->xbar[i] = EQ_R(0.0);
        c->xhat[i] = EQ_R(0.0);
    }
    for (i = 0; i < EQ_DELAY + 1; ++i) {
        c->queue[i] = EQ_R(0.0);
    }
}

eq_real eq_step(eq_controller *c, const eq_real y[EQ_N_Y])
{
    eq_real v, u;
    int i;
$estimate
    v = c->xhat[0] * K[0];
    for (i = 1; i < 5; ++i) {
        v += c->xhat[i] * K[i];
    }
    c->command = v;
    u = eq_limit(v);
$update
    c->started = 1;
    return u;
}
"""
)

_ESTIMATE_STATE = """\
    for (i = 0; i < 5; ++i) {
        c->xhat[i] = y[i];
    }"""

_ESTIMATE_FD = """\
    c->xhat[0] = y[EQ_Y_ALPHA];
    c->xhat[1] = y[EQ_Y_BETA];
    if (c->started) {
        c->xhat[2] = (y[EQ_Y_ALPHA] - c->prev[0]) / EQ_R(EQ_PERIOD);
        c->xhat[3] = (y[EQ_Y_BETA] - c->prev[1]) / EQ_R(EQ_PERIOD);
    } else {
        c->xhat[2] = c->xhat[3] = EQ_R(0.0); /* no previous frame */
    }
    c->xhat[4] = y[EQ_Y_PHI_DOT];
    c->prev[0] = y[EQ_Y_ALPHA];
    c->prev[1] = y[EQ_Y_BETA];"""

_ESTIMATE_OBSERVER = """\
    eq_real innovation[EQ_N_Y], s;
    int j;
    if (!c->started) { /* least-squares start: measured components as measured */
        for (i = 0; i < 5; ++i) {
            s = y[0] * C_PINV[i][0];
            for (j = 1; j < EQ_N_Y; ++j) {
                s += y[j] * C_PINV[i][j];
            }
            c->xbar[i] = s;
        }
    }
    for (j = 0; j < EQ_N_Y; ++j) { /* y - C xbar */
        s = c->xbar[0] * C_OUT[j][0];
        for (i = 1; i < 5; ++i) {
            s += c->xbar[i] * C_OUT[j][i];
        }
        innovation[j] = y[j] - s;
    }
    for (i = 0; i < 5; ++i) { /* xhat = xbar + M (y - C xbar) */
        s = innovation[0] * M_GAIN[i][0];
        for (j = 1; j < EQ_N_Y; ++j) {
            s += innovation[j] * M_GAIN[i][j];
        }
        c->xhat[i] = c->xbar[i] + s;
    }"""

_UPDATE_OBSERVER = """\
    {
        eq_real applied = EQ_R(0.0);
#if EQ_DELAY > 0
        /* the drive gets u EQ_DELAY samples from now; it gets the oldest queued now */
        if (c->queued == EQ_DELAY) {
            applied = c->queue[c->head];
        } else {
            c->queued += 1;
        }
        c->queue[c->head] = u;
        c->head = (c->head + 1) % EQ_DELAY;
#else
        applied = u;
#endif
        for (i = 0; i < 5; ++i) { /* xbar = xhat + (A_d - I) xhat + B_d u_applied */
            s = c->xhat[0] * A_D_MINUS_I[i][0];
            for (j = 1; j < 5; ++j) {
                s += c->xhat[j] * A_D_MINUS_I[i][j];
            }
            c->xbar[i] = c->xhat[i] + (s + applied * B_D[i]);
        }
    }"""

_ESTIMATOR_TEXT = {
    "state": "the measured reduced state (alpha, beta, alpha', beta', phi')",
    "fd": "alpha, beta, phi' with alpha', beta' from backward differences",
    "observer": "the estimate of the steady-state observer of the ZOH linear plant",
}


def _tables_text(t: ControllerTables) -> str:
    if t.estimator == "fd":
        return f"\n/* Control period T, s. */\n#define EQ_PERIOD {_num(t.period)}\n"
    if t.estimator != "observer":
        return ""
    assert t.A_d is not None and t.B_d is not None and t.C is not None
    assert t.M is not None and t.C_pinv is not None
    return (
        "\n/* Observer (sim/controllers.py ObserverFeedback): x-bar_{j+1} = A_d x-hat_j + "
        "B_d u_j,\n * x-hat_j = x-bar_j + M (y_j - C x-bar_j); pinv(C) starts the prior.  A_d "
        "is kept as\n * A_d - I: near I, float keeps its small entries to full precision. */\n"
        f"static const eq_real A_D_MINUS_I[5][5] = {_matrix(t.A_d - np.eye(5))};\n"
        f"static const eq_real B_D[5] = {_vector(t.B_d)};\n"
        f"static const eq_real C_OUT[EQ_N_Y][5] = {_matrix(t.C)};\n"
        f"static const eq_real M_GAIN[5][EQ_N_Y] = {_matrix(t.M)};\n"
        f"static const eq_real C_PINV[5][EQ_N_Y] = {_matrix(t.C_pinv)};\n"
    )


def c_sources(tables: ControllerTables, *, label: str) -> dict[str, bytes]:
    """The C files of the controller ``tables``: ``{file name: bytes}``.

    ``hil_client.c`` is included when the controller measures exactly alpha, beta,
    phi' (what the HIL server sends as angle estimates).

    Examples
    --------
    >>> from equilibrist import RobotParams
    >>> from equilibrist.sim.controllers import FiniteDifferenceFeedback
    >>> c = FiniteDifferenceFeedback([-64.0, 4.5, -14.4, 0.53, -0.95], rate=200.0)
    >>> files = c_sources(tables_of(c, params=RobotParams()), label="my gains")
    >>> sorted(files)
    ['eq_controller.c', 'eq_controller.h', 'hil_client.c', 'main.c']
    >>> b"#define EQ_RATE_HZ 200.0" in files["eq_controller.h"]
    True
    """
    from .. import __version__
    from . import _c_examples

    t = tables
    label = " ".join(str(label).split()).replace("*/", "* /")
    columns = "".join(f"#define EQ_Y_{name.upper()} {i}\n" for i, name in enumerate(t.outputs))
    q = t.quantization
    common = {
        "version": __version__,
        "label": label,
        "rate": _num(t.rate),
        "period": _num(t.period),
        "estimator": t.estimator,
    }
    header = _HEADER.substitute(
        common,
        what=_ESTIMATOR_TEXT[t.estimator],
        u0=_num(t.u0),
        quant_text=f", round to multiples of {_num(q)} V" if q > 0 else "",
        n_y=len(t.outputs),
        columns=columns,
        quantization=_num(q),
        delay=t.delay,
        estimator_code=ESTIMATORS.index(t.estimator),
    )
    estimate = {"state": _ESTIMATE_STATE, "fd": _ESTIMATE_FD, "observer": _ESTIMATE_OBSERVER}
    source = _SOURCE.substitute(
        common,
        gains=_vector(t.gains),
        tables=_tables_text(t),
        estimate=estimate[t.estimator],
        update=_UPDATE_OBSERVER if t.estimator == "observer" else "",
    )
    files = {
        "eq_controller.h": header.encode(),
        "eq_controller.c": source.encode(),
        "main.c": _c_examples.main_c(t.outputs).encode(),
    }
    if tuple(t.outputs) == _HIL_OUTPUTS:
        files["hil_client.c"] = _c_examples.hil_client_c().encode()
    return files


def controller_for_export(
    name: str | None,
    params: RobotParams,
    *,
    rate: float,
    estimator: str,
    gains: Sequence[float] | None = None,
    delay: int = 0,
    quantization: float = 0.0,
    measurement_std: Sequence[float] | None = None,
    process_std: float = 0.3,
    option: str = "controller",
    outputs: Sequence[str] | None = None,
) -> object:
    """The Python controller that the exported C reproduces.

    The registered design ``name`` (or ``gains``) at ``rate`` with ``estimator``:
    ``"state"`` (:class:`StateFeedback`), ``"fd"`` (:class:`FiniteDifferenceFeedback`
    on alpha, beta, phi'), ``"robust"`` (the observer with the model-error tuning
    :data:`~equilibrist.design.output_feedback.ROBUST_FILTER`; ``robust-output`` takes
    its own gains and filter tuning) or ``"observer"`` (:class:`ObserverFeedback` on alpha, beta,
    phi', modelling ``delay`` and ``quantization``).  ``outputs`` names the measured
    columns of ``fd`` and the observers (default alpha, beta, phi'; a sensor suite's
    :attr:`~equilibrist.sensors.SensorSuite.outputs`, e.g. with a rate gyro).

    Raises
    ------
    ParameterError
        For a controller that cannot be exported, an unknown estimator or options the
        estimator does not use.
    """
    from ..errors import require
    from ..registry import design_gains
    from ..sim.controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback
    from ..sim.measurement import CAMERA_OUTPUTS

    require("estimator", estimator, estimator in ESTIMATORS, f"one of {', '.join(ESTIMATORS)}")
    y = CAMERA_OUTPUTS if outputs is None else tuple(outputs)
    tuning: dict[str, Any] = {"process_std": process_std}
    if estimator == "robust" or name == "robust-output":
        from ..design.output_feedback import ROBUST_FILTER

        tuning = {
            "process_std": ROBUST_FILTER[0],
            "acceleration_std": np.asarray(ROBUST_FILTER[1]),
        }
    if gains is None and name == "robust-output":
        from ..design.output_feedback import shipped_design

        require(
            "estimator", estimator, estimator == "robust", "robust for robust-output (its filter)"
        )
        d = shipped_design(params, rate, delay)
        k = np.asarray(d.gains, dtype=float)
        tuning = {
            "process_std": d.process_std,
            "acceleration_std": np.asarray(d.acceleration_std),
        }  # its own filter, designed with its gains
    elif gains is None:
        if name is None:
            raise ParameterError(f"`{option}` or `gains` must be given", field=option)
        exportable(name, option=option)
        k = design_gains(name, params, rate=rate, option=option)
    else:
        k = _one_row(gains)
    if estimator not in OBSERVERS:
        require(
            "delay",
            delay,
            delay == 0,
            "0 unless the estimator is observer (only the observer models the drive)",
        )
        require(
            "measurement_std",
            measurement_std,
            measurement_std is None,
            "None unless the estimator is observer",
        )
    if estimator == "state":
        return StateFeedback(k)
    if estimator == "fd":
        return FiniteDifferenceFeedback(k, rate=rate, outputs=y)
    return ObserverFeedback(
        params,
        k,
        rate=rate,
        delay=delay,
        quantization=quantization,
        outputs=y,
        measurement_std=measurement_std,
        **tuning,
    )
