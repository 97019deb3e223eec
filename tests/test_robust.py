"""Robust analysis: per-row chunked runs, exact intervals, sensitivity, margins, the
Monte Carlo over robots, and the paper-slow fragility."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import MeasurementErrors
from equilibrist.design.lqr import lqr_gains
from equilibrist.design.paper import paper_slow_gains
from equilibrist.errors import ParameterError
from equilibrist.model.linear import voltage_state_space
from equilibrist.params import PARAM_FIELDS
from equilibrist.robust.analysis import MonteCarlo, clopper_pearson, robust_analysis
from equilibrist.robust.margins import input_margins
from equilibrist.robust.sensitivity import first_order_indices
from equilibrist.runner import RowInputs, RunConfig, evaluate
from equilibrist.sim import Sampling, simulate
from equilibrist.tolerance import sample_robots, uniform_tolerances

P = RobotParams()
TWELVE = ("M", "m", "J", "J_m", "J_u", "J0", "m0", "c1", "c2", "l", "a", "R")


def _abscissa(params, k):
    A, B = voltage_state_space(params)
    return float(np.linalg.eigvals(A + B @ np.asarray(k)[None, :]).real.max())


# ----------------------------------------------------------- the paper-slow fragility
def test_paper_slow_fragility_numbers():
    """c2 - c1 k5 = -5.2e-4 N m s: +0.1 % on c2 or -0.1 % on c1 alone destabilizes."""
    k = paper_slow_gains(P)
    assert P.c2 - P.c1 * k[4] == pytest.approx(-5.244e-4, rel=1e-3)
    assert _abscissa(P, k) == pytest.approx(-1.0, abs=1e-5)  # nominal poles -1 ... -1.04
    up_c2 = _abscissa(replace(P, c2=P.c2 * 1.001), k)
    down_c1 = _abscissa(replace(P, c1=P.c1 * 0.999), k)
    assert up_c2 == pytest.approx(0.0786, abs=5e-4) and down_c1 == pytest.approx(0.0798, abs=5e-4)
    # half the change keeps it stable: the loop crosses between +0.05 % and +0.1 %
    assert _abscissa(replace(P, c2=P.c2 * 1.0005), k) < 0


def test_paper_slow_gain_margin_is_where_a5_vanishes():
    """Scaling the input by g turns c2 - c1 k5 into c2 - g c1 k5: a real root crosses 0
    at g = c2 / (c1 k5) = 0.99931 - python-control's lower gain margin, to 1e-6."""
    pytest.importorskip("control")
    k = paper_slow_gains(P)
    m = input_margins(P, k)
    assert m.gain_low == pytest.approx(P.c2 / (P.c1 * k[4]), abs=1e-6)
    assert m.gain_low == pytest.approx(0.99931, abs=1e-5) and m.gain_high < 1.0025


# ----------------------------------------------------------- per-row chunked runner
def _rows(n, seed=3):
    robots = sample_robots(P, uniform_tolerances(0.1, TWELVE), n, seed=seed)
    Pm = np.array([[getattr(r, f) for f in PARAM_FIELDS] for r in robots])
    rng = np.random.default_rng(seed)
    bias = rng.uniform(-1e-3, 1e-3, (n, 5))
    prop = rng.uniform(-0.02, 0.02, (n, 5))
    return robots, RowInputs(params=Pm, bias=bias, proportional=prop)


CFG = RunConfig(params=P, gains=tuple(lqr_gains(P)), duration=3.0, sampling=Sampling(rate=500.0))


def test_row_inputs_equal_direct_simulation_and_resume(tmp_path):
    robots, rows = _rows(30)
    X = np.zeros((30, 6))
    X[:, 0] = np.linspace(-0.03, 0.03, 30)
    errs = [MeasurementErrors(*b, *p) for b, p in zip(rows.bias, rows.proportional, strict=True)]
    direct = simulate(robots, X, **{**CFG.simulate_kwargs(), "errors": errs}).outcome
    labels = evaluate(CFG, X, rows=rows, chunk_size=7, out_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(labels, direct)
    assert len(set(labels.tolist())) >= 2
    seen: list[int] = []
    again = evaluate(
        CFG, X, rows=rows, chunk_size=7, out_dir=tmp_path, on_chunk=seen.append, progress=False
    )
    assert seen == [] and np.array_equal(again, labels)
    # other rows are another run (another fingerprint folder), not the kept chunks
    _, other = _rows(30, seed=4)
    evaluate(CFG, X, rows=other, chunk_size=7, out_dir=tmp_path, progress=False)
    assert len([p for p in tmp_path.iterdir() if p.is_dir()]) == 2


def test_row_inputs_dask_equals_single_process():
    pytest.importorskip("distributed")
    _, rows = _rows(16)
    X = np.zeros((16, 6))
    X[:, 0] = np.linspace(-0.02, 0.02, 16)
    single = evaluate(CFG, X, rows=rows, chunk_size=5, progress=False)
    dist = evaluate(CFG, X, rows=rows, chunk_size=5, workers=2, progress=False)
    np.testing.assert_array_equal(dist, single)


def test_row_inputs_are_checked():
    with pytest.raises(ParameterError, match="shape"):
        RowInputs(params=np.zeros((3, 14)))
    with pytest.raises(ParameterError, match="together"):
        RowInputs(bias=np.zeros((3, 5)))
    _, rows = _rows(4)
    with pytest.raises(ParameterError, match="one row per initial state"):
        evaluate(CFG, np.zeros((5, 6)), rows=rows, progress=False)


# ----------------------------------------------------------- statistics
def test_clopper_pearson_matches_the_beta_quantiles():
    from scipy.stats import beta

    lo, hi = clopper_pearson(1950, 2000)
    assert lo == pytest.approx(beta.ppf(0.025, 1950, 51), rel=1e-9)
    assert hi == pytest.approx(beta.ppf(0.975, 1951, 50), rel=1e-9)
    assert clopper_pearson(0, 0) == (0.0, 1.0)


def test_sensitivity_recovers_a_known_first_order_index():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, (40000, 3))
    y = (X[:, 0] > 0.6).astype(float)  # only x0 matters: S_0 = 1 - E[Var(Y|X0)]/Var(Y) = 1
    s = first_order_indices(X, y, ["a", "b", "c"], bins=20)
    # binning blurs the one bin that straddles 0.6: S_0 is 1 minus that bin's share
    assert s.indices[0] > 0.9 and max(s.indices[1:]) < 0.005
    assert s.ranking()[0][0] == "a"
    # the bin rates are the conditional failure rates: 0 below 0.6, 1 above
    assert s.bin_rates[0, 0] == 0.0 and s.bin_rates[0, -1] == 1.0
    # additive model: y = x0 + 2 x1 -> S = (1/3, 4/3) / (5/3) = 0.2, 0.8
    s2 = first_order_indices(X, X[:, 0] + 2 * X[:, 1], ["a", "b", "c"], bins=40)
    np.testing.assert_allclose(s2.indices[:2], [0.2, 0.8], atol=0.01)


# ----------------------------------------------------------- margins
def test_margins_agree_with_eigenvalues_and_a_pure_delay():
    pytest.importorskip("control")
    k = lqr_gains(P)
    m = input_margins(P, k)
    assert m.stable and 0 < m.gain_low < 1
    A, B = voltage_state_space(P)
    # the gain margin is where a closed-loop eigenvalue crosses the imaginary axis
    for g, sign in ((m.gain_low * 0.99, 1), (m.gain_low * 1.01, -1)):
        assert sign * np.linalg.eigvals(A + g * B @ k[None, :]).real.max() > 0
    if math.isfinite(m.gain_high):
        assert np.linalg.eigvals(A + 1.01 * m.gain_high * B @ k[None, :]).real.max() > 0
    # the delay margin: 1 + L(jw) e^{-jw tau} = 0 at w = crossover, tau = delay margin
    w = m.crossover
    L = -k @ np.linalg.solve(1j * w * np.eye(5) - A, B[:, 0])
    assert abs(L) == pytest.approx(1.0, rel=1e-6)
    assert abs(1 + L * np.exp(-1j * w * m.delay_margin)) < 1e-6
    assert input_margins(replace(P, c2=P.c2 * 1.001), paper_slow_gains(P)).stable is False


# ----------------------------------------------------------- the experiment
def test_robust_analysis_small_run_is_consistent():
    tol = uniform_tolerances(0.2, TWELVE)
    mc = MonteCarlo(n=120, seed=5, duration=20.0)
    res = robust_analysis(
        P,
        tol,
        controllers=["paper-slow", "lqr"],
        monte_carlo=mc,
        sweep=(0.05, 0.2),
        sweep_n=60,
        n_margins=20,
    )
    slow, lqr = res.row("paper-slow"), res.row("lqr")
    # the same robots and starts for every controller: recoverable share is shared
    assert slow["recoverable_share"] == lqr["recoverable_share"] > 0.9
    # paper-slow fails on nearly every robot (its linear loop is unstable off nominal)
    assert slow["success"] < 0.05 and slow["margins"]["spread"]["stable_fraction"] < 0.05
    assert lqr["success"] > 0.4
    assert sum(lqr["counts"].values()) == 120
    lo, hi = lqr["ci"]
    assert lo < lqr["success"] < hi
    assert [pt["p"] for pt in lqr["sweep"]] == [0.05, 0.2]
    assert sum(b["n"] for b in lqr["by_slab_position"]) == lqr["n_recoverable"]
    assert lqr["sweep"][0]["success_recoverable"] >= lqr["sweep"][1]["success_recoverable"]
    assert res.samples["deviations"].shape == (120, 12)
    assert np.all(np.abs(res.samples["deviations"]) <= 0.2 + 1e-12)
    # the success counted here is the engine's, run for run
    robots = sample_robots(P, tol, 120, seed=5)
    b = simulate(
        robots,
        np.tile(mc.initial, (120, 1)),
        gains=lqr_gains(P),
        duration=20.0,
        sampling=Sampling(rate=1000.0),
    )
    assert lqr["converged"] == int(np.sum(b.outcome == 1))
    header, rows = res.csv_rows()
    assert header[-2:] == ["paper-slow", "lqr"] and len(rows) == 120
    assert "| lqr |" in res.to_markdown()


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"controllers": ["mpc"]}, "runs in the Python loop"),
        ({"controllers": ["nope"]}, "`controllers` must be one of"),
        ({"sweep": (0.0,)}, "`sweep` values must be in (0, 1)"),
        ({"level": 1.5}, "`level` must be in (0, 1]"),
        ({"n_margins": -1}, "`n_margins` must be >= 0"),
    ],
)
def test_robust_analysis_refuses_bad_input(kwargs, fragment):
    with pytest.raises(ParameterError) as err:
        robust_analysis(P, uniform_tolerances(0.1, TWELVE), monte_carlo=MonteCarlo(n=5), **kwargs)
    assert fragment in str(err.value)


def test_monte_carlo_options_are_checked():
    with pytest.raises(ParameterError, match="`n` must be"):
        MonteCarlo(n=0)
    with pytest.raises(ParameterError, match="`initial`"):
        MonteCarlo(initial=(2.0, 0, 0, 0, 0, 0))
    with pytest.raises(ParameterError, match="`error_spread`"):
        MonteCarlo(error_spread=MeasurementErrors(d_alpha=-1e-3))
    with pytest.raises(ParameterError, match="tolerances"):
        robust_analysis(P, uniform_tolerances(0.1, ()), monte_carlo=MonteCarlo(n=5))


# ----------------------------------------------------------- the design's constraints
def test_sampled_radius_agrees_with_the_continuous_loop_and_with_simulation():
    from equilibrist.design.lqr import discretize
    from equilibrist.robust.design import sampled_radius

    A, B = voltage_state_space(P)
    k = lqr_gains(P)
    # no delay, 1 kHz: radius = exp(T * max Re eig) to O(T^2)
    r = sampled_radius(k, [discretize(A, B, 1e-3)], 0)[0, 0]
    assert 1e3 * np.log(r) == pytest.approx(_abscissa(P, k), rel=1e-3)
    # 100 Hz with one frame of delay: stable for LQR, unstable for 3.6 x its k1
    high = np.array([-4848.21, 328.528, -1650.54, 145.997, -2.53771])
    r_lqr, r_high = sampled_radius(np.vstack([k, high]), [discretize(A, B, 1e-2)], 1)[:, 0]
    assert r_lqr < 1 < r_high
    x0 = np.array([0.01, 0, 0, 0, 0, 0])
    run = {"duration": 40.0, "sampling": Sampling(rate=100.0, delay=1)}
    assert simulate(P, x0, gains=k, **run).outcome_names == ["converged"]
    assert simulate(P, x0, gains=high, **run).outcome_names != ["converged"]


@pytest.mark.parametrize("sampled", [False, True])
def test_shipped_robust_gains_keep_the_design_constraints(sampled):
    from equilibrist.design.lqr import discretize
    from equilibrist.design.robust import default_tolerances, robust_gains
    from equilibrist.robust.design import (
        SAMPLED_OPTIONS,
        DesignOptions,
        sampled_radius,
        spectral_abscissa,
    )

    opts = SAMPLED_OPTIONS if sampled else DesignOptions()
    tol = default_tolerances()
    robots = sample_robots(P, tol.widened(opts.tolerance_scale), opts.n_train, seed=opts.seed)
    plants = [voltage_state_space(r) for r in robots]
    A = np.array([a for a, _ in plants])
    B = np.array([b[:, 0] for _, b in plants])
    k = robust_gains(P, rate=100.0 if sampled else 1000.0)
    assert spectral_abscissa(k, A, B).max() <= -opts.decay
    if sampled:
        T = 1.0 / opts.sampled_rate
        near = sample_robots(P, tol.widened(opts.sampled_scale), opts.n_train, seed=opts.seed)
        ds = [discretize(*voltage_state_space(r), T) for r in near]
        assert sampled_radius(k, ds, opts.sampled_delay).max() <= np.exp(-opts.decay * T)
    else:  # the fast gains cannot hold the 100 Hz loop with one frame of delay
        from equilibrist.design.lqr import discretize as d

        assert sampled_radius(k, [d(*voltage_state_space(P), 0.01)], 1)[0, 0] > 1
    x0 = np.array([opts.nominal_alpha0, 0, 0, 0, 0, 0])
    sampling = Sampling(rate=opts.rate, delay=opts.delay)
    b = simulate(P, x0, gains=k, duration=40.0, sampling=sampling)
    assert b.outcome_names == ["converged"]  # 0.030 rad: 92 % of the 0.03244 rad limit


def test_slab_position_with_a_dead_time():
    from equilibrist.analysis.null_controllable import largest_along, unstable_voltage_mode
    from equilibrist.robust.analysis import recoverable, slab_position

    limit = largest_along(P, (1, 0, 0, 0, 0))
    assert limit == pytest.approx(0.03244, abs=1e-5)
    x = np.zeros((1, 6))
    x[0, 0] = limit
    assert slab_position([P], x)[0] == pytest.approx(1.0, rel=1e-12)
    # one frame at 100 Hz with the motor off: the mode grows by e^{lam T} = 1.034 first,
    # so the limit from rest is 0.03137 rad (docs/controllers.md)
    lam, _ = unstable_voltage_mode(P)
    x[0, 0] = limit * np.exp(-lam * 0.01)
    assert x[0, 0] == pytest.approx(0.03137, abs=1e-5)
    assert slab_position([P], x, dead_time=0.01)[0] == pytest.approx(1.0, rel=1e-12)
    x[0, 0] *= 1.001
    assert not recoverable([P], x, dead_time=0.01)[0] and recoverable([P], x)[0]


# ----------------------------------------------------------- the registry's `robust`
def test_robust_through_the_python_control_adapter_and_the_gym_env():
    from equilibrist.registry import design_gains

    ct = pytest.importorskip("control")
    gym = pytest.importorskip("gymnasium")
    from equilibrist.interop.control import closed_loop
    from equilibrist.interop.gym import EquilibristEnv

    k = design_gains("robust", P, rate=1000.0)
    sys = closed_loop(P, k)
    lin = ct.linearize(sys, np.zeros(6), np.zeros(0))
    A, B = voltage_state_space(P)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(lin.A)[np.abs(np.linalg.eigvals(lin.A)) > 1e-9]),
        np.sort_complex(np.linalg.eigvals(A + B @ k[None, :])),
        rtol=1e-5,
    )
    env = EquilibristEnv(control_rate=250.0)
    k_env = design_gains("robust", P, rate=250.0)  # below 500 Hz: the sampled design
    obs, _ = env.reset(seed=3)
    for _ in range(env.max_episode_steps):
        obs, _, term, trunc, info = env.step(np.clip(np.atleast_1d(obs @ k_env), -12, 12))
        if term or trunc:
            break
    assert trunc and not term and abs(obs[0]) < 0.01, info
    assert gym is not None


def test_without_python_control_the_margins_are_left_out(monkeypatch):
    """The default install has no python-control: the analysis (and the demo) still run."""
    import sys

    monkeypatch.setitem(sys.modules, "control", None)  # import control -> ImportError
    res = robust_analysis(
        P,
        uniform_tolerances(0.1, TWELVE),
        controllers=["lqr"],
        monte_carlo=MonteCarlo(n=10, duration=5.0),
        sweep=(),
        n_margins=10,
    )
    m = res.row("lqr")["margins"]
    assert m["nominal"] is None and "pip install 'equilibrist[control]'" in m["note"]
    assert m["spread"]["stable_fraction"] == 1.0  # eigenvalues need no python-control
    assert "n/a (python-control)" in res.to_markdown()
