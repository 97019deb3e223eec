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


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--controllers", "pid"], "`controllers` must be names from"),
        (["--scenarios", "moon"], "`scenarios` must be names from"),
        (["--n-box", "0"], "`--n-box` must be > 0"),
    ],
)
def test_cli_errors(argv, match, tmp_path):
    args = _parser().parse_args(["compare", *argv, "--json", str(tmp_path / "x.json")])
    with pytest.raises(ParameterError, match=match):
        run(args, P)
