"""Stable-Baselines3 ``VecEnv`` adapter over the native vector environment, and its residual wrapper.

SB3 does not accept Gymnasium vector environments.  :class:`EDTVecEnv` runs
:class:`edt_gym.vector_env.EDTDoublePendulumVectorEnv` in ``SAME_STEP``
autoreset mode and speaks SB3's protocol: ``reset() -> obs``,
``step_wait() -> (obs, rewards, dones, infos)`` with one info dict per
environment, ``terminal_observation`` and ``TimeLimit.truncated`` set where an
episode ended (plus ``termination`` with the reason, as in the single
environment).  Seeding follows SB3: ``seed(s)`` makes the next ``reset`` seed
environment i with ``s + i`` -- the native vector environment's own rule, so
environment i is the single environment reset with ``s + i``.

:class:`ResidualVecEnv` is :class:`edt_gym.wrappers.ResidualWrapper` for a
whole batch: the base policy's ``predict`` is called once per step on all
observations.  :class:`VecActionCost` is a training-only reward shaping: a
penalty on the squared normalised agent action (the residual, for residual
agents).  This module imports SB3; the physics and the environments do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from edt_gym.config import EnvConfig, check_observation_layout
from edt_gym.physics.validation import real
from edt_gym.transition import STATUS_NAMES
from edt_gym.vector_env import EDTDoublePendulumVectorEnv
from edt_gym.wrappers import combine_actions, with_base_action_space

__all__ = ["EDTVecEnv", "ResidualVecEnv", "VecActionCost"]


class EDTVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` EDT environments stepped by the batched kernel.

    Args:
        num_envs: number of environments.
        config: the environments' :class:`edt_gym.config.EnvConfig` (e.g. a scenario's ``config``), or None:
        **kwargs: then the single environment's arguments (e.g. a scenario's ``env_kwargs()``); not both.
    """

    def __init__(self, num_envs: int, config: EnvConfig | None = None, **kwargs: Any) -> None:
        self.venv = EDTDoublePendulumVectorEnv(
            num_envs, autoreset_mode=AutoresetMode.SAME_STEP, config=config, **kwargs
        )
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.nonzero(dones)[0]:
            d = infos[i]
            d["terminal_observation"] = info["final_obs"][i]
            d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            d["termination"] = STATUS_NAMES.get(int(info["status"][i]))
            d["state"] = info["state"][i]
            if "reference" in info:  # tracking: the reference model's final state (final error, success)
                d["reference"] = info["reference"][i]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return list(self.venv.render() or [None] * self.num_envs)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError("the native vector environment's attributes are shared and read-only")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))


class ResidualVecEnv(VecEnvWrapper):
    """Residual actions on top of a batched base policy (the batch form of ``ResidualWrapper``).

    Args:
        venv: an SB3 VecEnv with the normalised action space ``Box(-1, 1, (2,))``.
        base_policy: an object with SB3's ``predict`` accepting a batch of observations.
        scale: residual authority in normalised action units.
        observe_base: append the base action to the observation.
    """

    def __init__(self, venv: VecEnv, base_policy: Any, scale: float = 0.5, observe_base: bool = False) -> None:
        scale = real("scale", scale, gt=0.0, why="residual authority in normalised action units")
        inner = getattr(venv, "unwrapped", venv)  # EDTVecEnv under SB3's wrappers
        config = getattr(getattr(inner, "venv", None), "config", None)
        if isinstance(config, EnvConfig):  # a base law built for another observation layout cannot read these
            check_observation_layout(base_policy, config, "base_policy")
        obs_space = with_base_action_space(venv.observation_space) if observe_base else venv.observation_space
        super().__init__(venv, observation_space=obs_space, action_space=spaces.Box(-1.0, 1.0, (2,), np.float32))
        self.base_policy = base_policy
        self.scale = float(scale)
        self.observe_base = bool(observe_base)
        self._base = np.zeros((venv.num_envs, 2), np.float32)

    def _predict(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.base_policy.predict(obs, deterministic=True)
        return np.clip(np.asarray(action, np.float32).reshape(-1, 2), -1.0, 1.0)

    def _observe(self, obs: np.ndarray, base: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, base], axis=-1).astype(np.float32) if self.observe_base else obs

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._base = self._predict(obs)
        return self._observe(obs, self._base)

    def step_async(self, actions: np.ndarray) -> None:
        residual = np.asarray(actions, dtype=np.float64)
        if residual.shape != (self.num_envs, 2) or not np.isfinite(residual).all():
            raise ValueError(f"actions (residuals) must be finite with shape ({self.num_envs}, 2)")
        applied, _ = combine_actions(self._base, residual, self.scale)
        self.venv.step_async(applied)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.observe_base:
            for i in np.nonzero(dones)[0]:
                final = infos[i]["terminal_observation"]
                infos[i]["terminal_observation"] = self._observe(final, self._predict(final[None])[0])
        self._base = self._predict(obs)
        return self._observe(obs, self._base), rewards, dones, infos


#: Largest weight of :class:`VecActionCost` (per squared normalised action; reward units per step).
MAX_ACTION_COST_WEIGHT = 1.0e6


class VecActionCost(VecEnvWrapper):
    """Training-only shaping: subtract ``weight * sum(clip(action, -1, 1) ** 2)`` from every reward.

    The action is the agent's own (normalised): for a residual agent the residual, so a positive weight
    makes the residual vanish where the base law alone is as good -- near the equilibrium, where the
    quadratic reward is nearly flat and a noisy observation would otherwise drive an unpenalised
    residual.  It sits outside the monitors, whose episode returns stay the environment's own.
    """

    def __init__(self, venv: VecEnv, weight: float) -> None:
        weight = real(
            "weight",
            weight,
            ge=0.0,
            le=MAX_ACTION_COST_WEIGHT,
            why="penalty per squared normalised action (the environment's per-step cost is capped at 100; "
            "larger weights only swamp it, and 1e308 overflowed the reward to -inf)",
        )
        super().__init__(venv)
        self.weight = weight
        self._cost = np.zeros(venv.num_envs)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        self._cost = self.weight * np.sum(a * a, axis=1)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards - self._cost.astype(rewards.dtype), dones, infos
