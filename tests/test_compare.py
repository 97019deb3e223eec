"""``equilibrist compare``: measurements, table, JSON and the CLI, on small budgets."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.compare import Budget, compare, markdown_table, register, run
from equilibrist.errors import ParameterError

P = RobotParams()
SMALL = Budget(duration=20.0, n_scan=8, n_box=64)
TINY_LOOP = Budget(duration=10.0, n_scan=2, bisect_steps=1, n_box=4)


@pytest.fixture(scope="module")
def ideal():
    return compare(
        P,
        controllers=("paper-slow", "saturation-aware"),
        scenarios=("ideal",),
        engine_budget=SMALL,
        loop_budget=TINY_LOOP,
    )


def test_ideal_rows(ideal):
    rows = {r["controller"]: r for r in ideal["rows"]}
    assert ideal["limits"]["alpha"] == pytest.approx(0.0324423, rel=1e-6)
    sat, slow = rows["saturation-aware"], rows["paper-slow"]
    assert sat["path"] == slow["path"] == "engine" and sat["rate"] == 1000.0
    # bracket 1.25 * 0.03244 * 2e-3 = 8e-5 rad below the limit (measured 0.03239)
    assert sat["alpha"] >= 0.99 * ideal["limits"]["alpha"]
    # paper-slow within 20 s: 0.0014 (its region needs a long horizon; 0.00279 at 60 s)
    assert sat["alpha"] > 10 * slow["alpha"]
    # the box lies 96 % in the slab (seed 0); the saturation-aware law gets all of that
    f = sat["fraction"]
    assert f["ci95"][0] <= f["fraction"] <= f["ci95"][1]
    assert f["fraction"] >= f["null_controllable_fraction"] - 0.05
    assert slow["fraction"]["fraction"] < 0.2
    push = sat["push"]
    assert push["outcome"] == "converged" and 0 < push["settling_time"] < 20
    assert 0 < push["peak_u"] <= P.u0 and push["peak_phi_dot"] < 12.64


def test_markdown_table_and_json(ideal, tmp_path):
    text = markdown_table(ideal)
    lines = text.splitlines()
    assert lines[0].startswith("| scenario | controller |")
    assert sum(line.startswith("| ideal |") for line in lines) == 2
    assert "Budget, loop (MPC, observers; Python, slow)" in text
    json.dumps(ideal, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else repr(o))


def test_camera_scenario_runs_in_the_loop():
    res = compare(
        P,
        controllers=("saturation-aware",),
        scenarios=("camera",),
        engine_budget=SMALL,
        loop_budget=TINY_LOOP,
    )
    (row,) = res["rows"]
    assert row["path"] == "loop" and row["rate"] == 100.0 and row["delay"] == 1
    assert row["fraction"]["n"] == 4


def _parser():
    ap = argparse.ArgumentParser()
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params")
    sub = ap.add_subparsers(dest="command")
    register(sub, common)
    return ap


def test_cli_in_process(tmp_path, capsys):
    out = tmp_path / "c.json"
    args = _parser().parse_args(
        [
            "compare",
            "--no-progress",
            "--controllers",
            "saturation-aware",
            "--scenarios",
            "ideal",
            "--n-box",
            "16",
            "--duration",
            "20",
            "--json",
            str(out),
        ]
    )
    assert run(args, P) == 0
    printed = capsys.readouterr().out
    assert "| ideal | saturation-aware | 1000, 0 | engine |" in printed
    data = json.loads(out.read_text())
    assert data["rows"][0]["controller"] == "saturation-aware"
    # the finished row is kept beside the JSON, keyed by its fingerprint
    (cached,) = (tmp_path / "c-rows").glob("ideal-saturation-aware-*.json")
    assert json.loads(cached.read_text())["row"]["alpha"] == data["rows"][0]["alpha"]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--controllers", "pid"], "`--controllers` must be names from"),
        (["--scenarios", "moon"], "`--scenarios` must be names from"),
        (["--n-box", "0"], r"`--n-box` must be in \[1, 1e\+08\]: 0"),
    ],
)
def test_cli_errors(argv, match, tmp_path):
    args = _parser().parse_args(["compare", *argv, "--json", str(tmp_path / "x.json")])
    with pytest.raises(ParameterError, match=match):
        run(args, P)


def test_brackets_in_rows(ideal):
    for r in ideal["rows"]:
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
    assert markdown_table(resumed) == markdown_table(ideal)
    err = capsys.readouterr().err
    assert "6/6" in err and "meas/" in err and "ETA" in err  # the rich bar: count, rate, ETA
    # other inputs (another seed) do not reuse the cached rows
    seen.clear()
    compare(P, on_row=seen.append, seed=1, **{**kwargs, "controllers": ("paper-slow",)})
    assert len(seen) == 1 and len(list((tmp_path / "rows").glob("*.json"))) == 3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"controllers": ()}, "`controllers` must name at least one"),
        ({"scenarios": []}, "`scenarios` must name at least one"),
        ({"rate": 300.0}, "`rate` must be a finite rate > 0 with 1/\\(rate dt\\) a whole"),
        ({"rate": float("inf")}, "`rate` must be a finite rate"),
        ({"mpc_rate": 0.0}, "`mpc_rate` must be a finite rate"),
        ({"seed": -1}, "`seed` must be an integer >= 0: -1"),
        ({"engine_budget": Budget(tolerance=0.0)}, "`engine_budget.tolerance` must be in"),
        ({"loop_budget": Budget(duration=0.0005)}, "`loop_budget.duration` must be > 0 s"),
    ],
)
def test_bad_inputs_fail_before_any_work(kwargs, match, monkeypatch):
    import equilibrist.compare as mod

    def boom(*a, **k):
        raise AssertionError("simulated before validating")

    monkeypatch.setattr(mod, "_runner", boom)
    with pytest.raises(ParameterError, match=match):
        compare(P, **kwargs)


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--seed", "-1"], "`--seed` must be an integer >= 0: -1"),
        (["--controllers", ","], "`--controllers` must name at least one"),
        (["--scenarios", ""], "`--scenarios` must name at least one"),
        (["--rate", "300"], "`--rate` must be a finite rate > 0 with 1/(rate dt) a whole number"),
        (["--rate", "inf"], "`--rate` must be a finite rate"),
        (["--mpc-rate", "nan"], "`--mpc-rate` must be a finite rate"),
        (["--duration", "0.0005"], "`--duration` must be > 0 s, a multiple of 0.001 s"),
        (["--controllers", "pid"], "`--controllers` must be names from"),
        (["--json", "/nonexistent-folder/c.json"], "folder '/nonexistent-folder' does not exist"),
    ],
)
def test_cli_mistakes_are_one_line_and_immediate(argv, fragment, tmp_path, capsys, monkeypatch):
    import time

    import equilibrist.compare as mod
    from equilibrist.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(mod, "_runner", lambda *a, **k: pytest.fail("simulated"))
    t0 = time.perf_counter()
    code = main(["compare", "--no-progress", *argv])
    _, err = capsys.readouterr()
    assert code == 2 and time.perf_counter() - t0 < 5
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("equilibrist: error: ") and fragment in lines[0]
    assert "Traceback" not in err and not (tmp_path / "compare.json").exists()
    assert not (tmp_path / "compare-rows").exists()  # nothing created for a mistake


def test_cli_json_folder_not_writable(tmp_path, capsys, monkeypatch):
    from equilibrist.cli import main

    target = tmp_path / "file"
    target.write_text("")
    code = main(["compare", "--no-progress", "--json", str(target / "c.json")])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and "`--json`" in err
