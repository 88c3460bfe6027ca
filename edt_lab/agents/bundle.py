"""The run bundle: a model saved by ``train.py`` with its config, written and read here -- as data, never as code.

``train.py`` saves ``NAME.zip`` (the SB3 model) and beside it ``NAME.json``
(the config: algorithm, scenario and environment arguments, residual base,
scale, whether the base action is observed, the policy class and its keyword
arguments, the observation-normalisation statistics file).  The config's schema lives here: the
writer (:func:`run_config`, :func:`policy_config`, :func:`save_bundle`) and the reader (:func:`read_config`),
and the one pair that turns an environment's configuration into JSON and back (:func:`env_config_of`,
:func:`env_kwargs_from_json`; every command goes through it).  :func:`load_agent`
rebuilds the whole chain -- base controller, residual combination,
normalisation -- so that the agent acts on the *unwrapped* environment's
observations like every other policy and ``edt-eval env --policy NAME.zip``
evaluates it exactly like the baselines.

Security: loading unpickles nothing.  SB3's own ``load`` unpickles the zip's
``data`` entry (cloudpickle: arbitrary code) and VecNormalize files are
pickles.  Here the policy network is rebuilt from the JSON config (policy class
and activation function by name from allow-lists, spaces from the environment
config) and only the weights are read: the zip's ``policy.pth`` through
``torch.load(weights_only=True)``.  Normalisation statistics are an ``.npz``
read with ``allow_pickle=False``.  Every path in the config is resolved inside
the model's own folder (no absolute paths, no ``..``, no symlink leaving it).

Resources: a model file cannot exhaust the evaluator.  Before anything is allocated, the sizes are
bounded -- the files on disk (:data:`MAX_CONFIG_BYTES`, :data:`MAX_MODEL_BYTES`), the zip's central
directory (:data:`MAX_ZIP_ENTRIES` entries) and the uncompressed size of ``policy.pth`` it declares
(:data:`MAX_WEIGHTS_BYTES`; zipfile never inflates a member beyond its declared size), the network's
shape (:data:`MAX_LAYERS` hidden layers of at most :data:`MAX_WIDTH` units, :data:`MAX_PARAMETERS`
parameters counted from ``net_arch`` and the spaces, :data:`MAX_CRITICS` critics) and the episode of its
environment (:data:`MAX_MODEL_EPISODE_STEPS` control steps).  After loading, the weights must be finite,
the normalisation statistics finite with var > 0 and of the observation's shape, and present when the
config says the model was trained on normalised observations; the config's ``scenario`` label must
describe its ``env_kwargs`` (the scenario of that name builds the same environment).
"""

from __future__ import annotations

import io
import itertools
import json
import math
import struct
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policy import check_observation_width
from baselines.registry import make_policy, residual_base_names
from edt_gym.wrappers import combine_actions
from edt_lab._cli import json_loads

__all__ = [
    "ACTIVATIONS",
    "MAX_CONFIG_BYTES",
    "MAX_CRITICS",
    "MAX_LAYERS",
    "MAX_MODEL_BYTES",
    "MAX_MODEL_EPISODE_STEPS",
    "MAX_NORMALIZER_BYTES",
    "MAX_PARAMETERS",
    "MAX_QUANTILES",
    "MAX_WEIGHTS_BYTES",
    "MAX_WIDTH",
    "MAX_ZIP_ENTRIES",
    "POLICY_CLASSES",
    "POLICY_KWARGS",
    "RECURRENT_ALGOS",
    "RESIDUAL_BASES",
    "ObsNormalizer",
    "TrainedAgent",
    "check_scenario_label",
    "config_path",
    "env_config_of",
    "env_kwargs_from_json",
    "load_agent",
    "load_obs_normalizer",
    "make_base_policy",
    "network_parameters",
    "policy_config",
    "policy_kwargs_from_config",
    "policy_kwargs_to_config",
    "read_config",
    "resolve_inside",
    "run_config",
    "save_bundle",
    "save_obs_normalizer",
    "write_json_atomic",
]

RESIDUAL_BASES = ("none", *residual_base_names())

#: Policy classes a config may name, per algorithm: ``{algo: {name: "module:Class"}}`` (imported on use).
POLICY_CLASSES: dict[str, dict[str, str]] = {
    "sac": {"MlpPolicy": "stable_baselines3.sac.policies:SACPolicy"},
    "td3": {"MlpPolicy": "stable_baselines3.td3.policies:TD3Policy"},
    "ppo": {"MlpPolicy": "stable_baselines3.common.policies:ActorCriticPolicy"},
    "tqc": {"MlpPolicy": "sb3_contrib.tqc.policies:TQCPolicy"},
    "crossq": {"MlpPolicy": "sb3_contrib.crossq.policies:CrossQPolicy"},
    "recurrentppo": {"MlpLstmPolicy": "sb3_contrib.common.recurrent.policies:RecurrentActorCriticPolicy"},
}

#: Algorithms whose policy carries a recurrent (LSTM) state from step to step (:class:`TrainedAgent` carries it).
RECURRENT_ALGOS = frozenset({"recurrentppo"})

#: Activation functions a config may name (``torch.nn`` classes).
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid")

NORMALIZER_KEYS = ("mean", "var", "count", "epsilon", "clip_obs")

# Bounds of a loaded model (module docstring); the shipped models are far below them (largest: sac-saturated,
# 3.1 MB on disk, policy.pth 1.4 MB, 2 x 256 units, 348 424 parameters, 498 steps per episode).
#: Largest model config (JSON), bytes.
MAX_CONFIG_BYTES = 1 << 20
#: Largest model zip on disk, bytes.
MAX_MODEL_BYTES = 256 << 20
#: Most entries in a model zip's central directory (an SB3 zip has 6 to 8).
MAX_ZIP_ENTRIES = 64
#: Largest uncompressed ``policy.pth`` (declared in the zip's directory), bytes.
MAX_WEIGHTS_BYTES = 128 << 20
#: Largest normalisation-statistics file, on disk and uncompressed, bytes.
MAX_NORMALIZER_BYTES = 1 << 20
#: Most hidden layers in one network of ``net_arch``.
MAX_LAYERS = 32
#: Most units in one hidden layer.
MAX_WIDTH = 4096
#: Most parameters of the whole policy (actor, critics and target networks), counted from ``net_arch``.
MAX_PARAMETERS = 20_000_000
#: Most critics (``n_critics``) of SAC / TD3 / TQC / CrossQ.
MAX_CRITICS = 16
#: Most quantiles per critic (``n_quantiles``) of TQC (sb3-contrib's default: 25).
MAX_QUANTILES = 1024
#: Most control steps of an episode of a model's environment (the shipped ones have 498 or 125).
MAX_MODEL_EPISODE_STEPS = 100_000


def _is_real(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _is_int_in(v: Any, lo: int, hi: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _check_net_arch(v: Any) -> bool:
    def layers(x: Any) -> bool:
        return (
            isinstance(x, list)
            and len(x) <= MAX_LAYERS
            and all(isinstance(n, int) and not isinstance(n, bool) and 0 < n <= MAX_WIDTH for n in x)
        )

    if isinstance(v, dict):
        return bool(v) and set(v) <= {"pi", "qf", "vf"} and all(layers(x) for x in v.values())
    return layers(v)


#: ``policy_kwargs`` keys a config (and ``train.py``'s hyperparameters) may use, with their checks.
POLICY_KWARGS: dict[str, tuple[str, Any]] = {
    "net_arch": (
        f"a list of at most {MAX_LAYERS} ints in [1, {MAX_WIDTH}] or a dict of such lists (pi, qf, vf)",
        _check_net_arch,
    ),
    "activation_fn": (f"one of {', '.join(ACTIVATIONS)}", lambda v: v in ACTIVATIONS),
    "log_std_init": ("a finite number", _is_real),
    "use_sde": ("a bool", lambda v: isinstance(v, bool)),
    "use_expln": ("a bool", lambda v: isinstance(v, bool)),
    "full_std": ("a bool", lambda v: isinstance(v, bool)),
    "squash_output": ("a bool", lambda v: isinstance(v, bool)),
    "ortho_init": ("a bool", lambda v: isinstance(v, bool)),
    "share_features_extractor": ("a bool", lambda v: isinstance(v, bool)),
    "clip_mean": ("a positive number", lambda v: _is_real(v) and v > 0),
    "n_critics": (
        f"an int in [1, {MAX_CRITICS}]",
        lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_CRITICS,
    ),
    # TQC: quantiles per critic
    "n_quantiles": (f"an int in [1, {MAX_QUANTILES}]", lambda v: _is_int_in(v, 1, MAX_QUANTILES)),
    # CrossQ: the batch renormalisation layers
    "batch_norm": ("a bool", lambda v: isinstance(v, bool)),
    "batch_norm_momentum": ("a number in (0, 1]", lambda v: _is_real(v) and 0 < v <= 1),
    "batch_norm_eps": ("a positive number", lambda v: _is_real(v) and v > 0),
    "renorm_warmup_steps": ("an int >= 0", lambda v: _is_int_in(v, 0, 10**12)),
    # RecurrentPPO: the LSTM
    "lstm_hidden_size": (f"an int in [1, {MAX_WIDTH}]", lambda v: _is_int_in(v, 1, MAX_WIDTH)),
    "n_lstm_layers": (f"an int in [1, {MAX_LAYERS}]", lambda v: _is_int_in(v, 1, MAX_LAYERS)),
    "shared_lstm": ("a bool", lambda v: isinstance(v, bool)),
    "enable_critic_lstm": ("a bool", lambda v: isinstance(v, bool)),
}


def make_base_policy(name: str, env: Any):
    """The residual base controller by name, for the environment ``env``: its :class:`edt_gym.EnvConfig` (as the
    training env builds it: the paper's laws keep the nominal model, read the pitch entries of an out-of-plane
    observation; a law for the realistic or 3-D plant knows the env's field and circuit), or a current limit (A).

    A thin wrapper of :func:`baselines.registry.make_policy` restricted to residual bases.
    """
    if name not in RESIDUAL_BASES[1:]:
        raise ValueError(f"unknown residual base {name!r}; choose from {', '.join(RESIDUAL_BASES[1:])}")
    return make_policy(name, env)


def check_policy_kwargs(kwargs: Any, where: str) -> dict[str, Any]:
    """``kwargs`` if every key is allowed and well-typed (``ValueError`` naming ``where`` and the key)."""
    if not isinstance(kwargs, dict):
        raise ValueError(f"{where}: policy_kwargs must be a mapping, got {type(kwargs).__name__}")
    for key, value in kwargs.items():
        if key not in POLICY_KWARGS:
            raise ValueError(f"{where}: policy_kwargs key {key!r} is not allowed; allowed: {', '.join(POLICY_KWARGS)}")
        what, ok = POLICY_KWARGS[key]
        if not ok(value):
            raise ValueError(f"{where}: policy_kwargs[{key!r}] must be {what}, got {value!r}")
    return dict(kwargs)


def policy_kwargs_from_config(kwargs: dict[str, Any], where: str = "policy_kwargs") -> dict[str, Any]:
    """Checked config ``policy_kwargs`` with ``activation_fn`` turned from its name into the ``torch.nn`` class."""
    import torch as th

    out = check_policy_kwargs(kwargs, where)
    if "activation_fn" in out:
        out["activation_fn"] = getattr(th.nn, out["activation_fn"])
    return out


def policy_kwargs_to_config(kwargs: dict[str, Any]) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` as JSON data (``activation_fn`` by class name); ``ValueError`` on unsupported keys."""
    out = dict(kwargs)
    if "activation_fn" in out and not isinstance(out["activation_fn"], str):
        out["activation_fn"] = out["activation_fn"].__name__
    return check_policy_kwargs(out, "policy_kwargs")


def config_path(model_path: str | Path) -> Path:
    """The config of a saved model: ``NAME.json`` beside ``NAME.zip`` (checkpoints have their own)."""
    return Path(model_path).with_suffix(".json")


def resolve_inside(folder: Path, relative: Any, key: str, where: Path) -> Path:
    """``folder / relative`` if it stays inside ``folder`` (``ValueError`` naming ``where`` and ``key`` otherwise).

    Refused: non-strings, absolute paths, any ``..`` component, and paths whose
    resolved target (symlinks followed) lies outside ``folder``.
    """
    if not isinstance(relative, str) or not relative:
        raise ValueError(f"config {str(where)!r}: {key!r} must be a file name, got {relative!r}")
    rel = Path(relative)
    if rel.is_absolute() or relative.startswith(("/", "\\")) or ".." in rel.parts or ".." in relative.split("\\"):
        raise ValueError(f"config {str(where)!r}: {key!r} must name a file inside the model's folder, got {relative!r}")
    base = folder.resolve()
    target = (folder / rel).resolve()
    if not target.is_relative_to(base):
        raise ValueError(f"config {str(where)!r}: {key!r} leaves the model's folder (symlink?), got {relative!r}")
    return target


# ------------------------------------------------------------ writing bundles
def policy_config(model: Any) -> dict[str, Any]:
    """The ``policy`` section of a config: the class name and the keyword arguments the SB3 ``model``'s network
    was built with."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    kwargs = dict(model.policy_kwargs)
    if isinstance(model, OnPolicyAlgorithm):
        kwargs["use_sde"] = bool(model.use_sde)  # on-policy algorithms pass it to the policy themselves
    name = next(n for n, cls in model.policy_aliases.items() if cls is type(model.policy))
    return {"class": name, "policy_kwargs": policy_kwargs_to_config(kwargs)}


def run_config(
    *,
    algo: str,
    scenario: str,
    env_json: dict[str, Any],
    residual: str,
    hyperparams: dict[str, Any],
    residual_cost: float,
    policy: dict[str, Any],
    seed: int,
    timesteps: int,
    n_envs: int,
    vec: str,
    reward_scale: float,
    resumed_from: str | None,
    command: str,
    machine: str,
) -> dict[str, Any]:
    """The config of a training run's bundles (what :func:`read_config` reads back; :func:`save_bundle` adds
    ``timesteps_done``, ``vecnormalize`` and per-file entries).

    ``scenario``: the scenario's name, recorded as ``scenario`` and ``env_kwargs.scenario``; ``env_json``: its
    environment's :func:`env_config_of`, recorded as ``env_kwargs``;
    ``hyperparams``: the run's checked hyperparameters (``residual_scale`` and ``observe_base`` are also
    recorded at the top level); ``policy``: :func:`policy_config` of the model.  ``observation_layout`` records
    the environment's :class:`edt_gym.config.ObservationLayout` (its one-line name; a bundle without it has the
    one of its ``env_kwargs``).
    """
    from edt_gym.config import EnvConfig

    layout = EnvConfig.from_json(env_json, where="env_kwargs").observation_layout
    return {
        "algo": algo,
        "scenario": scenario,
        "observation_layout": str(layout),
        "residual": residual,
        "residual_scale": hyperparams["residual_scale"],
        "observe_base": hyperparams["observe_base"],
        "residual_cost": residual_cost,
        "policy": policy,
        "env_kwargs": {**env_json, "scenario": scenario},
        "seed": seed,
        "timesteps": timesteps,
        "n_envs": n_envs,
        "vec": vec,
        "hyperparams": hyperparams,
        "reward_scale": reward_scale,
        "resumed_from": resumed_from,
        "command": command,
        "machine": machine,
    }


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to ``path`` via a temporary file and ``os.replace`` (never a half-written file)."""
    import os

    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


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


# ------------------------------------------------------------ reading bundles
_CONFIG_SCHEMA: dict[str, tuple[str, Any]] = {
    "algo": (f"one of {', '.join(POLICY_CLASSES)}", lambda v: isinstance(v, str) and v in POLICY_CLASSES),
    "scenario": ("a string", lambda v: isinstance(v, str)),
    "residual": (f"one of {', '.join(RESIDUAL_BASES)}", lambda v: isinstance(v, str) and v in RESIDUAL_BASES),
    "residual_scale": ("a positive number", lambda v: _is_real(v) and v > 0),
    "observe_base": ("a bool", lambda v: isinstance(v, bool)),
    "env_kwargs": ("a mapping", lambda v: isinstance(v, dict)),
    "vecnormalize": ("null or a file name", lambda v: v is None or isinstance(v, str)),
    "policy": ("a mapping with 'class' and 'policy_kwargs'", lambda v: isinstance(v, dict)),
}


def read_config(cfg_file: str | Path) -> dict[str, Any]:
    """Read and validate a model config (``ValueError`` naming the file and the key on any defect)."""
    cfg_file = Path(cfg_file)
    try:
        size = cfg_file.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ValueError(f"config {str(cfg_file)!r} has {size:,} bytes, more than {MAX_CONFIG_BYTES:,}")
        config = json_loads(cfg_file.read_text(), f"config {str(cfg_file)!r}")  # a too-long integer names its key
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read config {str(cfg_file)!r}: {e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"config {str(cfg_file)!r} is not valid JSON: {e}") from None
    except RecursionError:
        raise ValueError(f"config {str(cfg_file)!r} is nested too deeply to be a model config") from None
    if not isinstance(config, dict):
        raise ValueError(f"config {str(cfg_file)!r} must be a JSON object, got {type(config).__name__}")
    for key, (what, ok) in _CONFIG_SCHEMA.items():
        if key not in config:
            raise ValueError(f"config {str(cfg_file)!r} lacks the key {key!r}")
        if not ok(config[key]):
            raise ValueError(f"config {str(cfg_file)!r}: {key!r} must be {what}, got {_short(config[key])}")
    env = config["env_kwargs"]
    if env.get("task") not in ("stabilize", "track"):
        raise ValueError(f"config {str(cfg_file)!r}: 'env_kwargs.task' must be 'stabilize' or 'track'")
    if not (_is_real(env.get("max_current")) and env["max_current"] > 0):
        raise ValueError(f"config {str(cfg_file)!r}: 'env_kwargs.max_current' must be a positive number")
    if config["residual"] == "model-following" and env["task"] != "track":
        raise ValueError(f"config {str(cfg_file)!r}: 'residual' model-following needs env_kwargs.task 'track'")
    _check_episode_length(env, cfg_file)
    policy = config["policy"]
    for key in ("class", "policy_kwargs"):
        if key not in policy:
            raise ValueError(f"config {str(cfg_file)!r} lacks the key 'policy.{key}'")
    allowed = POLICY_CLASSES[config["algo"]]
    if policy["class"] not in allowed:
        raise ValueError(
            f"config {str(cfg_file)!r}: 'policy.class' {policy['class']!r} is not allowed for {config['algo']}; "
            f"choose from {', '.join(allowed)}"
        )
    check_policy_kwargs(policy["policy_kwargs"], f"config {str(cfg_file)!r}: 'policy.policy_kwargs'")
    check_run_fields(config, cfg_file)
    return config


def _is_count(v: Any) -> bool:
    return _is_int_in(v, 0, 2**63 - 1)


#: The run's record beside the model (what :func:`run_config` and :func:`save_bundle` write): key -> (what it must
#: be, check); each is checked when present (a hand-written config may lack them).
_RUN_FIELDS: dict[str, tuple[str, Any]] = {
    "seed": ("an int >= 0", _is_count),
    "timesteps_done": ("an int >= 0", _is_count),
    "interrupted": ("a bool", lambda v: isinstance(v, bool)),
    "wall_time_s": ("a finite number >= 0", lambda v: _is_real(v) and v >= 0),
    "best_mean_reward": ("null or a finite number", lambda v: v is None or _is_real(v)),
    "resumed_from": ("null or a string", lambda v: v is None or isinstance(v, str)),
    "command": ("a string", lambda v: isinstance(v, str)),
    "machine": ("a string", lambda v: isinstance(v, str)),
    "shipped_from": ("a string", lambda v: isinstance(v, str)),
    "selection": ("a string", lambda v: isinstance(v, str)),
    "observation_layout": ("a string", lambda v: isinstance(v, str)),
    "distilled": ("a mapping", lambda v: isinstance(v, dict)),
}
#: Top-level keys checked with train.py's own hyperparameter checks (:data:`edt_lab.training.recipe.HYPERPARAMS`).
_RUN_HYPERPARAMS = {
    "residual_scale": "residual_scale",
    "residual_cost": "residual_cost",
    "reward_scale": "reward_scale",
    "n_envs": "n_envs",
    "vec": "vec",
    "timesteps": "n_timesteps",
}


def check_run_fields(config: dict[str, Any], cfg_file: str | Path) -> None:
    """Every field of a config against what ``train.py`` (and the distillation) can write; ``ValueError`` naming
    the file and the field.

    ``residual_scale``, ``residual_cost``, ``reward_scale``, ``n_envs``, ``vec`` and ``timesteps`` pass train.py's
    own checks of those hyperparameters (:data:`edt_lab.training.recipe.HYPERPARAMS`: e.g. ``residual_scale`` in
    (0, 2]); ``hyperparams`` is present and passes :func:`edt_lab.training.recipe.validate_hyperparams`, with the
    ``residual_scale`` and ``observe_base`` the model uses and ``normalize`` true exactly when ``vecnormalize``
    names statistics; the record's other fields (:data:`_RUN_FIELDS`) have their types; a recorded
    ``observation_layout`` is the one of ``env_kwargs``.
    """
    from edt_lab.training.recipe import HYPERPARAMS, TrainError, validate_hyperparams

    where = f"config {str(cfg_file)!r}"
    for key, (what, ok) in _RUN_FIELDS.items():
        if key in config and not ok(config[key]):
            raise ValueError(f"{where}: {key!r} must be {what}, got {_short(config[key])}")
    labels = config.get("distilled", {}).get("labels", 0)
    if not _is_count(labels):
        raise ValueError(f"{where}: 'distilled.labels' must be an int >= 0, got {_short(labels)}")
    for key, hp_key in _RUN_HYPERPARAMS.items():
        if key == "timesteps" and "distilled" in config and config[key] == 0 and not isinstance(config[key], bool):
            continue  # distill.py --critic-warmup 0: the distilled student, not trained by PPO at all
        if key in config:
            what, ok, _ = HYPERPARAMS[hp_key]
            if not ok(config[key]):
                raise ValueError(f"{where}: {key!r} must be {what} (what train.py accepts), got {_short(config[key])}")
    hyper = config.get("hyperparams")
    if not isinstance(hyper, dict):
        raise ValueError(f"{where}: 'hyperparams' must be a mapping (train.py records the run's), got {_short(hyper)}")
    try:
        validate_hyperparams(config["algo"], dict(hyper), where=f"{where}: 'hyperparams'")
    except TrainError as e:
        raise ValueError(str(e)) from None
    for key in ("residual_scale", "observe_base"):
        if hyper[key] != config[key]:
            raise ValueError(
                f"{where}: {key!r} {config[key]!r} contradicts 'hyperparams.{key}' {hyper[key]!r} (train.py "
                "records one value in both)"
            )
    if hyper["normalize"] != (config["vecnormalize"] is not None):
        said = "on" if hyper["normalize"] else "off"
        has = f"names {config['vecnormalize']!r}" if config["vecnormalize"] is not None else "is null"
        raise ValueError(
            f"{where}: 'hyperparams.normalize' says observation normalisation was {said}, but 'vecnormalize' {has}"
        )
    if "observation_layout" in config:
        layout = str(env_from_json(config["env_kwargs"], where).observation_layout)
        if config["observation_layout"] != layout:
            raise ValueError(
                f"{where}: 'observation_layout' {config['observation_layout']!r} is not the layout of its "
                f"'env_kwargs' ({layout})"
            )


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a config's value in a one-line error)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[: limit - 5]}...{text[-2:]}"


def _check_episode_length(env: dict[str, Any], cfg_file: Path) -> None:
    """At most :data:`MAX_MODEL_EPISODE_STEPS` control steps per episode of the config's ``env_kwargs``."""
    from edt_gym.env import NOMINAL_PERIOD

    orbits, dt = env.get("episode_orbits", 2.0), env.get("dt", 30.0)
    if not (_is_real(orbits) and orbits > 0):
        raise ValueError(f"config {str(cfg_file)!r}: 'env_kwargs.episode_orbits' must be a positive number")
    if not (_is_real(dt) and dt > 0):
        raise ValueError(f"config {str(cfg_file)!r}: 'env_kwargs.dt' must be a positive number")
    steps = orbits * NOMINAL_PERIOD / dt  # edt_gym.env.episode_steps before its ceil (which overflows at inf)
    if not steps <= MAX_MODEL_EPISODE_STEPS:
        raise ValueError(
            f"config {str(cfg_file)!r}: 'env_kwargs.episode_orbits' {orbits:g} at dt {dt:g} s makes more than "
            f"{MAX_MODEL_EPISODE_STEPS:,} control steps per episode"
        )


def check_scenario_label(config: dict[str, Any], cfg_file: str | Path) -> None:
    """The config's ``scenario`` must name a scenario that builds the environment of its ``env_kwargs``.

    ``ValueError`` naming both (and the first differing argument) otherwise: a model must not be reported
    under a scenario it was not trained on.
    """

    from edt_gym import scenarios

    label, env = config["scenario"], config["env_kwargs"]
    where = f"config {str(cfg_file)!r}"
    inner = env.get("scenario", label)
    if inner != label:
        raise ValueError(f"{where}: 'scenario' {label!r} contradicts 'env_kwargs.scenario' {inner!r}")
    if label not in scenarios.SCENARIOS:
        raise ValueError(f"{where}: 'scenario' {label!r} is not a known scenario ({', '.join(scenarios.SCENARIOS)})")
    try:
        saved = env_from_json(env, where)
    except ValueError as e:
        raise ValueError(f"{where}: invalid 'env_kwargs': {e}") from None
    mine, theirs = saved.to_json(), scenarios.get(label).config.to_json()
    diff = [k for k in sorted(set(mine) | set(theirs)) if mine.get(k) != theirs.get(k)]
    if diff:
        key = diff[0]
        raise ValueError(
            f"{where}: 'scenario' {label!r} contradicts its 'env_kwargs' ({key}: {mine.get(key)!r} in the config, "
            f"{theirs.get(key)!r} in scenario {label!r})"
        )


def env_config_of(env) -> dict[str, Any]:
    """JSON-friendly resolved arguments of an environment (what a model's config records as ``env_kwargs``).

    ``env``: an :class:`edt_gym.EnvConfig`, a built environment, or a mapping of ``EDTDoublePendulum-v0``
    keyword arguments (e.g. a scenario's ``env_kwargs()``).  :meth:`edt_gym.EnvConfig.to_json` writes it (the
    realistic model's ``field`` / ``circuit`` / ``random_pole_phase`` and the reward weights only when they differ
    from the defaults); the inverse is :func:`env_kwargs_from_json`.
    """
    from collections.abc import Mapping

    from edt_gym.config import EnvConfig

    if isinstance(env, EnvConfig):
        return env.to_json()
    if isinstance(env, Mapping):
        return EnvConfig(**env).to_json()
    return env.unwrapped.config.to_json()


def env_from_json(config: Any, where: str):
    """The :class:`edt_gym.EnvConfig` of a config's ``env_kwargs`` (plain JSON values, validated; a ``scenario``
    label is dropped).  ``ValueError`` naming ``where`` for a malformed entry."""
    from edt_gym.config import EnvConfig

    if not isinstance(config, dict):
        raise ValueError(f"{where}: env_kwargs must be an object, got {type(config).__name__}")
    try:
        return EnvConfig.from_json(config, where="env_kwargs")
    except ValueError as e:
        raise ValueError(f"{where}: bad {e}") from None


def env_kwargs_from_json(config: Any, where: str) -> dict[str, Any]:
    """Keyword arguments of ``EDTDoublePendulum-v0`` from a config's ``env_kwargs``: those of
    :func:`env_from_json` (the inverse of :func:`env_config_of`)."""
    return env_from_json(config, where).to_kwargs()


def agent_spaces(config: dict[str, Any]):
    """Observation and action spaces of the agent's network, rebuilt from the config (env task, observe_base)."""
    from gymnasium import spaces

    from edt_gym.wrappers import with_base_action_space

    compiled = env_from_json(config["env_kwargs"], "config").transition_config()
    obs_space = spaces.Box(compiled.low, compiled.high, dtype=np.float32)  # the env's own observation space
    if config["residual"] != "none" and config["observe_base"]:
        obs_space = with_base_action_space(obs_space)
    return obs_space, spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


#: SB3's ``net_arch`` when a policy's ``policy_kwargs`` give none.
_DEFAULT_NET_ARCH: dict[str, Any] = {
    "ppo": [64, 64],
    "sac": [256, 256],
    "td3": [400, 300],
    "tqc": [256, 256],
    "crossq": {"pi": [256, 256], "qf": [1024, 1024]},
    "recurrentppo": [64, 64],
}


def network_parameters(algo: str, policy_kwargs: dict[str, Any], obs_dim: int, act_dim: int) -> int:
    """The number of entries of the state dict of the SB3 policy ``algo`` builds from checked ``policy_kwargs``
    for observations of ``obs_dim`` and actions of ``act_dim`` entries (all its networks: PPO's actor and value
    net; SAC's / TD3's / TQC's actor, ``n_critics`` critics and their target copies; TD3's target actor;
    CrossQ's actor and critics with their batch-renormalisation layers and no targets; RecurrentPPO's LSTMs,
    actor and value net), computed from the shape alone so that a network too large to build is refused
    before any allocation.
    """
    arch = policy_kwargs.get("net_arch", _DEFAULT_NET_ARCH[algo])
    if isinstance(arch, dict):
        pi, vf, qf = arch.get("pi", []), arch.get("vf", []), arch.get("qf", [])
    else:
        pi = vf = qf = arch

    def mlp(n_in: int, layers: list[int], n_out: int) -> int:
        sizes = [n_in, *layers] + ([n_out] if n_out else [])
        return sum((a + 1) * b for a, b in itertools.pairwise(sizes))

    def lstm(n_in: int, hidden: int, layers: int) -> int:  # weight_ih, weight_hh and two biases per layer
        return sum(4 * hidden * ((n_in if k == 0 else hidden) + hidden + 2) for k in range(layers))

    recurrent = algo == "recurrentppo"
    hidden = int(policy_kwargs.get("lstm_hidden_size", 256))
    features = hidden if recurrent else obs_dim  # what the MLPs see: the LSTM's output or the observation
    latent_pi = pi[-1] if pi else features
    # the log-std of the action noise: gSDE's (latent, act) or (latent, 1) matrix, else PPO's vector / SAC's head
    sde = latent_pi * (act_dim if policy_kwargs.get("full_std", True) else 1)
    use_sde = bool(policy_kwargs.get("use_sde", False))
    if algo in ("ppo", "recurrentppo"):
        count = mlp(features, pi, act_dim) + mlp(features, vf, 1) + (sde if use_sde else act_dim)
        if recurrent:
            layers = int(policy_kwargs.get("n_lstm_layers", 1))
            count += lstm(obs_dim, hidden, layers)  # the actor's LSTM
            if policy_kwargs.get("enable_critic_lstm", True):
                count += lstm(obs_dim, hidden, layers)
            elif not policy_kwargs.get("shared_lstm", False):
                count += (obs_dim + 1) * hidden  # the critic's linear layer in place of an LSTM
        return count
    n_critics = int(policy_kwargs.get("n_critics", 2))
    if algo == "td3":
        return 2 * mlp(obs_dim, pi, act_dim) + 2 * n_critics * mlp(obs_dim + act_dim, qf, 1)  # + targets
    heads = (latent_pi + 1) * act_dim + (sde if use_sde else (latent_pi + 1) * act_dim)  # mu and log_std
    if algo == "crossq":
        # a batch renormalisation layer of n features: scale, bias, running mean and variance (n each), steps
        bn = (lambda n: 4 * n + 1) if policy_kwargs.get("batch_norm", True) else (lambda n: 0)
        actor = mlp(obs_dim, pi, 0) + (bn(obs_dim) + sum(bn(n) for n in pi) if pi else 0) + heads
        critic = mlp(obs_dim + act_dim, qf, 1) + bn(obs_dim + act_dim) + sum(bn(n) for n in qf)
        return actor + n_critics * critic  # CrossQ has no target networks
    out = int(policy_kwargs.get("n_quantiles", 25)) if algo == "tqc" else 1
    return mlp(obs_dim, pi, 0) + heads + 2 * n_critics * mlp(obs_dim + act_dim, qf, out)  # critics + targets


def build_policy(config: dict[str, Any], where: str = "config"):
    """An untrained SB3 policy network of the config's class and ``policy_kwargs`` (allow-listed, no pickle).

    ``ValueError`` if it would have more than :data:`MAX_PARAMETERS` parameters (counted before building it).
    """
    import importlib

    module, name = POLICY_CLASSES[config["algo"]][config["policy"]["class"]].split(":")
    cls = getattr(importlib.import_module(module), name)
    obs_space, act_space = agent_spaces(config)
    checked = check_policy_kwargs(config["policy"]["policy_kwargs"], f"{where}: 'policy.policy_kwargs'")
    count = network_parameters(config["algo"], checked, obs_space.shape[0], act_space.shape[0])
    if count > MAX_PARAMETERS:
        raise ValueError(
            f"{where}: 'policy.policy_kwargs' net_arch {checked.get('net_arch')} makes {count:,} parameters, "
            f"more than {MAX_PARAMETERS:,}"
        )
    kwargs = policy_kwargs_from_config(checked, f"{where}: 'policy.policy_kwargs'")
    try:
        return cls(obs_space, act_space, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, AssertionError) as e:
        raise ValueError(f"{where}: cannot build {config['policy']['class']} with these policy_kwargs: {e}") from None


def load_policy_weights(policy: Any, zip_path: Path) -> None:
    """Load ``policy.pth`` of an SB3 zip into ``policy`` (``torch.load(weights_only=True)``; ``data`` is not read)."""
    import torch as th

    where = f"model {str(zip_path)!r}"
    try:
        size = zip_path.stat().st_size
        if size > MAX_MODEL_BYTES:
            raise ValueError(f"{where} has {size:,} bytes, more than {MAX_MODEL_BYTES:,}")
        _check_zip_directory(zip_path, where)
        with zipfile.ZipFile(zip_path) as zf:
            info = zf.getinfo("policy.pth")
            if info.file_size > MAX_WEIGHTS_BYTES:
                raise ValueError(
                    f"{where}: policy.pth declares {info.file_size:,} bytes uncompressed, more than "
                    f"{MAX_WEIGHTS_BYTES:,}"
                )
            raw = zf.read(info)
    except (zipfile.BadZipFile, KeyError, OSError, EOFError, NotImplementedError, RuntimeError) as e:
        raise ValueError(f"{where} is not an SB3 zip with a policy.pth entry: {e}") from None
    try:
        with warnings.catch_warnings():  # torch warns (2 lines on stderr) about a pickle protocol it then refuses
            warnings.simplefilter("ignore")
            state = th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, ... on bad data
        raise ValueError(
            f"model {str(zip_path)!r}: policy.pth is not a plain tensor state dict (nothing in it was run): "
            f"{_torch_reason(e)}"
        ) from None
    if not isinstance(state, dict):
        raise ValueError(f"model {str(zip_path)!r}: policy.pth holds a {type(state).__name__}, not a state dict")
    try:
        policy.load_state_dict(state)
    except (RuntimeError, TypeError, KeyError) as e:
        first = str(e).strip().splitlines()[0]
        raise ValueError(f"model {str(zip_path)!r}: weights do not fit the network of its config: {first}") from None
    for key, tensor in policy.state_dict().items():
        if tensor.is_floating_point() and not bool(th.isfinite(tensor).all()):
            raise ValueError(f"model {str(zip_path)!r}: weight {key!r} of policy.pth is not finite (NaN or inf)")
        if key.endswith("ra_var") and bool((tensor < 0).any()):  # CrossQ's batch renormalisation divides by it
            raise ValueError(f"model {str(zip_path)!r}: running variance {key!r} of policy.pth is negative")
    policy.set_training_mode(False)


def _torch_reason(error: BaseException) -> str:
    """The reason of a refused ``torch.load(weights_only=True)`` in one short line (torch's message is ~8 lines of
    advice around a line such as "Unsupported operand 149")."""
    text = str(error)
    _, sep, tail = text.partition("WeightsUnpickler error:")
    if sep:
        text = tail.split("Check the documentation")[0]
    text = " ".join(text.split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _check_zip_directory(path: Path, where: str) -> None:
    """The zip's end-of-central-directory record announces at most :data:`MAX_ZIP_ENTRIES` entries (read before
    ``zipfile`` parses, and allocates, the whole directory); ``ValueError`` otherwise or without the record."""
    tail_len = 22 + 0xFFFF  # the record (22 bytes) and at most a 64 KiB comment
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - tail_len))
        tail = f.read()
    start = tail.rfind(b"PK\x05\x06")
    if start < 0 or len(tail) - start < 22:
        raise ValueError(f"{where} is not a zip file (no end-of-central-directory record)")
    entries, directory = struct.unpack("<HI", tail[start + 10 : start + 16])
    if entries > MAX_ZIP_ENTRIES or directory > MAX_ZIP_ENTRIES * 1024:  # also catches ZIP64's 0xFFFF markers
        raise ValueError(
            f"{where}: its zip directory lists {entries:,} entries in {directory:,} bytes, more than "
            f"{MAX_ZIP_ENTRIES} entries / {MAX_ZIP_ENTRIES * 1024:,} bytes"
        )


class ObsNormalizer:
    """VecNormalize's observation normalisation from its statistics: ``clip((obs - mean) / sqrt(var + eps), +-clip)``.

    Args:
        mean, var: running mean and variance, shape (obs_dim,).
        count: number of samples behind them (kept to resume training).
        epsilon: added to ``var`` (avoids a division by zero).
        clip_obs: bound of the normalised observation.
    """

    def __init__(self, mean: np.ndarray, var: np.ndarray, count: float, epsilon: float, clip_obs: float) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.count = float(count)
        self.epsilon = float(epsilon)
        self.clip_obs = float(clip_obs)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Normalised observations, same shape as ``obs`` (..., obs_dim), float32."""
        out = np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)
        return out.astype(np.float32)


def save_obs_normalizer(vec_normalize: Any, path: str | Path) -> None:
    """Write a VecNormalize's observation statistics as ``.npz`` (plain arrays, no pickle), atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    rms = vec_normalize.obs_rms
    np.savez(
        tmp,
        mean=np.asarray(rms.mean, np.float64),
        var=np.asarray(rms.var, np.float64),
        count=np.float64(rms.count),
        epsilon=np.float64(vec_normalize.epsilon),
        clip_obs=np.float64(vec_normalize.clip_obs),
    )
    tmp.replace(path)


#: The prior of SB3's running statistics (``RunningMeanStd``: mean 0, var 1, count 1e-4): every update adds to
#: ``var * count`` (the sum of squared deviations), so statistics VecNormalize wrote have ``var * count`` >= 1e-4.
_PRIOR_SQUARES = 1e-4
#: Reset observations a run adds to its statistics beyond its steps: ``n_envs`` per start (a fresh run, each
#: resume), allowed for this many starts.
_MAX_STARTS = 64


def normalizer_defaults() -> tuple[float, float]:
    """``(epsilon, clip_obs)`` of SB3's ``VecNormalize``, read from its signature: what every statistics file
    ``train.py`` (``VecNormalize(norm_obs=True, norm_reward=False)``) and the distillation write."""
    import inspect

    from stable_baselines3.common.vec_env import VecNormalize

    parameters = inspect.signature(VecNormalize.__init__).parameters
    return float(parameters["epsilon"].default), float(parameters["clip_obs"].default)


def load_obs_normalizer(
    path: str | Path,
    obs_dim: int,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    max_count: float | None = None,
) -> ObsNormalizer:
    """Read statistics written by :func:`save_obs_normalizer` (``allow_pickle=False``; ``ValueError`` naming the
    file and the field if malformed or outside what training writes).

    Checked: the keys, shapes ((obs_dim,) for mean and var), finite values; ``epsilon`` and ``clip_obs`` equal to
    VecNormalize's (:func:`normalizer_defaults`: no run writes others); var > 0 and ``var * count`` at least the
    running statistics' prior (1e-4); count >= 1 and, with ``max_count``, at most it (the observations the run
    saw).  With ``bounds`` (the observation space's low and high), the mean inside them and the variance at most
    ``((high - low) / 2)^2`` (the largest variance of values inside them): a running mean and variance of
    observations of that space cannot be outside.
    """
    path = Path(path)
    where = f"normalisation file {str(path)!r}"
    try:
        size = path.stat().st_size
        if size > MAX_NORMALIZER_BYTES:
            raise ValueError(f"{where} has {size:,} bytes, more than {MAX_NORMALIZER_BYTES:,}")
        _check_zip_directory(path, where)
        with zipfile.ZipFile(path) as zf:
            declared = sum(i.file_size for i in zf.infolist())
        if declared > MAX_NORMALIZER_BYTES:
            raise ValueError(f"{where} declares {declared:,} bytes uncompressed, more than {MAX_NORMALIZER_BYTES:,}")
        with np.load(path, allow_pickle=False) as data:
            values = {k: np.asarray(data[k], dtype=np.float64) for k in NORMALIZER_KEYS}
    except KeyError as e:
        raise ValueError(f"{where} lacks {e}") from None
    except (OSError, ValueError, EOFError, MemoryError, TypeError, zipfile.BadZipFile) as e:
        if isinstance(e, ValueError) and str(e).startswith(where):
            raise
        raise ValueError(f"{where} is not a plain .npz: {e}") from None
    if values["mean"].shape != (obs_dim,) or values["var"].shape != (obs_dim,):
        raise ValueError(
            f"{where}: mean/var must have the observation's shape ({obs_dim},), got {values['mean'].shape} / "
            f"{values['var'].shape}"
        )
    for key in ("count", "epsilon", "clip_obs"):
        if values[key].shape != ():
            raise ValueError(f"{where}: {key!r} must be a scalar, got shape {values[key].shape}")
    for key, v in values.items():
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{where}: statistics must be finite (no NaN or inf); {key!r} is not")
    mean, var = values["mean"], values["var"]
    count, epsilon, clip_obs = float(values["count"]), float(values["epsilon"]), float(values["clip_obs"])
    if np.any(var <= 0):
        raise ValueError(f"{where}: var must be > 0 (a zero variance scales its entry by 1 / sqrt(epsilon))")
    for key, value, default in zip(("epsilon", "clip_obs"), (epsilon, clip_obs), normalizer_defaults(), strict=True):
        if value != default:
            raise ValueError(
                f"{where}: {key!r} must be VecNormalize's {default:g} (what training writes), got {value:g}"
            )
    untouched = count == _PRIOR_SQUARES and np.all(mean == 0.0) and np.all(var == 1.0)  # saved before any step
    if not (count >= 1 or untouched):
        raise ValueError(f"{where}: 'count' must be >= 1 (the observations behind the statistics), got {count:g}")
    if max_count is not None and count > max_count:
        raise ValueError(
            f"{where}: 'count' {count:,.0f} is more than the {max_count:,.0f} observations its run saw "
            "(timesteps_done, warm-up, labels and resets)"
        )
    k = int(np.argmin(var * count))
    if var[k] * count < _PRIOR_SQUARES * (1 - 1e-6):
        raise ValueError(
            f"{where}: 'var'[{k}] = {var[k]:.3g} with count {count:,.0f} is below what running statistics can reach "
            f"(var * count >= {_PRIOR_SQUARES:g})"
        )
    if bounds is not None:
        low, high = (np.asarray(b, dtype=np.float64) for b in bounds)
        slack = 1e-9 * np.maximum(1.0, high - low)
        outside = np.flatnonzero((mean < low - slack) | (mean > high + slack))
        if outside.size:
            k = int(outside[0])
            raise ValueError(
                f"{where}: 'mean'[{k}] = {mean[k]:.6g} lies outside the observation's range [{low[k]:g}, {high[k]:g}]"
            )
        largest = ((high - low) / 2.0) ** 2 * (1 + 1e-9)
        over = np.flatnonzero(var > largest)
        if over.size:
            k = int(over[0])
            raise ValueError(
                f"{where}: 'var'[{k}] = {var[k]:.6g} is more than the largest variance {largest[k]:.6g} of values in "
                f"the observation's range [{low[k]:g}, {high[k]:g}]"
            )
    return ObsNormalizer(mean, var, count, epsilon, clip_obs)


class TrainedAgent:
    """A trained SB3 policy network with its residual base and normalisation, as an SB3-style policy.

    A recurrent policy (:data:`RECURRENT_ALGOS`: RecurrentPPO's LSTM) takes and returns its hidden state as
    SB3's ``RecurrentPPO.predict`` does: ``predict(obs, state, episode_start)`` returns ``(action, state)``,
    the state a pair of arrays (n_lstm_layers, n, lstm_hidden_size), zeroed for the rows whose
    ``episode_start`` is true.  A caller that does not pass ``state`` (None) gets the state the agent returned
    last, carried for it -- as long as the batch size stays the same and :meth:`reset` was not called (both
    start from zeros) -- so a loop that calls ``reset()`` at the start of an episode or passes ``episode_start``
    but not ``state`` rolls the recurrent policy out correctly too.

    Args:
        model: the SB3 policy network (``predict(obs, deterministic=...)``), e.g. an ``SACPolicy``.
        config: the config dict saved by ``train.py``.
        obs_normalizer: an :class:`ObsNormalizer` (or anything with ``normalize_obs``) or None.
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
        normalizer = load_obs_normalizer(stats, space.shape[0], (space.low, space.high), _max_count(config))
    policy = build_policy(config, f"config {str(cfg_file)!r}")
    load_policy_weights(policy, path)
    _check_normalisation_record(config, cfg_file, path)
    return TrainedAgent(policy, config, normalizer)


def _max_count(config: dict[str, Any]) -> float | None:
    """The most observations a run's statistics can count: its steps (``timesteps_done``), the replay buffer's
    warm-up, the distillation's labels and ``n_envs`` reset observations per start (:data:`_MAX_STARTS`); None
    without ``timesteps_done`` and ``n_envs``."""
    done, n_envs = config.get("timesteps_done"), config.get("n_envs")
    if not (_is_count(done) and _is_count(n_envs)):
        return None
    warmup = config["hyperparams"].get("warmup_steps", 0)
    labels = config.get("distilled", {}).get("labels", 0)
    return float(done + warmup + labels + n_envs * _MAX_STARTS + 1)


def zip_normalisation(zip_path: Path) -> bool | None:
    """Whether the on-policy model of ``zip_path`` was trained on normalised observations, from its zip: SB3's
    ``data`` entry (JSON; its pickled entries are left encoded, never decoded) records ``_last_original_obs``,
    which an on-policy algorithm sets only under VecNormalize.  None when it cannot tell (no ``data``, no step
    taken, not JSON)."""
    try:
        with zipfile.ZipFile(zip_path) as zf:
            info = zf.getinfo("data")
            if info.file_size > MAX_CONFIG_BYTES:
                return None
            data = json.loads(zf.read(info))
    except (KeyError, OSError, ValueError, RecursionError, zipfile.BadZipFile, NotImplementedError, RuntimeError):
        return None
    if not isinstance(data, dict) or data.get("_last_obs") is None or "_last_original_obs" not in data:
        return None
    return data["_last_original_obs"] is not None


def _check_normalisation_record(config: dict[str, Any], cfg_file: Path, zip_path: Path) -> None:
    """An on-policy model's zip and its config agree on the observation normalisation (:func:`zip_normalisation`;
    the off-policy algorithms record nothing that tells); ``ValueError`` naming both files otherwise."""
    from edt_lab.training.algorithms import ALGORITHMS

    if ALGORITHMS[config["algo"]].off_policy:
        return
    trained = zip_normalisation(zip_path)
    config_says = config["vecnormalize"] is not None
    if trained is None or trained == config_says:
        return
    if trained:
        raise ValueError(
            f"config {str(cfg_file)!r}: 'vecnormalize' is null, but model {str(zip_path)!r} was trained on "
            "normalised observations (its zip records VecNormalize's original observations)"
        )
    raise ValueError(
        f"config {str(cfg_file)!r}: 'vecnormalize' names {config['vecnormalize']!r}, but model {str(zip_path)!r} "
        "was trained on raw observations (its zip records no VecNormalize)"
    )
