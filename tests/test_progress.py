"""Progress through the stages of a long command (issue 22 item 17)."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from equilibrist.cli import main
from equilibrist.errors import ParameterError
from equilibrist.progress import Stages

WEIGHTS = {"design": 1.0, "robots": 3.0, "report": 1.0}


def _console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, force_terminal=True, width=160, color_system=None), buf


def test_the_bar_names_each_stage_and_counts_a_countable_one():
    console, buf = _console()
    with Stages(True, "experiment", WEIGHTS, console=console) as st:
        st.start("design")
        with st.stage("robots", total=4, unit="robots") as advance:
            for _ in range(4):
                advance()
        st.start("report")
    text = buf.getvalue()
    for n, name in enumerate(WEIGHTS, 1):
        assert f"experiment: {name} ({n}/3)" in text
    assert "4/4 robots" in text and "robots/s" in text and "ETA" in text
    assert st.seen == list(WEIGHTS)


def test_disabled_it_shows_nothing_and_still_records():
    console, buf = _console()
    with Stages(False, "demo", WEIGHTS, console=console) as st:
        for name in WEIGHTS:
            st.start(name)
    assert buf.getvalue() == "" and st.seen == list(WEIGHTS)
    assert set(st.seconds) == set(WEIGHTS) and all(v >= 0 for v in st.seconds.values())


def test_an_unknown_stage_or_weight_is_refused():
    with pytest.raises(ParameterError, match="one of the stages design, robots, report"):
        with Stages(False, "demo", WEIGHTS) as st:
            st.start("moon")
    with pytest.raises(ParameterError, match="`weights`"):
        Stages(False, "demo", {"a": 0.0})


def test_an_error_leaves_no_bar_behind():
    console, buf = _console()
    with pytest.raises(ParameterError):
        with Stages(True, "demo", WEIGHTS, console=console) as st:
            st.start("design")
            raise ParameterError("`x` must be > 0: -1")
    assert "done" not in buf.getvalue()  # the bar is taken away, not finished
    console, buf = _console()
    with Stages(True, "demo", WEIGHTS, console=console) as st:
        st.start("design")
    assert "demo: done" in buf.getvalue()


def test_a_manoeuvre_goes_through_its_stages(tmp_path, capsys, monkeypatch):
    import equilibrist.cli.manoeuvre as cm

    made: list[Stages] = []

    class Recording(Stages):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(cm, "Stages", Recording)
    argv = ["manoeuvre", "tilt", "--alpha", "0.002", "--hold", "0.3", "--no-plot"]
    assert main([*argv, "--no-progress", "--out", str(tmp_path / "o")]) == 0
    assert made[0].seen == list(cm.MANOEUVRE_STAGES) and not made[0].enabled
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("tilt: alpha = 0.002") and "{" not in first
