"""The comparison experiment and ``equilibrist compare``, on small budgets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import beta as beta_dist

from equilibrist import RobotParams
from equilibrist.analysis.null_controllable import largest_along
from equilibrist.cli import main
from equilibrist.compare import Comparison, Effort, compare
from equilibrist.errors import ParameterError

P = RobotParams()
SMALL = Effort(duration=20.0, n_scan=8, n_box=64)
TINY_LOOP = Effort(duration=10.0, n_scan=2, bisect_steps=1, n_box=4)


@pytest.fixture(scope="module")
def ideal() -> Comparison:
    return compare(
        P,
        controllers=("paper-slow", "saturation-aware"),
        scenarios=("ideal",),
        engine_budget=SMALL,
        loop_budget=TINY_LOOP,
    )


def test_ideal_rows(ideal):
    sat, slow = ideal.row("ideal", "saturation-aware"), ideal.row("ideal", "paper-slow")
    assert ideal.limits["alpha"] == pytest.approx(largest_along(P, (1, 0, 0, 0, 0)), rel=1e-12)
    assert ideal.limits["alpha"] == pytest.approx(0.0324423, rel=1e-6)
    assert sat["path"] == slow["path"] == "engine" and sat["rate"] == 1000.0
    # bracket 1.25 * 0.03244 * 2e-3 = 8e-5 rad below the limit (measured 0.03239)
    assert sat["alpha"] >= 0.99 * ideal.limits["alpha"]
    # paper-slow within 20 s: 0.0014 (its region needs a long horizon; 0.00279 at 60 s)
    assert sat["alpha"] > 10 * slow["alpha"]
    # the box lies 96 % in the slab (seed 0); the saturation-aware law gets all of that
    f = sat["fraction"]
    assert f["fraction"] >= f["null_controllable_fraction"] - 0.05
    assert slow["fraction"]["fraction"] < 0.2
    push = sat["push"]
    assert push["outcome"] == "converged" and 0 < push["settling_time"] < 20
    assert 0 < push["peak_u"] <= P.u0 and push["peak_phi_dot"] < 12.64


def test_fraction_interval_is_the_exact_binomial_one(ideal):
    # Clopper-Pearson from the beta distribution, computed here independently
    for r in ideal.rows:
        f = r["fraction"]
        k, n = f["converged"], f["n"]
        assert f["fraction"] == k / n and n == SMALL.n_box
        lo = 0.0 if k == 0 else beta_dist.ppf(0.025, k, n - k + 1)
        hi = 1.0 if k == n else beta_dist.ppf(0.975, k + 1, n - k)
        assert f["ci95"] == pytest.approx([lo, hi], abs=1e-9)


def test_markdown_and_json(ideal):
    text = ideal.to_markdown()
    lines = text.splitlines()
    assert lines[0].startswith("| scenario | controller |")
    row = next(line for line in lines if line.startswith("| ideal | saturation-aware |"))
    assert f"| {ideal.row('ideal', 'saturation-aware')['alpha']:.4g} |" in row
    assert "Budget, loop (MPC, observers; Python, slow)" in text
    # plain JSON, no fallback: every value is a JSON number, string, list or null
    data = json.loads(json.dumps(ideal.to_json(), allow_nan=False))
    assert data["rows"][1]["alpha"] == ideal.rows[1]["alpha"]
    assert data["limits"]["alpha"] == ideal.limits["alpha"]


def test_camera_scenario_recovers_from_the_push_within_12_v():
    loop = Effort(duration=20.0, n_scan=2, bisect_steps=1, n_box=4)
    res = compare(
        P,
        controllers=("saturation-aware",),
        scenarios=("camera",),
        engine_budget=SMALL,
        loop_budget=loop,
    )
    row = res.row("camera", "saturation-aware")
    assert row["path"] == "loop" and row["rate"] == 100.0 and row["delay"] == 1
    # the observer with a misaligned, noisy camera still holds 1 mrad, inside u0, and
    # settles into the loose ball (measured 14.1 s: the observer is slow to trust beta)
    assert row["push"]["outcome"] == "converged"
    assert 5.0 < row["push"]["settling_time"] < 20.0
    assert 0 < row["push"]["peak_u"] < 0.5 * P.u0
    # on a 20 s horizon the tilt limit is set by the horizon, and the row says so
    assert row["failure"][0] == "timeout"
    assert row["alpha_bracket"][1] < res.limits["alpha"]


def test_noise_free_ideal_suite_is_the_ideal_scenario():
    """--sensors ideal: exact whole-state sensors, the engine, the ideal scenario's row."""
    from equilibrist.sensors import SUITES

    res = compare(
        P,
        controllers=("saturation-aware",),
        scenarios=("ideal",),
        engine_budget=SMALL,
        loop_budget=TINY_LOOP,
        suite=SUITES["ideal"],
    )
    a, b = res.row("ideal", "saturation-aware"), res.row("sensors:ideal", "saturation-aware")
    assert b["path"] == "engine"
    for key in ("alpha", "beta", "alpha_bracket", "beta_bracket", "fraction", "push"):
        assert a[key] == b[key], key
    assert res.sensors == SUITES["ideal"].to_toml()


def test_camera_suite_runs_at_its_frame_rate_with_its_noise():
    """--sensors camera: the loop at 100 Hz, one frame, the suite's noise; the push is
    judged held or not as well as converged (1 mrad stays far inside u0)."""
    from equilibrist.sensors import SUITES

    loop = Effort(duration=20.0, n_scan=2, bisect_steps=1, n_box=4)
    res = compare(
        P,
        controllers=("saturation-aware",),
        scenarios=("ideal",),
        engine_budget=SMALL,
        loop_budget=loop,
        suite=SUITES["camera"],
    )
    row = res.row("sensors:camera", "saturation-aware")
    assert row["path"] == "loop" and row["rate"] == 100.0 and row["delay"] == 1
    push = row["push"]
    assert push["outcome"] in ("converged", "timeout")  # no fall, no floor
    assert isinstance(push["held"], bool) and 0 < push["voltage_rms"] < 1.0
    assert 0 < push["peak_u"] < 0.5 * P.u0
    assert "sensors:camera" in res.to_markdown()


def test_brackets_in_rows(ideal):
    for r in ideal.rows:
        for d in ("alpha", "beta"):
            lo, hi = r[f"{d}_bracket"]
            assert lo == r[d] and lo < hi and hi - lo <= SMALL.tolerance * hi


def test_interrupt_and_resume(ideal, tmp_path, capsys):
    class Stop(Exception):
        pass

    def stop(row):
        raise Stop

    kwargs = dict(
        controllers=("paper-slow", "saturation-aware"),
        scenarios=("ideal",),
        engine_budget=SMALL,
        loop_budget=TINY_LOOP,
        cache_dir=tmp_path / "rows",
    )
    with pytest.raises(Stop):
        compare(P, on_row=stop, **kwargs)
    (first,) = (tmp_path / "rows").glob("*.json")
    assert first.name.startswith("ideal-paper-slow-")
    assert not list((tmp_path / "rows").glob(".*"))  # nothing half-written
    seen = []
    resumed = compare(P, on_row=seen.append, progress=True, **kwargs)
    assert [r["controller"] for r in seen] == ["saturation-aware"]  # first row not redone
    assert resumed.to_markdown() == ideal.to_markdown()
    err = capsys.readouterr().err
    assert "6/6" in err and "meas/" in err and "ETA" in err  # the rich bar: count, rate, ETA
    # other inputs (another seed) do not reuse the cached rows
    seen.clear()
    compare(P, on_row=seen.append, seed=1, **{**kwargs, "controllers": ("paper-slow",)})
    assert len(seen) == 1 and len(list((tmp_path / "rows").glob("*.json"))) == 3
    # an unreadable row is recomputed, never fatal
    first.write_text("{ truncated")
    seen.clear()
    again = compare(P, on_row=seen.append, **kwargs)
    assert [r["controller"] for r in seen] == ["paper-slow"]
    assert again.to_markdown() == ideal.to_markdown()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"controllers": ()}, "`controllers` must name at least one"),
        ({"controllers": ("pid",)}, "`controllers` must be names from"),
        ({"scenarios": []}, "`scenarios` must name at least one"),
        ({"rate": 300.0}, "`rate` must be a finite rate > 0 with 1/\\(rate dt\\) a whole"),
        ({"rate": float("inf")}, "`rate` must be a finite rate"),
        ({"mpc_rate": 0.0}, "`mpc_rate` must be a finite rate"),
        ({"seed": -1}, "`seed` must be an integer >= 0: -1"),
        ({"engine_budget": "fast"}, "`engine_budget` must be an Effort"),
    ],
)
def test_bad_inputs_fail_before_any_work(kwargs, match, monkeypatch):
    import equilibrist.compare as mod

    monkeypatch.setattr(mod, "_runner", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(ParameterError, match=match):
        compare(P, **kwargs)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Effort(tolerance=0.0), "`tolerance` must be in"),
        (lambda: Effort(duration=0.0005), "`duration` must be > 0 s"),
        (lambda: Effort(n_box=0), r"`n_box` must be in \[1, 1e\+08\]"),
    ],
)
def test_budgets_validate_themselves(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_cli_in_process(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["compare", "--no-progress", "--controllers", "saturation-aware"]
    argv += ["--scenarios", "ideal", "--n-box", "16", "--duration", "20", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| ideal | saturation-aware | 1000, 0 | engine |" in printed
    assert f"wrote {out / 'compare.md'}" in printed and f"wrote {out / 'compare.json'}" in printed
    data = json.loads((out / "compare.json").read_text())
    assert data["rows"][0]["controller"] == "saturation-aware"
    assert (out / "compare.md").read_text().startswith("| scenario |")
    # the finished row is kept under rows/, keyed by its fingerprint
    (cached,) = (out / "rows").glob("ideal-saturation-aware-*.json")
    assert json.loads(cached.read_text())["row"]["alpha"] == data["rows"][0]["alpha"]


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--seed", "-1"], "`--seed` must be an integer >= 0: -1"),
        (["--controllers", ","], "argument --controllers: expected comma-separated"),
        (["--scenarios", ""], "argument --scenarios: expected comma-separated"),
        (["--controllers", "pid"], "argument --controllers: expected comma-separated"),
        (["--controllers", "lqr,lqr"], "(each once)"),
        (["--rate", "300"], "`--rate` must be a finite rate > 0 with 1/(rate dt) a whole number"),
        (["--rate", "inf"], "`--rate` must be a finite rate"),
        (["--mpc-rate", "nan"], "`--mpc-rate` must be a finite rate"),
        (["--duration", "0.0005"], "`--duration` must be"),
        (["--n-box", "0"], "`--n-box` must be"),
        (["--out", ""], "`--out` must be a folder path"),
        (["--sensors", "bogus"], "`--sensors` must be one of ideal, camera, camera+gyro"),
        (["--sensors", "file"], "`--sensors` file needs a robot file with a [sensors] table"),
    ],
)
def test_cli_mistakes_are_one_line_and_immediate(argv, fragment, tmp_path, capsys, monkeypatch):
    import equilibrist.compare as mod

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(mod, "_runner", lambda *a, **k: pytest.fail("simulated"))
    code = main(["compare", "--no-progress", *argv])  # the run itself would fail the test
    _, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("equilibrist: error: ") and fragment in lines[0]
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []  # nothing created


def test_cli_out_below_a_file(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("")
    code = main(["compare", "--no-progress", "--out", str(target / "c")])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and "`--out`" in err
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


def test_rows_are_numbers_not_reprs(ideal):
    # every numeric field of a row is a plain float/int (no numpy scalars, no reprs)
    for r in ideal.rows:
        for key in ("alpha", "beta", "rate", "seconds"):
            assert type(r[key]) in (float, int)
        assert all(type(v) is float for v in r["fraction"]["ci95"])
        assert np.isfinite(r["push"]["peak_u"])
