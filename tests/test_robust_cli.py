"""The robust commands and the tolerance options of compare and region montecarlo."""

from __future__ import annotations

import csv
import json

import pytest
import tomli_w

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.compare import Effort, compare
from equilibrist.tolerance import uniform_tolerances

P = RobotParams()
FAST = ["--duration", "10", "--dt", "0.002", "--rate", "250", "--no-progress"]


def test_robust_command_writes_every_output(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(
        [
            "robust",
            "--n",
            "40",
            "--sweep",
            "0.05,0.2",
            "--sweep-n",
            "30",
            "--margins-n",
            "5",
            "--controllers",
            "paper-slow,lqr",
            *FAST,
            "--out",
            str(out),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "| lqr |" in printed and "wrote" in printed
    data = json.loads((out / "robust.json").read_text())
    assert [r["controller"] for r in data["rows"]] == ["paper-slow", "lqr"]
    assert data["monte_carlo"]["n"] == 40 and data["sweep"] == [0.05, 0.2]
    rows = list(csv.reader((out / "robust.csv").read_text().splitlines()))
    assert rows[0][-2:] == ["paper-slow", "lqr"] and len(rows) == 41
    sweep = list(csv.reader((out / "sweep.csv").read_text().splitlines()))
    assert len(sweep) == 1 + 2 * 2
    assert (out / "robust.png").read_bytes().startswith(b"\x89PNG")
    html = (out / "robust.html").read_text()
    assert 'id="robustness"' in html and 'data-name="lqr"' in html
    assert (out / "chunks").is_dir()  # resumable


def test_robust_uses_the_files_tolerance_table(tmp_path, capsys):
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps({**P.to_dict(), "tolerance": {"c2": 0.01}}))
    out = tmp_path / "r"
    assert (
        main(
            [
                "robust",
                "--params",
                str(robot),
                "--n",
                "20",
                "--sweep",
                "0",
                "--controllers",
                "paper-slow",
                *FAST,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    data = json.loads((out / "robust.json").read_text())
    assert data["tolerances"] == {"c2": 0.01} and data["parameters"] == ["c2"]
    assert data["rows"][0]["sweep"] == [] and data["rows"][0]["largest_p"] is None


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--n", "0"], "`--n` must be in [1"),
        (["--tolerance", "1.5"], "relative tolerance in (0, 1)"),
        (["--controllers", "mpc"], "--controllers"),
        (["--sweep", "0.5,2"], "`--sweep` values must be in (0, 1)"),
        (["--level", "0"], "`--level` must be in (0, 1]"),
        (["--seed", "-1"], "`--seed`"),
        (["--alpha0", "2"], "`--alpha0`"),
    ],
)
def test_robust_mistakes_are_one_line(tmp_path, capsys, argv, fragment):
    out = tmp_path / "o"
    code = main(["robust", *argv, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing written before the options are checked


def test_robust_needs_a_tolerance_for_a_file_without_one(tmp_path, capsys):
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps(P.to_dict()))
    code = main(["robust", "--params", str(robot), "--out", str(tmp_path / "o")])
    assert code == 2 and "has no [tolerance] table" in capsys.readouterr().err


def test_robust_gains_for_another_robot_need_a_design(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps({**P.to_dict(), "M": 2.2}))
    code = main(
        ["simulate", "--params", str(robot), "--controller", "robust", "--out", str(tmp_path / "s")]
    )
    err = capsys.readouterr().err
    assert code == 2 and "equilibrist robust-design" in err


def test_robust_design_command_stores_what_the_registry_finds(tmp_path, capsys, monkeypatch):
    from equilibrist.design.robust import cached_design
    from equilibrist.registry import design_gains

    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    other = RobotParams(M=2.2)
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps({**other.to_dict(), "tolerance": {"c2": 0.05, "R": 0.05}}))
    out = tmp_path / "d"
    code = main(
        [
            "robust-design",
            "--params",
            str(robot),
            "--n-train",
            "6",
            "--maxiter",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    data = json.loads((out / "design.json").read_text())
    assert data["tolerances"] == {"R": 0.05, "c2": 0.05}
    stored = cached_design(other)
    assert stored is not None and stored["gains"] == data["gains"]
    assert design_gains("robust", other).tolist() == data["gains"]


def test_compare_gains_a_robustness_section():
    res = compare(
        P,
        controllers=["lqr"],
        scenarios=["ideal"],
        engine_budget=Effort(duration=10.0, n_scan=4, bisect_steps=2, n_box=20),
        tolerances=uniform_tolerances(0.2, ("c2", "R")),
        robust_n=40,
    )
    rob = res.robustness
    assert rob is not None and rob["rows"][0]["controller"] == "lqr"
    text = res.to_markdown()
    assert "Robustness (robots drawn within +-p on R, c2" in text
    assert text.split("Robustness (")[1].count("| lqr |") == 1 and "p = 0.3" in text


def test_region_montecarlo_with_a_tolerance(tmp_path, capsys):
    out = tmp_path / "m"
    code = main(
        ["region", "montecarlo", "--n", "30", "--tolerance", "0.2", *FAST, "--out", str(out)]
    )
    assert code == 0
    data = json.loads((out / "montecarlo.json").read_text())
    assert data["tolerances"]["c2"] == 0.2 and data["n"] == 30
    code = main(
        ["region", "montecarlo", "--n", "30", "--tolerance", "table", *FAST, "--out", str(out)]
    )
    assert code == 2 and "[tolerance] table" in capsys.readouterr().err


def test_robust_design_through_a_sensor_suite(tmp_path, capsys, monkeypatch):
    """``robust-design --sensors camera``: gains and filter designed together for the
    suite (a short search here); the law it writes holds the nominal robot through the
    camera suite in the sampled nonlinear loop, a check the linear score does not make."""
    import numpy as np

    from equilibrist.sensors import SUITES, measurement
    from equilibrist.sim.controllers import ObserverFeedback
    from equilibrist.sim.held import held
    from equilibrist.sim.loop import simulate_loop
    from equilibrist.sim.options import Sampling

    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "d"
    argv = ["robust-design", "--sensors", "camera", "--tolerance", "0.1", "--n-train", "5"]
    assert main([*argv, "--maxiter", "40", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "robust-output gains k = " in printed and "for camera" in printed
    assert "keeps the shipped design" in printed  # the section 7 robot: shipped stays
    d = json.loads((out / "design.json").read_text())
    assert d["law"] == "robust-output" and d["sensors"]["name"] == "camera"
    assert d["rate"] == 100.0 and d["delay"] == 1 and d["outputs"] == ["alpha", "beta", "phi_dot"]
    p, suite = RobotParams(), SUITES["camera"]
    law = ObserverFeedback(
        p,
        d["gains"],
        rate=d["rate"],
        delay=d["delay"],
        outputs=tuple(d["outputs"]),
        measurement_std=np.array(d["measurement_std"]),
        process_std=d["process_std"],
        acceleration_std=np.array(d["acceleration_std"]),
    )
    b = simulate_loop(
        p,
        [0.01, 0, 0, 0, 0, 0],
        law,
        measurement=measurement(p, suite, rate=100.0, seed=2),
        duration=30.0,
        sampling=Sampling(rate=100.0, delay=1),
        save_every=10,
    )
    assert bool(held(b)["held"][0])


def test_a_stored_output_design_is_what_robust_output_uses(tmp_path, capsys, monkeypatch):
    """``robust-design --sensors`` for another robot stores the design where
    ``--controller robust-output`` finds it; a stored file edited afterwards is refused
    in one line, before anything is written."""
    from equilibrist.design.output_feedback import shipped_design, store_design, stored_design
    from equilibrist.errors import DesignError

    monkeypatch.setenv("EQUILIBRIST_CACHE", str(tmp_path / "cache"))
    other = RobotParams(M=2.2)
    robot = tmp_path / "robot.toml"
    robot.write_text(tomli_w.dumps({**other.to_dict(), "tolerance": {"c2": 0.05, "R": 0.05}}))
    sim = ["simulate", "--params", str(robot), "--controller", "robust-output"]
    sim += ["--sensors", "camera", "--no-plot", "--duration", "2"]
    assert main([*sim, "--out", str(tmp_path / "s0")]) == 2  # nothing stored yet
    assert "robust-design --sensors camera" in capsys.readouterr().err
    out = tmp_path / "d"
    argv = ["robust-design", "--sensors", "camera", "--params", str(robot), "--n-train", "5"]
    assert main([*argv, "--maxiter", "40", "--out", str(out)]) == 0
    assert "--controller robust-output uses it" in capsys.readouterr().out
    d = json.loads((out / "design.json").read_text())
    got = shipped_design(other, 100.0, 1)
    assert list(got.gains) == d["gains"] and got.process_std == d["process_std"]
    assert stored_design(other, 50.0, 1) is None  # another loop: not this design
    assert main([*sim, "--out", str(tmp_path / "s1")]) == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "s1" / "summary.json").read_text())
    law = summary["options"]["controller"]
    assert law["kind"] == "ObserverFeedback" and law["gains"] == d["gains"]
    # the stored file edited (gains flipped): the checksum refuses it, one line, no output
    path = next((tmp_path / "cache" / "robust").glob("output-*.json"))
    data = json.loads(path.read_text())
    data["design"]["gains"] = [-g for g in data["design"]["gains"]]
    path.write_text(json.dumps(data))
    capsys.readouterr()
    assert main([*sim, "--out", str(tmp_path / "s2")]) == 2
    err = capsys.readouterr().err
    assert "does not match its checksum" in err and err.count("\n") == 1
    assert not (tmp_path / "s2").exists()
    # a design that does not hold the nominal loop is never stored
    with pytest.raises(DesignError, match="not stable"):
        from dataclasses import replace

        store_design(other, replace(got, gains=tuple(-g for g in got.gains)))


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--sensors", "bogus"], "`--sensors` must be one of ideal"),
        (["--sensors", "noisy-state"], "a camera suite with one frame of latency"),
        (["--sensors", "camera", "--sampled"], "`--sampled` is not used with --sensors"),
    ],
)
def test_robust_design_suite_mistakes_are_one_line(tmp_path, capsys, argv, fragment):
    code = main(["robust-design", *argv, "--tolerance", "0.1", "--out", str(tmp_path / "d")])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and fragment in err, err
    assert not (tmp_path / "d").exists()
