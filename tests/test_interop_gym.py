"""Gymnasium adapter: API check, determinism, vector = N singles, the paper's policy."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.analysis.stabilizability import alpha_range
from equilibrist.design.paper import paper_slow_gains

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import SyncVectorEnv  # noqa: E402

from equilibrist.interop.gym import (  # noqa: E402
    ENV_ID,
    EquilibristEnv,
    EquilibristVectorEnv,
    register_envs,
)

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)

#: check_env's advice that does not apply: the action is a voltage in +-u0 by design
#: (the issue asks for it), and the measured state has no natural bound.
_EXPECTED_ADVICE = ("symmetric and normalized", "observation space minimum", "maximum value")


def _check(env) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    unexpected = [
        str(w.message) for w in caught if not any(a in str(w.message) for a in _EXPECTED_ADVICE)
    ]
    assert not unexpected, unexpected


def _episode(env, seed: int, policy, max_steps: int | None = None):
    obs, info = env.reset(seed=seed)
    rows = [obs]
    rewards, infos = [], [info]
    for _ in range(max_steps or 10**9):
        obs, r, term, trunc, info = env.step(policy(obs))
        rows.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(rows), np.array(rewards), infos, term, trunc


def _slow(obs):
    return np.clip(np.atleast_1d(obs @ K_SLOW), -PAPER.u0, PAPER.u0)


@pytest.mark.parametrize(
    "kwargs", [{}, {"observation_noise": 1e-4}, {"control_rate": 100.0, "substeps": 10}]
)
def test_check_env(kwargs):
    # through make, so that the env has a spec and check_env also tries render modes
    _check(gym.make(ENV_ID, **kwargs).unwrapped)


def test_registered_and_checked_through_make():
    register_envs()  # idempotent
    env = gym.make(ENV_ID, render_mode="rgb_array")
    assert isinstance(env.unwrapped, EquilibristEnv)
    _check(env.unwrapped)
    frame = env.unwrapped.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 0
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, EquilibristVectorEnv) and venv.num_envs == 3


@pytest.mark.parametrize("noise", [0.0, 1e-4])
def test_same_seed_same_run(noise):
    def rand_policy(rng):
        return lambda obs: _slow(obs) + rng.uniform(-1, 1, 1)

    runs = [
        _episode(
            EquilibristEnv(observation_noise=noise), 7, rand_policy(np.random.default_rng(1)), 300
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    other = _episode(EquilibristEnv(observation_noise=noise), 8, _slow, 300)
    assert not np.array_equal(runs[0][0][0], other[0][0])


def test_paper_slow_controller_balances_every_episode():
    """u = k . obs with the section 7 calm gains survives the full episode, any seed."""
    env = EquilibristEnv()
    for seed in range(5):
        obs, rewards, infos, term, trunc = _episode(env, seed, _slow)
        assert trunc and not term, infos[-1]
        assert len(rewards) == env.max_episode_steps == 2500
        assert infos[-1]["outcome"] == "timeout" and math.isclose(infos[-1]["time"], 10.0)
        assert np.abs(obs[:, 0]).max() < 0.01
        assert rewards.min() > 0.9  # upright, and far from full voltage


def test_no_control_falls_and_terminates():
    _, _, infos, term, trunc = _episode(EquilibristEnv(), 0, lambda o: np.zeros(1))
    assert term and not trunc
    assert infos[-1]["outcome"] in {"floor", "fallen", "lift", "slip"}
    assert infos[-1]["time"] < 10.0


def test_reward_is_the_documented_formula():
    env = EquilibristEnv(voltage_weight=0.25, alpha_weight=2.0)
    env.reset(seed=0, options={"state": [0.01, 0, 0, 0, 0, 0]})
    _, r, *_ = env.step(np.array([30.0]))  # clipped to u0
    assert env._u == PAPER.u0
    expected = 1.0 - 2.0 * (env.state[0] / alpha_range(PAPER)) ** 2 - 0.25
    assert r == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("noise", [0.0, 1e-5])
def test_vector_env_equals_sync_vector_of_single_envs(noise):
    """Step for step, including autoresets after falls and time limits."""
    n = 6
    kwargs = {"duration": 1.0, "initial_scale": 2e-3, "observation_noise": noise}
    vec = EquilibristVectorEnv(n, **kwargs)
    ref = SyncVectorEnv([lambda: EquilibristEnv(**kwargs) for _ in range(n)])
    obs_v, info_v = vec.reset(seed=11)
    obs_r, info_r = ref.reset(seed=11)
    np.testing.assert_array_equal(obs_v, obs_r)
    assert info_v.keys() == info_r.keys()
    for key in info_r:
        np.testing.assert_array_equal(info_v[key], info_r[key])
    controlled = np.arange(n) % 2 == 0  # the others get full voltage and fall
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(400):
        actions = np.where(controlled, np.clip(obs_v @ K_SLOW, -12, 12), 12.0)[:, None]
        out_v = vec.step(actions)
        out_r = ref.step(actions)
        for a, b in zip(out_v[:4], out_r[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        assert out_v[4].keys() == out_r[4].keys()
        for key in out_r[4]:
            np.testing.assert_array_equal(out_v[4][key], out_r[4][key])
        ends["terminated"] += int(out_v[2].sum())
        ends["truncated"] += int(out_v[3].sum())
        obs_v = out_v[0]
    assert ends["terminated"] >= 3 and ends["truncated"] >= 3, ends


def test_invalid_arguments():
    with pytest.raises(ParameterError, match="`render_mode`"):
        EquilibristEnv(render_mode="human")
    with pytest.raises(ParameterError, match="`initial_scale`"):
        EquilibristEnv(initial_scale=-1.0)
    with pytest.raises(ParameterError, match="`control_rate`"):
        EquilibristEnv(control_rate=0.0)
    env = EquilibristEnv()
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="`action` must be finite"):
        env.step(np.array([np.nan]))
    with pytest.raises(ParameterError, match=r"`options\['state'\]`"):
        env.reset(options={"state": [0.0, 0.0]})
    with pytest.raises(ParameterError, match="`num_envs`"):
        EquilibristVectorEnv(0)
