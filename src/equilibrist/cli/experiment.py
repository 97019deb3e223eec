"""``equilibrist experiment``: design a safe identification run.

A thin command over :func:`equilibrist.ident.experiment.design_experiment`: the prior
robot and its ``[tolerance]`` table (``--params``), the sensors, the controller and the
excitation; writes the schedule that ``equilibrist simulate --schedule`` plays and a
plot of the planned run.
"""

from __future__ import annotations

import argparse

from ..errors import ParameterError
from ._common import (
    Outputs,
    add_out_option,
    add_suite_option,
    float_list,
    positive,
    robot_and_tolerances,
    suite_of,
    suite_sampling,
)

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "experiment-out"
_OUTPUT_NAMES = ("schedule.json", "experiment.png")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``experiment`` sub-command."""
    from ..names import DESIGN_KINDS
    from ..registry import controller_names

    p = sub.add_parser(
        "experiment",
        parents=[common],
        help="design a safe identification run (controller + excitation)",
        description=(
            "Design an identification run for the robot of --params: a linear law of the "
            "registry on a Kalman observer robust to the prior's [tolerance], plus an "
            "excitation (by default a multisine whose lines, powers and phases minimize the "
            "worst expected error of the unknowns) whose amplitude keeps every robot drawn "
            "from the tolerance well inside its null-controllable region under u0. Writes "
            "schedule.json (play it with `equilibrist simulate --schedule`) and "
            "experiment.png."
        ),
    )
    linear = controller_names(linear_only=True)
    p.add_argument(
        "--controller",
        default="lqr",
        metavar="NAME",
        help=f"stabilizing linear law (default lqr): {', '.join(linear)}",
    )
    p.add_argument(
        "--rate",
        type=positive(float),
        default=None,
        help="control rate, Hz (default 200, or a camera suite's frame rate)",
    )
    p.add_argument(
        "--duration",
        type=positive(float, upper=3600.0),
        default=60.0,
        help="run length, s (default 60)",
    )
    p.add_argument(
        "--dt", type=positive(float, upper=0.1), default=1e-3, help="RK4 step, s (default 1e-3)"
    )
    p.add_argument(
        "--excitation",
        default="optimal",
        metavar="KIND",
        help=f"{', '.join(DESIGN_KINDS)} (default optimal: designed line powers and phases; "
        "multisine: equal lines, Schroeder phases)",
    )
    p.add_argument(
        "--band",
        type=float_list(2, "frequencies LOW,HIGH (Hz)"),
        default=None,
        metavar="LO,HI",
        help="excitation band, Hz (default 0.05,2 for optimal, 0.05,1 for multisine and "
        "PRBS; PRBS: bits of 1/(2 HI) s)",
    )
    p.add_argument(
        "--period", type=positive(float), default=20.0, help="multisine period, s (default 20)"
    )
    p.add_argument(
        "--rms",
        type=positive(float),
        default=None,
        help="excitation RMS at full amplitude, V (default: the largest the safety limits allow)",
    )
    p.add_argument(
        "--ramp",
        type=positive(float, allow_zero=True),
        default=None,
        help="fade-in of the excitation, s (default 5, or a quarter of a shorter run)",
    )
    g = p.add_argument_group("sensors (the observer's noise model and the expected errors)")
    add_suite_option(
        g,
        what="its noise on alpha, beta and phi' at the rate is the observer's noise model "
        "(instead of --noise, --encoder-noise, --camera-geometry); a camera suite sets --rate",
    )
    g.add_argument(
        "--noise",
        type=positive(float, allow_zero=True),
        default=None,
        metavar="STD",
        help="camera noise on each image coordinate, image units (default 1e-4)",
    )
    g.add_argument(
        "--encoder-noise",
        type=positive(float, allow_zero=True),
        default=None,
        metavar="STD",
        help="encoder noise on phi', rad/s (default 1e-3)",
    )
    g.add_argument(
        "--camera-geometry",
        type=float_list(4, "numbers z1,z2,h,k"),
        default=None,
        metavar="Z1,Z2,H,K",
        help="marker heights z'1 < z'2 (m), camera distance h (m), image scale k "
        "(default 0.25,0.75,2,1 as simulate)",
    )
    s = p.add_argument_group("safety")
    s.add_argument(
        "--robots",
        type=positive(int, allow_zero=True, upper=1000),
        default=20,
        help="robots drawn from the prior's tolerance for the nonlinear checks (default 20)",
    )
    s.add_argument(
        "--linear-robots",
        type=positive(int, allow_zero=True, upper=100_000),
        default=300,
        help="further robots drawn for the checks on the sampled linear loop (default 300)",
    )
    s.add_argument(
        "--seed", type=positive(int, allow_zero=True), default=0, help="seed of the draw"
    )
    s.add_argument(
        "--nc-limit",
        type=positive(float, upper=1.0),
        default=0.5,
        help="largest null-controllable value lam |w.x| / u0 along the run (default 0.5; "
        "1 is the edge of what any |u| <= u0 can recover)",
    )
    s.add_argument(
        "--u-limit",
        type=positive(float, upper=1.0),
        default=0.75,
        help="largest |u| / u0 along the run (default 0.75)",
    )
    s.add_argument(
        "--alpha-limit",
        type=positive(float, upper=1.5),
        default=0.05,
        metavar="RAD",
        help="largest board tilt |alpha| along the run, rad (default 0.05)",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write experiment.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar through the design")
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``experiment``: check the options, design, print the checks, write the files."""
    import numpy as np

    from ..ident.experiment import design_experiment
    from ..scenarios import camera_sensors

    prior, tolerances = robot_and_tolerances(args)
    suite = suite_of(args)
    rate, _ = suite_sampling(suite, args.rate, None)
    rate = 200.0 if rate is None else rate
    if suite is not None:
        for option, value in (
            ("--noise", args.noise),
            ("--encoder-noise", args.encoder_noise),
            ("--camera-geometry", args.camera_geometry),
        ):
            if value is not None:
                raise ParameterError(
                    f"`{option}` must be left out with --sensors (the suite's noise is the "
                    f"observer's): {value!r}",
                    field=option,
                    value=value,
                )
        std = dict(zip(suite.outputs, suite.noise_std(prior, rate), strict=True))
        sensor_std = (std["alpha"], std["beta"], std["phi_dot"])
    else:
        geometry = [0.25, 0.75, 2.0, 1.0] if args.camera_geometry is None else args.camera_geometry
        try:
            sensors = camera_sensors(
                geometry=geometry, noise_std=1e-4 if args.noise is None else args.noise
            )
        except ParameterError as err:
            if err.field != "geometry":
                raise
            raise ParameterError(
                f"`--camera-geometry` must describe a valid camera: {err}",
                field="--camera-geometry",
            ) from None
        sa, sb, _ = sensors.output_std(prior)
        sensor_std = (sa, sb, 1e-3 if args.encoder_noise is None else args.encoder_noise)
    names = _OUTPUT_NAMES if not args.no_plot else _OUTPUT_NAMES[:1]
    out = Outputs(args.out, names)
    if not tolerances:
        print("note: the prior has no [tolerance] table: the design is checked on it alone")
    schedule = design_experiment(
        prior,
        tolerances,
        controller=args.controller,
        rate=rate,
        duration=args.duration,
        dt=args.dt,
        kind=args.excitation,
        band=tuple(args.band) if args.band is not None else None,
        period=args.period,
        rms=args.rms,
        ramp=args.ramp,
        sensor_std=tuple(float(v) for v in sensor_std),
        robots=args.robots,
        linear_robots=args.linear_robots,
        seed=args.seed,
        nc_limit=args.nc_limit,
        u_limit=args.u_limit,
        alpha_limit=args.alpha_limit,
        progress=not args.no_progress,
    )
    c = schedule.check
    print(
        f"{schedule.controller} at {schedule.rate:g} Hz on a Kalman observer (unmodelled "
        f"accelerations {', '.join(f'{q:g}' for q in c['observer_acceleration_std'])} rad/s^2); "
        f"{schedule.kind} {schedule.band[0]:g}-{schedule.band[1]:g} Hz, {schedule.rms:.3g} V RMS"
        f" after a {schedule.ramp:g} s fade-in"
    )
    if schedule.lines is not None:
        hz, amp = np.array(schedule.lines["hz"]), np.array(schedule.lines["amplitude_v"])
        top = np.argsort(-amp)[:3]
        share = np.sum(amp[top] ** 2) / np.sum(amp**2)
        print(
            f"{hz.size} lines; the strongest "
            + ", ".join(f"{hz[i]:g} Hz ({amp[i]:.3g} V)" for i in sorted(top))
            + f" carry {share:.0%} of the power"
        )
    print(
        f"checked on {c['robots']} robots: peak null-controllable value "
        f"{c['peak_null_controllable_value']:.3f} (limit {c['nc_limit']:g}), peak |u| "
        f"{c['peak_voltage']:.2f} V (limit {c['u_limit']:.3g} V), peak |alpha| "
        f"{c['peak_alpha']:.4f} rad (limit {c['alpha_limit']:g} rad), peak |beta| "
        f"{c['peak_beta']:.3f} rad, {c['lost']} lost"
    )
    print(
        f"linear loop on {c['linear_robots']} robots: peak null-controllable value "
        f"{c['linear_peak_null_controllable_value']:.3f}, peak |u| "
        f"{c['linear_peak_voltage']:.2f} V, peak |alpha| {c['linear_peak_alpha']:.4f} rad"
    )
    expected = c.get("expected_relative_std_error")
    if expected:
        print(
            "expected relative standard errors: "
            + ", ".join(f"{n} {v:.2%}" for n, v in expected.items())
        )
    worst = c.get("worst_expected_relative_std_error")
    if worst and c["robots"] > 1:
        print(
            f"  worst over the {c['robots']} robots: "
            + ", ".join(f"{n} {v:.2%}" for n, v in worst.items())
        )
    files = {"schedule.json": schedule.json_bytes()}
    if not args.no_plot:
        from ..scenarios import EXACT_CAMERA_OUTPUTS
        from ..sim.loop import simulate_loop
        from ..sim.options import Convergence
        from ..viz.batch_plot import require_matplotlib

        try:
            require_matplotlib()
        except ImportError as err:  # pragma: no cover - depends on the environment
            print(f"note: no plot written ({err})")
        else:
            from ..viz.ident_plot import experiment_png

            b = simulate_loop(
                prior,
                np.zeros(6),
                schedule.make_controller(),
                measurement=EXACT_CAMERA_OUTPUTS.measurement(prior),
                duration=schedule.duration,
                sampling=schedule.sampling(),
                convergence=Convergence(tol=0.0),
                record_samples=True,
            )
            s = b.samples
            files["experiment.png"] = experiment_png(s.t, schedule.excitation, s.state[0], s.u[0])
    out.write(files)
    return 0
