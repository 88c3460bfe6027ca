"""Train an agent on an edt-gym scenario with Stable-Baselines3, optionally residual on a paper controller.

    edt-train | python train.py
              [--algo {sac,td3,ppo}] [--scenario NAME] [--residual {none,decoupling,model-following}]
              [--timesteps N] [--n-envs K] [--seed S] [--out DIR] [--vec {dummy,subproc,native}]
              [--normalize | --no-normalize] [--overwrite] [--quiet] [--no-progress]
              [--resume CHECKPOINT.zip --trust-checkpoint] [--hyperparams KEY=VALUE ...]

Defaults: SAC, residual on the decoupling law, scenario ``saturated``, the
hyperparameters of ``hyperparams/<algo>.yml`` (``default`` merged with the
scenario's section, then with ``--hyperparams``; the files and values are read
with ``yaml.safe_load``, never evaluated, and checked against :data:`HYPERPARAMS`
and the chosen algorithm's SB3 constructor before anything is built or written).
Writes into ``--out`` (refused if it already holds files, unless ``--overwrite``;
default ``runs/<scenario>-<residual>-<algo>-s<seed>``):

- ``model.zip`` (final), ``best_model.zip`` (best on the evaluation episodes,
  saved whenever the evaluation improves), ``checkpoints/model_<N>_steps.zip``;
  each with its config ``.json`` beside it (everything needed to rebuild the
  environment, the scenario, the residual base and the policy network) and,
  when normalising, its observation statistics ``<name>_vecnormalize.npz``;
- ``eval/evaluations.npz`` (SB3's ``timesteps``, ``results``, ``ep_lengths``, and
  ``successes`` and ``final_errors`` (rad) per evaluation episode), TensorBoard logs in ``tb/``
  (the ``tensorboard --logdir`` command is printed at the start).

**Steps.**  ``--timesteps`` (default: the recipe's ``n_timesteps``) is the number of
environment steps this invocation trains, at most :data:`MAX_TIMESTEPS`.  SB3 steps
all ``n_envs`` environments at once and PPO collects whole rollouts, so the run
trains the next multiple of ``n_envs`` (SAC/TD3: ``n_envs * train_freq``; PPO:
``n_envs * n_steps``) at or above it; a note says so when that differs.

**Evaluation and checkpoints.**  Every ``eval_freq`` steps the policy is evaluated
on ``eval_episodes`` episodes and, unless ``--quiet``, one line is printed: the step
count, the mean return (environment units) with its standard deviation, the mean
final angle error (rad), the success rate (not terminated and within 0.02 rad at
the end) and the training throughput (env-steps/s, evaluation time excluded).  A
checkpoint is written every ``checkpoint_freq`` steps.  The frequencies scale to the
run: unless given with ``--hyperparams``, ``eval_freq`` is min(recipe's, T / 10) and
``checkpoint_freq`` min(recipe's, T / 2), T the steps this run trains (recipe
defaults 10 000 and 25 000 unless the YAML sets them); and a last evaluation runs at
the end of training when none fell on the final step.  So any run leaves
``best_model.zip``, ``eval/evaluations.npz`` and (unless ``checkpoint_freq`` was set
above T) a checkpoint.

Each config is written after the network it describes, atomically (tmp file +
``os.replace``), and the old config is removed before a model file is
replaced, so no file ever pairs a network with another network's config.
Ctrl-C saves the current model as ``model.zip`` with ``"interrupted": true``
in its config and exits with status 130.  Nothing is written before the model
is built: a refused or failed setup leaves no folder behind and an ``--overwrite``
removes the old run only once the new one is ready to train.

**Resume.**  ``--resume`` loads the checkpoint with SB3's full ``load``, which unpickles
code from the zip: it requires ``--trust-checkpoint``.  (Evaluation never
unpickles: :func:`edt_lab.agents.bundle.load_agent` reads the weights only.)  The run
continues in the checkpoint's own run folder (the folder of ``model.zip`` /
``best_model.zip``, or the parent of ``checkpoints/``) unless ``--out`` names an
empty or new folder; a folder holding another run is never written.  It is refused
when the checkpoint's folder is not a run folder of that checkpoint's run, and when
the folder's ``model.zip`` is further trained than the checkpoint (it would be
replaced by a continuation of an older state: resume from ``model.zip``, or
``--out`` elsewhere).  Algorithm, scenario, residual, seed, ``n_envs``, ``vec`` and
normalisation are the run's recorded ones (a contradicting command-line value is
refused); ``--timesteps`` is required and counts the *additional* steps
(``timesteps_done`` = checkpoint's + these); only :data:`RESUME_OVERRIDES` may change.
In its own folder, the evaluations continue ``eval/evaluations.npz`` and
``best_model.zip`` is only replaced by a better evaluation than the recorded best.

**Ranges** (beyond the types; :data:`HYPERPARAMS` has them, the error messages quote them):
``learning_rate`` and ``clip_range`` in (0, 1], ``reward_scale`` in (0, 10], ``residual_scale`` in
(0, 2], ``residual_cost``, ``vf_coef`` and ``ent_coef`` (a number or ``auto_<init>``; PPO: a number
only) at most 1e3, ``target_entropy`` at most 2 log 2, noise scales at most 10, ``train_freq`` <= 1e5,
``gradient_steps`` and ``n_epochs`` <= 1000, ``eval_episodes`` <= 1e4, ``policy_kwargs.log_std_init``
in [-20, 2], ``--timesteps`` <= 1e12, ``--n-envs`` <= :data:`MAX_N_ENVS`, ``--torch-threads`` <= 256;
the replay or rollout buffer and the networks must fit in half of this machine's memory; off-policy
``batch_size`` and ``warmup_steps`` at most ``buffer_size``; PPO needs ``batch_size`` > 1 and
``n_steps * n_envs`` > 1 (advantage normalisation); ``policy_kwargs`` keys must be arguments of the
algorithm's policy class.  (Larger values overflowed the losses to NaN, ran for ever or exhausted the
memory.)  Should a run still diverge, it stops with one line and exit status 2.

The training environments draw their episodes from generators seeded with
``seed + rank`` at the first reset; the evaluation callback uses episode seeds
from ``seed + 1_000_000`` on.  Report results on other seeds (edt-eval).

This is the only module that builds SB3 models; ``train.py`` and the ``edt-train``
console script call :func:`main`.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import inspect
import json
import math
import operator
import os
import platform
import re
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from baselines.registry import residual_base_names
from edt_lab.agents.bundle import (
    POLICY_CLASSES,
    check_policy_kwargs,
    config_path,
    env_config_of,
    load_obs_normalizer,
    policy_kwargs_from_config,
    policy_kwargs_to_config,
    read_config,
    resolve_inside,
    save_obs_normalizer,
)

ROOT = Path(__file__).resolve().parents[2]  # the source checkout: hyperparams/ lives there
HYPERPARAMS_DIR = ROOT / "hyperparams"
DEFAULT_REWARD_SCALE = 0.01  # rewards reach -100 per step (and a lump on termination): keep targets O(1)
EVAL_SEED_OFFSET = 1_000_000
VEC_KINDS = ("dummy", "subproc", "native")
EXIT_INTERRUPTED = 130  # the shell's code for SIGINT: a script can tell an interrupted run from a finished one
RUN_FILES = ("model.zip", "model.json", "model_vecnormalize.npz", "best_model.zip", "best_model.json")
RUN_FILES += ("best_model_vecnormalize.npz",)
RUN_DIRS = ("checkpoints", "eval")
MAX_TIMESTEPS = 10**12  # environment steps of one invocation (years at 10^4 steps/s; SB3 logs them as int64)
MAX_N_ENVS = 4096
MAX_TORCH_THREADS = 256
DEFAULT_EVAL_FREQ = 10_000  # steps, when the recipe sets none
DEFAULT_CHECKPOINT_FREQ = 25_000


class TrainError(Exception):
    """A user error, reported as one line."""


class VecScaleReward(VecEnvWrapper):
    """Multiply rewards by a constant (the monitor inside records the environment's own rewards)."""

    def __init__(self, venv, scale: float) -> None:
        super().__init__(venv)
        self.scale = scale

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


# ------------------------------------------------------------- algorithms
def _zero_sac(model, log_std_bias: float = -2.3) -> None:
    """SAC: the mean head (``actor.mu``) is zeroed, the log-std head starts at std = exp(-2.3) ~ 0.1 before tanh.

    With gSDE (``use_sde``) ``actor.mu`` is the linear layer followed by a Hardtanh (SB3's ``clip_mean``) and
    ``actor.log_std`` the exploration matrix's parameter, left at ``policy_kwargs.log_std_init`` (SB3's -3).
    """
    import torch as th

    mu = model.actor.mu
    last = mu if isinstance(mu, th.nn.Linear) else [m for m in mu if isinstance(m, th.nn.Linear)][-1]
    last.weight.zero_()
    last.bias.zero_()
    if isinstance(model.actor.log_std, th.nn.Linear):
        model.actor.log_std.weight.zero_()
        model.actor.log_std.bias.fill_(log_std_bias)


def _zero_td3(model) -> None:
    """TD3: the last linear layer of the actor (and its target)."""
    import torch as th

    last = [m for m in model.actor.mu if isinstance(m, th.nn.Linear)][-1]
    last.weight.zero_()
    last.bias.zero_()
    model.actor_target.load_state_dict(model.actor.state_dict())


def _zero_ppo(model) -> None:
    """PPO: ``action_net`` (the initial std comes from ``log_std_init``)."""
    model.policy.action_net.weight.zero_()
    model.policy.action_net.bias.zero_()


@dataclass(frozen=True)
class Algorithm:
    """One SB3 algorithm as train.py uses it.

    Attributes:
        name: the ``--algo`` value.
        sb3_class: ``"module:Class"`` of the SB3 algorithm (imported on use).
        off_policy: has a replay buffer (warm-up with base-controller data applies).
        zero_last_layer: makes the initial deterministic policy output zero (residual runs start at the base).
        policies: the policy class names allowed in ``policy`` (those :func:`edt_lab.agents.bundle.load_agent`
            rebuilds).
    """

    name: str
    sb3_class: str
    off_policy: bool
    zero_last_layer: Callable[[Any], None]

    @property
    def policies(self) -> tuple[str, ...]:
        return tuple(POLICY_CLASSES[self.name])

    def cls(self):
        module, name = self.sb3_class.split(":")
        return getattr(importlib.import_module(module), name)


#: The algorithms, by ``--algo`` name: the one table train.py reads.
ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("sac", "stable_baselines3:SAC", True, _zero_sac),
        Algorithm("td3", "stable_baselines3:TD3", True, _zero_td3),
        Algorithm("ppo", "stable_baselines3:PPO", False, _zero_ppo),
    )
}


def zero_last_layer(model, algo: str) -> None:
    """Make the initial deterministic policy output zero (see :class:`Algorithm`)."""
    import torch as th

    with th.no_grad():
        ALGORITHMS[algo].zero_last_layer(model)


# ------------------------------------------------------------ hyperparameters
def _real(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _pos(v: Any) -> bool:
    return _real(v) and v > 0


def _nonneg(v: Any) -> bool:
    return _real(v) and v >= 0


def _pos_int(v: Any) -> bool:
    return _int(v) and v > 0


def _unit(v: Any) -> bool:
    return _real(v) and 0 < v <= 1


def _within(lo: float, hi: float, lo_open: bool = False) -> Callable[[Any], bool]:
    """A check: a finite number in [lo, hi] ((lo, hi] if ``lo_open``)."""
    return lambda v: _real(v) and (v > lo if lo_open else v >= lo) and v <= hi


MAX_COEF = 1e3  # the largest loss or reward coefficient accepted (larger ones overflow float32 losses to NaN)
#: The largest entropy of a tanh-squashed 2-D action (uniform on [-1, 1]^2): a higher SAC target is unreachable
#: and drives the entropy coefficient up without bound.
MAX_TARGET_ENTROPY = 2 * math.log(2.0)
LOG_STD_RANGE = (-20.0, 2.0)  # SB3's own clamp of SAC's log-std; PPO's std = exp(log_std_init)


def _ent_coef(v: Any) -> bool:
    if isinstance(v, str):
        if v == "auto":
            return True
        head, _, tail = v.partition("_")
        try:
            return head == "auto" and _pos(float(tail)) and float(tail) <= MAX_COEF
        except ValueError:
            return False
    return _nonneg(v) and v <= MAX_COEF


#: Every hyperparameter train.py accepts: ``key -> (what it must be, check, SB3 argument?)``.  A key is
#: accepted for an algorithm if it is project-only (not SB3) or an argument of that SB3 class.
HYPERPARAMS: dict[str, tuple[str, Callable[[Any], bool], bool]] = {
    # SB3 arguments
    "policy": ("a policy class name", lambda v: isinstance(v, str), True),
    "policy_kwargs": ("a mapping", lambda v: isinstance(v, dict), True),
    "learning_rate": ("a number in (0, 1]", _unit, True),
    "batch_size": ("a positive int", _pos_int, True),
    "buffer_size": ("a positive int", _pos_int, True),
    "learning_starts": ("an int >= 0", lambda v: _int(v) and v >= 0, True),
    "gamma": ("a number in (0, 1]", _unit, True),
    "tau": ("a number in (0, 1]", _unit, True),
    "train_freq": ("an int in [1, 100000]", lambda v: _int(v) and 1 <= v <= 100_000, True),
    "gradient_steps": ("an int in [1, 1000] or -1", lambda v: _int(v) and (1 <= v <= 1000 or v == -1), True),
    "ent_coef": ("a number in [0, 1e3], 'auto' or 'auto_<initial value in (0, 1e3]>'", _ent_coef, True),
    "target_update_interval": ("a positive int", _pos_int, True),
    "target_entropy": (
        f"'auto' or a number <= 2 log 2 = {MAX_TARGET_ENTROPY:.4f}",
        lambda v: v == "auto" or (_real(v) and v <= MAX_TARGET_ENTROPY),
        True,
    ),
    "policy_delay": ("a positive int", _pos_int, True),
    "target_policy_noise": ("a number in [0, 10]", _within(0, 10), True),
    "target_noise_clip": ("a number in [0, 10]", _within(0, 10), True),
    "n_steps": ("a positive int", _pos_int, True),
    "n_epochs": ("an int in [1, 1000]", lambda v: _int(v) and 1 <= v <= 1000, True),
    "gae_lambda": ("a number in (0, 1]", _unit, True),
    "clip_range": ("a number in (0, 1]", _unit, True),
    "clip_range_vf": ("null or a number in (0, 1e3]", lambda v: v is None or _within(0, MAX_COEF, True)(v), True),
    "normalize_advantage": ("a bool", lambda v: isinstance(v, bool), True),
    "vf_coef": ("a number in [0, 1e3]", _within(0, MAX_COEF), True),
    "max_grad_norm": ("a positive number", _pos, True),
    "target_kl": ("null or a positive number", lambda v: v is None or _pos(v), True),
    "use_sde": ("a bool", lambda v: isinstance(v, bool), True),
    "sde_sample_freq": ("an int >= -1", lambda v: _int(v) and v >= -1, True),
    "stats_window_size": ("a positive int", _pos_int, True),
    # project-only keys
    "n_timesteps": (
        "a positive int <= 1e12",
        lambda v: (_pos_int(v) or (_pos(v) and float(v).is_integer())) and v <= MAX_TIMESTEPS,
        False,
    ),
    "residual_scale": ("a number in (0, 2]", _within(0, 2, True), False),
    "observe_base": ("a bool", lambda v: isinstance(v, bool), False),
    "normalize": ("a bool", lambda v: isinstance(v, bool), False),
    "warmup_steps": ("an int >= 0", lambda v: _int(v) and v >= 0, False),
    "warmup_noise": ("a number in [0, 10]", _within(0, 10), False),
    "action_noise_std": ("a number in [0, 10]", _within(0, 10), False),
    "reward_scale": ("a number in (0, 10]", _within(0, 10, True), False),
    "residual_cost": ("a number in [0, 1e3]", _within(0, MAX_COEF), False),
    "eval_freq": ("a positive int", _pos_int, False),
    "eval_episodes": ("an int in [1, 10000]", lambda v: _int(v) and 1 <= v <= 10_000, False),
    "checkpoint_freq": ("a positive int", _pos_int, False),
    "n_envs": ("an int in [1, 4096]", lambda v: _int(v) and 1 <= v <= MAX_N_ENVS, False),
    "vec": ("one of 'dummy', 'subproc', 'native'", lambda v: v in VEC_KINDS, False),
}
EXTRA_KEYS = frozenset(k for k, (_, _, sb3) in HYPERPARAMS.items() if not sb3)
#: What a resumed model can still change (set on the loaded model); every other override is refused.
RESUME_OVERRIDES = frozenset(
    {"learning_rate", "batch_size", "gamma", "tau", "gradient_steps", "n_epochs", "max_grad_norm", "vf_coef"}
    | {"reward_scale", "eval_freq", "eval_episodes", "checkpoint_freq", "n_timesteps"}
)


def allowed_hyperparams(algo: str) -> set[str]:
    """The hyperparameter keys accepted for ``algo``."""
    signature = set(inspect.signature(ALGORITHMS[algo].cls().__init__).parameters)
    return {k for k, (_, _, sb3) in HYPERPARAMS.items() if not sb3 or k in signature}


_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def parse_overrides(overrides: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings as a dict (values parsed as YAML, never evaluated)."""
    out: dict[str, Any] = {}
    for item in overrides:
        if "=" not in item:
            raise TrainError(f"--hyperparams takes KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as e:
            raise TrainError(f"--hyperparams {key.strip()}: not a YAML value: {str(e).splitlines()[0]}") from None
        if isinstance(parsed, str) and _FLOAT.fullmatch(parsed):
            parsed = float(parsed)  # YAML 1.1 reads 1e-4 (no dot) as a string
        out[key.strip()] = parsed
    return out


def validate_hyperparams(algo: str, hp: dict[str, Any], where: str = "hyperparameter") -> dict[str, Any]:
    """Check every key and value of ``hp`` for ``algo`` (:class:`TrainError` naming the key)."""
    allowed = allowed_hyperparams(algo)
    unknown = sorted((k for k in hp if k not in allowed), key=str)
    if unknown:
        raise TrainError(f"unknown hyperparameter(s) {unknown} for {algo}; known: {', '.join(sorted(allowed))}")
    for key, value in hp.items():
        what, ok, _ = HYPERPARAMS[key]
        if not ok(value):
            raise TrainError(f"{where} {key} must be {what}, got {value!r}")
    policy = hp.get("policy", "MlpPolicy")
    if policy not in ALGORITHMS[algo].policies:
        raise TrainError(f"{where} policy must be one of {', '.join(ALGORITHMS[algo].policies)}, got {policy!r}")
    try:
        check_policy_kwargs(hp.get("policy_kwargs", {}), f"{where} policy_kwargs")
    except ValueError as e:
        raise TrainError(str(e)) from None
    for key in ("residual_scale", "observe_base", "normalize"):
        if key not in hp:
            raise TrainError(f"{where} {key} is required (set it in hyperparams/{algo}.yml or --hyperparams)")
    check_algorithm_values(algo, hp, where)
    return hp


def check_algorithm_values(algo: str, hp: dict[str, Any], where: str = "hyperparameter") -> None:
    """The constraints of ``algo``'s SB3 constructor and training that the per-key checks cannot see.

    Raises :class:`TrainError` naming the key: PPO's ``ent_coef`` must be a number (SB3 learns it for SAC
    only), PPO's ``batch_size`` > 1 with advantage normalisation, an off-policy ``batch_size`` at most the
    ``buffer_size`` (and ``warmup_steps`` too: more would overwrite itself), ``policy_kwargs.log_std_init`` in
    :data:`LOG_STD_RANGE`.
    """
    if algo == "ppo" and isinstance(hp.get("ent_coef"), str):
        raise TrainError(
            f"{where} ent_coef must be a number in [0, 1e3] for ppo (only sac learns it), got {hp['ent_coef']!r}"
        )
    if algo == "ppo" and hp.get("normalize_advantage", True) and hp.get("batch_size", 64) < 2:
        raise TrainError(f"{where} batch_size must be > 1 for ppo with normalize_advantage, got {hp['batch_size']}")
    if ALGORITHMS[algo].off_policy and hp.get("warmup_steps", 0) > hp.get("buffer_size", 1_000_000):
        raise TrainError(
            f"{where} warmup_steps must be at most buffer_size ({hp.get('buffer_size', 1_000_000)}), "
            f"got {hp['warmup_steps']}"
        )
    if ALGORITHMS[algo].off_policy and hp.get("batch_size", 256) > hp.get("buffer_size", 1_000_000):
        raise TrainError(
            f"{where} batch_size must be at most buffer_size ({hp.get('buffer_size', 1_000_000)}), "
            f"got {hp['batch_size']}"
        )
    log_std = hp.get("policy_kwargs", {}).get("log_std_init")
    if log_std is not None and not LOG_STD_RANGE[0] <= log_std <= LOG_STD_RANGE[1]:
        raise TrainError(
            f"{where} policy_kwargs.log_std_init must be in [{LOG_STD_RANGE[0]:g}, {LOG_STD_RANGE[1]:g}], "
            f"got {log_std!r}"
        )


def check_buildable(algo: str, hp: dict[str, Any], n_envs: int, obs_dim: int) -> None:
    """What a fresh ``algo`` model built from ``hp`` on ``n_envs`` environments needs (:class:`TrainError`).

    ``policy_kwargs`` keys must be arguments of the algorithm's policy class (``use_sde`` is the top-level
    key); PPO needs ``n_steps * n_envs`` > 1; the replay or rollout buffer and the networks (parameters,
    gradients, Adam's two moments, target copies; float32) must fit in half of the physical memory.
    ``obs_dim``: the length of the policy's observation.
    """
    algorithm = ALGORITHMS[algo]
    module, name = POLICY_CLASSES[algo][hp.get("policy", "MlpPolicy")].split(":")
    policy_cls = getattr(importlib.import_module(module), name)
    accepted = set(inspect.signature(policy_cls.__init__).parameters) - {"self", "use_sde"}
    kwargs = hp.get("policy_kwargs", {})
    for key in kwargs:
        if key not in accepted:
            hint = " (set the hyperparameter use_sde instead)" if key == "use_sde" else ""
            raise TrainError(f"hyperparameter policy_kwargs.{key} is not an argument of {algo}'s {name}{hint}")
    if algo == "ppo" and hp.get("normalize_advantage", True) and hp.get("n_steps", 2048) * n_envs < 2:
        raise TrainError(
            f"hyperparameter n_steps * n_envs must be > 1 for ppo, got {hp.get('n_steps', 2048)} * {n_envs}"
        )
    n_act = 2
    if algorithm.off_policy:
        buffer = hp.get("buffer_size", 1_000_000) * (2 * obs_dim + n_act + 3) + hp.get("batch_size", 256) * (
            obs_dim + 8
        )
        what = "buffer_size"
    else:
        buffer = hp.get("n_steps", 2048) * n_envs * (obs_dim + n_act + 6)
        what = "n_steps * n_envs"
    arch = kwargs.get("net_arch", [256, 256] if algorithm.off_policy else [64, 64])
    nets = arch.values() if isinstance(arch, dict) else [arch, arch]
    params = sum(sum(a * b for a, b in zip([obs_dim, *layers], [*layers, n_act], strict=False)) for layers in nets)
    params *= kwargs.get("n_critics", 2) if algorithm.off_policy else 1
    need = 4 * (buffer + 8 * params)  # bytes; a network: weights, gradients, 2 Adam moments, a target copy (x2)
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not POSIX: no check
        return
    if need > memory / 2:
        raise TrainError(
            f"hyperparameters {what} and policy_kwargs.net_arch need ~{need / 2**30:.1f} GiB, "
            f"more than half of this machine's {memory / 2**30:.1f} GiB"
        )


def read_recipe(algo: str) -> dict[str, Any]:
    """``hyperparams/<algo>.yml`` as a mapping of sections (read with ``yaml.safe_load``: tags never run code)."""
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        table = yaml.safe_load(path.read_text())
    except OSError as e:
        raise TrainError(f"cannot read the recipe {str(path)!r}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise TrainError(f"recipe {str(path)!r} is not UTF-8 text") from None
    except yaml.YAMLError as e:
        first = " ".join(str(e).split())
        raise TrainError(f"recipe {str(path)!r} is not plain YAML: {first}") from None
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise TrainError(f"recipe {str(path)!r} must be a mapping of sections, got {type(table).__name__}")
    for section, values in table.items():
        if values is not None and not isinstance(values, dict):
            raise TrainError(f"recipe {str(path)!r}: section {section!r} must be a mapping, got {values!r}")
    return table


def load_hyperparams(algo: str, scenario: str, overrides: list[str]) -> dict[str, Any]:
    """``hyperparams/<algo>.yml``: ``default`` <- scenario section <- ``KEY=VALUE`` overrides, validated."""
    table = read_recipe(algo)
    hp = {**(table.get("default") or {}), **(table.get(scenario) or {}), **parse_overrides(overrides)}
    return validate_hyperparams(algo, hp)


def env_config(scenario: str, env) -> dict[str, Any]:
    """JSON-friendly resolved environment arguments of a built env (for the saved config)."""
    return {**env_config_of(env), "scenario": scenario}


def model_hyperparams(model, hp: dict[str, Any], algo: str) -> dict[str, Any]:
    """``hp`` with every SB3 value replaced by what ``model`` really has (read back from the model)."""
    out = dict(hp)
    for key, (_, _, sb3) in HYPERPARAMS.items():
        if not sb3 or key in ("policy", "policy_kwargs") or not hasattr(model, key):
            continue
        value = getattr(model, key)
        if key == "train_freq" and hasattr(value, "frequency"):
            value = value.frequency
        if isinstance(value, (np.integer, np.floating)):
            value = value.item()
        if value is None or isinstance(value, (bool, int, float, str)):
            out[key] = value
    out["policy_kwargs"] = policy_config(model, algo)["policy_kwargs"]
    return out


def policy_config(model, algo: str) -> dict[str, Any]:
    """The ``policy`` section of a config: the class name and the keyword arguments the network was built with."""
    kwargs = dict(model.policy_kwargs)
    if not ALGORITHMS[algo].off_policy:
        kwargs["use_sde"] = bool(model.use_sde)  # on-policy algorithms pass it to the policy themselves
    name = next(n for n, cls in model.policy_aliases.items() if cls is type(model.policy))
    return {"class": name, "policy_kwargs": policy_kwargs_to_config(kwargs)}


# ------------------------------------------------------------------ env setup
def make_env_fn(scenario: str, residual: str, hp: dict[str, Any], reward_scale: float | None):
    """A picklable factory of one training (``reward_scale`` set) or evaluation (None) environment."""
    return functools.partial(_build_env, scenario, residual, hp["residual_scale"], hp["observe_base"], reward_scale)


def _build_env(scenario: str, residual: str, scale: float, observe_base: bool, reward_scale: float | None):
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from baselines.registry import make_policy
    from edt_gym import scenarios
    from edt_gym.wrappers import ResidualWrapper

    env = scenarios.make(scenario)
    if residual != "none":
        base = make_policy(residual, env.unwrapped.max_current, task=env.unwrapped.task)
        env = ResidualWrapper(env, base, scale, observe_base)
    env = Monitor(env)  # episode returns in the environment's own reward units
    if reward_scale is not None and reward_scale != 1.0:
        env = gym.wrappers.TransformReward(env, functools.partial(operator.mul, reward_scale))
    return env


def make_native_vec(scenario: str, residual: str, hp: dict[str, Any], n_envs: int, seed: int, reward_scale: float):
    """The native batched vector env (one kernel call for all envs), with the same wrapper stack as the others."""
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.registry import make_policy
    from edt_gym import scenarios
    from edt_gym.sb3_vec_env import EDTVecEnv, ResidualVecEnv

    kwargs = scenarios.get(scenario).env_kwargs()
    venv = EDTVecEnv(n_envs, **kwargs)
    if residual != "none":
        base = make_policy(residual, venv.venv.max_current, task=scenarios.get(scenario).task)
        venv = ResidualVecEnv(venv, base, hp["residual_scale"], hp["observe_base"])
    venv = VecScaleReward(VecMonitor(venv), reward_scale)  # always, so train and eval envs have one type
    venv.seed(seed)
    return venv


def make_vec(env_fn, n_envs: int, seed: int, vec: str):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec == "subproc" and n_envs > 1:
        venv = SubprocVecEnv([env_fn] * n_envs, start_method="fork")
    else:
        venv = DummyVecEnv([env_fn] * n_envs)
    venv.seed(seed)
    return venv


def warmup_replay_buffer(model, venv, n_steps: int, noise: float, seed: int) -> None:
    """Fill the replay buffer with ``n_steps`` transitions of the base controller plus small residual noise.

    Stores the original (unnormalised) observations and the buffer actions as
    SB3's own ``_store_transition`` does, terminal observations included.
    """
    rng = np.random.default_rng(seed)
    obs = venv.reset()
    n_envs = venv.num_envs
    for _ in range(math.ceil(n_steps / n_envs)):
        action = np.clip(rng.normal(0.0, noise, (n_envs, 2)), -1.0, 1.0).astype(np.float32)
        new_obs, rewards, dones, infos = venv.step(action)
        next_obs = new_obs.copy()
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        model.replay_buffer.add(obs, next_obs, action, rewards, dones, infos)
        obs = new_obs
    model._last_obs = None  # learn() resets the environments


# -------------------------------------------------------------- saving runs
def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to ``path`` via a temporary file and ``os.replace`` (never a half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def save_bundle(model, folder: Path, stem: str, config: dict[str, Any], **extra: Any) -> Path:
    """Save ``stem.zip`` (+ ``stem_vecnormalize.npz`` when normalising), then its config ``stem.json``.

    Order: the old config is removed first, the model and statistics are
    written to temporary files and moved into place, the config last -- an
    interruption leaves a model without config (refused by ``load_agent``),
    never a network under another network's config.  ``extra`` entries are
    added to the config.
    """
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


class SaveBestCallback(BaseCallback):
    """``callback_on_new_best`` of the EvalCallback: saves ``best_model.zip`` with its config (and statistics)."""

    def __init__(self, folder: Path, config: dict[str, Any]) -> None:
        super().__init__()
        self.folder = folder
        self.config = config

    def _on_step(self) -> bool:
        best = float(self.parent.best_mean_reward) if self.parent is not None else None
        save_bundle(self.model, self.folder, "best_model", self.config, best_mean_reward=best, interrupted=False)
        return True


class CheckpointWithConfig(BaseCallback):
    """Every ``save_freq`` calls: ``checkpoints/model_<N>_steps.zip`` with its own config (and statistics)."""

    def __init__(self, save_freq: int, folder: Path, config: dict[str, Any]) -> None:
        super().__init__()
        self.save_freq = save_freq
        self.folder = folder
        self.config = config

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_bundle(self.model, self.folder, f"model_{self.num_timesteps}_steps", self.config, interrupted=False)
        return True


class EvalWithMetrics(EvalCallback):
    """SB3's :class:`EvalCallback` plus each episode's final angle error and success, one printed line per
    evaluation (unless ``quiet``) and a last evaluation after training (:meth:`evaluate_last`).

    The final angle error (rad) is :func:`edt_lab.evaluation.metrics.angle_errors`' norm at the episode's last step
    (``info["state"]``, and ``info["reference"]`` when tracking; nan where the environment does not report
    it); success: not terminated and final error <= :data:`edt_lab.evaluation.metrics.SETTLE_TOL`.  Both go into
    ``evaluations.npz`` (``final_errors``, ``successes``, shape (evaluations, episodes)) and TensorBoard
    (``eval/final_angle_error``, ``eval/success_rate``).
    """

    def __init__(self, eval_env, *, task: str, quiet: bool, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.task = task
        self.quiet = quiet
        self.evaluations_final_errors: list[list[float]] = []
        self._final_errors: list[float] = []
        self._mark = (0.0, 0)  # (wall clock s, num_timesteps) at the end of the previous evaluation

    def continue_run(self, npz: Path, best_mean_reward: float | None) -> str | None:
        """Continue an earlier run's ``evaluations.npz`` and best mean return (a resume in the run's folder).

        A file of another layout (other episode count, or written before ``final_errors``) is moved aside
        to ``evaluations_until_<N>.npz``; returns a note saying so, else None.
        """
        if best_mean_reward is not None and math.isfinite(best_mean_reward):
            self.best_mean_reward = float(best_mean_reward)
        if not npz.is_file():
            return None
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as e:
            arrays = {"error": str(e)}
        results = arrays.get("results")
        if (
            results is not None
            and results.ndim == 2
            and results.shape[1] == self.n_eval_episodes
            and "final_errors" in arrays
            and "timesteps" in arrays
            and "ep_lengths" in arrays
        ):
            self.evaluations_timesteps = [int(t) for t in arrays["timesteps"]]
            self.evaluations_results = results.tolist()
            self.evaluations_length = arrays["ep_lengths"].tolist()
            self.evaluations_final_errors = arrays["final_errors"].tolist()
            if "successes" in arrays:
                self.evaluations_successes = arrays["successes"].astype(bool).tolist()
            return None
        steps = arrays.get("timesteps")
        last = int(steps[-1]) if steps is not None and steps.size else 0
        aside = npz.with_name(f"evaluations_until_{last}.npz")
        os.replace(npz, aside)
        return f"kept the earlier evaluations (another layout) as {aside}"

    def _on_training_start(self) -> None:
        self._mark = (time.perf_counter(), int(self.model.num_timesteps))

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if not locals_["done"]:
            return
        from edt_lab.evaluation.metrics import SETTLE_TOL, angle_errors

        info = locals_["info"]
        state, ref = info.get("state"), info.get("reference")
        if state is None or (self.task == "track" and ref is None):
            self._final_errors.append(math.nan)  # e.g. EDTVecEnv does not pass the reference of a track episode
            return
        xm = None if ref is None else np.asarray(ref, dtype=np.float64)[None]
        err = float(np.linalg.norm(angle_errors(self.task, np.asarray(state, dtype=np.float64)[None], xm)))
        self._final_errors.append(err)
        self._is_success_buffer.append(info.get("termination") is None and err <= SETTLE_TOL)
        self.logger.record_mean("eval/final_angle_error", err)

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        started = time.perf_counter()
        rate = (self.num_timesteps - self._mark[1]) / max(started - self._mark[0], 1e-9)
        self._final_errors = []
        before = len(self.evaluations_timesteps)
        go_on = super()._on_step()
        if len(self.evaluations_timesteps) > before:
            self.evaluations_final_errors.append(self._final_errors)
            self._save()
            if not self.quiet:
                print(self.line(rate), flush=True)
        self._mark = (time.perf_counter(), int(self.num_timesteps))
        return go_on

    def _save(self) -> None:
        """``evaluations.npz`` with SB3's arrays and ``final_errors`` (tmp file + ``os.replace``)."""
        extra = {"successes": self.evaluations_successes} if self.evaluations_successes else {}
        target = Path(f"{self.log_path}.npz")
        tmp = target.with_name(f".{target.name}.tmp")
        with tmp.open("wb") as f:
            np.savez(
                f,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
                final_errors=self.evaluations_final_errors,
                **extra,
            )
        os.replace(tmp, target)

    def line(self, rate: float) -> str:
        """The printed summary of the last evaluation."""
        returns = np.asarray(self.evaluations_results[-1], dtype=np.float64)
        errors = np.asarray(self._final_errors, dtype=np.float64)
        if errors.size and np.isfinite(errors).all():
            quality = (
                f"final angle error {errors.mean():.4f} rad, success {100 * np.mean(self._is_success_buffer):.0f} %"
            )
        else:
            quality = "final angle error n/a, success n/a"
        return (
            f"eval at {self.num_timesteps} steps: return {returns.mean():.1f} +/- {returns.std():.1f} "
            f"({returns.size} episode{'' if returns.size == 1 else 's'}), {quality}, {rate:.0f} env-steps/s"
        )

    def evaluate_last(self) -> None:
        """After ``learn``: one more evaluation on the final step unless the last one fell there."""
        self.num_timesteps = int(self.model.num_timesteps)
        if self.n_calls > 0 and (
            not self.evaluations_timesteps or self.evaluations_timesteps[-1] != self.num_timesteps
        ):
            every = self.eval_freq
            self.eval_freq = self.n_calls  # due now: one last evaluation on the final step
            try:
                self._on_step()
            finally:
                self.eval_freq = every


def nearest_created(out: Path) -> Path | None:
    """The topmost folder of ``out`` (itself or a parent) that does not exist yet; None if ``out`` exists."""
    created = None
    for folder in (out, *out.parents):
        if folder.exists():
            break
        created = folder
    return created


def check_out(out: Path, continuing: bool, resuming: bool, overwrite: bool) -> None:
    """Refuse an ``out`` that is a file, or holds files (unless ``overwrite``, or ``continuing`` the resumed run
    in its own folder)."""
    if out.exists() and not out.is_dir():
        raise TrainError(f"--out {str(out)!r} is a file, not a folder")
    if continuing:
        return
    try:
        holds = out.is_dir() and any(out.iterdir())
    except OSError as e:
        raise TrainError(f"cannot read --out {str(out)!r}: {e.strerror}") from None
    if holds and not overwrite:
        if resuming:
            raise TrainError(
                f"--out {str(out)!r} already holds files; a resumed run continues in its checkpoint's run folder "
                "(omit --out) or in an empty or new folder"
            )
        raise TrainError(
            f"--out {str(out)!r} already holds a run; pass --overwrite to replace it or --resume to continue"
        )


def make_out(out: Path) -> Path | None:
    """Create ``out`` and check it is writable; returns the topmost folder created (None: it existed)."""
    created = nearest_created(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        remove_created(created)
        raise TrainError(f"cannot write --out {str(out)!r}: {e.strerror}") from None
    return created


def remove_created(created: Path | None) -> None:
    """Remove a folder this run created (a failed setup leaves nothing behind)."""
    if created is not None and created.is_dir():
        shutil.rmtree(created, ignore_errors=True)


def clear_run(out: Path) -> None:
    """``--overwrite``: remove the old run's models, configs, checkpoints and evaluations (other files stay)."""
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in RUN_DIRS:
        if (out / name).is_dir():
            shutil.rmtree(out / name)


def _steps_of(path: Path) -> int | None:
    match = re.fullmatch(r"model_(\d+)_steps\.zip", path.name)
    return int(match.group(1)) if match else None


def checkpoint_folder(ckpt: Path) -> Path:
    """The folder a checkpoint's run would be in: the parent of ``checkpoints/``, else the file's folder."""
    return ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent


def resume_home(ckpt: Path, cfg: dict[str, Any]) -> Path | None:
    """The run folder the checkpoint ``ckpt`` (config ``cfg``) belongs to, or None if it is not in one.

    :func:`checkpoint_folder`, if it holds ``model.json`` or ``checkpoints/``.  Refused (:class:`TrainError`)
    when its ``model.json`` is another run's (algorithm, scenario, residual or seed differ) or further trained
    than the checkpoint, or when ``checkpoints/`` holds later checkpoints: continuing there would replace them.
    """
    folder = checkpoint_folder(ckpt)
    model_cfg = folder / "model.json"
    if not (model_cfg.is_file() or (folder / "checkpoints").is_dir()):
        return None
    done = int(cfg.get("timesteps_done", 0))
    if model_cfg.is_file() and model_cfg.resolve() != config_path(ckpt).resolve():
        try:
            final = read_config(model_cfg)
        except ValueError as e:
            raise TrainError(f"cannot tell whether {str(folder)!r} is this checkpoint's run folder: {e}") from None
        for key in ("algo", "scenario", "residual", "seed"):
            if final.get(key) != cfg.get(key):
                raise TrainError(
                    f"{str(folder)!r} holds another run ({key} {final.get(key)!r}, the checkpoint has "
                    f"{cfg.get(key)!r}); give --out with an empty or new folder"
                )
        if int(final.get("timesteps_done", 0)) > done:
            raise TrainError(
                f"the run in {str(folder)!r} has a model.zip of {final.get('timesteps_done')} steps, further than "
                f"the checkpoint's {done}: continuing there would replace it; resume from "
                f"{str(folder / 'model.zip')!r} or give --out with an empty or new folder"
            )
    later = sorted(
        (s, p.name) for p in (folder / "checkpoints").glob("model_*_steps.zip") if (s := _steps_of(p)) and s > done
    )
    if later:
        raise TrainError(
            f"{str(folder / 'checkpoints')!r} holds later checkpoints ({later[-1][1]}): continuing from step {done} "
            "there would replace them; resume from the latest or give --out with an empty or new folder"
        )
    return folder


# ----------------------------------------------------------------------- main
class _Explicit(argparse.Action):
    """Store the value and remember that the user gave it (resume compares it with the checkpoint)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        namespace.explicit = {*getattr(namespace, "explicit", set()), self.dest}


def prog_name() -> str:
    """``edt-train`` when run as the console script, else ``train.py`` (the prefix of the messages)."""
    return "edt-train" if Path(sys.argv[0]).name == "edt-train" else "train.py"


def build_parser() -> argparse.ArgumentParser:
    from edt_gym.scenarios import SCENARIOS

    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:
            raise TrainError(message)

    residuals = ("none", *residual_base_names())
    epilog = (
        f"scenarios: {', '.join(SCENARIOS)}.  residual bases: {', '.join(residuals)} "
        "(model-following needs a track-* scenario).  Hyperparameters: hyperparams/<algo>.yml.  "
        "Evaluation every eval_freq steps (unless given with --hyperparams: min(the recipe's, T/10), T the "
        "steps this run trains) and once more at the end; a checkpoint every checkpoint_freq steps (unless "
        "given: min(the recipe's, T/2)).  --resume continues in the checkpoint's run folder with the run's "
        "settings; its --timesteps are additional steps."
    )
    p = Parser(
        prog=prog_name(),
        description="Train an agent on an edt-gym scenario (SB3).",
        epilog=epilog,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", choices=tuple(ALGORITHMS), default="sac", action=_Explicit, help="SB3 algorithm")
    p.add_argument("--scenario", default="saturated", action=_Explicit, help=f"one of: {', '.join(SCENARIOS)}")
    p.add_argument("--residual", choices=residuals, default="decoupling", action=_Explicit, help="residual base")
    p.add_argument(
        "--timesteps",
        type=int,
        help="environment steps this run trains, rounded up to whole vector steps (PPO: rollouts); with --resume "
        "required, additional to the checkpoint's (None: the YAML's n_timesteps)",
    )
    p.add_argument(
        "--n-envs",
        type=int,
        help=f"parallel training environments, <= {MAX_N_ENVS} (None: the YAML's n_envs, else 1; --resume: the run's)",
    )
    p.add_argument("--seed", type=int, default=0, action=_Explicit, help="training seed (>= 0; --resume: the run's)")
    p.add_argument(
        "--out",
        type=Path,
        help="output folder (None: runs/<scenario>-<residual>-<algo>-s<seed>; --resume: the checkpoint's run folder)",
    )
    p.add_argument(
        "--vec",
        choices=VEC_KINDS,
        help="vector env: DummyVecEnv, SubprocVecEnv, or the native batched kernel (EDTVecEnv) "
        "(None: the YAML's vec, else dummy; --resume: the run's)",
    )
    p.add_argument(
        "--normalize",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="VecNormalize observations (None: the YAML's normalize)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace the run already in --out")
    p.add_argument("--resume", type=Path, help="continue from a model or checkpoint (.zip) of an earlier run")
    p.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="allow --resume to run SB3's full load, which unpickles (runs code from) the checkpoint file",
    )
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="override YAML values")
    p.add_argument("--quiet", action="store_true", help="no evaluation lines and no TensorBoard hint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--torch-threads", type=int, default=1, help=f"torch intra-op threads (1 .. {MAX_TORCH_THREADS})")
    return p


def check_path(flag: str, path: Path | None) -> None:
    """A path the system cannot even look up (name too long, permission, a loop) as a one-line error."""
    if path is None:
        return
    try:
        path.stat()
    except (FileNotFoundError, NotADirectoryError):
        pass
    except OSError as e:
        raise TrainError(f"{flag} {str(path)!r}: {e.strerror}") from None
    except ValueError as e:  # an embedded NUL character (only through the Python API)
        raise TrainError(f"{flag} {str(path)!r}: {e}") from None


def check_args(args: argparse.Namespace) -> None:
    """Range checks of the numeric arguments and usable paths (one-line errors, before anything is built)."""
    check_path("--out", args.out)
    check_path("--resume", args.resume)
    if args.n_envs is not None and not 1 <= args.n_envs <= MAX_N_ENVS:
        raise TrainError(f"--n-envs must be in [1, {MAX_N_ENVS}], got {args.n_envs}")
    if args.seed < 0:
        # the upper bound depends on the resolved n_envs: checked in train() before anything is built
        raise TrainError(f"--seed must be in [0, 2^32 - {EVAL_SEED_OFFSET} - n_envs), got {args.seed}")
    if not 1 <= args.torch_threads <= MAX_TORCH_THREADS:
        raise TrainError(f"--torch-threads must be in [1, {MAX_TORCH_THREADS}], got {args.torch_threads}")
    if args.timesteps is not None and args.timesteps <= 0:
        raise TrainError(f"--timesteps must be positive, got {args.timesteps}")
    if args.timesteps is not None and args.timesteps > MAX_TIMESTEPS:
        raise TrainError(f"--timesteps must be at most {MAX_TIMESTEPS:.0e}, got {args.timesteps}")
    if args.resume is not None and not args.trust_checkpoint:
        raise TrainError(
            "--resume runs SB3's full load, which unpickles the checkpoint and can run code from it; "
            "add --trust-checkpoint if you trust that file"
        )
    if args.overwrite and args.resume is not None:
        raise TrainError("--overwrite and --resume exclude each other")


def resume_settings(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """The checkpoint's config and the run's hyperparameters: the checkpoint's, plus the overrides it can take.

    Sets ``args``' algorithm, scenario, residual, seed, ``n_envs``, ``vec`` and normalisation to the run's
    recorded ones; a command-line value contradicting one is refused.
    """
    if args.resume.is_dir():
        raise TrainError(f"--resume checkpoint {str(args.resume)!r} is a folder, not a model file (.zip)")
    if not args.resume.is_file():
        raise TrainError(f"--resume checkpoint {str(args.resume)!r} does not exist")
    cfg_file = config_path(args.resume)
    if not cfg_file.is_file():
        raise TrainError(f"--resume checkpoint {str(args.resume)!r} has no config {str(cfg_file)!r} beside it")
    try:
        cfg = read_config(cfg_file)
    except ValueError as e:
        raise TrainError(str(e)) from None
    if not isinstance(cfg.get("hyperparams"), dict):
        raise TrainError(f"config {str(cfg_file)!r} lacks the key 'hyperparams' (a mapping)")
    explicit = getattr(args, "explicit", set())
    for key in ("algo", "scenario", "residual", "seed"):
        if key in explicit and getattr(args, key) != cfg.get(key):
            raise TrainError(
                f"--{key} {getattr(args, key)} cannot apply to the resumed model (trained with {key} {cfg.get(key)})"
            )
        if key in cfg:
            setattr(args, key, cfg[key])
    if not (_int(cfg.get("seed")) and cfg["seed"] >= 0):
        raise TrainError(f"config {str(cfg_file)!r}: 'seed' must be an int >= 0, got {cfg.get('seed')!r}")
    for key, flag, ok in (
        ("n_envs", "--n-envs", lambda v: _int(v) and 1 <= v <= MAX_N_ENVS),
        ("vec", "--vec", lambda v: v in VEC_KINDS),
    ):
        recorded = cfg.get(key)
        if not ok(recorded):
            raise TrainError(f"config {str(cfg_file)!r}: {key!r} must be {HYPERPARAMS[key][0]}, got {recorded!r}")
        given = getattr(args, key)
        if given is not None and given != recorded:
            raise TrainError(f"{flag} {given} cannot apply to the resumed run (trained with {key} {recorded})")
        setattr(args, key, recorded)
    if args.timesteps is None:
        raise TrainError(
            f"--resume needs --timesteps, the steps to train beyond the checkpoint's {cfg.get('timesteps_done')}"
        )
    hp = dict(cfg["hyperparams"])
    validate_hyperparams(cfg["algo"], hp, f"config {str(cfg_file)!r}: hyperparameter")
    overrides = parse_overrides(args.hyperparams)
    for key, value in overrides.items():
        if key not in RESUME_OVERRIDES and value != hp.get(key):
            raise TrainError(
                f"hyperparameter {key} cannot change on --resume (the model has {key}={hp.get(key)!r}); "
                f"changeable: {', '.join(sorted(RESUME_OVERRIDES))}"
            )
    hp.update(overrides)
    validate_hyperparams(cfg["algo"], hp)
    normalize = cfg["vecnormalize"] is not None
    if args.normalize is not None and args.normalize != normalize:
        raise TrainError(f"--normalize {args.normalize} cannot apply: the resumed model was trained with {normalize}")
    args.normalize = normalize
    return cfg, hp


def planned_steps(algo: str, hp: dict[str, Any], n_envs: int, asked: int) -> int:
    """The steps SB3 trains when asked for ``asked``: whole vector steps of ``n_envs`` (times ``train_freq``),
    PPO whole rollouts of ``n_steps * n_envs``."""
    unit = n_envs * int(hp.get("n_steps", 2048) if algo == "ppo" else hp.get("train_freq", 1))
    return -(-asked // unit) * unit


def run_frequencies(hp: dict[str, Any], explicit: set[str], steps: int) -> tuple[int, int]:
    """(evaluation, checkpoint) frequencies in steps for a run of ``steps``: a key in ``explicit`` (given with
    --hyperparams) as given, else min(recipe's or default, steps / 10) and min(recipe's or default, steps / 2)."""
    eval_freq = int(hp.get("eval_freq", DEFAULT_EVAL_FREQ))
    ckpt_freq = int(hp.get("checkpoint_freq", DEFAULT_CHECKPOINT_FREQ))
    if "eval_freq" not in explicit:
        eval_freq = min(eval_freq, max(steps // 10, 1))
    if "checkpoint_freq" not in explicit:
        ckpt_freq = min(ckpt_freq, max(steps // 2, 1))
    return eval_freq, ckpt_freq


def train(args: argparse.Namespace) -> tuple[Path, bool]:
    """Run one training; returns the output folder and whether it was interrupted (Ctrl-C)."""
    check_args(args)
    from edt_gym import scenarios

    prog = prog_name()
    resumed_cfg = None
    if args.resume is not None:
        resumed_cfg, hp = resume_settings(args)
    try:
        scenario = scenarios.get(args.scenario)
    except ValueError as e:
        raise TrainError(str(e)) from None
    if args.residual == "model-following" and scenario.task != "track":
        raise TrainError("--residual model-following needs a tracking scenario (track-*)")
    overrides = parse_overrides(args.hyperparams)
    if resumed_cfg is None:
        hp = load_hyperparams(args.algo, args.scenario, args.hyperparams)
    if args.residual == "none" and overrides.get("residual_cost", 0) != 0:
        print(f"{prog}: note: residual_cost penalises a residual; --residual none has none, so it is not applied")
    timesteps = int(args.timesteps if args.timesteps is not None else hp["n_timesteps"])
    # the recipe's vector env (hyperparams n_envs / vec) unless given on the command line (resume: the run's)
    args.n_envs = int(args.n_envs if args.n_envs is not None else hp.get("n_envs", 1))
    args.vec = args.vec if args.vec is not None else hp.get("vec", "dummy")
    if args.seed + EVAL_SEED_OFFSET + args.n_envs >= 2**32:  # seeds of the envs and the evaluation stay 32-bit
        raise TrainError(f"--seed must be in [0, {2**32 - EVAL_SEED_OFFSET - args.n_envs - 1}], got {args.seed}")
    normalize = bool(hp["normalize"] if args.normalize is None else args.normalize)
    hp["normalize"] = normalize  # the config records what the run uses (load_agent requires the statistics if so)
    probe = scenarios.make(args.scenario)
    env_kwargs = env_config(args.scenario, probe)
    obs_dim = int(probe.observation_space.shape[0]) + (2 if args.residual != "none" and hp["observe_base"] else 0)
    probe.close()
    if resumed_cfg is None:
        check_buildable(args.algo, hp, args.n_envs, obs_dim)
    steps = planned_steps(args.algo, hp, args.n_envs, timesteps)
    if steps != timesteps:
        unit = "rollouts of n_steps * n_envs" if args.algo == "ppo" else "vector steps of n_envs * train_freq"
        print(f"{prog}: note: {args.algo} trains whole {unit}: {steps} steps (asked {timesteps})")
    home = None  # the resumed run's own folder, when the run continues there
    if resumed_cfg is not None and (args.out is None or args.out.resolve() == checkpoint_folder(args.resume).resolve()):
        home = resume_home(args.resume, resumed_cfg)
        if home is None:
            raise TrainError(
                f"cannot tell the run folder of {str(args.resume)!r} (no model.json or checkpoints/ beside it); "
                "give --out with an empty or new folder"
            )
    out = args.out or home or Path("runs") / f"{args.scenario}-{args.residual}-{args.algo}-s{args.seed}"
    continuing = home is not None
    check_out(out, continuing, resumed_cfg is not None, args.overwrite)
    created = make_out(out)
    try:
        built = build(args, hp, resumed_cfg, out, normalize)
    except BaseException:
        remove_created(created)  # nothing written: the model was never built
        raise
    model, venv, eval_venv, reward_scale, residual_cost = built
    if args.overwrite:
        clear_run(out)  # only now that the new run is ready to train
    if resumed_cfg is not None:
        hp = model_hyperparams(model, hp, args.algo)
    config = {
        "algo": args.algo,
        "scenario": args.scenario,
        "residual": args.residual,
        "residual_scale": hp["residual_scale"],
        "observe_base": hp["observe_base"],
        "residual_cost": residual_cost,
        "policy": policy_config(model, args.algo),
        "env_kwargs": env_kwargs,
        "seed": args.seed,
        "timesteps": timesteps,
        "n_envs": args.n_envs,
        "vec": args.vec,
        "hyperparams": hp,
        "reward_scale": reward_scale,
        "resumed_from": str(args.resume) if args.resume else None,
        "command": " ".join(sys.argv),
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
    }

    eval_freq, checkpoint_freq = run_frequencies(hp, set(overrides), steps)
    evaluation = EvalWithMetrics(
        eval_venv,
        task=scenario.task,
        quiet=args.quiet,
        best_model_save_path=None,  # SaveBestCallback saves best_model.zip together with its config
        callback_on_new_best=SaveBestCallback(out, config),
        log_path=str(out / "eval"),
        eval_freq=max(eval_freq // args.n_envs, 1),
        n_eval_episodes=int(hp.get("eval_episodes", 5)),
        deterministic=True,
        verbose=0,
    )
    if continuing:
        best = None
        if (out / "best_model.json").is_file():
            try:
                best = read_config(out / "best_model.json").get("best_mean_reward")
            except ValueError:
                best = None
        note = evaluation.continue_run(out / "eval" / "evaluations.npz", best if _real(best) else None)
        if note:
            print(f"{prog}: note: {note}")
    callbacks = [evaluation, CheckpointWithConfig(max(checkpoint_freq // args.n_envs, 1), out / "checkpoints", config)]
    if not args.quiet:
        where = "continuing in" if continuing else "writing to"
        print(f"{prog}: {where} {out}; TensorBoard: tensorboard --logdir {shlex.quote(str(out / 'tb'))}", flush=True)
    t0 = time.perf_counter()
    start = int(model.num_timesteps)
    interrupted = False
    try:
        model.learn(
            total_timesteps=timesteps,
            callback=callbacks,
            progress_bar=not args.no_progress,
            tb_log_name=f"{args.algo}",
            reset_num_timesteps=args.resume is None,
        )
    except KeyboardInterrupt:
        interrupted = True
    except ValueError as e:
        if "invalid values" not in str(e):
            raise
        close_envs(venv, eval_venv)
        raise TrainError(
            f"training diverged at step {model.num_timesteps}: the policy's outputs became NaN "
            "(lower learning_rate, reward_scale or the loss coefficients); nothing more saved"
        ) from None
    wall = time.perf_counter() - t0  # training only: the last evaluation below is not part of it
    if not interrupted:
        try:
            evaluation.evaluate_last()
        except KeyboardInterrupt:
            interrupted = True
    save_bundle(model, out, "model", config, wall_time_s=wall, interrupted=interrupted)
    close_envs(venv, eval_venv)
    done = model.num_timesteps
    steps_text = f"{done} steps" if start == 0 else f"{done - start} more steps ({done} in all)"
    if interrupted:
        print(f"{prog}: interrupted after {done} steps; saved {out / 'model.zip'} (config says interrupted)")
    else:
        print(
            f"trained {args.algo} ({args.residual} base) on {args.scenario} for {steps_text} in {wall:.0f} s -> {out}"
        )
    return out, interrupted


def close_envs(*envs) -> None:
    for env in envs:
        try:
            env.close()
        except (EOFError, BrokenPipeError, OSError):  # subprocess workers may have died with the Ctrl-C
            pass


def build(args: argparse.Namespace, hp: dict[str, Any], resumed_cfg: dict[str, Any] | None, out: Path, normalize: bool):
    """The training and evaluation vector envs and the model (fresh, or the checkpoint loaded); writes nothing.

    Returns ``(model, venv, eval_venv, reward_scale, residual_cost)``.
    """
    import torch as th

    from edt_gym.vector_env import prefer_sleeping_threads

    prefer_sleeping_threads()  # torch runs in this process: no spinning kernel threads
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecNormalize

    from edt_gym.sb3_vec_env import VecActionCost

    th.set_num_threads(args.torch_threads)
    algorithm = ALGORITHMS[args.algo]
    reward_scale = float(hp.get("reward_scale", DEFAULT_REWARD_SCALE))
    if args.vec == "native":
        venv = make_native_vec(args.scenario, args.residual, hp, args.n_envs, args.seed, reward_scale)
        eval_venv = make_native_vec(args.scenario, args.residual, hp, 1, args.seed + EVAL_SEED_OFFSET, 1.0)
    else:
        venv = make_vec(make_env_fn(args.scenario, args.residual, hp, reward_scale), args.n_envs, args.seed, args.vec)
        eval_fn = make_env_fn(args.scenario, args.residual, hp, None)
        eval_venv = make_vec(eval_fn, 1, args.seed + EVAL_SEED_OFFSET, "dummy")
    try:
        # the penalty on the residual (residual runs only: a pure-RL action is the whole current), in the
        # environment's reward units, then scaled like the reward; the evaluation env gets a zero one, so that
        # both have one wrapper type (EvalCallback warns otherwise)
        residual_cost = float(hp.get("residual_cost", 0.0)) if args.residual != "none" else 0.0
        venv = VecActionCost(venv, residual_cost * reward_scale)
        eval_venv = VecActionCost(eval_venv, 0.0)
        if normalize:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
            eval_venv = VecNormalize(eval_venv, norm_obs=True, norm_reward=False, training=False)
            if resumed_cfg is not None:
                try:
                    stats_file = resolve_inside(
                        args.resume.parent, resumed_cfg["vecnormalize"], "vecnormalize", config_path(args.resume)
                    )
                    stats = load_obs_normalizer(stats_file, venv.observation_space.shape[0])
                except ValueError as e:
                    raise TrainError(str(e)) from None
                venv.obs_rms.mean, venv.obs_rms.var, venv.obs_rms.count = stats.mean, stats.var, stats.count

        algo_cls = algorithm.cls()
        tb = str(out / "tb")
        if resumed_cfg is not None:
            model = load_checkpoint(algo_cls, args.resume, venv, hp, tb)
        else:
            sb3_kwargs = {k: v for k, v in hp.items() if k not in EXTRA_KEYS}
            sb3_kwargs["policy_kwargs"] = policy_kwargs_from_config(hp.get("policy_kwargs", {}))
            if args.algo == "td3" and hp.get("action_noise_std"):
                sb3_kwargs["action_noise"] = NormalActionNoise(np.zeros(2), hp["action_noise_std"] * np.ones(2))
            warmup = int(hp.get("warmup_steps", 0)) if args.residual != "none" and algorithm.off_policy else 0
            if warmup:
                sb3_kwargs["learning_starts"] = 0  # the buffer is warmed up with base-controller data instead
            try:
                model = algo_cls(env=venv, seed=args.seed, device="cpu", tensorboard_log=tb, verbose=0, **sb3_kwargs)
            except (ValueError, TypeError, AssertionError, RuntimeError, MemoryError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise TrainError(f"cannot build {args.algo} with these hyperparameters: {first}") from None
            if args.residual != "none":
                zero_last_layer(model, args.algo)
                if warmup:
                    warmup_replay_buffer(model, venv, warmup, float(hp.get("warmup_noise", 0.1)), args.seed)
    except BaseException:
        close_envs(venv, eval_venv)
        raise
    return model, venv, eval_venv, reward_scale, residual_cost


def load_checkpoint(algo_cls, path: Path, venv, hp: dict[str, Any], tb: str):
    """SB3's full load of a trusted checkpoint onto ``venv``, with the overrides a model can take applied."""
    try:
        model = algo_cls.load(path, env=venv, device="cpu", tensorboard_log=tb)
    except (ValueError, KeyError, OSError, RuntimeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise TrainError(f"cannot resume from {str(path)!r}: {first}") from None
    for key in ("batch_size", "gamma", "tau", "gradient_steps", "n_epochs", "max_grad_norm", "vf_coef"):
        if key in hp and hasattr(model, key):
            setattr(model, key, hp[key])
    if "learning_rate" in hp:
        model.learning_rate = hp["learning_rate"]
        model._setup_lr_schedule()  # SB3 keeps the rate as a schedule built from learning_rate
    return model


def main(argv: list[str] | None = None) -> int:
    try:
        _, interrupted = train(build_parser().parse_args(argv))
    except TrainError as e:
        print(f"{prog_name()}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before learn() started (setup, warm-up): there is no model worth saving yet
        print(f"{prog_name()}: interrupted before training started; nothing saved", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_INTERRUPTED if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
