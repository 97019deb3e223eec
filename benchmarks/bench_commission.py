"""The commissioning chain against its targets: true robots within +-20 % of a sheet.

Each trial draws a true robot uniformly within +-20 % of the build sheet
``examples/commissioning/sheet.toml`` in J, J_m, J_u, J0, c1, c2 (masses and lengths
are weighed and measured: exact), and runs :func:`equilibrist.commission.commission` on
it: the sign check, the experiment designed on the sheet's prior, the 60 s
identification run on the truth with the camera (image noise 1e-4 m) and the encoder
(1e-3 rad/s), ``identify``, the design on the identified robot, the export, and the
exported C compiled in single precision closing ``--runs`` noisy 40 s runs on the truth
from alpha0 = 0.01 rad.  Reported per trial and overall: the share of runs up (with the
exact 95 % interval of the pooled share), the largest identified-parameter error
against the targets (2 %; 1 % for c1, c2), the operation count.

Trials are kept in ``--cache`` (each trial's stages): an interrupted run resumes.

Run::

    PYTHONPATH=src python benchmarks/bench_commission.py --trials 5   # ~3 min a trial here
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from scipy.stats import beta as beta_dist

from equilibrist.buildsheet import derive, load_sheet
from equilibrist.commission import CommissionOptions, commission
from equilibrist.tolerance import sample_robots, uniform_tolerances

SHEET = Path(__file__).resolve().parents[1] / "examples" / "commissioning" / "sheet.toml"
UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--cache", default=".bench-commission-cache")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    sheet = load_sheet(SHEET)
    prior = derive(sheet).params
    truths = sample_robots(prior, uniform_tolerances(0.2, UNKNOWN), args.trials, seed=2026)
    ups = runs = 0
    worst = {n: 0.0 for n in UNKNOWN}
    print(f"{'trial':>5} {'up':>9} {'worst |alpha|':>13} {'max |err|':>10} {'(which)':>8} {'s':>6}")
    for t, truth in enumerate(truths):
        t0 = time.perf_counter()
        r = commission(
            sheet,
            truth=truth,
            options=CommissionOptions(runs=args.runs, seed=t),
            cache=Path(args.cache) / f"trial-{t}",
        )
        b = r.summary["balance"]
        errs = {p["name"]: p["error"] for p in r.summary["parameters"]}
        for n, e in errs.items():
            worst[n] = max(worst[n], abs(e))
        name = max(errs, key=lambda n: abs(errs[n]))
        ups += b["up"]
        runs += b["runs"]
        print(
            f"{t:5d} {b['up']:4d}/{b['runs']:<4d} {b['worst_alpha']:13.3g} "
            f"{abs(errs[name]):10.3%} {name:>8} {time.perf_counter() - t0:6.0f}"
        )
    lo = beta_dist.ppf(0.025, ups, runs - ups + 1) if ups > 0 else 0.0
    hi = beta_dist.ppf(0.975, ups + 1, runs - ups) if ups < runs else 1.0
    print(f"\nup in {ups}/{runs} runs ({ups / runs:.2%}; exact 95 % interval {lo:.4f}-{hi:.4f})")
    print(
        "largest |error| over the trials: "
        + ", ".join(f"{n} {worst[n]:.3%}" for n in UNKNOWN)
        + " (targets: 2 %, c1 and c2 1 %)"
    )
    ops = r.summary["export"]["operations"]
    print(f"operations a tick: {ops['arithmetic']} (+ {ops['compare']} compares)")


if __name__ == "__main__":
    main()
