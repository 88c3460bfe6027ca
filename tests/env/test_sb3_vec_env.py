"""The SB3 VecEnv adapter and the batched residual wrapper."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import edt_gym  # noqa: F401
from baselines import DecouplingController
from edt_gym.sb3_vec_env import EDTVecEnv, ResidualVecEnv
from edt_gym.wrappers import ResidualWrapper

ENV_ID = "EDTDoublePendulum-v0"


def _dummy(n, wrap=None, **kwargs):
    def fn():
        env = gym.make(ENV_ID, **kwargs)
        return wrap(env) if wrap else env

    return DummyVecEnv([fn] * n)


def test_adapter_equals_dummy_vec_env_of_single_envs():
    kwargs = {"task": "track", "episode_orbits": 0.1, "observation_noise": 0.005}
    native, dummy = EDTVecEnv(4, **kwargs), _dummy(4, **kwargs)
    native.seed(11)
    dummy.seed(11)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(60):
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        o1, r1, d1, i1 = native.step(a)
        o2, r2, d2, i2 = dummy.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in np.nonzero(d1)[0]:
            ended += 1
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"]
    assert ended >= 4
    assert native.get_attr("dt") == [30.0] * 4 and native.env_is_wrapped(gym.Wrapper) == [False] * 4


def test_residual_vec_env_equals_the_single_residual_wrapper():
    base = DecouplingController(max_current=3.0)
    kwargs = {"max_current": 3.0, "episode_orbits": 0.1}
    native = ResidualVecEnv(EDTVecEnv(3, **kwargs), base, scale=0.7, observe_base=True)
    dummy = _dummy(3, wrap=lambda e: ResidualWrapper(e, base, scale=0.7, observe_base=True), **kwargs)
    native.seed(2)
    dummy.seed(2)
    np.testing.assert_allclose(native.reset(), dummy.reset(), rtol=0, atol=0)
    rng = np.random.default_rng(3)
    for _ in range(60):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        o1, r1, d1, i1 = native.step(a)
        o2, r2, d2, i2 = dummy.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in np.nonzero(d1)[0]:
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
    assert native.observation_space.shape == (13,)


def test_action_cost_subtracts_the_squared_clipped_action_and_leaves_the_monitor_alone():
    from stable_baselines3.common.vec_env import VecMonitor

    from edt_gym.sb3_vec_env import VecActionCost

    plain, shaped = (VecMonitor(EDTVecEnv(3)) for _ in range(2))
    shaped = VecActionCost(shaped, 2.5)
    plain.seed(7)
    shaped.seed(7)
    plain.reset()
    shaped.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1.5, 1.5, (3, 2)).astype(np.float32)  # partly outside [-1, 1]: the env clips too
        _, r0, _, _ = plain.step(a)
        _, r1, _, _ = shaped.step(a)
        c = np.clip(a.astype(np.float64), -1, 1)
        np.testing.assert_allclose(r0 - r1, 2.5 * (c**2).sum(axis=1), rtol=1e-6)
        assert np.all(r1 < r0)
    assert shaped.venv.episode_returns.tolist() == plain.episode_returns.tolist()  # the env's own returns
    for bad, err in (
        (-1.0, ValueError),
        (float("nan"), ValueError),
        (1e308, ValueError),  # gave reward -inf
        (True, TypeError),
        ("1", TypeError),
    ):
        with pytest.raises(err, match="weight"):
            VecActionCost(plain, bad)


def test_residual_vec_env_takes_numpy_scalars_and_names_a_bad_scale():
    base = DecouplingController(max_current=10.0)
    venv = ResidualVecEnv(EDTVecEnv(2), base, scale=np.float32(0.5))
    assert venv.scale == 0.5 and type(venv.scale) is float
    for bad, err in ((0.0, ValueError), (float("inf"), ValueError), ("0.5", TypeError), (True, TypeError)):
        with pytest.raises(err, match="scale"):
            ResidualVecEnv(EDTVecEnv(2), base, scale=bad)


def test_finished_tracking_episodes_report_their_reference_like_the_single_env():
    """The adapter's info of a finished "track" episode holds the reference model's final state (train.py's
    final error and success read it; without it they were n/a with ``--vec native``)."""
    native, dummy = EDTVecEnv(2, task="track", episode_orbits=0.05), _dummy(2, task="track", episode_orbits=0.05)
    native.seed(4)
    dummy.seed(4)
    native.reset()
    dummy.reset()
    for _ in range(200):
        _, _, d1, i1 = native.step(np.zeros((2, 2), np.float32))
        _, _, d2, i2 = dummy.step(np.zeros((2, 2), np.float32))
        if d1.any():
            break
    assert d1.any() and (d1 == d2).all()
    for k in np.nonzero(d1)[0]:
        np.testing.assert_array_equal(i1[k]["reference"], i2[k]["reference"])
