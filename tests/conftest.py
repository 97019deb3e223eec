"""Shared fixtures, command-line helpers and Hypothesis strategies."""

from __future__ import annotations

import contextlib
import signal

import numpy as np
import pytest
from hypothesis import strategies as st

from equilibrist import RobotParams

#: Section 7 robot (the paper's numbers are for it).
PAPER = RobotParams()


def run_cli(capsys, *argv: object) -> tuple[int, str, str]:
    """Run the command line in this process: (exit code, stdout, stderr)."""
    from equilibrist.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code: int, out: str, err: str, *fragments: str, quiet: bool = False) -> str:
    """The one line of a refused command, checked: exit code 2, no traceback, a single
    line on stderr that starts with ``equilibrist: error:`` and holds every fragment,
    nothing written (no ``wrote`` on stdout; with ``quiet``, nothing on stdout at all)."""
    assert code == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("equilibrist: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "wrote" not in out, out
    if quiet:
        assert out == "", out
    return lines[0]


@pytest.fixture
def params() -> RobotParams:
    return RobotParams()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20021213)


def scaled_robots(rng: np.random.Generator, n: int) -> list[RobotParams]:
    """Section 7 robot with every parameter scaled by a random factor in [0.5, 2]."""
    import dataclasses

    out = []
    for _ in range(n):
        kw = {
            f.name: getattr(PAPER, f.name) * rng.uniform(0.5, 2.0)
            for f in dataclasses.fields(PAPER)
        }
        out.append(RobotParams(**kw))
    return out


def _pos(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def robots(draw) -> RobotParams:
    """Physically plausible robots over a wide range (masses 0.1-50 kg, sizes cm-m)."""
    J_m = draw(_pos(1e-4, 1.0))
    J_u = draw(_pos(1e-6, 1e-2))
    gamma_star = -J_m / J_u
    # keep gamma away from gamma* by more than the validation threshold
    gamma = draw(
        _pos(-100.0, 100.0).filter(lambda gm: abs(gm - gamma_star) > 0.01 * abs(gamma_star))
    )
    return RobotParams(
        l=draw(_pos(0.05, 3.0)),
        a=draw(_pos(0.01, 3.0)),
        J_u=J_u,
        J_m=J_m,
        R=draw(_pos(0.01, 0.5)),
        M=draw(_pos(0.1, 50.0)),
        c1=draw(_pos(0.01, 10.0)) * draw(st.sampled_from([-1.0, 1.0])),
        J=draw(_pos(1e-3, 10.0)),
        m0=draw(_pos(0.1, 50.0)),
        u0=draw(_pos(1.0, 100.0)),
        c2=draw(_pos(0.0, 5.0)),
        J0=draw(_pos(1e-5, 1.0)),
        gamma=gamma,
        m=draw(_pos(0.1, 50.0)),
        g=draw(_pos(1.0, 25.0)),
    )


@contextlib.contextmanager
def hang_guard(seconds: float = 300.0):
    """Fail a block that never returns (a hang), after a generous ``seconds``.

    This is a hang guard, not a speed assertion: tests never assert wall-clock budgets
    (speed is measured in benchmarks/). Pick ``seconds`` far beyond what a loaded
    machine needs, so only a block that would wait forever trips it.
    """

    def _trip(signum, frame):
        raise TimeoutError(f"hang guard: the block did not return within {seconds:g} s")

    old = signal.signal(signal.SIGALRM, _trip)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
