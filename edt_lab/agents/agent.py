"""The trained agent: a bundle loaded as data (:func:`load_agent`) and acting through SB3's predict protocol
(:class:`TrainedAgent`); its writer (:func:`save_bundle`).

:func:`load_agent` rebuilds the whole chain -- the config (:mod:`edt_lab.agents.schema`), the network and its
weights (:mod:`edt_lab.agents.network`), the normalisation (:mod:`edt_lab.agents.normalizer`), the residual base
controller and combination -- so that the agent acts on the *unwrapped* environment's observations like every
other policy and ``edt-eval env --policy NAME.zip`` evaluates it exactly like the baselines.

Security: loading unpickles nothing.  The policy network is rebuilt from the JSON config and only the weights are
read (``torch.load(weights_only=True)``); normalisation statistics are an ``.npz`` read with
``allow_pickle=False``; every path in the config is resolved inside the model's own folder.  Every file is bounded
before anything is allocated (the bounds: :mod:`edt_lab.agents.schema`); after loading, the weights must be finite,
the normalisation statistics finite with var > 0 and of the observation's shape, and present when the config says
the model was trained on normalised observations; the config's ``scenario`` label must describe its
``env_kwargs`` (the scenario of that name builds the same environment).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from baselines import registry
from baselines.policy import check_observation_width
from edt_gym.config import EnvConfig
from edt_gym.wrappers import combine_actions
from edt_lab._io import write_json_atomic
from edt_lab.agents.network import agent_spaces, build_policy, load_policy_weights
from edt_lab.agents.normalizer import (
    check_normalisation_record,
    load_obs_normalizer,
    max_observations,
    save_obs_normalizer,
)
from edt_lab.agents.schema import (
    RECURRENT_ALGOS,
    RESIDUAL_BASES,
    check_scenario_label,
    config_path,
    env_from_json,
    read_config,
    resolve_inside,
)

__all__ = ["TrainedAgent", "load_agent", "make_base_policy", "save_bundle"]


def make_base_policy(name: str, config: EnvConfig):
    """The residual base controller by name, for the environment ``config`` (as the training env builds it: the
    paper's laws keep the nominal model, read the pitch entries of an out-of-plane observation; a law for the
    realistic or 3-D plant knows the env's field and circuit).

    A thin wrapper of :func:`baselines.registry.make_policy` restricted to residual bases.
    """
    if name not in RESIDUAL_BASES[1:]:
        raise ValueError(f"unknown residual base {name!r}; choose from {', '.join(RESIDUAL_BASES[1:])}")
    return registry.make_policy(name, config)  # looked up per call (a patched registry is seen)


class TrainedAgent:
    """A trained SB3 policy network with its residual base and normalisation, as an SB3-style policy.

    A recurrent policy (:data:`~edt_lab.agents.schema.RECURRENT_ALGOS`: RecurrentPPO's LSTM) takes and returns its
    hidden state as SB3's ``RecurrentPPO.predict`` does: ``predict(obs, state, episode_start)`` returns
    ``(action, state)``, the state a pair of arrays (n_lstm_layers, n, lstm_hidden_size), zeroed for the rows whose
    ``episode_start`` is true.  A caller that does not pass ``state`` (None) gets the state the agent returned
    last, carried for it -- as long as the batch size stays the same and :meth:`reset` was not called (both
    start from zeros) -- so a loop that calls ``reset()`` at the start of an episode or passes ``episode_start``
    but not ``state`` rolls the recurrent policy out correctly too.

    Args:
        model: the SB3 policy network (``predict(obs, deterministic=...)``), e.g. an ``SACPolicy``.
        config: the config dict saved by ``train.py``.
        obs_normalizer: an :class:`~edt_lab.agents.normalizer.ObsNormalizer` (or anything with
            ``normalize_obs``) or None.
    """

    def __init__(self, model: Any, config: dict[str, Any], obs_normalizer: Any = None) -> None:
        self.model = model
        self.config = config
        self.obs_normalizer = obs_normalizer
        residual = config["residual"]
        env = env_from_json(config["env_kwargs"], "config")
        #: The layout of the environment observations the agent acts on (its bundle's ``env_kwargs``):
        #: :func:`baselines.policy.check_observation_layout` matches it with an environment's.
        self.observation_layout = env.observation_layout
        self.base = None if residual == "none" else make_base_policy(residual, env)
        self.scale = float(config.get("residual_scale", 1.0))
        self.observe_base = bool(config.get("observe_base", False))
        self.recurrent = config.get("algo") in RECURRENT_ALGOS
        self._state: tuple[np.ndarray, np.ndarray] | None = None  # the last returned LSTM state (recurrent only)
        if hasattr(model, "set_training_mode"):
            model.set_training_mode(False)  # once here: SB3's predict() sets it again on every call

    def _network_actions(self, model_obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """The network's actions for (obs_dim,) or (n, obs_dim) float32 observations: SB3's ``predict`` without its
        per-call overhead (re-setting eval mode, the input checks), the same forward pass and post-processing.

        The same actions as ``self.model.predict(model_obs, deterministic)``, bit for bit (a test compares them);
        a decision costs 0.6-0.7 of SB3's ``predict`` (96 vs 141 µs for a 64 x 64 PPO network, 125 vs 210 µs for
        SAC's 256 x 256, one thread; docs/speed.md).
        """
        import torch as th
        from gymnasium import spaces

        policy = self.model
        if not hasattr(policy, "_predict") or not isinstance(getattr(policy, "action_space", None), spaces.Box):
            return policy.predict(model_obs, deterministic=deterministic)[0]  # not an SB3 Box policy: its own path
        shape = policy.observation_space.shape
        if model_obs.shape[-len(shape) :] != shape or model_obs.ndim > len(shape) + 1:
            raise ValueError(f"observation must have shape {shape} or (n, *{shape}), got {model_obs.shape}")
        with th.no_grad():
            obs = th.as_tensor(model_obs.reshape(-1, *shape), device=policy.device)
            actions = policy._predict(obs, deterministic=deterministic)
        actions = actions.cpu().numpy().reshape((-1, *policy.action_space.shape))
        if policy.squash_output:
            actions = policy.unscale_action(actions)
        else:
            actions = np.clip(actions, policy.action_space.low, policy.action_space.high)
        return actions[0] if model_obs.ndim == 1 else actions

    def reset(self) -> None:
        """Forget the base controller's and the recurrent policy's state (call at the start of an episode)."""
        if self.base is not None:
            self.base.reset()
        self._state = None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Actions in [-1, 1], shape (2,) or (n, 2), for raw environment observations (11,) / (n, 11) (21 on track).

        Returns ``(action, state)``: the recurrent policy's next state (see the class docstring), else None.
        ``ValueError`` for observations of another width than :attr:`observation_layout`'s.
        """
        check_observation_width(self.observation_layout, observation, "the trained agent")
        obs = np.asarray(observation, dtype=np.float32)
        base = None
        model_obs = obs
        if self.base is not None:
            base, _ = self.base.predict(obs)
            if self.observe_base:
                model_obs = np.concatenate([obs, base], axis=-1).astype(np.float32)
        if self.obs_normalizer is not None:
            model_obs = self.obs_normalizer.normalize_obs(model_obs).astype(np.float32)
        next_state = None
        if self.recurrent:
            n = 1 if model_obs.ndim == 1 else model_obs.shape[0]
            if state is None and self._state is not None and self._state[0].shape[1] == n:
                state = self._state
            if episode_start is not None:
                episode_start = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (n,))
            action, next_state = self.model.predict(
                model_obs, state=state, episode_start=episode_start, deterministic=deterministic
            )
            self._state = next_state
        else:
            action = self._network_actions(model_obs, deterministic)
        if base is not None:
            action, _ = combine_actions(base, action, self.scale)
        return np.asarray(action, dtype=np.float32), next_state


def load_agent(path: str | Path) -> TrainedAgent:
    """Load ``NAME.zip`` with its ``NAME.json`` config, as data (nothing is unpickled; see the module docstring).

    ``ValueError`` with the file and the key on a missing or malformed model, config or statistics file.
    """
    try:
        return _load_agent(Path(path))
    except ValueError as e:  # one line, whatever a library put in the message (every CLI prints it as is)
        raise ValueError(" ".join(str(e).split())) from None


def _load_agent(path: Path) -> TrainedAgent:
    if not path.is_file():
        raise ValueError(f"no model file {str(path)!r}")
    cfg_file = config_path(path)
    if not cfg_file.is_file():
        raise ValueError(f"model {str(path)!r} has no config {str(cfg_file)!r} beside it (saved by train.py)")
    config = read_config(cfg_file)
    check_scenario_label(config, cfg_file)
    normalizer = None
    if config["vecnormalize"] is not None:
        stats = resolve_inside(path.parent, config["vecnormalize"], "vecnormalize", cfg_file)
        if stats.suffix != ".npz":
            raise ValueError(f"config {str(cfg_file)!r}: 'vecnormalize' must name an .npz file, got {stats.name!r}")
        if not stats.is_file():
            raise ValueError(f"config {str(cfg_file)!r}: 'vecnormalize' file {stats.name!r} does not exist")
        space = agent_spaces(config)[0]
        normalizer = load_obs_normalizer(stats, space.shape[0], (space.low, space.high), max_observations(config))
    policy = build_policy(config, f"config {str(cfg_file)!r}")
    load_policy_weights(policy, path)
    check_normalisation_record(config, cfg_file, path)
    return TrainedAgent(policy, config, normalizer)


def save_bundle(model: Any, folder: Path, stem: str, config: dict[str, Any], **extra: Any) -> Path:
    """Save ``stem.zip`` (+ ``stem_vecnormalize.npz`` when normalising), then its config ``stem.json``.

    Order: the old config is removed first, the model and statistics are
    written to temporary files and moved into place, the config last -- an
    interruption leaves a model without config (refused by ``load_agent``),
    never a network under another network's config.  ``extra`` entries are
    added to the config.
    """
    import os

    from stable_baselines3.common.vec_env import VecNormalize, unwrap_vec_normalize

    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{stem}.zip"
    cfg_file = config_path(target)
    cfg_file.unlink(missing_ok=True)
    tmp = folder / f".{stem}.tmp.zip"
    model.save(tmp)
    os.replace(tmp, target)
    cfg = {**config, **extra, "timesteps_done": int(model.num_timesteps), "vecnormalize": None}
    norm = unwrap_vec_normalize(model.get_env()) if model.get_env() is not None else None
    if isinstance(norm, VecNormalize):
        stats = f"{stem}_vecnormalize.npz"
        save_obs_normalizer(norm, folder / stats)
        cfg["vecnormalize"] = stats
    write_json_atomic(cfg_file, cfg)
    return target
