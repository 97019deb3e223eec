"""Recordings shared by the viz tests: the saturated slow design of section 7.

They are made here with scipy's ``solve_ivp`` on the model (1.6) + (4.1) under the
voltage law (4.5), so the viz tests depend on neither the simulator nor each other.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from equilibrist import RobotParams
from equilibrist.design.paper import paper_slow_gains
from equilibrist.model.dynamics import rhs

#: State components the gains act on: (alpha, beta, alpha', beta', phi').
REDUCED = [0, 1, 3, 4, 5]


def saturated_voltage(p: RobotParams, k: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The law (4.5), u = clip(k . x, -u0, u0), written here in numpy on purpose."""
    return np.clip(x @ k, -p.u0, p.u0)


@lru_cache(maxsize=8)
def slow_run(
    alpha0: float = 0.003, t_end: float = 6.0, n: int = 601
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, states, u)`` of the saturated slow design from alpha = ``alpha0``, at rest."""
    p = RobotParams()
    k = paper_slow_gains(p)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        return rhs(p, x, saturated_voltage(p, k, x[REDUCED]))

    x0 = [alpha0, 0.0, 0.0, 0.0, 0.0, 0.0]
    t_eval = np.linspace(0.0, t_end, n)
    sol = solve_ivp(f, (0.0, t_end), x0, t_eval=t_eval, rtol=1e-9, atol=1e-11)
    assert sol.success, sol.message
    states = sol.y.T.copy()
    u = saturated_voltage(p, k, states[:, REDUCED])
    for a in (states, u):
        a.setflags(write=False)
    return sol.t, states, u


def test_slow_run_balances_and_saturates_briefly():
    """The demo recording is worth showing: it saturates (4.5) yet stays upright."""
    p = RobotParams()
    _, states, u = slow_run(0.003, 10.0, 1001)
    assert np.max(np.abs(states[:, 0])) < 0.01
    saturated = np.abs(u) >= p.u0 * (1 - 1e-9)
    assert 0.0 < saturated.mean() < 0.5
    assert abs(states[-1, 0]) < 1e-3


def artifact_dir(tmp_path) -> Path:
    """Folder for files a person may want to look at: $EQUILIBRIST_ARTIFACTS or tmp_path."""
    env = os.environ.get("EQUILIBRIST_ARTIFACTS")
    if not env:
        return tmp_path
    folder = Path(env)
    folder.mkdir(parents=True, exist_ok=True)
    return folder
