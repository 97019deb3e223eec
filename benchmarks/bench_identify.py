"""Identification on synthetic runs: accuracy, interval coverage, design quality, speed.

Each trial draws a true robot within +-20 % of section 7 (``tolerance.sample_robots``,
uniform, on M, m, J, J_m, J_u, J0, m0, c1, c2, l, a, R; gamma, u0 and g exact).  The
prior knows the masses and lengths (weighed and measured: the true values) and takes
the inertias and drive constants J, J_m, J_u, J0, c1, c2 from section 7 with a +-20 %
tolerance.  Then, as a user would:

1. ``design_experiment`` on the prior (lqr at 200 Hz on its Kalman observer, the
   optimal multisine of ``ident.input_design`` in 0.05-2 Hz faded in over 5 s, its line
   powers, phases and amplitude from the safety limits checked on 10 robots drawn from
   the prior's tolerance);
2. the 60 s schedule played on the *true* robot with the section 6 camera (noise 1e-4
   image units on each coordinate, the simulate command's default geometry: sigma_alpha
   = 0.28 mrad, sigma_beta = 2.1 mrad) and encoder noise 1e-3 rad/s;
3. ``identify`` on the log (200 Hz, 12001 samples): the six unknowns;
4. the controller designed on the identified robot, on the prior and on the truth,
   each run on the true robot: the largest recoverable |alpha0| from rest
   (``ident.validate.alpha_limit``, 1 kHz, ideal sensors).

Reported: per parameter the largest error, the share of trials within 2 % (1 % for c1,
c2), the coverage of the 95 % intervals (with its exact binomial 95 % interval), the
RMS of (estimate - truth) / standard error; the alpha-limit ratios; the time of
``identify`` per trial.  Then the speed of one output-error residual evaluation on the
compiled core against scipy ``solve_ivp`` (what a user would otherwise write: RK45 on
the numpy model, restarted at every sample because the voltage jumps there), side by
side.

Trials are kept in ``--cache`` (one JSON row each): an interrupted run resumes.

Run::

    PYTHONPATH=src python benchmarks/bench_identify.py               # 100 trials, ~20 min
    PYTHONPATH=src python benchmarks/bench_identify.py --trials 10   # ~2 min
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.stats import beta as beta_dist

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup
from equilibrist.ident.experiment import design_experiment
from equilibrist.ident.identify import identify
from equilibrist.ident.validate import alpha_limit
from equilibrist.rowcache import RowCache, fingerprint
from equilibrist.runner import ProgressBar
from equilibrist.sim import CameraMeasurement, simulate_loop
from equilibrist.tolerance import sample_robots, uniform_tolerances

UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")
DRAWN = ("M", "m", "J", "J_m", "J_u", "J0", "m0", "c1", "c2", "l", "a", "R")
#: Accuracy target per parameter (issue 13).
TARGET = {"c1": 0.01, "c2": 0.01}
DEFAULT_TARGET = 0.02
CAMERA = CameraSetup(z1=0.25, z2=0.75, h=2.0, k=1.0)
SETTINGS = {
    "spread": 0.2,
    "camera_noise": 1e-4,
    "encoder_noise": 1e-3,
    "design_robots": 10,
    "controller": "lqr",
    "rate": 200.0,
    "duration": 60.0,
    "excitation": "optimal",
    "version": 2,
}


def robots(trial: int) -> tuple[RobotParams, RobotParams]:
    """(truth, prior) of a trial."""
    nominal = RobotParams()
    truth = sample_robots(nominal, uniform_tolerances(SETTINGS["spread"], DRAWN), 1, seed=trial)[0]
    prior = RobotParams(**{**truth.to_dict(), **{n: getattr(nominal, n) for n in UNKNOWN}})
    return truth, prior


def run_trial(trial: int) -> dict:
    truth, prior = robots(trial)
    measurement = CameraMeasurement(
        truth,
        CAMERA,
        noise_std=SETTINGS["camera_noise"],
        encoder_noise_std=SETTINGS["encoder_noise"],
        seed=trial,
    )
    sa, sb = measurement.angle_noise_std()
    t0 = time.perf_counter()
    schedule = design_experiment(
        prior,
        uniform_tolerances(SETTINGS["spread"], UNKNOWN),
        controller=SETTINGS["controller"],
        rate=SETTINGS["rate"],
        duration=SETTINGS["duration"],
        sensor_std=(sa, sb, SETTINGS["encoder_noise"]),
        kind=SETTINGS["excitation"],
        robots=SETTINGS["design_robots"],
        seed=trial,
    )
    t_design = time.perf_counter() - t0
    batch = simulate_loop(
        truth,
        np.zeros(6),
        schedule.make_controller(),
        measurement=measurement,
        duration=schedule.duration,
        sampling=schedule.sampling(),
        record_samples=True,
    )
    log = batch.samples.log()
    t0 = time.perf_counter()
    result = identify(log, prior, free=UNKNOWN)
    t_identify = time.perf_counter() - t0
    true = np.array([getattr(truth, n) for n in UNKNOWN])
    limits = {}
    for controller in ("saturation-aware", "lqr"):
        own = alpha_limit(truth, truth, controller=controller)
        limits[controller] = {
            "truth": own,
            "identified": alpha_limit(truth, result.params, controller=controller),
            "prior": alpha_limit(truth, prior, controller=controller),
        }
    from equilibrist.analysis.null_controllable import largest_along, null_controllable_value

    return {
        "trial": trial,
        "outcome": batch.outcome_names[0],
        "samples": len(log),
        "rms_v": schedule.rms,
        "peak_alpha": float(np.max(np.abs(batch.samples.state[0][:, 0]))),
        "peak_beta": float(np.max(np.abs(batch.samples.state[0][:, 1]))),
        "peak_u": float(np.max(np.abs(batch.samples.u[0]))),
        "peak_nc": float(
            np.max(
                np.abs(null_controllable_value(truth, batch.samples.state[0][:, [0, 1, 3, 4, 5]]))
            )
        ),
        "expected_worst": [schedule.check["worst_expected_relative_std_error"][n] for n in UNKNOWN],
        "relative_error": ((result.values - true) / true).tolist(),
        "z": ((result.values - true) / result.std_errors).tolist(),
        "relative_std_error": (result.std_errors / np.abs(true)).tolist(),
        "equation_error_relative_error": ((result.equation_error.values - true) / true).tolist(),
        "s2": result.s2,
        "seconds_design": t_design,
        "seconds_identify": t_identify,
        "alpha_limit": limits,
        "null_controllable_alpha": largest_along(truth, [1.0, 0, 0, 0, 0]),
    }


def observer_growth(row: dict) -> tuple[float, float]:
    """Growth rate on the truth of lqr on the registry's Kalman observer (no unmodelled
    accelerations), designed on the prior and on the identified robot."""
    from dataclasses import replace

    from equilibrist.ident.experiment import observer_loop_growth
    from equilibrist.registry import design_gains
    from equilibrist.sim.controllers import ObserverFeedback

    truth, prior = robots(row["trial"])
    values = {
        n: getattr(truth, n) * (1.0 + e)
        for n, e in zip(UNKNOWN, row["relative_error"], strict=True)
    }
    identified = replace(truth, **values)
    sa, sb = CameraMeasurement(truth, CAMERA, noise_std=SETTINGS["camera_noise"]).angle_noise_std()
    out = []
    for p in (prior, identified):
        c = ObserverFeedback(
            p,
            design_gains("lqr", p, rate=SETTINGS["rate"]),
            rate=SETTINGS["rate"],
            measurement_std=[sa, sb, SETTINGS["encoder_noise"]],
        )
        out.append(observer_loop_growth(truth, c))
    return out[0], out[1]


def coverage_interval(k: int, n: int) -> tuple[float, float]:
    """Exact (Clopper-Pearson) 95 % interval of a proportion k / n."""
    lo = beta_dist.ppf(0.025, k, n - k + 1) if k > 0 else 0.0
    hi = beta_dist.ppf(0.975, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def peer_speed() -> None:
    """One residual evaluation: compiled core against solve_ivp, side by side."""
    from scipy.integrate import solve_ivp

    from equilibrist.ident.shooting import simulate_segments
    from equilibrist.model.dynamics import rhs
    from equilibrist.sim.core import params_matrix

    p = RobotParams()
    rng = np.random.default_rng(0)
    K, L, rate, dt = 30, 401, 200.0, 1e-3
    U = 0.5 * rng.standard_normal((K, L - 1))
    X0 = np.zeros((K, 6))
    X0[:, 0] = 1e-3
    P = params_matrix(p, K)
    simulate_segments(P, X0, U, dt=dt, every=5)  # compile
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        Y = simulate_segments(P, X0, U, dt=dt, every=5)
        best = min(best, time.perf_counter() - t0)
    # scipy on 3 segments, scaled to K
    n_ref = 3
    t0 = time.perf_counter()
    Y_ref = np.empty((n_ref, L, 3))
    for k in range(n_ref):
        x = X0[k].copy()
        Y_ref[k, 0] = x[[0, 1, 5]]
        for j in range(L - 1):
            u = U[k, j]
            sol = solve_ivp(
                lambda t, s, u=u: rhs(p, s, u), (0.0, 1.0 / rate), x, rtol=1e-8, atol=1e-10
            )
            x = sol.y[:, -1]
            Y_ref[k, j + 1] = x[[0, 1, 5]]
    scipy_s = (time.perf_counter() - t0) * K / n_ref
    diff = float(np.max(np.abs(Y_ref - Y[:n_ref])))
    print(
        f"\none residual evaluation ({K} segments x {L} samples at {rate:g} Hz): compiled core "
        f"{best * 1e3:.1f} ms, scipy solve_ivp (RK45, rtol 1e-8, restarted per sample) "
        f"{scipy_s:.1f} s -> {scipy_s / best:.0f}x; largest output difference {diff:.1e}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--first", type=int, default=0, help="seed of the first trial")
    ap.add_argument("--cache", default=".bench-identify-cache", help="folder of finished trials")
    ap.add_argument("--no-peer", action="store_true", help="skip the solve_ivp comparison")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    cache = RowCache(args.cache)
    fp = fingerprint(SETTINGS)
    trials = list(range(args.first, args.first + args.trials))
    rows = {t: cache.load(f"trial-{t}", fp) for t in trials}
    todo = [t for t in trials if rows[t] is None]
    with ProgressBar(
        True, "trials", total=len(trials), done=len(trials) - len(todo), unit="trial"
    ) as bar:
        for t in todo:
            rows[t] = run_trial(t)
            cache.store(f"trial-{t}", fp, rows[t])
            bar.advance(1)
    R = [rows[t] for t in trials]
    n = len(R)
    err = np.array([r["relative_error"] for r in R])
    z = np.array([r["z"] for r in R])
    rse = np.array([r["relative_std_error"] for r in R])
    ee = np.array([r["equation_error_relative_error"] for r in R])
    print(
        f"\n{n} trials; outcomes: {sorted({r['outcome'] for r in R})}; excitation RMS "
        f"{min(r['rms_v'] for r in R):.2f}-{max(r['rms_v'] for r in R):.2f} V"
    )
    print(
        "on the true robots: peak null-controllable value "
        f"{max(r['peak_nc'] for r in R):.3f} (limit 0.5), peak |u| "
        f"{max(r['peak_u'] for r in R):.2f} V (limit 9 V), peak |alpha| "
        f"{max(r['peak_alpha'] for r in R):.4f} rad (limit 0.05), peak |beta| "
        f"{max(r['peak_beta'] for r in R):.3f} rad"
    )
    print(
        f"{'param':>6} {'max|err|':>9} {'within':>7} {'target':>7} {'cover95':>8} "
        f"{'(exact 95% CI)':>16} {'rms z':>6} {'med s.e.':>9} {'max s.e.':>9} "
        f"{'design max':>10} {'EE max|err|':>11}"
    )
    worst_design = np.array([r["expected_worst"] for r in R])
    for j, name in enumerate(UNKNOWN):
        target = TARGET.get(name, DEFAULT_TARGET)
        within = int(np.sum(np.abs(err[:, j]) <= target))
        k = int(np.sum(np.abs(z[:, j]) <= 1.959964))
        lo, hi = coverage_interval(k, n)
        print(
            f"{name:>6} {np.max(np.abs(err[:, j])):9.3%} {within:4d}/{n:<3d} {target:6.0%} "
            f"{k:4d}/{n:<3d} [{lo:.3f}, {hi:.3f}] {np.sqrt(np.mean(z[:, j] ** 2)):6.2f} "
            f"{np.median(rse[:, j]):8.3%} {np.max(rse[:, j]):8.3%} "
            f"{np.max(worst_design[:, j]):9.3%} {np.max(np.abs(ee[:, j])):10.2%}"
        )
    all_in = int(np.sum(np.all(np.abs(z) <= 1.959964, axis=1)))
    print(f"all six intervals cover the truth in {all_in}/{n} trials")
    for controller in ("saturation-aware", "lqr"):
        own = np.array([r["alpha_limit"][controller]["truth"] for r in R])
        ident = np.array([r["alpha_limit"][controller]["identified"] for r in R])
        prior = np.array([r["alpha_limit"][controller]["prior"] for r in R])
        nc = np.array([r["null_controllable_alpha"] for r in R])
        print(
            f"{controller}: designed on the identified robot / on the truth: min "
            f"{np.min(ident / own):.4f}, median {np.median(ident / own):.4f} "
            f"(>= 0.98 in {int(np.sum(ident / own >= 0.98))}/{n}); on the prior / truth: min "
            f"{np.min(prior / own):.4f} (>= 0.98 in {int(np.sum(prior / own >= 0.98))}/{n}); "
            f"truth's own / null-controllable limit: median {np.median(own / nc):.4f}"
        )
    plain = [observer_growth(r) for r in R]
    g_prior = np.array([g[0] for g in plain])
    g_ident = np.array([g[1] for g in plain])
    print(
        "lqr on the registry's Kalman observer (camera and encoder), on the true robot: "
        f"stable (linear sampled loop) designed on the prior in {int(np.sum(g_prior < 0))}/{n}, "
        f"on the identified robot in {int(np.sum(g_ident < 0))}/{n} (worst growth "
        f"{g_prior.max():+.3f} and {g_ident.max():+.3f} 1/s)"
    )
    t_id = np.array([r["seconds_identify"] for r in R])
    t_de = np.array([r["seconds_design"] for r in R])
    print(
        f"identify per 60 s, 200 Hz log: median {np.median(t_id):.1f} s, max {np.max(t_id):.1f} s "
        f"(experiment design: median {np.median(t_de):.1f} s)"
    )
    if not args.no_peer:
        peer_speed()


if __name__ == "__main__":
    main()
