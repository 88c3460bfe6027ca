"""ResidualWrapper: arithmetic, clipping and info on a stub env; equivalence with the base on the real env."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import edt_gym  # noqa: F401
from baselines import DecouplingController, ModelFollowingController
from edt_gym.wrappers import ResidualWrapper, combine_actions


class EchoEnv(gym.Env):
    """Observation = the last applied action and a step counter; reward = the sum of the action."""

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self):
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.steps = 0
        self.applied = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return np.zeros(3, np.float32), {}

    def step(self, action):
        self.steps += 1
        self.applied.append(np.array(action))
        obs = np.array([action[0], action[1], self.steps], np.float32)
        return obs, float(np.sum(action)), False, self.steps >= 5, {}


class ObsBase:
    """Base policy whose action depends on the observation: (0.8, -0.3) + 0.1 * step counter."""

    def __init__(self):
        self.calls = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls.append(np.array(observation))
        k = float(np.asarray(observation)[2])
        return np.array([0.8 + 0.01 * k, -0.3], np.float32), None


def test_arithmetic_clipping_and_info():
    env = ResidualWrapper(EchoEnv(), ObsBase(), scale=0.5)
    _, info = env.reset(seed=0)
    np.testing.assert_allclose(info["base_action"], [0.8, -0.3])
    _, reward, _, _, info = env.step(np.array([0.5, 0.5], np.float32))
    # 0.8 + 0.25 = 1.05 -> 1 (saturated); -0.3 + 0.25 = -0.05
    np.testing.assert_allclose(info["applied_action"], [1.0, -0.05], rtol=1e-6)
    np.testing.assert_allclose(env.unwrapped.applied[-1], [1.0, -0.05], rtol=1e-6)
    assert info["saturated"] is True
    np.testing.assert_allclose(info["base_action"], [0.8, -0.3])
    np.testing.assert_allclose(info["residual_action"], [0.5, 0.5])
    assert reward == pytest.approx(0.95)
    # the next base action is computed on the new observation (step counter 1)
    _, _, _, _, info = env.step(np.array([-3.0, 0.0], np.float32))  # residual clipped to -1 first
    np.testing.assert_allclose(info["base_action"], [0.81, -0.3], rtol=1e-6)
    np.testing.assert_allclose(info["residual_action"], [-1.0, 0.0])
    np.testing.assert_allclose(info["applied_action"], [0.31, -0.3], rtol=1e-6)
    assert info["saturated"] is False


def test_combine_actions_batched():
    applied, saturated = combine_actions(np.array([[0.9, 0.0], [0.1, -0.2]]), np.array([[1.0, 0.0], [0.0, 0.0]]), 0.2)
    np.testing.assert_allclose(applied, [[1.0, 0.0], [0.1, -0.2]], rtol=1e-6)
    assert saturated


def test_observe_base_appends_the_next_base_action():
    env = ResidualWrapper(EchoEnv(), ObsBase(), scale=1.0, observe_base=True)
    assert env.observation_space.shape == (5,)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[3:], [0.8, -0.3])
    obs, *_, info = env.step(np.zeros(2, np.float32))
    np.testing.assert_allclose(obs[3:], [0.81, -0.3], rtol=1e-6)
    _, *_, info = env.step(np.zeros(2, np.float32))
    np.testing.assert_allclose(info["applied_action"], [0.81, -0.3], rtol=1e-6)  # what was observed is applied


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.zeros(3)])
def test_bad_residual_raises_without_stepping(bad):
    stub = EchoEnv()
    env = ResidualWrapper(stub, ObsBase())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="residual"):
        env.step(bad)
    assert stub.steps == 0


def test_bad_construction():
    with pytest.raises(ValueError, match="scale"):
        ResidualWrapper(EchoEnv(), ObsBase(), scale=0.0)
    with pytest.raises(TypeError, match="predict"):
        ResidualWrapper(EchoEnv(), object())
    wide = EchoEnv()
    wide.action_space = spaces.Box(-2.0, 2.0, (2,), np.float32)
    with pytest.raises(ValueError, match="action space"):
        ResidualWrapper(wide, ObsBase())


@pytest.mark.parametrize("observe_base", [False, True])
@pytest.mark.parametrize("task", ["stabilize", "track"])
def test_check_env_passes(task, observe_base):
    base = DecouplingController() if task == "stabilize" else ModelFollowingController()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the one expected notice: check_env is being given a wrapper (which is the point here)
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
        env = ResidualWrapper(gym.make("EDTDoublePendulum-v0", task=task).unwrapped, base, 0.5, observe_base)
        check_env(env)
        sb3_check_env(env)


def test_zero_residual_reproduces_the_base_rollout_exactly():
    base = DecouplingController(max_current=3.0)
    plain = gym.make("EDTDoublePendulum-v0", max_current=3.0)
    wrapped = ResidualWrapper(gym.make("EDTDoublePendulum-v0", max_current=3.0), base, scale=1.0)
    obs, _ = plain.reset(seed=42)
    wobs, _ = wrapped.reset(seed=42)
    done = False
    while not done:
        np.testing.assert_array_equal(obs, wobs)
        action, _ = base.predict(obs)
        obs, r, te, tr, info = plain.step(action)
        wobs, wr, wte, wtr, winfo = wrapped.step(np.zeros(2, np.float32))
        assert r == wr and te == wte and tr == wtr
        np.testing.assert_array_equal(info["state"], winfo["state"])
        done = te or tr
