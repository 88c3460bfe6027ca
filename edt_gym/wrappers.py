"""Residual learning on top of a base controller.

:class:`ResidualWrapper` turns any environment with the normalised
``Box(-1, 1, (2,))`` action of EDTDoublePendulum-v0 into one whose action is a
*residual* added to a base policy's action:

    applied = clip(base + scale * clip(residual, -1, 1), -1, 1)

in normalised action units.  ``base_policy`` is anything with SB3's
``predict(observation, state=None, episode_start=None, deterministic=True)``:
the baselines of :mod:`baselines` or a trained SB3 model.  The base acts on
the wrapped environment's own observation (noise included).

With ``observe_base=True`` the base action that will be applied at the next
step is appended to the observation (two entries in [-1, 1]).  It is a
deterministic function of the observation, so it adds no information, but it
hands the network the nonlinear (and, under saturation, clipped) decoupling
law directly.  On the ``saturated`` scenario (README, "Residual RL"; one
100k-step SAC run each) the two variants ended level: observing the base gave
a 6 % better held-out return and a 12 % worse final error.  The default and
the shipped agent use ``observe_base=False``, the smaller network input.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from edt_gym.config import check_observation_layout
from edt_gym.physics.validation import real

__all__ = ["ResidualWrapper", "combine_actions", "with_base_action_space"]


def combine_actions(base: np.ndarray, residual: np.ndarray, scale: float) -> tuple[np.ndarray, bool]:
    """clip(base + scale * clip(residual, -1, 1), -1, 1) and whether that sum saturated (any |entry| > 1)."""
    total = np.asarray(base, dtype=np.float64) + scale * np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return np.clip(total, -1.0, 1.0).astype(np.float32), bool(np.any(np.abs(total) > 1.0))


def with_base_action_space(space: spaces.Box) -> spaces.Box:
    """The observation space ``space`` with the two base-action entries in [-1, 1] appended."""
    return spaces.Box(
        np.concatenate([space.low, -np.ones(2, np.float32)]),
        np.concatenate([space.high, np.ones(2, np.float32)]),
        dtype=np.float32,
    )


class ResidualWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Residual action on top of ``base_policy`` (see the module docstring).

    Args:
        env: an environment with action space ``Box(-1, 1, (2,), float32)``.
        base_policy: an object with SB3's ``predict``.
        scale: residual authority in normalised action units (> 0).
        observe_base: append the base action to the observation.

    ``info`` of ``step`` carries ``base_action``, ``residual_action``,
    ``applied_action`` (normalised units) and ``saturated`` (the sum left
    [-1, 1] and was clipped).
    """

    def __init__(self, env: gym.Env, base_policy: Any, scale: float = 0.5, observe_base: bool = False) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, base_policy=base_policy, scale=scale, observe_base=observe_base)
        gym.Wrapper.__init__(self, env)
        space = env.action_space
        if not (
            isinstance(space, spaces.Box)
            and space.shape == (2,)
            and np.all(space.low == -1)
            and np.all(space.high == 1)
        ):
            raise ValueError(f"env must have the normalised action space Box(-1, 1, (2,)), got {space}")
        if not callable(getattr(base_policy, "predict", None)):
            raise TypeError(f"base_policy must have an SB3-style predict method, got {type(base_policy).__name__}")
        self.scale = real("scale", scale, gt=0.0, why="residual authority in normalised action units")
        config = getattr(env.unwrapped, "config", None)
        if config is not None:  # a base law built for another observation layout cannot read this env's
            check_observation_layout(base_policy, config, "base_policy")
        self.base_policy = base_policy
        self.observe_base = bool(observe_base)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        if self.observe_base:
            self.observation_space = with_base_action_space(env.observation_space)
        self._base = np.zeros(2, dtype=np.float32)

    def _base_action(self, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        action, _ = self.base_policy.predict(obs, episode_start=np.array([episode_start]), deterministic=True)
        action = np.asarray(action, dtype=np.float32).reshape(2)
        return np.clip(action, -1.0, 1.0)

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self._base]).astype(np.float32) if self.observe_base else obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if hasattr(self.base_policy, "reset"):
            self.base_policy.reset()
        self._base = self._base_action(obs, True)
        info["base_action"] = self._base.copy()
        return self._observe(obs), info

    def step(self, action: np.ndarray):
        residual = np.asarray(action, dtype=np.float64)
        if residual.shape != (2,):
            raise ValueError(f"action (the residual) must have shape (2,), got {residual.shape}")
        if not np.isfinite(residual).all():
            raise ValueError(f"action (the residual) must be finite, got {residual}")
        base = self._base
        applied, saturated = combine_actions(base, residual, self.scale)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["base_action"] = base.copy()
        info["residual_action"] = np.clip(residual, -1.0, 1.0).astype(np.float32)
        info["applied_action"] = applied
        info["saturated"] = saturated
        self._base = self._base_action(obs, False)
        return self._observe(obs), reward, terminated, truncated, info
