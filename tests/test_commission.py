"""The commissioning chain: the docs page's commands run as written, the chain resumes,
and its mistakes are one line."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from equilibrist import ParameterError
from equilibrist.buildsheet import paper_sheet
from equilibrist.cli import main
from equilibrist.commission import CommissionOptions, commission

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "commissioning.md"


def _blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def _shim(folder: Path) -> dict[str, str]:
    """An `equilibrist` on PATH that runs this checkout's package with this Python."""
    bin_ = folder / "bin"
    bin_.mkdir()
    exe = bin_ / "equilibrist"
    exe.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m equilibrist "$@"\n')
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    env = dict(os.environ)
    env["PATH"] = f"{bin_}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_options_are_checked():
    with pytest.raises(ParameterError, match="`runs` must be an integer >= 1"):
        CommissionOptions(runs=0)
    with pytest.raises(ParameterError, match="`alpha0` must be a number > 0"):
        CommissionOptions(alpha0=-1.0)


def test_a_sheet_without_tolerance_has_nothing_to_identify():
    with pytest.raises(ParameterError, match="nothing to identify"):
        commission(paper_sheet(), truth=paper_sheet().derive())


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["commission"], "`--params` must name the build sheet"),
        (["commission", "--params", "examples/commissioning/sheet.toml"], "give `--truth`"),
        (
            ["commission", "--params", "examples/commissioning/truth.toml", "--truth", "x"],
            "[drive]",
        ),
    ],
)
def test_mistakes_are_one_line(argv, message, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_docs_page_runs_and_the_chain_resumes(tmp_path, monkeypatch, capsys):
    """Every bash block of docs/commissioning.md, in order, in a copy of the examples;
    then the chain again in-process: every stage comes from commission/stages."""
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    env = _shim(tmp_path)
    blocks = _blocks(PAGE.read_text())
    assert len(blocks) >= 5
    needs_arm = shutil.which("arm-none-eabi-gcc") is None
    for block in blocks:
        if needs_arm and "arm-none-eabi-gcc" in block:
            continue  # the Cortex-M build: tests/test_export_mcu.py says why it is skipped
        done = subprocess.run(
            ["bash", "-e", "-c", block], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, f"{block}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    summary = json.loads((tmp_path / "commission" / "commission.json").read_text())
    assert summary["verdict"]["passed"], summary["verdict"]
    assert summary["balance"]["up"] == summary["balance"]["runs"] == 50
    for p in summary["parameters"]:
        assert abs(p["error"]) <= (0.01 if p["name"] in ("c1", "c2") else 0.02), p
    assert summary["export"]["operations"]["arithmetic"] < 2000
    # resume: nothing is designed, identified or simulated again
    import importlib

    experiment = importlib.import_module("equilibrist.ident.experiment")
    identify = importlib.import_module("equilibrist.ident.identify")  # the module

    def refuse(*a, **k):
        raise AssertionError("a finished stage was computed again")

    monkeypatch.setattr(experiment, "design_experiment", refuse)
    monkeypatch.setattr(identify, "identify", refuse)
    monkeypatch.chdir(tmp_path)
    argv = [
        "commission",
        "--params",
        "examples/commissioning/sheet.toml",
        "--truth",
        "examples/commissioning/truth.toml",
        "--runs",
        "50",
        "--no-progress",
        "--out",
        "commission",
    ]
    assert main(argv) == 0
    again = json.loads((tmp_path / "commission" / "commission.json").read_text())
    assert again["balance"] == summary["balance"] and again["parameters"] == summary["parameters"]
