"""``equilibrist region``: regions of attraction on the nonlinear saturated model.

Sub-commands ``slice``, ``bisect``, ``montecarlo`` and ``table``; see
:mod:`equilibrist.region.tasks`.  Bad options raise :class:`ParameterError` (one line,
exit code 2 in the CLI).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError, ParameterError
from ..fileio import atomic_write_bytes
from ..params import RobotParams
from .runner import RunConfig
from .tasks import largest_recoverable, recoverable_fraction, region_slice
from .theory import COORDINATES, LIMITS, coordinate_index

__all__ = ["register"]

_UNITS = {"alpha": "rad", "beta": "rad", "phi": "rad"}


def _axis(text: str) -> tuple[str, float, float, int]:
    """``name:lo:hi:n`` -> (name, lo, hi, n)."""
    parts = text.split(":")
    try:
        name, lo, hi, n = parts[0], float(parts[1]), float(parts[2]), int(parts[3])
        if len(parts) != 4 or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo or n < 2:
            raise ValueError
        coordinate_index(name)
    except (ValueError, IndexError):
        raise argparse.ArgumentTypeError(
            f"expected NAME:LO:HI:N with NAME in {', '.join(COORDINATES)}, LO < HI and "
            f"N >= 2, e.g. alpha:-0.01:0.01:200; got {text!r}"
        ) from None
    except ParameterError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return name, lo, hi, n


def _assignments(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, text.replace(" ", "").split(",")):
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE items, got {item!r}")
        k, v = item.split("=", 1)
        if k not in COORDINATES:
            raise argparse.ArgumentTypeError(
                f"unknown coordinate {k!r}; allowed: {', '.join(COORDINATES)}"
            )
        out[k] = v
    return out


def _state(text: str) -> np.ndarray:
    x = np.zeros(6)
    for k, v in _assignments(text).items():
        try:
            x[COORDINATES.index(k)] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{k}` must be a number, got {v!r}") from None
    if not np.all(np.isfinite(x)):
        raise argparse.ArgumentTypeError(f"state values must be finite: {text!r}")
    return x


def _box(text: str) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.zeros(6), np.zeros(6)
    for k, v in _assignments(text).items():
        try:
            a, b = (float(s) for s in v.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{k}` must be LO:HI, got {v!r}") from None
        if not (math.isfinite(a) and math.isfinite(b) and a <= b):
            raise argparse.ArgumentTypeError(f"`{k}` needs finite LO <= HI, got {v!r}")
        i = COORDINATES.index(k)
        lo[i], hi[i] = a, b
    return lo, hi


def register(
    subparsers: argparse._SubParsersAction, common_parent: argparse.ArgumentParser
) -> argparse.ArgumentParser:
    """Add ``region`` with its sub-commands; returns the ``region`` parser."""
    sim = argparse.ArgumentParser(add_help=False)
    sim.add_argument(
        "--controller",
        default="paper-slow",
        help="paper-slow, paper-fast or k1,k2,k3,k4,k5 (V per SI unit)",
    )
    sim.add_argument("--duration", type=float, default=10.0, help="horizon, s (default 10)")
    sim.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s (default 1e-3)")
    sim.add_argument(
        "--rate", type=float, default=1000.0, help="control rate, Hz (default 1000; 0: continuous)"
    )
    sim.add_argument("--delay", type=int, default=0, help="delay, whole samples")
    sim.add_argument("--board-half-length", type=float, default=0.5, help="m (default 0.5)")
    sim.add_argument("--out", metavar="DIR", default=None, help="output folder")
    sim.add_argument("--workers", type=int, default=None, help="start a local Dask cluster")
    sim.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    sim.add_argument("--no-progress", action="store_true", help="no progress bar")

    region = subparsers.add_parser(
        "region",
        help="regions of attraction on the nonlinear saturated model",
        description="Where does a controller really hold the robot? Outcomes of many "
        "initial states on the nonlinear model (1.6) with the saturated law (4.5), beside "
        "the paper's region (5.18) and the exact null-controllable region.",
    )
    sub = region.add_subparsers(dest="region_command", required=True, parser_class=type(region))

    p = sub.add_parser("slice", parents=[common_parent, sim], help="2-D grid of outcomes")
    p.add_argument("--x", type=_axis, default=("alpha", -0.01, 0.01, 200), metavar="NAME:LO:HI:N")
    p.add_argument("--y", type=_axis, default=("beta", -0.2, 0.2, 200), metavar="NAME:LO:HI:N")
    p.add_argument("--base", type=_state, default=np.zeros(6), metavar="NAME=V,...")
    p.set_defaults(region_func=_cmd_slice)

    p = sub.add_parser("bisect", parents=[common_parent, sim], help="largest recoverable scale")
    p.add_argument(
        "--direction",
        type=_state,
        action="append",
        metavar="NAME=V,...",
        help="direction, e.g. alpha=1 (repeatable; default alpha=1 and beta=1)",
    )
    p.add_argument("--s-max", type=float, default=None, help="largest scale tried")
    p.add_argument("--tolerance", type=float, default=1e-3, help="bracket, relative to s-max")
    p.set_defaults(region_func=_cmd_bisect)

    p = sub.add_parser("montecarlo", parents=[common_parent, sim], help="recoverable fraction")
    p.add_argument(
        "--box",
        type=_box,
        default=_box(
            "alpha=-0.002:0.002,beta=-0.05:0.05,alpha_dot=-0.01:0.01,beta_dot=-0.05:0.05,phi_dot=-1:1"
        ),
        metavar="NAME=LO:HI,...",
    )
    p.add_argument("--n", type=int, default=10000)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(region_func=_cmd_montecarlo)

    p = sub.add_parser(
        "table", parents=[common_parent, sim], help="largest |alpha0|, |beta0| vs theory"
    )
    p.add_argument(
        "--controllers",
        default="paper-slow;paper-fast",
        help="semicolon-separated controllers (default paper-slow;paper-fast)",
    )
    p.set_defaults(region_func=_cmd_table)
    return region


def _config(args: argparse.Namespace, params: RobotParams, controller: str | None = None):
    from ..sim.cli import gains_from_option

    for name, value, ok, allowed in (
        ("--duration", args.duration, math.isfinite(args.duration) and args.duration > 0, "> 0 s"),
        ("--dt", args.dt, math.isfinite(args.dt) and 0 < args.dt <= 0.1, "in (0, 0.1] s"),
        ("--rate", args.rate, math.isfinite(args.rate) and args.rate >= 0, ">= 0 Hz"),
        ("--delay", args.delay, args.delay >= 0, ">= 0"),
        ("--workers", args.workers, args.workers is None or args.workers >= 1, ">= 1"),
        (
            "--board-half-length",
            args.board_half_length,
            args.board_half_length > 0,
            "> 0 m",
        ),
    ):
        if not ok:
            raise ParameterError(f"`{name}` must be {allowed}: {value!r}", field=name, value=value)
    gains = gains_from_option(controller or args.controller, params)
    return RunConfig(
        params=params,
        gains=tuple(float(g) for g in gains),
        duration=args.duration,
        dt=args.dt,
        rate=args.rate or None,
        delay=args.delay,
        sim_options={"board_half_length": args.board_half_length},
    )


def _run_options(args: argparse.Namespace, out: Path | None) -> dict[str, Any]:
    return {
        "out_dir": out / "chunks" if out is not None else None,
        "workers": args.workers,
        "scheduler": args.scheduler,
        "progress": not args.no_progress,
    }


def _mkdir(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create output folder {str(folder)!r}: {err.strerror}") from None


def _write_json(path: Path, data: Any) -> None:
    _mkdir(path.parent)
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=float) + "\n").encode())


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    _mkdir(path.parent)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def _cmd_slice(args: argparse.Namespace, params: RobotParams) -> int:
    from ..sim import Outcome
    from .plot import plot_slice
    from .theory import slab_lines

    out = Path(args.out or "equilibrist-region")
    cfg = _config(args, params)
    res = region_slice(cfg, x=args.x, y=args.y, base=args.base, **_run_options(args, out))
    names = {int(o): o.name.lower() for o in Outcome}
    X, Y = np.meshgrid(res.x_values, res.y_values, indexing="ij")
    _write_csv(
        out / "slice.csv",
        [res.axes[0], res.axes[1], "outcome"],
        [
            [f"{a:.10g}", f"{b:.10g}", names[int(c)]]
            for a, b, c in zip(X.ravel(), Y.ravel(), res.outcome.ravel(), strict=True)
        ],
    )
    axes = (coordinate_index(res.axes[0]), coordinate_index(res.axes[1]))
    theory = {}
    for kind in LIMITS:
        c2, lo, hi = slab_lines(params, kind, axes=axes, base=res.base)
        theory[kind] = {"line_coefficients": c2.tolist(), "bounds": [lo, hi]}
    _write_json(
        out / "slice.json",
        {
            "axes": list(res.axes),
            "base": res.base.tolist(),
            "counts": res.counts(),
            "converged_fraction": res.converged_fraction,
            "theory": theory,
            "config": cfg.to_json(),
        },
    )
    plot_slice(res, out / "slice.png", title=f"{args.controller}: outcome of each start")
    print(
        f"{res.converged_fraction:.2%} converged; "
        + ", ".join(f"{k} {v}" for k, v in res.counts().items() if v)
    )
    for f in ("slice.png", "slice.csv", "slice.json"):
        print(f"wrote {out / f}")
    return 0


def _default_directions() -> tuple[list[np.ndarray], list[str]]:
    a, b = np.zeros(6), np.zeros(6)
    a[0], b[1] = 1.0, 1.0
    return [a, b], ["alpha", "beta"]


def _label(d: np.ndarray) -> str:
    return ",".join(f"{COORDINATES[i]}={v:g}" for i, v in enumerate(d) if v != 0) or "0"


def _bisect(cfg: RunConfig, dirs: list[np.ndarray], s_max, args) -> Any:
    if s_max is None:
        from .theory import limit_along

        # twice the exact linear limit (no controller can do better on the linear plant)
        s_max = [2.0 * min(limit_along(cfg.params, "null_controllable", d), 1e3) for d in dirs]
    return largest_recoverable(
        cfg,
        np.array(dirs),
        s_max=s_max,
        tolerance=args.tolerance if hasattr(args, "tolerance") else 1e-3,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )


def _cmd_bisect(args: argparse.Namespace, params: RobotParams) -> int:
    if args.s_max is not None and not (math.isfinite(args.s_max) and args.s_max > 0):
        raise ParameterError(f"`--s-max` must be > 0: {args.s_max!r}", field="--s-max")
    cfg = _config(args, params)
    dirs, labels = (
        (args.direction, [_label(d) for d in args.direction])
        if args.direction
        else _default_directions()
    )
    res = _bisect(cfg, dirs, args.s_max, args)
    rows = res.table(labels)
    for r in rows:
        print(
            f"{r['direction']:>20}: largest recoverable {r['largest_recoverable']:.5g} "
            f"(fails at {r['first_failure']:.5g}: {r['failure_outcome']}); "
            f"null-controllable {r['limit_null_controllable']:.5g}, "
            f"(5.18) {r['limit_paper']:.5g}"
        )
    if args.out:
        out = Path(args.out)
        _write_json(out / "bisect.json", {"rows": rows, "config": cfg.to_json()})
        print(f"wrote {out / 'bisect.json'}")
    return 0


def _cmd_montecarlo(args: argparse.Namespace, params: RobotParams) -> int:
    if args.n < 1:
        raise ParameterError(f"`--n` must be >= 1: {args.n}", field="--n")
    out = Path(args.out) if args.out else None
    cfg = _config(args, params)
    lo, hi = args.box
    res = recoverable_fraction(
        cfg, lows=lo, highs=hi, n=args.n, seed=args.seed, **_run_options(args, out)
    )
    print(
        f"recoverable fraction {res.fraction:.4f} ({res.converged}/{res.n}), "
        f"{res.confidence:.0%} CI [{res.ci_low:.4f}, {res.ci_high:.4f}]; "
        + ", ".join(f"{k} {v}" for k, v in res.counts.items() if v)
    )
    if out is not None:
        _write_json(
            out / "montecarlo.json",
            {
                "box_low": lo.tolist(),
                "box_high": hi.tolist(),
                "n": res.n,
                "seed": res.seed,
                "fraction": res.fraction,
                "ci": [res.ci_low, res.ci_high],
                "confidence": res.confidence,
                "counts": res.counts,
                "config": cfg.to_json(),
            },
        )
        print(f"wrote {out / 'montecarlo.json'}")
    return 0


def _cmd_table(args: argparse.Namespace, params: RobotParams) -> int:
    dirs, labels = _default_directions()
    controllers = [c for c in args.controllers.split(";") if c]
    results = {}
    for ctl in controllers:
        results[ctl] = _bisect(_config(args, params, ctl), dirs, None, args)
    first = next(iter(results.values()))
    header = (
        "| direction | "
        + " | ".join(controllers)
        + " | (5.18) as printed | (5.18) exact | null-controllable |"
    )
    print(header)
    print("|" + "---|" * (len(controllers) + 4))
    table = []
    for d, lab in enumerate(labels):
        vals = [results[c].largest[d] for c in controllers]
        lim = [first.limits[k][d] for k in ("paper", "paper_exact", "null_controllable")]
        print(
            f"| \\|{lab}0\\| (rad) | "
            + " | ".join(f"{v:.4g}" for v in vals)
            + " | "
            + " | ".join(f"{v:.4g}" for v in lim)
            + " |"
        )
        table.append(
            {
                "direction": lab,
                **dict(zip(controllers, vals, strict=True)),
                **dict(zip(LIMITS, lim, strict=True)),
            }
        )
    if args.out:
        out = Path(args.out)
        _write_json(
            out / "table.json",
            {"rows": table, "duration": args.duration, "rate": args.rate, "dt": args.dt},
        )
        print(f"wrote {out / 'table.json'}")
    return 0
