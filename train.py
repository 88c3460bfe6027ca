"""Train an agent on an edt-gym scenario with Stable-Baselines3, optionally residual on a paper controller.

    python train.py [--algo {sac,td3,ppo}] [--scenario NAME] [--residual {none,decoupling,model-following}]
                    [--timesteps N] [--n-envs K] [--seed S] [--out DIR] [--vec {dummy,subproc,native}]
                    [--normalize | --no-normalize] [--resume CHECKPOINT.zip] [--hyperparams KEY=VALUE ...]

Defaults: SAC, residual on the decoupling law, scenario ``saturated``, the
hyperparameters of ``hyperparams/<algo>.yml`` (``default`` merged with the
scenario's section, then with ``--hyperparams``; values are parsed as YAML,
never evaluated).  Writes into ``--out``: ``model.zip`` (final) and
``best_model.zip`` (best on the evaluation episodes), each with its config
``.json`` beside it (everything needed to rebuild the environment, the
scenario and the residual base), ``vecnormalize.pkl`` when normalising,
``checkpoints/``, ``eval/evaluations.npz``, TensorBoard logs in ``tb/``.

The training environments draw their episodes from generators seeded with
``seed + rank`` at the first reset; the evaluation callback uses episode seeds
from ``seed + 1_000_000`` on.  Report results on other seeds (edt-eval).

This is the only module that builds SB3 models; nothing imports it.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import json
import math
import operator
import platform
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.vec_env import VecEnvWrapper

HERE = Path(__file__).resolve().parent
EXTRA_KEYS = {
    "n_timesteps",
    "residual_scale",
    "observe_base",
    "normalize",
    "warmup_steps",
    "warmup_noise",
    "action_noise_std",
    "reward_scale",
    "eval_freq",
    "eval_episodes",
    "checkpoint_freq",
}
DEFAULT_REWARD_SCALE = 0.01  # rewards reach -100 per step (and a lump on termination): keep targets O(1)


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


# --------------------------------------------------------------------- config
def load_hyperparams(algo: str, scenario: str, overrides: list[str]) -> dict[str, Any]:
    """``hyperparams/<algo>.yml``: ``default`` <- scenario section <- ``KEY=VALUE`` overrides (YAML values)."""
    from stable_baselines3 import PPO, SAC, TD3

    path = HERE / "hyperparams" / f"{algo}.yml"
    table = yaml.safe_load(path.read_text())
    hp = {**table.get("default", {}), **table.get(scenario, {})}
    for item in overrides:
        if "=" not in item:
            raise TrainError(f"--hyperparams takes KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        hp[key.strip()] = yaml.safe_load(value)
    algo_cls = {"sac": SAC, "td3": TD3, "ppo": PPO}[algo]
    allowed = set(inspect.signature(algo_cls.__init__).parameters) - {"self", "env"} | EXTRA_KEYS
    unknown = sorted(set(hp) - allowed)
    if unknown:
        raise TrainError(f"unknown hyperparameter(s) {unknown} for {algo}")
    return hp


def env_config(scenario: str, env) -> dict[str, Any]:
    """JSON-friendly resolved environment arguments of a built env (for the saved config)."""
    u = env.unwrapped
    return {
        "task": u.task,
        "dt": u.dt,
        "max_current": u.max_current,
        "initial_state": u.initial_state,
        "episode_orbits": u.episode_orbits,
        "params": u.nominal_params.to_dict(),
        "random_ranges": asdict(u.random_ranges),
        "param_spread": dict(u.param_spread),
        "observation_noise": u.observation_noise,
        "max_substep": u.max_substep,
        "scenario": scenario,
    }


# ------------------------------------------------------------------ env setup
def make_env_fn(scenario: str, residual: str, hp: dict[str, Any], reward_scale: float | None):
    """A picklable factory of one training (``reward_scale`` set) or evaluation (None) environment."""
    return functools.partial(_build_env, scenario, residual, hp["residual_scale"], hp["observe_base"], reward_scale)


def _build_env(scenario: str, residual: str, scale: float, observe_base: bool, reward_scale: float | None):
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from baselines.agent import make_base_policy
    from edt_gym import scenarios
    from edt_gym.wrappers import ResidualWrapper

    env = scenarios.make(scenario)
    if residual != "none":
        env = ResidualWrapper(env, make_base_policy(residual, env.unwrapped.max_current), scale, observe_base)
    env = Monitor(env)  # episode returns in the environment's own reward units
    if reward_scale is not None and reward_scale != 1.0:
        env = gym.wrappers.TransformReward(env, functools.partial(operator.mul, reward_scale))
    return env


def make_native_vec(scenario: str, residual: str, hp: dict[str, Any], n_envs: int, seed: int, reward_scale: float):
    """The native batched vector env (one kernel call for all envs), with the same wrapper stack as the others."""
    from stable_baselines3.common.vec_env import VecMonitor

    from baselines.agent import make_base_policy
    from edt_gym import scenarios
    from edt_gym.sb3_vec_env import EDTVecEnv, ResidualVecEnv

    kwargs = scenarios.get(scenario).env_kwargs()
    venv = EDTVecEnv(n_envs, **kwargs)
    if residual != "none":
        base = make_base_policy(residual, venv.venv.max_current)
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


def zero_last_layer(model, algo: str, log_std_bias: float = -2.3) -> None:
    """Make the initial deterministic policy output zero, so residual training starts at the base controller.

    SAC: the mean head (``actor.mu``) is zeroed and the log-std head starts
    at a small constant (std = exp(-2.3) ~ 0.1 before tanh); TD3: the last
    linear layer of the actor (and its target); PPO: ``action_net`` (the
    initial std comes from ``log_std_init``).
    """
    import torch as th

    with th.no_grad():
        if algo == "sac":
            for layer in (model.actor.mu,):
                layer.weight.zero_()
                layer.bias.zero_()
            model.actor.log_std.weight.zero_()
            model.actor.log_std.bias.fill_(log_std_bias)
        elif algo == "td3":
            last = [m for m in model.actor.mu if isinstance(m, th.nn.Linear)][-1]
            last.weight.zero_()
            last.bias.zero_()
            model.actor_target.load_state_dict(model.actor.state_dict())
        else:
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()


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


# ----------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:
            raise TrainError(message)

    p = Parser(description="Train an agent on an edt-gym scenario (SB3).")
    p.add_argument("--algo", choices=("sac", "td3", "ppo"), default="sac")
    p.add_argument("--scenario", default="saturated")
    p.add_argument("--residual", choices=("none", "decoupling", "model-following"), default="decoupling")
    p.add_argument("--timesteps", type=int, help="total environment steps (default: the YAML's n_timesteps)")
    p.add_argument("--n-envs", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default runs/<scenario>-<residual>-<algo>-s<seed>)")
    p.add_argument(
        "--vec",
        choices=("dummy", "subproc", "native"),
        default="dummy",
        help="vector env: DummyVecEnv, SubprocVecEnv, or the native batched kernel (EDTVecEnv)",
    )
    p.add_argument("--normalize", action=argparse.BooleanOptionalAction, default=None, help="VecNormalize observations")
    p.add_argument("--resume", type=Path, help="continue from a checkpoint (.zip) of an earlier run")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--torch-threads", type=int, default=1)
    return p


def train(args: argparse.Namespace) -> Path:
    import torch as th

    from edt_gym.vector_env import prefer_sleeping_threads

    prefer_sleeping_threads()  # torch runs in this process: no spinning kernel threads
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines.agent import checkpoint_vecnormalize_path
    from edt_gym import scenarios

    try:
        scenario = scenarios.get(args.scenario)
    except ValueError as e:
        raise TrainError(str(e)) from None
    if args.residual == "model-following" and scenario.task != "track":
        raise TrainError("--residual model-following needs a tracking scenario (track-*)")
    if args.n_envs < 1:
        raise TrainError(f"--n-envs must be positive, got {args.n_envs}")
    hp = load_hyperparams(args.algo, args.scenario, args.hyperparams)
    timesteps = int(args.timesteps if args.timesteps is not None else hp["n_timesteps"])
    if timesteps <= 0:
        raise TrainError(f"--timesteps must be positive, got {timesteps}")
    normalize = bool(hp["normalize"] if args.normalize is None else args.normalize)
    out = args.out or Path("runs") / f"{args.scenario}-{args.residual}-{args.algo}-s{args.seed}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TrainError(f"cannot create --out {str(out)!r}: {e.strerror}") from None
    if args.resume is not None and not args.resume.is_file():
        raise TrainError(f"--resume checkpoint {str(args.resume)!r} does not exist")
    th.set_num_threads(args.torch_threads)

    reward_scale = float(hp.get("reward_scale", DEFAULT_REWARD_SCALE))
    train_fn = make_env_fn(args.scenario, args.residual, hp, reward_scale)
    eval_fn = make_env_fn(args.scenario, args.residual, hp, None)
    if args.vec == "native":
        venv = make_native_vec(args.scenario, args.residual, hp, args.n_envs, args.seed, reward_scale)
    else:
        venv = make_vec(train_fn, args.n_envs, args.seed, args.vec)
    if args.vec == "native":
        eval_venv = make_native_vec(args.scenario, args.residual, hp, 1, args.seed + 1_000_000, 1.0)
    else:
        eval_venv = make_vec(eval_fn, 1, args.seed + 1_000_000, "dummy")
    if normalize:
        if args.resume is not None and checkpoint_vecnormalize_path(args.resume).is_file():
            venv = VecNormalize.load(str(checkpoint_vecnormalize_path(args.resume)), venv)
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
        eval_venv = VecNormalize(eval_venv, norm_obs=True, norm_reward=False, training=False)

    algo_cls = {"sac": SAC, "td3": TD3, "ppo": PPO}[args.algo]
    sb3_kwargs = {k: v for k, v in hp.items() if k not in EXTRA_KEYS}
    if args.algo == "td3" and hp.get("action_noise_std"):
        sb3_kwargs["action_noise"] = NormalActionNoise(np.zeros(2), hp["action_noise_std"] * np.ones(2))
    warmup = int(hp.get("warmup_steps", 0)) if args.residual != "none" and args.algo != "ppo" else 0
    if warmup:
        sb3_kwargs["learning_starts"] = 0  # the buffer is warmed up with base-controller data instead
    if args.resume is not None:
        model = algo_cls.load(args.resume, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
    else:
        model = algo_cls(
            env=venv, seed=args.seed, device="cpu", tensorboard_log=str(out / "tb"), verbose=0, **sb3_kwargs
        )
        if args.residual != "none":
            zero_last_layer(model, args.algo)
            if warmup:
                warmup_replay_buffer(model, venv, warmup, float(hp.get("warmup_noise", 0.1)), args.seed)

    eval_freq = int(hp.get("eval_freq", 10_000))
    callbacks = [
        EvalCallback(
            eval_venv,
            best_model_save_path=str(out),
            log_path=str(out / "eval"),
            eval_freq=max(eval_freq // args.n_envs, 1),
            n_eval_episodes=int(hp.get("eval_episodes", 5)),
            deterministic=True,
            verbose=0,
        ),
        CheckpointCallback(
            save_freq=max(int(hp.get("checkpoint_freq", 25_000)) // args.n_envs, 1),
            save_path=str(out / "checkpoints"),
            name_prefix="model",
            save_vecnormalize=normalize,
        ),
    ]
    probe = scenarios.make(args.scenario)
    config = {
        "algo": args.algo,
        "scenario": args.scenario,
        "residual": args.residual,
        "residual_scale": hp["residual_scale"],
        "observe_base": hp["observe_base"],
        "env_kwargs": env_config(args.scenario, probe),
        "vecnormalize": None,
        "seed": args.seed,
        "timesteps": timesteps,
        "n_envs": args.n_envs,
        "vec": args.vec,
        "hyperparams": hp,
        "reward_scale": reward_scale,
        "wall_time_s": None,
        "resumed_from": str(args.resume) if args.resume else None,
        "command": " ".join(sys.argv),
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
    }
    probe.close()
    if normalize:
        config["vecnormalize"] = "vecnormalize.pkl"
    # written now (checkpoints find it during and after the run), completed after training
    (out / "model.json").write_text(json.dumps(config, indent=2, default=str))
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=timesteps,
        callback=callbacks,
        progress_bar=not args.no_progress,
        tb_log_name=f"{args.algo}",
        reset_num_timesteps=args.resume is None,
    )
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    config["wall_time_s"] = wall
    if normalize:
        venv.save(str(out / "vecnormalize.pkl"))
    text = json.dumps(config, indent=2, default=str)
    (out / "model.json").write_text(text)
    if (out / "best_model.zip").is_file():
        (out / "best_model.json").write_text(text)
    venv.close()
    eval_venv.close()
    print(
        f"trained {args.algo} ({args.residual} base) on {args.scenario} for {timesteps} steps in {wall:.0f} s -> {out}"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    try:
        train(build_parser().parse_args(argv))
    except TrainError as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
