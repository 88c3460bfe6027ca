"""Trained agents saved by ``train.py``, loaded as policies on the raw environment.

``train.py`` saves ``NAME.zip`` (the SB3 model) and beside it ``NAME.json``
(the config: algorithm, scenario and environment arguments, residual base,
scale, whether the base action is observed, the observation-normalisation
statistics file).  :func:`load_agent` rebuilds the whole chain -- base
controller, residual combination, normalisation -- so that the agent acts on
the *unwrapped* environment's observations like every other policy and
``edt-eval env --policy NAME.zip`` evaluates it exactly like the baselines.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from baselines.decoupling import DecouplingController
from baselines.model_following import ModelFollowingController
from edt_gym.wrappers import combine_actions

__all__ = [
    "RESIDUAL_BASES",
    "TrainedAgent",
    "checkpoint_vecnormalize_path",
    "config_path",
    "load_agent",
    "make_base_policy",
]

RESIDUAL_BASES = ("none", "decoupling", "model-following")


def make_base_policy(name: str, max_current: float):
    """The residual base controller by name (nominal paper model), for an env with ``max_current`` (A)."""
    if name == "decoupling":
        return DecouplingController(max_current=max_current)
    if name == "model-following":
        return ModelFollowingController(max_current=max_current)
    raise ValueError(f"unknown residual base {name!r}; choose from {', '.join(RESIDUAL_BASES[1:])}")


def config_path(model_path: str | Path) -> Path:
    """The config of a saved model: ``NAME.json`` beside ``NAME.zip``; for a checkpoint
    (``RUN/checkpoints/model_<N>_steps.zip``, which has none of its own) the run's ``RUN/model.json``."""
    path = Path(model_path)
    own = path.with_suffix(".json")
    if own.is_file() or path.parent.name != "checkpoints":
        return own
    return path.parent.parent / "model.json"


def checkpoint_vecnormalize_path(checkpoint: str | Path) -> Path:
    """SB3 CheckpointCallback's statistics file beside ``model_<N>_steps.zip``: ``model_vecnormalize_<N>_steps.pkl``."""
    path = Path(checkpoint)
    return path.with_name(path.name.replace("model_", "model_vecnormalize_", 1).replace(".zip", ".pkl"))


class TrainedAgent:
    """A trained SB3 model with its residual base and normalisation, as an SB3-style policy.

    Args:
        model: the loaded SB3 model.
        config: the config dict saved by ``train.py``.
        obs_normalizer: a ``VecNormalize`` (statistics only) or None.
    """

    def __init__(self, model: Any, config: dict[str, Any], obs_normalizer: Any = None) -> None:
        self.model = model
        self.config = config
        self.obs_normalizer = obs_normalizer
        residual = config["residual"]
        self.base = None if residual == "none" else make_base_policy(residual, config["env_kwargs"]["max_current"])
        self.scale = float(config.get("residual_scale", 1.0))
        self.observe_base = bool(config.get("observe_base", False))

    def reset(self) -> None:
        if self.base is not None:
            self.base.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        base = None
        model_obs = obs
        if self.base is not None:
            base, _ = self.base.predict(obs)
            if self.observe_base:
                model_obs = np.concatenate([obs, base], axis=-1).astype(np.float32)
        if self.obs_normalizer is not None:
            model_obs = self.obs_normalizer.normalize_obs(model_obs).astype(np.float32)
        action, _ = self.model.predict(model_obs, deterministic=deterministic)
        if base is not None:
            action, _ = combine_actions(base, action, self.scale)
        return np.asarray(action, dtype=np.float32), None


def load_agent(path: str | Path) -> TrainedAgent:
    """Load ``NAME.zip`` and its ``NAME.json`` config (``ValueError`` with a clear message if either is missing)."""
    from stable_baselines3 import PPO, SAC, TD3

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no model file {str(path)!r}")
    cfg_file = config_path(path)
    if not cfg_file.is_file():
        raise ValueError(f"model {str(path)!r} has no config {str(cfg_file)!r} beside it (saved by train.py)")
    config = json.loads(cfg_file.read_text())
    algos = {"sac": SAC, "td3": TD3, "ppo": PPO}
    if config.get("algo") not in algos:
        raise ValueError(f"config {str(cfg_file)!r} names an unknown algorithm {config.get('algo')!r}")
    model = algos[config["algo"]].load(path, device="cpu")
    normalizer = None
    if config.get("vecnormalize"):
        stats = path.parent / config["vecnormalize"]
        if path.parent.name == "checkpoints":  # CheckpointCallback's statistics of that checkpoint
            stats = checkpoint_vecnormalize_path(path)
        with stats.open("rb") as fh:
            normalizer = pickle.load(fh)  # statistics only; no venv is needed to normalise observations
        normalizer.training = False
    return TrainedAgent(model, config, normalizer)
