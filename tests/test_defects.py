"""Issue 22 items 1-16: never a confident wrong answer, never a lost run.

Each test reproduces one defect class found by the audits (the item number is in the
test's name) and asserts the mechanism that now prevents the class; the table at the
end runs a fresh set of malformed inputs and faults across the commands.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.errors import ParameterError

P = RobotParams()
SRC = Path(__file__).resolve().parents[1] / "src" / "equilibrist"


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code, out, err, *fragments):
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("equilibrist: error: ") and "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def _strict(path):
    """The JSON file at ``path`` parsed strictly (NaN and Infinity refused)."""

    def refuse(token):
        raise ValueError(f"{path}: non-standard JSON token {token}")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


# ----------------------------------------------------- item 1: NaN and tiny moves
def test_01_json_is_written_strictly_by_one_writer():
    from equilibrist.fileio import json_bytes

    data = {"x": float("nan"), "y": [np.float64("inf"), np.int64(2)], "z": np.arange(2.0)}
    assert json.loads(json_bytes(data)) == {"x": None, "y": [None, 2], "z": [0.0, 1.0]}
    # every JSON the package writes or prints goes through fileio.json_bytes; other
    # json.dumps calls are strict themselves (allow_nan=False) or canonical text for a
    # fingerprint (sort_keys, hashed, never written)
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).as_posix()
        if rel == "fileio.py":
            continue
        calls = [
            node
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "dumps"
            and getattr(node.func.value, "id", "") == "json"
        ]
        for c in calls:
            kw = {k.arg: getattr(k.value, "value", None) for k in c.keywords}
            assert kw.get("allow_nan") is False or kw.get("sort_keys") is True, (rel, c.lineno)


@pytest.mark.parametrize("to", ["1e-6", "-2e-5", "1e-300"])
def test_01_a_move_below_the_resolution_is_refused(tmp_path, capsys, to):
    out = tmp_path / "mv"
    line = _one_line(
        *_run(capsys, ["manoeuvre", "move", f"--to={to}", "--no-plot", "--out", str(out)]),
        "below the resolution of a move, 0.1 mm",
    )
    assert "farthest" not in line  # not the message for a move too far
    assert not out.exists()


def test_01_the_smallest_move_is_performed_and_held(tmp_path, capsys):
    from equilibrist.manoeuvre import move_resolution

    to = 1.5 * move_resolution(P)
    out = tmp_path / "mv"
    code, _text, err = _run(
        capsys, ["manoeuvre", "move", f"--to={to}", "--no-plot", "--out", str(out)]
    )
    assert code == 0, err
    data = _strict(out / "manoeuvre.json")
    held = data["closed_loop"]["held_position"]
    # the hold at x_o = to is kept to within the tracking of the feedback (10 %)
    assert held == pytest.approx(to, rel=0.1)
    _strict(out / "summary.json")


# --------------------------------------------- items 2-3: identify and its doubt
UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")


def _ident_log(truth, *, duration=6.0, seed=0):
    """An excited closed-loop run of ``truth`` under lqr designed on the prior, as a log
    with ideal angle sensors plus noise (as in test_ident_identify)."""
    from equilibrist.registry import design_gains
    from equilibrist.sim import Sampling, simulate_loop
    from equilibrist.sim.controllers import StateFeedback
    from equilibrist.sim.excitation import ExcitedController, multisine

    rate = 200.0
    n = round(duration * rate) + 1
    e = multisine(n, rate=rate, rms=2.5, band=(0.05, 1.0), period=duration)
    ctrl = StateFeedback(design_gains("lqr", P, rate=rate))
    b = simulate_loop(
        truth,
        np.array([0.002, 0, 0, 0, 0, 0]),
        ExcitedController(ctrl, e, rate=rate),
        duration=duration,
        sampling=Sampling(rate=rate),
        record_samples=True,
    )
    log = b.samples.log()
    rng = np.random.default_rng(seed)
    cols = dict(log.columns)
    for name, s in (("alpha", 1e-4), ("beta", 1e-4), ("phi_dot", 1e-3)):
        cols[name] = cols[name] + s * rng.standard_normal(len(cols[name]))
    return type(log)(cols, dict(log.meta), source="test")


@pytest.fixture(scope="module")
def ident_log():
    return _ident_log(P)


def _with(log, **cols):
    out = dict(log.columns)
    for k, v in cols.items():
        if v is None:
            out.pop(k)
        else:
            out[k] = v
    return type(log)(out, dict(log.meta), source="test")


def test_02_a_voltage_beyond_u0_is_refused(ident_log):
    from equilibrist.ident.identify import identify

    bad = _with(ident_log, u=ident_log["u"] * 1e6)
    with pytest.raises(ParameterError, match=r"`u` reaches .* beyond the robot's u0 = 12 V"):
        identify(bad, P, free=UNKNOWN)


def test_02_a_voltage_that_is_not_the_command_is_refused(ident_log):
    from equilibrist.ident.identify import identify

    bad = _with(ident_log, u=-ident_log["u"])
    with pytest.raises(ParameterError, match=r"not the command .* correlation -1"):
        identify(bad, P, free=UNKNOWN)


def test_02_03_estimates_outside_the_prior_are_flagged_and_widened(ident_log, tmp_path):
    from equilibrist.ident.identify import identify
    from equilibrist.tolerance import robot_toml, uniform_tolerances

    prior_tol = uniform_tolerances(0.2, UNKNOWN)
    flipped = _with(ident_log, u=-ident_log["u"], u_command=None)
    r = identify(flipped, P, free=UNKNOWN, prior_tolerances=prior_tol)
    c1 = r.values[r.free.index("c1")]
    assert c1 > 0  # the sign the flipped column implies
    assert any(
        w.startswith(f"c1 = {c1:.6g} is outside the prior's interval [-0.96, -0.64]")
        for w in r.warnings
    ), r.warnings
    # what robust-design reads carries the doubt: c1 no narrower than its move from
    # the prior (so the truth, -0.8, lies within 2 standard deviations)
    bound = r.tolerances()["c1"].bound
    assert bound >= abs(c1 - P.c1) > 100 * r.std_errors[r.free.index("c1")]
    assert "tolerances widened" in r.doubt_note() and "c1" in r.doubt_note()
    assert r.to_json()["widened_std"]["c1"] == pytest.approx(bound)
    # a clean fit carries its standard errors, unwidened
    clean = identify(ident_log, P, free=UNKNOWN, prior_tolerances=prior_tol)
    assert clean.doubt == {} and clean.doubt_note() == ""
    for e in clean.tolerances().entries:
        assert e.bound == pytest.approx(clean.std_errors[clean.free.index(e.name)])
    assert robot_toml(clean.params, clean.tolerances())


@pytest.mark.slow
def test_03_a_wrong_known_parameter_widens_identified_toml(tmp_path, capsys):
    from equilibrist.runlog import RunLog  # noqa: F401  (the log's type)
    from equilibrist.tolerance import load_robot, robot_toml, uniform_tolerances

    truth = dataclasses.replace(P, l=1.13 * P.l)  # the prior's l is 13 % short
    log = _ident_log(truth, duration=8.0)
    (tmp_path / "run.csv").write_bytes(log.csv_bytes())
    (tmp_path / "prior.toml").write_bytes(robot_toml(P, uniform_tolerances(0.2, UNKNOWN)))
    out = tmp_path / "fit"
    argv = ["identify", str(tmp_path / "run.csv"), "--params", str(tmp_path / "prior.toml")]
    code, text, err = _run(capsys, [*argv, "--no-plot", "--out", str(out)])
    assert code == 0, err
    assert "residuals are not white" in text
    head = (out / "identified.toml").read_text().splitlines()[0]
    assert head.startswith("# identify: tolerances widened")
    _params, tol = load_robot(out / "identified.toml")
    fit = _strict(out / "identification.json")
    assert fit["widened_std"] and fit["warnings"]
    for name in UNKNOWN:  # no narrower than the prior's own +-20 % (std 0.2 |x|)
        assert tol[name].bound >= 0.2 * abs(getattr(P, name)) - 1e-12
        assert tol[name].bound == pytest.approx(fit["widened_std"][name])


# ------------------------------------------- item 4: designs that fail themselves
def test_04_a_robust_design_failing_its_constraints_is_refused(tmp_path, capsys):
    from equilibrist.design.robust import default_tolerances
    from equilibrist.errors import DesignError
    from equilibrist.robust.design import DesignOptions, design_robust

    out = tmp_path / "rd"
    argv = ["robust-design", "--maxiter", "3", "--n-train", "40", "--no-store"]
    code, text, err = _run(capsys, [*argv, "--out", str(out)])
    assert code == 2 and "Traceback" not in err and "robust gains" not in text
    last = err.strip().splitlines()[-1]
    assert last.startswith("equilibrist: error: the robust design fails its own constraints")
    assert "the nominal robot from alpha0 = 0.03 rad does not converge" in last
    assert "training score 0.0000" in last and not out.exists()
    with pytest.raises(DesignError, match=r"fails its own constraints after 3 generation"):
        design_robust(
            P,
            default_tolerances(),
            options=dataclasses.replace(DesignOptions(), maxiter=3, n_train=40),
        )


# ----------------------------------------- item 6: a coarse step and its results
def test_06_a_step_far_off_is_refused_unless_forced_and_the_file_says_it(tmp_path, capsys):
    argv = ["simulate", "--controller", "paper-fast", "--alpha0=-0.0019", "--beta0=-0.0251"]
    argv += ["--dt", "0.1", "--no-plot", "--out", str(tmp_path / "o")]
    line = _one_line(*_run(capsys, argv), "40% off (more than 10%)", "--force-step")
    assert "`--dt` <= 0.045 s" in line and not (tmp_path / "o").exists()
    code, _, err = _run(capsys, [*argv, "--force-step"])
    assert code == 0
    summary = _strict(tmp_path / "o" / "summary.json")
    (warning,) = summary["warnings"]
    assert "40% off" in warning and "-19.35" in warning and warning in err
    # a step within 10 % (but over 1 %) runs and the results file still says it
    argv[argv.index("0.1")] = "0.05"
    code, _, err = _run(capsys, argv)
    assert code == 0 and "warning" in err
    (warning,) = _strict(tmp_path / "o" / "summary.json")["warnings"]
    assert "off" in warning
    # the API refuses too when asked, with the same number
    from equilibrist.design.paper import paper_fast_gains
    from equilibrist.sim.core import params_matrix
    from equilibrist.sim.stepcheck import REFUSE_ERROR_LIMIT, check_step

    with pytest.raises(ParameterError, match="40% off"):
        check_step(
            params_matrix(P, 1),
            np.asarray(paper_fast_gains()).reshape(1, 5),
            dt=0.1,
            law=True,
            refuse_above=REFUSE_ERROR_LIMIT,
        )


def test_06_region_results_carry_the_step_warning(tmp_path, capsys):
    argv = ["region", "slice", "--x", "alpha:-0.001:0.001:2", "--y", "beta:0:0.01:2"]
    argv += ["--controller", "paper-fast", "--rate", "0", "--dt", "0.05", "--duration", "2"]
    code, _, err = _run(capsys, [*argv, "--no-progress", "--out", str(tmp_path / "r")])
    assert code == 0, err
    (warning,) = _strict(tmp_path / "r" / "slice.json")["warnings"]
    assert "`--dt` = 0.05 s is too coarse" in warning


# ------------------------------------------------- item 7: stored designs checked
def test_07_a_stored_design_is_checked_before_use(tmp_path, capsys, monkeypatch):
    import tomli_w

    from equilibrist.design import robust as dr
    from equilibrist.errors import DesignError
    from equilibrist.registry import design_gains

    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    other = RobotParams(M=2.2)
    good = design_gains("lqr", other)
    design = {"gains": good.tolist(), "score": 0.9, "extra": {"nominal_ok": True}}
    path = dr.store_design(other, design)
    assert design_gains("robust", other).tolist() == good.tolist()
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps(other.to_dict()))
    # destabilizing gains edited into the file: the checksum no longer matches
    data = json.loads(path.read_text())
    data["gains"] = (-good).tolist()
    path.write_text(json.dumps(data))
    for argv in (
        ["simulate", "--controller", "robust", "--no-plot"],
        ["export-c", "--controller", "robust", "--rate", "1000"],
    ):
        out = tmp_path / argv[0]
        _one_line(
            *_run(capsys, [*argv, "--params", str(robot), "--out", str(out)]),
            "does not match its checksum",
        )
        assert not out.exists()
    # the same gains with the checksum recomputed: the nominal loop itself refuses them
    data["checksum"] = dr._checksum(data)
    path.write_text(json.dumps(data))
    with pytest.raises(DesignError, match=r"do not stabilize the nominal linear loop"):
        design_gains("robust", other)
    # a design that failed its own training is refused too, and never stored
    with pytest.raises(DesignError, match="training score is 0"):
        dr.store_design(other, {**design, "score": 0.0})
    bad = dict(design, gains=(-good).tolist())
    with pytest.raises(DesignError, match="do not stabilize"):
        dr.store_design(other, bad)


# --------------------------------------------------- item 8: chunks are checked
def test_08_a_damaged_chunk_is_recomputed_with_a_notice(tmp_path, capsys):
    argv = ["region", "slice", "--x", "alpha:-0.004:0.004:4", "--y", "beta:-0.1:0.1:4"]
    argv += ["--duration", "2", "--dt", "0.002", "--rate", "250"]
    argv += ["--no-progress", "--out", str(tmp_path)]
    assert main(argv) == 0
    capsys.readouterr()
    first = _strict(tmp_path / "slice.json")
    first_csv = (tmp_path / "slice.csv").read_text()
    (chunk,) = tmp_path.glob("chunks/*/chunk-000000.npy")
    manifest = _strict(chunk.parent / "manifest.json")
    import hashlib

    assert manifest["chunks"][chunk.name] == hashlib.sha256(chunk.read_bytes()).hexdigest()
    # flip outcome bytes (still valid outcome codes: the old check could not see it)
    raw = bytearray(chunk.read_bytes())
    raw[-4:] = bytes([1, 3, 1, 3])
    chunk.write_bytes(bytes(raw))
    from equilibrist.errors import EquilibristWarning

    with pytest.warns(EquilibristWarning, match="does not match its sha256 in the manifest"):
        assert main(argv) == 0
    assert (tmp_path / "slice.csv").read_text() == first_csv
    assert _strict(tmp_path / "slice.json")["counts"] == first["counts"]
    # and the recomputed chunk is the original again
    assert hashlib.sha256(chunk.read_bytes()).hexdigest() == manifest["chunks"][chunk.name]


# ------------------------------------------- item 5: margins of the loop that was run
@pytest.mark.parametrize(("rate", "delay"), [(1000.0, 0), (100.0, 0), (100.0, 1)])
def test_05_sampled_margins_are_those_of_the_discrete_loop(rate, delay):
    import control

    from equilibrist.registry import design_gains
    from equilibrist.robust.margins import closed_loop_growth, input_margins, loop_transfer

    k = design_gains("lqr", P, rate=rate)
    m = input_margins(P, k, rate=rate, delay=delay)
    cont = input_margins(P, k)
    assert m.stable
    # independent route 1: the closed-loop eigenvalues of the discrete loop.  The lower
    # gain margin is the DC one (zero-order hold keeps the DC gain: 0.4142 at every
    # rate); the upper one is finite only because of the sampling
    for g in (m.gain_low, m.gain_high):
        assert abs(closed_loop_growth(P, g * k, rate=rate, delay=delay)) < 1e-9
    assert closed_loop_growth(P, 0.99 * m.gain_low * k, rate=rate, delay=delay) > 0
    assert closed_loop_growth(P, 1.01 * m.gain_high * k, rate=rate, delay=delay) > 0
    assert m.gain_low == pytest.approx(cont.gain_low, rel=1e-9)
    assert math.isinf(cont.gain_high) and m.gain_high < 200
    # the delay margin in whole samples: one sample short of it is stable, one over not
    extra = m.delay_margin * rate
    assert closed_loop_growth(P, k, rate=rate, delay=delay + math.floor(extra)) < 0
    assert closed_loop_growth(P, k, rate=rate, delay=delay + math.ceil(extra)) > 0
    # independent route 2: python-control's margins of the same discrete system agree
    # at the crossover (its frd fallback adds spurious crossings near 2.4 rad/s at 100
    # Hz, where |L| is 2.6, so only the matching crossover is compared)
    _, pm, _, _, wgc, _ = control.stability_margins(
        loop_transfer(P, k, rate=rate, delay=delay), returnall=True
    )
    i = int(np.argmin(np.abs(np.atleast_1d(wgc) - m.crossover)))
    assert np.atleast_1d(wgc)[i] == pytest.approx(m.crossover, rel=1e-4)
    assert np.mod(np.atleast_1d(pm)[i], 360) == pytest.approx(m.phase_margin, abs=1e-3)
    if rate == 100.0 and delay == 1:  # the run's loop has less margin than the continuous
        assert m.delay_margin < 0.9 * cont.delay_margin
        assert m.phase_margin < cont.phase_margin - 10


def test_05_robust_reports_the_margins_of_the_sampled_loop(tmp_path, capsys):
    base = ["robust", "--controllers", "lqr", "--n", "4", "--sweep", "0", "--duration", "5"]
    got = {}
    for extra in ([], ["--rate", "100", "--delay", "1"]):
        out = tmp_path / ("r" + "".join(extra))
        code, _, err = _run(capsys, [*base, *extra, "--no-progress", "--out", str(out)])
        assert code == 0, err
        (row,) = _strict(out / "robust.json")["rows"]
        got[bool(extra)] = row["margins"]
    assert got[False]["loop"].startswith("sampled at 1000 Hz")
    assert got[True]["loop"] == "sampled at 100 Hz, zero-order hold, delay 1 sample(s)"
    slow, fast = got[True]["nominal"], got[False]["nominal"]
    assert slow["gain_high"] < 10 < fast["gain_high"]
    assert slow["delay_margin"] < fast["delay_margin"] - 0.01


# ------------------------------------- items 11-12: resources refused with estimates
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["robust", "--n", "1e8"], ("100,006,000 robots", "GiB of memory")),
        (["robust", "--n", "100", "--workers", "1000"], ("1000 worker processes", "at most")),
        (["region", "montecarlo", "--n", "100", "--workers", "500"], ("500 worker processes",)),
        (
            ["robust-design", "--n-train", "100000", "--maxiter", "100000", "--no-store"],
            ("would take about", "more than --max-hours = 24"),
        ),
        (["robust-design", "--maxiter", "400", "--max-hours", "0.01"], ("would take",)),
    ],
)
def test_11_runs_beyond_the_machine_are_refused_with_the_estimate(
    tmp_path, capsys, argv, fragments
):
    line = _one_line(*_run(capsys, [*argv, "--out", str(tmp_path / "o")]), *fragments)
    assert "--scheduler" not in line or argv[0] != "robust-design"
    assert list(tmp_path.iterdir()) == []


def test_11_the_api_refuses_what_memory_cannot_hold(monkeypatch):
    from equilibrist import budget
    from equilibrist.registry import design_gains
    from equilibrist.runner import RunConfig, evaluate
    from equilibrist.sim import simulate

    monkeypatch.setattr(budget, "available_memory", lambda: 8 << 20)  # 8 MiB free
    X = np.zeros((20000, 6))
    X[:, 0] = 0.001
    with pytest.raises(ParameterError, match=r"`x0` holds 20,000 initial states .* GiB"):
        simulate(P, X, gains=design_gains("lqr", P), duration=0.01)
    simulate(P, X[:100], gains=design_gains("lqr", P), duration=0.01)  # what fits runs
    cfg = RunConfig(params=P, gains=tuple(design_gains("lqr", P)), duration=0.01)
    with pytest.raises(ParameterError, match="`workers` = 1000 would start 1000"):
        evaluate(cfg, X[:10], workers=1000, progress=False)


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["manoeuvre", "move", "--to", "0.1", "--hold", "1e9"], "--hold"),
        (["manoeuvre", "tilt", "--hold", "1e7"], "--hold"),
        (["manoeuvre", "tilt", "--ramp", "5000"], "--ramp"),
        (["manoeuvre", "slide", "--slide", "1e12"], "--slide"),
        (["manoeuvre", "move", "--pulse", "1e5"], "--pulse"),
        (["manoeuvre", "transfer", "--settle", "1e9"], "--settle"),
        (["hil", "--wait", "1e9"], "--wait"),
    ],
)
def test_12_every_duration_like_option_is_bounded(tmp_path, capsys, argv, option):
    _one_line(
        *_run(capsys, [*argv, "--no-plot", "--out", str(tmp_path / "o")] if argv[0] != "hil"
              else [*argv, "--out", str(tmp_path / "o")]),
        f"`{option}` must be a duration in [0, 3600] s",
    )  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_12_the_manoeuvre_api_bounds_its_durations():
    from equilibrist.manoeuvre import move_reference, tilt_reference

    with pytest.raises(ParameterError, match="`hold` must be a duration in"):
        move_reference(P, to=0.005, hold=1e9)
    with pytest.raises(ParameterError, match="`ramp` must be a duration in"):
        tilt_reference(P, alpha=0.002, hold=0.5, ramp=1e6)


# ------------------------------------------ item 16: robust refusals leave nothing
@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--controllers", "self-tuning", "--rate", "100"], "needs a control rate of at least"),
        pytest.param(
            ["--scheduler", "tcp://127.0.0.1:9"],
            "no Dask scheduler answered",
            marks=pytest.mark.slow,  # the connection's 10 s timeout
        ),
        (["--scheduler", "bogus"], "`--scheduler` must be"),
    ],
)
def test_16_a_refused_robust_run_leaves_nothing_and_shows_no_progress(
    tmp_path, capsys, argv, fragment
):
    out = tmp_path / "deep" / "r"
    # progress on: the bar must not start before the refusal
    _one_line(*_run(capsys, ["robust", "--n", "4", *argv, "--out", str(out)]), fragment)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------ item 13: recorded-run metadata
def _log_csv(tmp_path, meta="", cols="t,u,alpha,beta,phi_dot", n=80, name="run.csv"):
    rest = ",".join(["0.001"] + ["0.0"] * (cols.count(",") - 2))
    rows = [f"{0.005 * i!r},{0.1 * (i % 3)},{rest}" for i in range(n)]
    path = tmp_path / name
    path.write_text(meta + cols + "\n" + "\n".join(rows) + "\n")
    return path


def _log_npz(tmp_path, name, **arrays):
    t = np.arange(80) * 0.005
    base = {"t": t, "u": 0.1 * (np.arange(80) % 3), "alpha": np.full(80, 1e-3)}
    base |= {"beta": np.zeros(80), "phi_dot": np.zeros(80)}
    path = tmp_path / name
    np.savez(path, **{**base, **arrays})
    return path


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda d: _log_csv(d, "# rate = abc\n"), "`rate` in the metadata must be a finite"),
        (lambda d: _log_csv(d, "# rate = nan\n"), "`rate` in the metadata must be a finite"),
        (lambda d: _log_csv(d, "# rate = -200\n"), "`rate` in the metadata must be"),
        (lambda d: _log_csv(d, "# dt = inf\n"), "`dt` in the metadata must be"),
        (
            lambda d: _log_csv(
                d, "# z1 = x\n# z2 = 0.7\n# h = 2\n# k = 1\n", "t,u,x1,z1,x2,z2,phi_dot"
            ),
            "`z1` in the metadata must be a finite number",
        ),
        (lambda d: _log_npz(d, "l.npz", meta_json=np.array("[1, 2]")), "`meta_json` must be"),
        (lambda d: _log_npz(d, "s.npz", meta_json=np.array('"x"')), "`meta_json` must be"),
        (
            lambda d: _log_npz(d, "r.npz", meta_json=np.array('{"rate": [200]}')),
            "`rate` in the metadata must be",
        ),
        (
            lambda d: _log_npz(d, "r2.npz", meta_json=np.array('{"rate": "200"}')),
            "`rate` in the metadata must be",
        ),
        (lambda d: _log_npz(d, "t0.npz", t=np.array(1.0)), "column 't' must be one value per"),
        (
            lambda d: _log_npz(d, "c.npz", u=np.ones(80) * (1 + 1j)),
            "column 'u' holds complex numbers",
        ),
        (lambda d: _log_npz(d, "b.npz", u=np.array(["a"] * 80)), "column 'u' holds <U1"),
    ],
)
def test_13_recorded_run_metadata_is_validated(tmp_path, capsys, make, fragment):
    from equilibrist.runlog import load_log

    path = make(tmp_path)
    with pytest.raises(ParameterError) as info:
        load_log(path)
    assert fragment in str(info.value), str(info.value)
    out = tmp_path / "fit"
    _one_line(*_run(capsys, ["identify", str(path), "--no-plot", "--out", str(out)]), fragment)
    assert not out.exists()


# ---------------------------------------------------- item 14: schedule files
@pytest.fixture(scope="module")
def schedule_json():
    from equilibrist.ident.experiment import design_experiment
    from equilibrist.tolerance import uniform_tolerances

    s = design_experiment(P, uniform_tolerances(0.2, UNKNOWN), duration=4.0, robots=1, seed=1)
    return json.loads(s.json_bytes())


def _edit(path, *keys):
    def change(d):
        *head, last = path.split(".")
        for k in head:
            d = d[k]
        if keys == ("<drop>",):
            d.pop(last)
        else:
            d[last] = keys[0]

    return change


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        (_edit("rate", "200"), "`rate` must be a number in"),
        (_edit("observer.process_std", "0.1"), "`observer.process_std` must be a number"),
        (_edit("excitation.ramp_s", "1"), "`excitation.ramp_s` must be a number"),
        (_edit("excitation.band_hz", ["0.1", 1]), "`excitation.band_hz` must be finite numbers"),
        (_edit("excitation.samples", "abc"), "`excitation.samples` must be a list of finite"),
        (_edit("duration", float("nan")), "`duration` must be a number in"),
        (_edit("duration", float("inf")), "`duration` must be a number in"),
        (_edit("observer.acceleration_std", [1e300, 0, 0]), "numbers in [0, 1000] (entry 0)"),
        (_edit("gains", [-1e308, 1, 1, 1, 1]), "`gains` must be finite numbers in"),
        (_edit("excitation.hold_samples", 2.5), "must be an integer in"),
        (_edit("observer", [1, 2]), "`observer` must be a JSON object"),
        (_edit("dt", True), "`dt` must be a number in"),
        (_edit("controller", 3), "`controller` must be a string"),
        (_edit("design", "<drop>"), "missing or malformed field `design`"),
    ],
)
def test_14_schedule_files_follow_a_schema(schedule_json, tmp_path, capsys, change, fragment):
    import copy

    data = copy.deepcopy(schedule_json)
    change(data)
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(data))  # NaN and Infinity as Python writes them
    out = tmp_path / "run"
    argv = ["simulate", "--schedule", str(path), "--no-plot", "--out", str(out)]
    _one_line(*_run(capsys, argv), fragment)
    assert not out.exists()


# ------------------------------------------------------ item 15: absurd numbers
@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["export-c", "--rate", "200", "--measurement-std", "1e300,1e300,1e300"],
         "`--measurement-std` must be standard deviations of magnitude at most 1000"),
        (["export-c", "--rate", "200", "--process-std", "1e300"], "`--process-std` must be"),
        (["simulate", "--gains=-1e308,1e308,-1e308,1e308,-1e308", "--no-plot"],
         "of magnitude at most 1e+06"),
        (["simulate", "--measurement", "camera", "--rate", "100", "--noise", "1e300",
          "--no-plot"], "`--noise` must be a standard deviation of magnitude at most 1000"),
        (["simulate", "--measurement", "camera", "--rate", "100", "--encoder-noise",
          "1e5", "--no-plot"], "`--encoder-noise` must be"),
        (["hil", "--noise", "1e300"], "`--noise` must be a standard deviation"),
    ],
)  # fmt: skip
def test_15_absurd_numbers_are_refused_in_one_line(tmp_path, capsys, argv, fragment):
    _one_line(*_run(capsys, [*argv, "--out", str(tmp_path / "o")]), fragment)
    assert list(tmp_path.iterdir()) == []


def test_15_the_api_refuses_absurd_gains_and_noise():
    from equilibrist.sim import simulate
    from equilibrist.sim.controllers import kalman_gain

    with pytest.raises(ParameterError, match="`gains` must be gains"):
        simulate(P, np.zeros(6), gains=[-1e308, 1e308, -1e308, 1e308, -1e308], duration=0.01)
    A, B, C = np.eye(2) * 0.5, np.ones(2), np.eye(2)
    with pytest.raises(ParameterError, match="`process_std` must be"):
        kalman_gain(A, B, C, [1e-3, 1e-3], 1e300, outputs=("a", "b"))


# ------------------------------------------------------------ items 9-10: hil
def _hil_client(port, *, token=0, stop=None, answered=None):
    """A loopback controller answering u = 0 until the end packet (or ``stop``)."""
    import socket
    import time

    from equilibrist.hil import protocol as wire

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("127.0.0.1", port))
        s.settimeout(0.2)
        data = None
        for _ in range(300):  # until the server is up
            try:
                s.send(wire.pack_voltage(token, 0.0, hello=True))
                data = s.recv(4096)
                break
            except TimeoutError:
                continue
            except OSError:
                time.sleep(0.1)
        s.settimeout(5.0)
        while data is not None:
            flags, seq, _, _ = wire.unpack_sensor(data)
            if flags & wire.FLAG_END or (stop is not None and stop.is_set()):
                return
            s.send(wire.pack_voltage(seq, 0.0))
            if answered is not None:
                answered.append(seq)
            try:
                data = s.recv(4096)
            except OSError:
                return


def _free_port():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_09_ctrl_c_writes_the_partial_log_marked_interrupted(tmp_path):
    import signal
    import subprocess
    import sys
    import threading
    import time

    port = _free_port()
    out = tmp_path / "hil"
    argv = [sys.executable, "-m", "equilibrist", "hil", "--listen", f"127.0.0.1:{port}"]
    argv += ["--duration", "60", "--rate", "100", "--alpha0", "0", "--until-end"]
    argv += ["--out", str(out)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    answered: list[int] = []
    stop = threading.Event()
    th = threading.Thread(
        target=_hil_client, args=(port,), kwargs={"stop": stop, "answered": answered}
    )
    th.start()
    # hang guard: 150 answers take 1.5 s at 100 Hz; 120 s only stops a client that never
    # gets any (not a speed assertion)
    deadline = time.monotonic() + 120
    while len(answered) < 150 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    stop.set()
    th.join(timeout=10)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "marked interrupted" in err.strip().splitlines()[-1]
    from equilibrist.runlog import load_log

    log = load_log(out / "log.csv")
    assert log.meta["interrupted"].startswith("Ctrl-C at t = ")
    assert len(log) >= 150 and log.rate == 100.0  # nothing recorded was dropped
    summary = _strict(out / "summary.json")
    assert summary["outcome"] == "interrupted" and summary["interrupted"] is True
    assert summary["samples"] == len(log)


def test_09_a_run_that_would_not_fit_on_the_disk_is_refused_before_binding(
    tmp_path, capsys, monkeypatch
):
    import collections

    from equilibrist import budget

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(budget.shutil, "disk_usage", lambda p: usage(1 << 30, 1 << 30, 10_000))
    port = _free_port()
    argv = ["hil", "--listen", f"127.0.0.1:{port}", "--duration", "10", "--wait", "0.1"]
    _one_line(*_run(capsys, [*argv, "--out", str(tmp_path / "o")]), "writes about", "GiB are free")
    assert list(tmp_path.iterdir()) == []


def test_10_the_session_token_keeps_other_processes_out():
    import socket
    import threading

    from equilibrist.analysis.camera import CameraSetup
    from equilibrist.hil import protocol as wire
    from equilibrist.hil.server import serve
    from equilibrist.sim.measurement import CameraMeasurement
    from equilibrist.sim.options import Sampling

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.connect(("127.0.0.1", port))
    intruder_port = intruder.getsockname()[1]
    for _ in range(3):  # first in line, without the token
        intruder.send(wire.pack_voltage(0, 0.0, hello=True))
    th = threading.Thread(target=_hil_client, args=(port,), kwargs={"token": 987654321})
    th.start()
    try:
        res = serve(
            sock,
            P,
            np.zeros(6),
            measurement=CameraMeasurement(P, CameraSetup(z1=0.25, z2=0.75, h=2.0)),
            sampling=Sampling(rate=50.0, delay=1),
            duration=0.2,
            wait=20.0,
            token=987654321,
        )
    finally:
        th.join(timeout=10)
        sock.close()
        intruder.close()
    assert res.counts.refused_hello == 3 and res.client[1] != intruder_port
    assert res.counts.on_time >= 1 and not res.interrupted
    with pytest.raises(ParameterError, match="`token` must be an integer in"):
        serve(sock, P, np.zeros(6), measurement=None, sampling=Sampling(rate=50.0, delay=1),
              duration=0.2, token=-1)  # fmt: skip


def test_10_a_flood_cannot_hold_the_drain_past_its_budget():
    from equilibrist.hil import protocol as wire
    from equilibrist.hil.server import DRAIN_MAX, Counts, _Receiver

    class Flood:  # a socket with datagrams from another port, without end
        reads = 0

        def recvfrom_into(self, buf):
            self.reads += 1
            data = wire.pack_voltage(1, 1.0)
            buf[: len(data)] = data
            return len(data), ("127.0.0.1", 9)

    now = [0.0]

    def clock():
        now[0] += 1e-6  # each look at the clock is a microsecond later
        return now[0]

    sock, counts = Flood(), Counts()
    rx = _Receiver(sock, ("127.0.0.1", 7), counts, clock)
    rx.drain(3, until=5e-5)  # 50 microseconds of budget
    assert sock.reads < 100 and now[0] >= 5e-5 and counts.unread == 1
    rx.drain(3)  # without a deadline: at most DRAIN_MAX datagrams
    assert sock.reads < 100 + DRAIN_MAX + 1 and counts.unread == 2
    assert counts.foreign == sock.reads


# ------------------------------------- a fresh table of malformed inputs and faults
def _fresh_cases(tmp_path, schedule_json):
    """(command, argv) of malformed inputs and faults of the classes of issue 22 (not its
    exact cases): each must end in one line, exit code 2, nothing on disk."""
    import copy

    from equilibrist.design import robust as dr
    from equilibrist.registry import design_gains

    def text(name, body):
        path = tmp_path / "in" / name
        path.parent.mkdir(exist_ok=True)
        path.write_text(body)
        return str(path)

    def log(name, meta="", cols="t,u,alpha,beta,phi_dot", u=lambda i: 0.1 * (i % 3), extra=""):
        n = cols.count(",") + 1
        rows = []
        for i in range(80):
            rest = ["0.001"] + ["0.0"] * (n - 3)
            if extra:
                rest[-1] = extra.format(u=-u(i))
            rows.append(",".join([repr(0.005 * i), repr(u(i)), *rest]))
        return text(name, meta + cols + "\n" + "\n".join(rows) + "\n")

    def npz(name, **arrays):
        t = np.arange(80) * 0.005
        base = {"t": t, "u": 0.1 * (np.arange(80) % 3), "alpha": np.full(80, 1e-3)}
        base |= {"beta": np.zeros(80), "phi_dot": np.zeros(80)}
        path = tmp_path / "in" / name
        path.parent.mkdir(exist_ok=True)
        np.savez(path, **{**base, **arrays})
        return str(path)

    def schedule(name, change):
        data = copy.deepcopy(schedule_json)
        change(data)
        return text(name, json.dumps(data))

    # a stored design for another robot, then damaged two ways
    other = RobotParams(M=2.3)
    robot = text("other.toml", "".join(f"{k} = {v!r}\n" for k, v in other.to_dict().items()))
    k = design_gains("lqr", other)
    path = dr.store_design(other, {"gains": k.tolist(), "score": 0.8})
    stored = json.loads(path.read_text())

    def damage(how):
        if how == "json":
            path.write_text('{"key": ')
        else:
            path.write_text(json.dumps({**stored, "gains": (2 * k).tolist()}))

    mv = ["manoeuvre", "move", "--no-plot"]
    yield "manoeuvre", [*mv, "--to", "5e-5"], None  # below the resolution
    yield "manoeuvre", [*mv, "--to=-3e-5"], None
    yield "manoeuvre", [*mv, "--to", "0.004", "--settle", "1e5"], None  # durations
    yield "manoeuvre", ["manoeuvre", "tilt", "--no-plot", "--hold", "4000"], None
    yield "manoeuvre", ["manoeuvre", "slide", "--no-plot", "--pulse", "1e4"], None
    yield "manoeuvre", ["manoeuvre", "transfer", "--no-plot", "--settle=-1"], None
    sim = ["simulate", "--no-plot", "--duration", "0.96"]
    yield "simulate", [*sim, "--controller", "paper-fast", "--dt", "0.08"], None  # 16 % off
    yield "simulate", [*sim, "--controller", "lqr", "--dt", "0.06"], None  # 23 % off
    yield "simulate", [*sim, "--gains=2e7,0,0,0,0"], None
    yield "simulate", [*sim, "--measurement", "camera", "--rate", "100", "--noise", "5000"], None
    slice_ = ["region", "slice", "--controller", "lqr", "--rate", "0", "--dt", "0.06"]
    yield "slice", [*slice_, "--no-progress"], None
    yield "export-c", ["export-c", "--rate", "200", "--process-std", "1e9"], None
    yield "export-c", ["export-c", "--rate", "200", "--measurement-std", "0,0,1e6"], None
    yield "hil", ["hil", "--encoder-noise", "1e9"], None  # `--encoder-noise` named
    yield "hil", ["hil", "--wait", "1e5"], None
    yield "hil", ["hil", "--token", "0"], None
    yield "hil", ["hil", "--token", str(2**64)], None
    rob = ["robust", "--no-progress"]
    yield "robust", [*rob, "--n", "5e7"], None  # memory
    yield "robust", [*rob, "--n", "10", "--workers", "64"], None
    yield "robust", [*rob, "--n", "4", "--controllers", "self-tuning", "--rate", "200"], None
    yield "robust", [*rob, "--n", "4", "--scheduler", "tcp://127.0.0.1:2"], None
    yield "montecarlo", ["region", "montecarlo", "--n", "10", "--workers", "99"], None
    yield "bisect", ["region", "bisect", "--direction", "alpha=1", "--workers", "9999"], None
    rd = ["robust-design", "--no-store"]
    yield "robust-design", [*rd, "--n-train", "50000", "--maxiter", "5000"], None
    yield "robust-design", [*rd, "--max-hours", "0"], None
    yield "robust-design", [*rd, "--max-hours", "nan"], None
    ident = ["identify", "--no-plot"]
    yield "identify", [*ident, log("inf.csv", "# rate = inf\n")], None
    yield "identify", [*ident, log("delay.csv", "# delay = -3\n")], None
    geo = "# z1 = 0.25\n# z2 = 0.75\n# h = 0\n# k = 1\n"
    yield "identify", [*ident, log("h.csv", geo, cols="t,u,x1,z1,x2,z2,phi_dot")], None
    yield "identify", [*ident, log("big-u.csv", u=lambda i: 50.0 * (i % 3))], None
    yield "identify", [*ident, log("flip.csv", cols="t,u,alpha,beta,phi_dot,u_command",
                                   extra="{u!r}")], None  # fmt: skip
    yield "identify", [*ident, npz("num.npz", meta_json=np.array("5"))], None
    yield "identify", [*ident, npz("2d.npz", t=(np.arange(80) * 0.005)[:, None])], None
    yield "identify", [*ident, npz("cplx.npz", phi_dot=np.zeros(80) * 1j + 1e-3j)], None
    yield "identify", [*ident, npz("obj.npz", u=np.array([b"x"] * 80))], None
    yield "identify", [*ident, "--segment", "1e6", log("ok.csv")], None
    sched = ["simulate", "--no-plot", "--schedule"]
    for name, change in (
        ("rate.json", _edit("rate", "fast")),
        ("neg.json", _edit("duration", -1.0)),
        ("ps.json", _edit("observer.process_std", 1e30)),
        ("null.json", lambda d: d["excitation"]["samples"].__setitem__(3, None)),
        ("gains.json", _edit("gains", [1.0, 2.0, 3.0, 4.0])),
        ("kind.json", _edit("excitation.kind", 5)),
        ("obs.json", _edit("observer", "<drop>")),
        ("band.json", _edit("excitation.band_hz", [0.1, float("inf")])),
        ("hold.json", _edit("excitation.hold_samples", "2")),
    ):
        yield "simulate", [*sched, schedule(name, change)], None
    yield "simulate", [*sched, text("list.json", "[1, 2, 3]")], None
    robust_sim = ["simulate", "--no-plot", "--controller", "robust", "--params", robot]
    yield "simulate", robust_sim, lambda: damage("json")
    yield (
        "export-c",
        ["export-c", "--controller", "robust", "--rate", "1000", "--params", robot],
        (lambda: damage("gains")),
    )


@pytest.mark.slow
def test_fresh_malformed_inputs_and_faults_end_in_one_line(
    tmp_path, capsys, monkeypatch, schedule_json
):
    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    work = tmp_path / "work"
    work.mkdir()
    cases = list(_fresh_cases(tmp_path, schedule_json))
    assert len(cases) >= 40
    for name, argv, fault in cases:
        if fault is not None:
            fault()
        before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
        cwd = os.getcwd()
        os.chdir(work)  # default output folders would appear here
        try:
            code = main([*argv, "--out", str(work / "o")])
        finally:
            os.chdir(cwd)
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert code == 2, (name, argv, out, err)
        assert len(lines) == 1 and lines[0].startswith("equilibrist: error: "), (argv, err)
        assert "Traceback" not in err and "wrote" not in out, argv
        assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before, argv
