"""What a run will cost (equilibrist.budget): a run beyond the machine is refused before
any work, with the estimate, and leaves nothing behind."""

from __future__ import annotations

import pytest

from .conftest import hang_guard, one_line_error, run_cli


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (
            ["region", "slice", "--x", "alpha:-0.01:0.01:10000", "--y", "beta:-0.2:0.2:10000"],
            "`--x` x `--y` = 100000000 needs",
        ),
        (["region", "montecarlo", "--n", "1e8"], "`--n` = 100000000"),
        (["region", "montecarlo", "--n", "1e6", "--max-hours", "0.01"], "more than --max-hours"),
        (["compare", "--n-box-loop", "1e8"], "`--n-box-loop` = 100000000"),
        (["compare", "--n-box-loop", "100000", "--max-hours", "1"], "would take"),
    ],
)
def test_runs_beyond_the_machine_are_refused_with_the_estimate(tmp_path, capsys, argv, fragment):
    # refused from the estimate: a run that started would take hours, which the hang guard
    # (not a speed assertion) turns into a failure
    with hang_guard(300):
        argv = [*argv, "--out", str(tmp_path / "o"), "--no-progress"]
        one_line_error(*run_cli(capsys, *argv), fragment)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["robust", "--n", "1e8"], "100,000,000 of `--n` and 6 x 1,000 of `--sweep-n`"),
        (["robust", "--sweep-n", "1e7"], "2,000 of `--n` and 6 x 10,000,000 of `--sweep-n`"),
        # 18.6 GiB: refused for memory below 37 GiB free, else for time (days of work)
        (["compare", "--n-box", "1e8"], "`--n-box`"),
        (["compare", "--n-box", "1e7", "--max-hours", "1"], "`--n-box` x `--duration`"),
        (["compare", "--tolerance", "0.1", "--robust-n", "1e7"], "of `--robust-n`"),
        # the sensor-suite analysis draws all its robots at once (it used to start)
        (["robust", "--sensors", "camera", "--n", "1e8"], "100,000,000 of `--n`, 2048 bytes"),
        (["robust", "--sensors", "camera", "--n", "1e10"], "`--n` must be in [1, 1e+08]"),
    ],
)
def test_budget_refusals_name_the_command_line_option(tmp_path, capsys, argv, fragment):
    # the refusal names the option the user typed (`--n`), never the API's field (`n`),
    # and the option whose value is to blame (not --n-box-loop for a large --n-box)
    with hang_guard(300):
        argv = [*argv, "--out", str(tmp_path / "o"), "--no-progress"]
        line = one_line_error(*run_cli(capsys, *argv), fragment)
    assert "`n`" not in line and "`robust_n`" not in line and "--n-box-loop" not in line
    assert not (tmp_path / "o").exists()


def test_the_compare_api_refuses_its_robust_section_before_any_row(tmp_path):
    # the robots of the robustness section are checked with the other inputs, not
    # after the rows have run for minutes (cache_dir stays empty)
    from equilibrist import RobotParams
    from equilibrist.compare import compare
    from equilibrist.errors import ParameterError
    from equilibrist.tolerance import uniform_tolerances

    with hang_guard(300), pytest.raises(ParameterError, match="of `robust_n`"):
        compare(
            RobotParams(),
            controllers=["lqr"],
            tolerances=uniform_tolerances(0.1, ("m", "M")),
            robust_n=10**8,
            cache_dir=tmp_path / "rows",
        )
    assert not (tmp_path / "rows").exists()


def test_the_feedback_api_refuses_robots_beyond_memory(monkeypatch):
    from equilibrist import RobotParams, budget
    from equilibrist.errors import ParameterError
    from equilibrist.robust.feedback import feedback_analysis
    from equilibrist.sensors import resolve_suite
    from equilibrist.tolerance import uniform_tolerances

    monkeypatch.setattr(budget, "available_memory", lambda: 8 << 20)  # 8 MiB free
    with hang_guard(300), pytest.raises(ParameterError, match=r"20,000 of `n`, 2048 bytes"):
        feedback_analysis(
            RobotParams(), uniform_tolerances(0.1, ("m",)), resolve_suite("camera"), n=20_000
        )
