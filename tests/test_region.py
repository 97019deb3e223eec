"""Regions of attraction: theory limits, slices, bisection, Monte-Carlo, the command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from scipy.integrate import solve_ivp

from equilibrist import ParameterError, RobotParams
from equilibrist.analysis.null_controllable import (
    largest_along,
    null_controllable_value,
    unstable_voltage_mode,
)
from equilibrist.analysis.stabilizability import region_value
from equilibrist.cli import main
from equilibrist.design.paper import paper_fast_gains, paper_slow_gains
from equilibrist.model import voltage_state_space
from equilibrist.region import (
    RunConfig,
    bracket_boundary,
    largest_recoverable,
    limit_along,
    recoverable_fraction,
    region_slice,
    slab_coefficients,
)
from equilibrist.region.tasks import SCALE_FLOOR, scan_grid
from equilibrist.region.theory import reduced, slab_lines
from equilibrist.sim import Outcome, Sampling, simulate

from .conftest import one_line_error, robots, run_cli

#: A coarse step and a slow control rate: the runs these tests start are short.
QUICK = ["--dt", "0.002", "--rate", "250", "--no-progress"]

P = RobotParams()
CFG = RunConfig(
    params=P, gains=tuple(paper_slow_gains()), duration=4.0, sampling=Sampling(dt=2e-3, rate=250.0)
)


# ------------------------------------------------------------------------- theory
def test_null_controllable_flywheel_speed_limit_is_no_load_speed():
    """From rest with the flywheel spinning, the limit is |c1| u0 / c2 (motor no-load speed)."""
    assert largest_along(P, [0, 0, 0, 0, 1]) == pytest.approx(abs(P.c1) * P.u0 / P.c2, rel=1e-9)


def test_null_controllable_section7_numbers():
    lam, _ = unstable_voltage_mode(P)
    assert lam == pytest.approx(3.37994, abs=1e-5)
    assert largest_along(P, [1, 0, 0, 0, 0]) == pytest.approx(0.032442, abs=1e-6)
    assert largest_along(P, [0, 1, 0, 0, 0]) == pytest.approx(0.42860, abs=1e-5)
    # far inside the paper's (5.18): the motor's back-EMF limits the flywheel
    assert limit_along(P, "paper", np.eye(6)[0]) == pytest.approx(0.204636, abs=1e-6)
    assert limit_along(P, "paper_exact", np.eye(6)[0]) == pytest.approx(0.215342, abs=1e-6)


def test_slabs_match_analysis_modules(rng):
    X = rng.normal(size=(200, 6)) * [0.1, 0.5, 1, 0.5, 1, 10]
    np.testing.assert_allclose(
        reduced(X) @ slab_coefficients(P, "null_controllable"),
        null_controllable_value(P, reduced(X)),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        np.abs(reduced(X) @ slab_coefficients(P, "paper_exact")),
        np.abs(region_value(P, reduced(X))) / P.u0,
        rtol=1e-10,
    )


def test_slab_lines_in_a_slice():
    base = np.array([0.0, 0.01, 0.0, 0.02, 0.0, 1.0])
    c2, lo, hi = slab_lines(P, "null_controllable", axes=(0, 1), base=base)
    c = slab_coefficients(P, "null_controllable")
    # a point on the upper line has slab value exactly +1
    x = 0.003
    y = (hi - c2[0] * x) / c2[1]
    s = base.copy()
    s[0], s[1] = x, y
    assert float(reduced(s) @ c) == pytest.approx(1.0, rel=1e-12)
    assert lo < hi


def _linear_run(x0, control, t_end):
    A, B = voltage_state_space(P)
    return solve_ivp(
        lambda t, x: A @ x + B[:, 0] * control(t, x), (0, t_end), x0, rtol=1e-10, atol=1e-12
    )


@pytest.mark.parametrize("direction", [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0.3, -1, 2, 0.5, 4]])
def test_null_controllable_boundary_by_simulation(direction, rng):
    """Outside the slab the unstable mode escapes under any |u| <= u0; inside, the
    relay u = -u0 sign(z) brings it to zero at the predicted time."""
    lam, w = unstable_voltage_mode(P)
    d = np.asarray(direction, dtype=float)
    s = largest_along(P, d)
    out = 1.03 * s * d
    levels = rng.uniform(-P.u0, P.u0, 64)
    for control in (
        lambda t, x: P.u0,
        lambda t, x: -P.u0,
        lambda t, x: -P.u0 * np.sign(w @ x),
        lambda t, x: levels[min(int(t / 0.05), 63)],
    ):
        sol = _linear_run(out, control, 2.0)
        z = w @ sol.y
        assert np.all(np.abs(z) >= abs(z[0]) * (1 - 1e-9))
        assert abs(z[-1]) > 5 * abs(z[0])
    x0 = 0.9 * s * d
    z0 = w @ x0

    def hit(t, x):
        return w @ x

    hit.terminal = True
    A, B = voltage_state_space(P)
    sol = solve_ivp(
        lambda t, x: A @ x - B[:, 0] * P.u0 * np.sign(z0),
        (0, 10),
        x0,
        rtol=1e-10,
        atol=1e-12,
        events=hit,
    )
    t_star = -np.log(1 - abs(z0) * lam / P.u0) / lam
    assert sol.t_events[0][0] == pytest.approx(t_star, rel=1e-6)


@settings(max_examples=50, deadline=None)
@given(robots())
def test_unstable_voltage_mode_is_a_normalised_left_eigenvector(p):
    try:
        lam, w = unstable_voltage_mode(p)
    except ValueError:
        return  # more than one unstable mode: the slab formula does not apply
    A, B = voltage_state_space(p)
    np.testing.assert_allclose(w @ A, lam * w, atol=1e-8 * np.abs(A).max() * np.abs(w).max())
    assert w @ B[:, 0] == pytest.approx(1.0)
    assert lam > 0


# ------------------------------------------------------------------------- tasks
def test_slice_layout_and_classes():
    res = region_slice(CFG, x=("alpha", -0.006, 0.006, 7), y=("beta", -0.1, 0.1, 5), progress=False)
    assert res.outcome.shape == (7, 5)
    # point (i, j) is the state (x_i, y_j)
    i, j = 1, 3
    x = np.zeros(6)
    x[0], x[1] = res.x_values[i], res.y_values[j]
    assert simulate(P, x, **CFG.simulate_kwargs()).outcome[0] == res.outcome[i, j]
    assert res.outcome[3, 2] == Outcome.CONVERGED  # the origin
    assert sum(res.counts().values()) == 35


def test_slice_rejects_bad_axes():
    with pytest.raises(ParameterError, match="unknown coordinate"):
        region_slice(CFG, x=("gamma", 0, 1, 3), y=("beta", 0, 1, 3), progress=False)
    with pytest.raises(ParameterError, match="must differ"):
        region_slice(CFG, x=("beta", 0, 1, 3), y=("beta", 0, 1, 3), progress=False)


def test_bisection_brackets_the_boundary():
    cfg = RunConfig(
        params=P, gains=tuple(paper_slow_gains()), duration=40.0, sampling=Sampling(rate=1000.0)
    )
    dirs = np.eye(6)[[0, 1]]
    res = largest_recoverable(
        cfg, dirs, s_max=[0.01, 0.2], n_scan=16, tolerance=1e-3, progress=False
    )
    for d in range(2):
        lo, hi = res.largest[d], res.first_failure[d]
        assert 0 < lo < hi and hi - lo <= 1e-3 * hi  # relative to the bracket
        np.testing.assert_array_equal(res.bracket[d], [lo, hi])
        ok = simulate(P, lo * dirs[d], **cfg.simulate_kwargs()).outcome[0]
        bad = simulate(P, hi * dirs[d], **cfg.simulate_kwargs()).outcome[0]
        assert ok == Outcome.CONVERGED and bad != Outcome.CONVERGED
        # the nonlinear controller stays inside the linear null-controllable limit
        assert lo < res.limits["null_controllable"][d]
    assert res.largest[0] == pytest.approx(0.0028, abs=2e-4)
    assert res.resolved.all() and 0 < res.iterations <= 60
    row = res.table(["alpha", "beta"])[0]
    assert row["direction"] == "alpha"
    assert row["bracket"] == [row["largest_recoverable"], row["first_failure"]]
    assert row["largest_recoverable"] == res.largest[0]


def test_montecarlo_deterministic_with_exact_ci():
    lows = np.array([-0.004, -0.05, 0, 0, 0, 0])
    highs = np.array([0.004, 0.05, 0, 0, 0, 0])
    a = recoverable_fraction(CFG, lows=lows, highs=highs, n=80, seed=11, progress=False)
    b = recoverable_fraction(CFG, lows=lows, highs=highs, n=80, seed=11, progress=False)
    c = recoverable_fraction(CFG, lows=lows, highs=highs, n=80, seed=12, progress=False)
    assert a.converged == b.converged and np.array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, c.samples)
    assert a.ci_low <= a.fraction <= a.ci_high
    assert sum(a.counts.values()) == 80
    from scipy.stats import beta as beta_dist

    # Clopper-Pearson bounds from the beta distribution
    k, n = a.converged, a.n
    if 0 < k < n:
        assert a.ci_low == pytest.approx(beta_dist.ppf(0.025, k, n - k + 1), rel=1e-6)
        assert a.ci_high == pytest.approx(beta_dist.ppf(0.975, k + 1, n - k), rel=1e-6)


# --------------------------------------------------------------------------- CLI
def test_cli_slice_writes_outputs(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(
        [
            "region", "slice", "--x", "alpha:-0.006:0.006:6", "--y", "beta:-0.1:0.1:4",
            "--duration", "4", "--dt", "0.002", "--rate", "250", "--out", str(out), "--no-progress",
        ]
    )  # fmt: skip
    assert code == 0
    for f in ("slice.png", "slice.csv", "slice.json"):
        assert (out / f).stat().st_size > 0
    meta = json.loads((out / "slice.json").read_text())
    assert sum(meta["counts"].values()) == 24
    assert set(meta["theory"]) == {"paper", "paper_exact", "null_controllable"}
    lines = (out / "slice.csv").read_text().splitlines()
    assert lines[0] == "alpha,beta,outcome" and len(lines) == 25


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["region", "slice", "--x", "alpha:1:0:5"], "NAME:LO:HI:N"),
        (["region", "slice", "--x", "gamma:0:1:5"], "NAME:LO:HI:N"),
        (["region", "slice", "--duration", "-1"], "`--duration`"),
        (["region", "montecarlo", "--n", "0"], "`--n`"),
        (["region", "bisect", "--direction", "alpha=x"], "must be a number"),
        (["region", "slice", "--controller", "nope"], "--controller"),
    ],
)
def test_cli_region_errors(tmp_path, capsys, argv, fragment):
    code = main([*argv, "--out", str(tmp_path / "o"), "--no-progress"])
    _, err = capsys.readouterr()
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and fragment in err


def test_cli_bisect_writes_json(tmp_path, capsys):
    out = tmp_path / "b"
    code = main(
        ["region", "bisect", "--direction", "alpha=1", "--s-max", "0.01", "--duration", "4",
         "--dt", "0.002", "--rate", "250", "--out", str(out), "--no-progress"]
    )  # fmt: skip
    text, _ = capsys.readouterr()
    assert code == 0 and "largest recoverable" in text
    rows = json.loads((out / "bisect.json").read_text())["rows"]
    assert rows[0]["direction"] == "alpha=1"
    assert rows[0]["limit_null_controllable"] == pytest.approx(0.032442, abs=1e-6)


# ------------------------------------------------------------ bisection: termination
def _step_labels(boundary: float, axis: int = 0):
    """A fake outcome map: converged below ``boundary`` along ``axis``, fallen above."""

    def labels_of(states):
        s = np.asarray(states)[:, axis]
        return np.where(np.abs(s) < boundary, int(Outcome.CONVERGED), int(Outcome.FALLEN))

    return labels_of


def test_bracket_is_relative_to_the_boundary_not_to_s_max():
    # a boundary 88 times below s_max (paper-fast beta: 0.00978 of 0.857) is resolved to
    # 1e-3 of itself, not to 1e-3 * s_max = 8.6e-4 (which gave 0.009208)
    lo, hi, code, steps = bracket_boundary(
        _step_labels(0.00978), np.eye(6)[:1], s_max=0.857, n_scan=64, tolerance=1e-3
    )
    assert lo[0] < 0.00978 <= hi[0] and hi[0] - lo[0] <= 1e-3 * hi[0]
    assert code[0] == Outcome.FALLEN and steps <= 12
    # the geometric scan alone brackets it to a few per cent before any bisection
    grid = scan_grid(64)
    assert grid[0] == pytest.approx(1e-3) and np.all(np.diff(grid) > 0) and grid[-1] == 1.0
    ratios = grid[1:65] / grid[:64]
    assert ratios.max() < 1.045


def test_tiny_tolerance_stops_at_adjacent_floats():
    lo, hi, _, steps = bracket_boundary(
        _step_labels(0.3), np.eye(6)[:1], s_max=1.0, n_scan=4, tolerance=1e-300
    )
    assert steps <= 60 and lo[0] < 0.3 <= hi[0]
    assert hi[0] - lo[0] <= 2 * np.spacing(0.3)  # nothing left between the two


def test_bisection_is_capped():
    lo, hi, _, steps = bracket_boundary(
        _step_labels(0.3), np.eye(6)[:1], s_max=1.0, n_scan=4, tolerance=1e-12, max_iterations=5
    )
    assert steps == 5 and hi[0] - lo[0] == pytest.approx(0.25 / 2**5)


def test_nothing_recoverable_stops_near_zero():
    lo, hi, _, steps = bracket_boundary(
        _step_labels(0.0), np.eye(6)[:1], s_max=1.0, n_scan=4, tolerance=1e-3
    )
    assert lo[0] == 0.0 and 0 < hi[0] <= 1e-9 and steps <= 60


@pytest.mark.parametrize("tolerance", [0.0, -1e-3, 1.0, 2.0, float("nan")])
def test_tolerance_outside_zero_one_is_refused(tolerance):
    with pytest.raises(ParameterError, match=r"`tolerance` must be in \(0, 1\)"):
        largest_recoverable(CFG, np.eye(6)[:1], s_max=0.01, tolerance=tolerance, progress=False)


def test_zero_direction_is_refused():
    with pytest.raises(ParameterError, match="direction 1 is all zeros"):
        largest_recoverable(CFG, [np.eye(6)[0], np.zeros(6)], s_max=0.01, progress=False)


def test_paper_fast_beta_limit_at_60s():
    # the reviewer's boundary 0.00977-0.0098 (the old rule reported 0.009208)
    cfg = RunConfig(params=P, gains=tuple(paper_fast_gains()), duration=60.0)
    res = largest_recoverable(
        cfg, np.eye(6)[[1]], s_max=2 * largest_along(P, [0, 1, 0, 0, 0]), progress=False
    )
    lo, hi = res.bracket[0]
    assert 0.00977 <= lo < hi <= 0.0098 and hi - lo <= 1e-3 * hi
    assert res.failure == ["floor"]


def test_state_count_is_bounded():
    with pytest.raises(ParameterError, match="at most 1e\\+08"):
        region_slice(CFG, x=("alpha", 0, 1e-3, 100_000), y=("beta", 0, 1, 100_000), progress=False)
    box = np.zeros(6), np.full(6, 1e-3)
    with pytest.raises(ParameterError, match="`n` asks for"):
        recoverable_fraction(CFG, lows=box[0], highs=box[1], n=10**11, seed=0, progress=False)
    with pytest.raises(ParameterError, match="`seed` must be an integer >= 0: -1"):
        recoverable_fraction(CFG, lows=box[0], highs=box[1], n=10, seed=-1, progress=False)


# ------------------------------------------------------------------- CLI mistakes
_FAST = ["--duration", "4", "--dt", "0.002", "--rate", "250", "--no-progress"]


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["region", "bisect", "--tolerance", "0"], "`--tolerance` must be in (0, 1)"),
        (["region", "bisect", "--tolerance", "1"], "`--tolerance` must be in (0, 1)"),
        (["region", "bisect", "--direction", "alpha=0"], "needs a non-zero coordinate"),
        (["region", "bisect", "--direction", "alpha=0,beta=0"], "needs a non-zero coordinate"),
        (["region", "montecarlo", "--seed", "-1"], "`--seed` must be >= 0: -1"),
        (["region", "montecarlo", "--n", "100000000000"], "`--n` must be between 1 and 1e+08"),
        (["region", "montecarlo", "--n", "1e11"], "--n"),
        (["region", "montecarlo", "--box", "alpha=-2:2"], "`alpha` must stay within (-pi/2"),
        (["region", "montecarlo", "--box", "beta=0:1,beta=0:2"], "`beta` is given twice"),
        (["region", "montecarlo", "--sensors", "bogus"], "`--sensors` must be one of ideal"),
        (["region", "montecarlo", "--sensors", "file"], "`--sensors` file needs a robot file"),
        (["region", "montecarlo", "--sensors", "camera"], "`--rate` must be 100 for --sensors"),
        (
            ["region", "slice", "--x", "alpha:-0.01:0.01:100000", "--y", "beta:0:1:100000"],
            "`--x` x `--y` is a grid of 100000 x 100000 = 1e+10 points; at most 1e+08",
        ),
        (["region", "slice", "--x", "alpha:-1.6:0:5"], "argument --x: `alpha` must stay within"),
        (["region", "slice", "--y", "alpha:0:2:5", "--x", "beta:0:1:5"], "argument --y:"),
        (["region", "slice", "--base", "alpha=0.001"], "`--base` sets alpha, which is the `--x`"),
        (["region", "slice", "--base", "beta=0"], "`--base` sets beta, which is the `--y`"),
        (["region", "slice", "--base", "phi_dot=1,phi_dot=2"], "`phi_dot` is given twice"),
        (["region", "slice", "--x", "beta:0:1:3"], "`--x` and `--y` must be different"),
        (["region", "table", "--controllers", ""], "argument --controllers: expected"),
        (["region", "table", "--controllers", ",,"], "argument --controllers: expected"),
        (["region", "table", "--controllers", "mpc"], "argument --controllers: expected"),
        (["region", "table", "--controller", "lqr"], "unrecognized arguments: --controller"),
    ],
)
def test_cli_mistakes_are_one_line(tmp_path, capsys, argv, fragment):
    line = one_line_error(*run_cli(capsys, *argv, "--out", str(tmp_path / "o"), *_FAST))
    assert fragment in line
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("*.json"))


def test_cli_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    from equilibrist import runner

    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT", 0.5)
    out = tmp_path / "new" / "out"
    argv = ["region", "montecarlo", "--n", "4", "--scheduler", "tcp://127.0.0.1:1"]
    line = one_line_error(*run_cli(capsys, *argv, "--out", str(out), *_FAST))
    assert "`--scheduler` 'tcp://127.0.0.1:1': no Dask scheduler answered within 0.5 s" in line
    # nothing was computed, so nothing is left: not even the folders the run created
    assert not (tmp_path / "new").exists()


def test_cli_help_texts(capsys):
    for sub, phrases in (
        ("slice", ("grid axis: coordinate NAME", "values of the coordinates", "lqr")),
        ("slice", ("saturation-aware", "|alpha| < pi/2")),
        ("montecarlo", ("sampling box", "number of samples, 1 to 1e+08", "integer >= 0")),
    ):
        with pytest.raises(SystemExit):
            main(["region", sub, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        for phrase in phrases:
            assert phrase in text


def test_cli_default_out_holds_several_runs_and_resumes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    small = ["region", "slice", "--y", "beta:-0.1:0.1:3", *_FAST]
    assert main([*small, "--x", "alpha:-0.006:0.006:4"]) == 0
    assert main([*small, "--x", "alpha:-0.004:0.004:5"]) == 0  # used to fail: other run
    runs = sorted((tmp_path / "region-out" / "chunks").iterdir())
    assert len(runs) == 2
    before = {p: p.stat().st_mtime_ns for r in runs for p in r.glob("chunk-*.npy")}
    assert main([*small, "--x", "alpha:-0.006:0.006:4"]) == 0  # the same run: resumed
    after = {p: p.stat().st_mtime_ns for r in runs for p in r.glob("chunk-*.npy")}
    assert before == after
    out = capsys.readouterr().out
    assert out.count("wrote region-out/slice.csv") == 3


def test_cli_bisect_prints_and_stores_the_bracket(tmp_path, capsys):
    out = tmp_path / "b"
    code = main(
        ["region", "bisect", "--direction", "alpha=1", "--s-max", "0.01", "--out", str(out),
         *_FAST]
    )  # fmt: skip
    text, _ = capsys.readouterr()
    assert code == 0
    (row,) = json.loads((out / "bisect.json").read_text())["rows"]
    lo, hi = row["bracket"]
    assert lo == row["largest_recoverable"] and hi == row["first_failure"]
    assert 0 < lo < hi and hi - lo <= 1e-3 * hi
    assert f"largest recoverable {lo:.4g} [{lo:.5g}, {hi:.5g}]" in text


def test_cli_table_prints_brackets(tmp_path, capsys):
    code = main(
        ["region", "table", "--controllers", "paper-fast", "--out", str(tmp_path), *_FAST]
    )  # fmt: skip
    text, _ = capsys.readouterr()
    assert code == 0
    rows = json.loads((tmp_path / "table.json").read_text())["rows"]
    lo, hi = rows[0]["brackets"]["paper-fast"]
    assert rows[0]["paper-fast"] == lo and hi - lo <= 1e-3 * hi
    assert f"| \\|alpha0\\| (rad) | {lo:.4g} [{lo:.5g}, {hi:.5g}] |" in text


# ----------------------------------------------- bisection, horizons, large runs
@pytest.mark.parametrize("s_max", [1.0, 1e3, 1e6])
def test_the_bracket_is_bisected_whatever_s_max(s_max):
    boundary = 1.9e-5

    def labels_of(states):
        return np.where(np.abs(states[:, 1]) < boundary, 1, 3).astype(np.int8)  # beta

    direction = np.zeros((1, 6))
    direction[0, 1] = 1.0
    lo, hi, code, steps = bracket_boundary(labels_of, direction, s_max=s_max, tolerance=1e-3)
    assert lo[0] < boundary <= hi[0] and hi[0] - lo[0] <= 1e-3 * hi[0]
    assert code[0] == 3 and steps <= 60
    # a controller that recovers nothing ends at the absolute floor, not at 1e-9 s_max
    lo, hi, _, _ = bracket_boundary(
        lambda s: np.full(len(s), 3, np.int8), direction, s_max=s_max, tolerance=1e-3
    )
    assert lo[0] == 0.0 and hi[0] <= 2 * SCALE_FLOOR


def test_s_max_beyond_the_physical_range_is_refused(tmp_path, capsys):
    line = one_line_error(
        *run_cli(
            capsys, *["region", "bisect", "--s-max", "1e6", "--out", str(tmp_path / "o"), *QUICK]
        )
    )
    assert "`--s-max` = 1e+06 puts alpha at 1e+06 rad" in line and "1.5708" in line
    assert not (tmp_path / "o").exists()
    from equilibrist.region import RunConfig, largest_recoverable

    cfg = RunConfig(params=P, gains=(0.0,) * 5)
    with pytest.raises(ParameterError, match="`s_max` = 2 puts alpha at 2 rad"):
        largest_recoverable(cfg, np.eye(6)[:1], s_max=2.0, progress=False)


def test_default_horizon_follows_the_controller(tmp_path, capsys):
    from equilibrist.region.theory import default_horizon
    from equilibrist.registry import design_gains

    conv = {"tol": 1e-3, "tol_phi_dot": 1e-2, "hold_time": 0.5}
    h, settle = default_horizon(P, design_gains("paper-slow", P), **conv)
    assert h == 59.0 and settle == pytest.approx(19.26, abs=0.02)
    assert default_horizon(P, design_gains("paper-fast", P), **conv)[0] == 10.0
    code, out, err = run_cli(
        capsys,
        "region",
        "bisect",
        "--direction",
        "alpha=1",
        "--out",
        str(tmp_path),
        "--no-progress",
    )
    assert code == 0 and "horizon 59 s" in err
    # the reviewer's 5.1e-5 "(fails with: timeout)" was the 10 s horizon; 0.0028 is the limit
    assert "largest recoverable 0.002788" in out and "fails with: floor" in out


def test_timeouts_setting_the_limit_are_named(tmp_path, capsys):
    argv = ["region", "bisect", "--direction", "alpha=1", "--duration", "10", "--no-progress"]
    code, out, err = run_cli(capsys, *argv, "--out", str(tmp_path))
    assert code == 0 and "fails with: timeout" in out
    assert "every failure is a timeout" in err and "try --duration 20" in err


def test_a_large_slice_csv_is_streamed(tmp_path):
    from equilibrist.cli.region import _slice_csv
    from equilibrist.region.tasks import SliceResult

    res = SliceResult(
        axes=("alpha", "beta"),
        x_values=np.linspace(0, 1, 700),
        y_values=np.linspace(0, 1, 700),
        base=np.zeros(6),
        outcome=np.ones((700, 700), np.int8),
        config=None,
    )
    blocks = list(_slice_csv(res, {1: "converged"}))
    assert len(blocks) > 2 and max(len(b) for b in blocks) < 10 << 20
    text = b"".join(blocks).decode()
    assert text.count("\n") == 700 * 700 + 1 and text.startswith("alpha,beta,outcome")


def test_cli_montecarlo_ideal_suite_is_the_engine_run(tmp_path, capsys):
    """--sensors ideal (exact whole state): the engine, the same file byte for byte."""
    base = ["region", "montecarlo", "--controller", "robust", "--n", "40", "--duration", "10"]
    base += ["--box", "alpha=-0.01:0.01", "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--sensors", "ideal", "--out", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    a = (tmp_path / "a" / "montecarlo.json").read_bytes()
    assert a == (tmp_path / "b" / "montecarlo.json").read_bytes()


def test_cli_montecarlo_through_the_camera_suite_reports_held(tmp_path, capsys):
    """--sensors camera: the sampled loop at the camera's 100 Hz and one frame, its noise;
    the camera's misalignment leaves a constant flywheel speed (E4) outside even the loose
    ball, so none converge, yet the robust gains hold the robot (measured 40 of 40 over
    30 s from |alpha0| <= 0.01 rad)."""
    out = tmp_path / "mc"
    argv = ["region", "montecarlo", "--controller", "robust", "--sensors", "camera"]
    argv += ["--n", "20", "--duration", "30", "--box", "alpha=-0.01:0.01", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "through camera: held" in printed
    data = json.loads((out / "montecarlo.json").read_text())
    assert data["path"] == "loop" and data["sensors"]["name"] == "camera"
    assert data["config"]["sampling"]["rate"] == 100.0
    assert data["config"]["sampling"]["delay"] == 1
    held = data["held"]
    assert held["n"] == 20 and held["count"] >= 18
    assert held["ci"][0] < held["share"] <= held["ci"][1]
    assert data["counts"]["fallen"] == data["counts"]["floor"] == 0
