"""edt-eval: reproduce the paper's simulations and compare policies on the environment.

    edt-eval paper [--out DIR] [--orbits 3]
    edt-eval env [--task {stabilize,track} | --scenario NAME] --policy NAME [--policy NAME ...]
                 --episodes N --seed S [--json FILE] [--out DIR]

NAME is ``zero``, ``random``, ``decoupling``, ``model-following`` or the path
of a model saved by ``train.py`` (``*.zip`` with its ``.json`` config beside it).

Also ``python -m baselines.evaluate``.  Metrics of ``env`` (per episode, then
averaged over episodes; the angle error is the Euclidean norm of the task's two
wrapped angle errors, rad):

- ``return``: sum of the environment's rewards;
- ``final_error``: angle error at the last step, rad;
- ``settling_time``: first time after which the angle error stays below
  ``SETTLE_TOL`` = 0.02 rad to the end of the episode, s (averaged over the
  episodes that settle; null if none does);
- ``peak_current``: largest |I_k| applied, A;
- ``current_sq_integral``: integral of I1^2 + I2^2 over the episode, A^2 s
  (proportional to the ohmic energy);
- ``success``: the episode was not terminated and settled.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.decoupling import DecouplingController
from baselines.model_following import ModelFollowingController
from baselines.policy import RandomPolicy, ZeroPolicy
from edt_gym.dynamics import wrap_angle
from edt_gym.env import NOMINAL_PERIOD
from edt_gym.simulate import SimulationResult, simulate
from edt_gym.task import paper_initial_state

__all__ = ["SETTLE_TOL", "EpisodeMetrics", "evaluate_policy_metrics", "main", "make_policy", "paper_claims"]

SETTLE_TOL = 0.02  # rad
POLICY_NAMES = ("zero", "random", "decoupling", "model-following")


class CLIError(Exception):
    """A user error, reported as one line."""


# --------------------------------------------------------------------- metrics
def angle_errors(task: str, x: np.ndarray, xm: np.ndarray | None) -> np.ndarray:
    """The task's wrapped angle errors (N, 2), rad, for plant states (N, 8) and reference states (N, 4)."""
    if task == "track":
        return wrap_angle(xm[:, :2] - x[:, 2:4])
    return np.stack([wrap_angle(x[:, 2] - np.pi), wrap_angle(x[:, 3])], axis=-1)


def settling_time(t: np.ndarray, err: np.ndarray, tol: float = SETTLE_TOL) -> float:
    """First time (s) after which ``err`` stays <= tol to the end; nan if the last value exceeds tol."""
    above = np.nonzero(err > tol)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(err) - 1:
        return math.nan
    return float(t[above[-1] + 1])


@dataclass
class EpisodeMetrics:
    ret: float
    final_error: float
    settling_time: float
    peak_current: float
    current_sq_integral: float
    terminated: bool
    trace: dict[str, np.ndarray]

    @property
    def success(self) -> bool:
        return not self.terminated and math.isfinite(self.settling_time)


def run_episode(env, policy, seed: int) -> EpisodeMetrics:
    """One episode of ``policy`` (SB3 ``predict``) on ``env`` reset with ``seed``."""
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    task = env.unwrapped.task
    ts, xs, xms, us = [info["t"]], [info["state"]], [info.get("reference", np.zeros(4))], [np.zeros(2)]
    ret, terminated, done, first = 0.0, False, False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=np.array([first]), deterministic=True)
        first = False
        obs, reward, terminated, truncated, info = env.step(action)
        ret += float(reward)
        done = terminated or truncated
        ts.append(info["t"])
        xs.append(info["state"])
        xms.append(info.get("reference", np.zeros(4)))
        us.append(info["currents"])
    t, x, xm, u = np.array(ts), np.array(xs), np.array(xms), np.array(us)
    return _episode_metrics(task, env.unwrapped.dt, ret, terminated, t, x, xm, u)


def _summarise(results: list[EpisodeMetrics]) -> dict[str, Any]:
    rets = np.array([r.ret for r in results])
    settled = [r.settling_time for r in results if math.isfinite(r.settling_time)]
    return {
        "mean_return": float(rets.mean()),
        "std_return": float(rets.std()),
        "mean_final_error": float(np.mean([r.final_error for r in results])),
        "mean_settling_time": float(np.mean(settled)) if settled else None,
        "mean_peak_current": float(np.mean([r.peak_current for r in results])),
        "mean_current_sq_integral": float(np.mean([r.current_sq_integral for r in results])),
        "success_rate": float(np.mean([r.success for r in results])),
    }


def _episode_metrics(task, dt, ret, terminated, t, x, xm, u) -> EpisodeMetrics:
    err = np.linalg.norm(angle_errors(task, x, xm), axis=-1)
    return EpisodeMetrics(
        ret=float(ret),
        final_error=float(err[-1]),
        settling_time=settling_time(t, err),
        peak_current=float(np.abs(u).max()),
        current_sq_integral=float(np.sum(u[1:] ** 2) * dt),  # currents held over each step
        terminated=bool(terminated),
        trace={"t": t, "x": x, "xm": xm, "u": u},
    )


def evaluate_batched(
    env_kwargs: dict[str, Any], policy, episodes: int, seed: int, progress: bool = False, label: str = ""
) -> tuple[dict[str, Any], list[EpisodeMetrics]]:
    """The same evaluation as :func:`evaluate_policy_metrics` in one batched rollout of the native vector env.

    Environment k runs the episode of seed ``seed + k`` (the vector env's seeding rule), so for a
    deterministic policy the results equal the sequential ones exactly.
    """
    from gymnasium.vector import AutoresetMode

    from edt_gym.vector_env import EDTDoublePendulumVectorEnv

    venv = EDTDoublePendulumVectorEnv(episodes, autoreset_mode=AutoresetMode.DISABLED, **env_kwargs)
    obs, info = venv.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    n = episodes
    ts, xs, xms, us = [info["t"]], [info["state"]], [info.get("reference", np.zeros((n, 4)))], [np.zeros((n, 2))]
    rets = np.zeros(n)
    lengths = np.zeros(n, dtype=np.int64)
    term = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=venv.max_episode_steps, desc=label or "steps", unit="step", leave=False)
    first = True
    while not done.all():
        action, _ = policy.predict(obs, episode_start=np.full(n, first), deterministic=True)
        first = False
        obs, rewards, terminated, truncated, info = venv.step(np.asarray(action, dtype=np.float32).reshape(n, 2))
        live = ~done
        rets[live] += rewards[live]
        lengths[live] += 1
        term |= terminated
        done |= terminated | truncated
        ts.append(info["t"])
        xs.append(info["state"])
        xms.append(info.get("reference", np.zeros((n, 4))))
        us.append(info["currents"])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    t, x, xm, u = np.array(ts), np.array(xs), np.array(xms), np.array(us)
    dt = venv.dt
    results = [
        _episode_metrics(venv.task, dt, rets[k], term[k], t[: L + 1, k], x[: L + 1, k], xm[: L + 1, k], u[: L + 1, k])
        for k, L in enumerate(lengths)
    ]
    venv.close()
    return _summarise(results), results


def evaluate_policy_metrics(
    env_factory: Callable[[], Any], policy, episodes: int, seed: int, progress: bool = False, label: str = ""
) -> tuple[dict[str, Any], list[EpisodeMetrics]]:
    """Roll ``policy`` out for ``episodes`` episodes with seeds seed, seed + 1, ...; summary and per-episode results."""
    env = env_factory()
    seeds = range(seed, seed + episodes)
    if progress:
        from tqdm.auto import tqdm

        seeds = tqdm(seeds, desc=label or "episodes", unit="ep", leave=False)
    results = [run_episode(env, policy, s) for s in seeds]
    env.close()
    summary = _summarise(results)
    return summary, results


def make_policy(name: str, task: str, max_current: float, seed: int):
    """A baseline by name, or a trained agent by path, acting on an env with current limit ``max_current`` (A)."""
    if name.endswith(".zip"):
        from baselines.agent import load_agent

        try:
            agent = load_agent(name)
        except ValueError as e:
            raise CLIError(str(e)) from None
        if agent.config["env_kwargs"]["task"] != task:
            raise CLIError(f"model {name!r} was trained for task {agent.config['env_kwargs']['task']!r}, not {task!r}")
        return agent
    if name == "zero":
        return ZeroPolicy()
    if name == "random":
        return RandomPolicy(seed)
    if name == "decoupling":
        return DecouplingController(max_current=max_current)
    if name == "model-following":
        if task != "track":
            raise CLIError("policy 'model-following' needs --task track (it follows the reference model)")
        return ModelFollowingController(max_current=max_current)
    raise CLIError(f"unknown policy {name!r}; choose from {', '.join(POLICY_NAMES)}")


# ----------------------------------------------------------------------- paper
PAPER_COLUMNS = ["t", "Rc", "eta", "theta1", "theta2", "dRc", "deta", "dtheta1", "dtheta2", "I1", "I2"]
REFERENCE_COLUMNS = ["thetaM1", "thetaM2", "dthetaM1", "dthetaM2"]


def run_paper_scenario(kind: str, orbits: float, max_current: float = math.inf, step: float = 1.0) -> SimulationResult:
    """Continuous-time closed loop of the paper's scenario ("decoupling" or "model-following")."""
    tracking = kind == "model-following"
    x0, xm0 = paper_initial_state(tracking)
    if tracking:
        ctrl = ModelFollowingController(max_current=max_current, action_scale=10.0)
        return simulate(
            ctrl.model, x0, orbits * NOMINAL_PERIOD, lambda t, x, xm: ctrl.currents(x, xm, t), xm0=xm0, step=step
        )
    ctrl = DecouplingController(max_current=max_current, action_scale=10.0)
    return simulate(ctrl.model, x0, orbits * NOMINAL_PERIOD, lambda t, x: ctrl.currents(x), step=step)


def run_paper_sampled(kind: str, orbits: float, dt: float | None = None) -> dict[str, np.ndarray]:
    """The same scenario through the environment at its control interval (current held over a step)."""
    import gymnasium as gym

    import edt_gym  # noqa: F401  (registers the environment)

    task = "track" if kind == "model-following" else "stabilize"
    kwargs = {"task": task, "initial_state": "paper", "episode_orbits": orbits}
    if dt is not None:
        kwargs["dt"] = dt
    env = gym.make("EDTDoublePendulum-v0", **kwargs)
    policy = make_policy(kind, task, env.unwrapped.max_current, 0)
    m = run_episode(env, policy, 0)
    trace = dict(m.trace)
    # the current in force from each sample onward (the trace's u[k] is the one applied up to sample k)
    trace["u"] = np.vstack([trace["u"][1:], trace["u"][-1:]])
    trace["dt"] = env.unwrapped.dt
    return trace


def paper_claims(kind: str, t: np.ndarray, x: np.ndarray, u: np.ndarray, xm: np.ndarray | None) -> dict[str, float]:
    """The measured figures behind MODEL.md's "What the paper reports"."""
    orbit = NOMINAL_PERIOD
    both = np.abs(u).min(axis=1) > 1e-3  # both currents are flowing
    opposite = float(np.mean((u[:, 0] * u[:, 1] < 0)[both])) if both.any() else math.nan
    late = t >= t[-1] - orbit
    out: dict[str, float] = {"peak_I1": float(np.abs(u[:, 0]).max()), "peak_I2": float(np.abs(u[:, 1]).max())}
    out["opposite_sign_fraction"] = opposite
    out["late_current_rms"] = float(np.sqrt(np.mean(u[late] ** 2)))
    if kind == "decoupling":
        out["theta1_max_deviation"] = float(np.abs(wrap_angle(x[:, 2] - np.pi)).max())
        err2 = np.abs(wrap_angle(x[:, 3]))
        out["theta2_settling_orbits"] = settling_time(t, err2, 0.02 * abs(x[0, 3])) / orbit
        out["theta2_final"] = float(err2[-1])
    else:
        err = np.linalg.norm(wrap_angle(xm[:, :2] - x[:, 2:4]), axis=-1)
        out["error_settling_orbits"] = settling_time(t, err, 0.02 * err[0]) / orbit
        out["error_final"] = float(err[-1])
    return out


def _write_csv(path: Path, columns: Sequence[str], rows: np.ndarray) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([f"{v:.12g}" for v in row])


def _paper_figure(kind: str, path: Path, cont: SimulationResult, sampled: dict[str, np.ndarray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    orbit = NOMINAL_PERIOD
    fig, axes = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True, constrained_layout=True)
    to = cont.t / orbit
    ts = sampled["t"] / orbit
    label_s = f"environment, dt = {sampled['dt']:g} s (held current)"
    for k, ax in enumerate(axes[:2]):
        ax.plot(to, cont.x[:, 2 + k], color="C0", lw=1.6, label="plant, continuous-time law")
        ax.plot(ts, sampled["x"][:, 2 + k], color="C1", lw=1.0, ls="--", label=label_s)
        if cont.xm is not None:
            ax.plot(to, cont.xm[:, k], color="k", lw=1.0, ls=":", label="reference model (circular orbit)")
        ax.set_ylabel(f"θ{k + 1} [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    for k, colour in enumerate(("C2", "C3")):
        axes[2].plot(to, cont.u[:, k], color=colour, lw=1.2, label=f"I{k + 1}, continuous-time law")
        axes[2].step(
            ts, sampled["u"][:, k], where="post", color=colour, lw=0.8, ls="--", alpha=0.8, label=f"I{k + 1}, env"
        )
    axes[2].axhline(10, color="grey", lw=0.6, ls=":")
    axes[2].axhline(-10, color="grey", lw=0.6, ls=":")
    axes[2].set_ylabel("current [A]")
    axes[2].set_xlabel("time [orbits of 7457 s]")
    axes[2].grid(alpha=0.3)
    axes[2].legend(loc="best", fontsize=8, ncol=2)
    title = {
        "decoupling": "Decoupling control (paper Fig. 2): θ1 held at π, θ2 → 0",
        "model-following": "Model-following decoupling control (paper Fig. 3): plant follows the reference",
    }[kind]
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v:.{digits}g}"


def command_paper(out: Path, orbits: float, console) -> dict[str, Any]:
    """Both paper scenarios, continuous-time and sampled; CSVs, figures and the claims table."""
    from rich.table import Table

    results: dict[str, Any] = {}
    for kind in ("decoupling", "model-following"):
        with console.status(f"[bold]simulating {kind} ({orbits:g} orbits, continuous-time)…"):
            cont = run_paper_scenario(kind, orbits)
            saturated = run_paper_scenario(kind, orbits, max_current=10.0)
            sampled = run_paper_sampled(kind, orbits)
        cols = np.column_stack([cont.t, cont.x, cont.u] + ([cont.xm] if cont.xm is not None else []))
        names = PAPER_COLUMNS + (REFERENCE_COLUMNS if cont.xm is not None else [])
        _write_csv(out / f"paper-{kind}.csv", names, cols)
        _paper_figure(kind, out / f"paper-{kind}.png", cont, sampled)
        results[kind] = {
            "continuous": paper_claims(kind, cont.t, cont.x, cont.u, cont.xm),
            "continuous_saturated_10A": paper_claims(kind, saturated.t, saturated.x, saturated.u, saturated.xm),
            "sampled": paper_claims(kind, sampled["t"], sampled["x"], sampled["u"], sampled["xm"]),
        }

    d, m = results["decoupling"], results["model-following"]
    rows = [
        ("θ1 does not move from π (decoupling)", "max |θ1 − π| [rad]", "theta1_max_deviation", d),
        ("θ2 settles to 0 in about one orbit", "2 % settling time [orbits]", "theta2_settling_orbits", d),
        ("", "final |θ2| [rad]", "theta2_final", d),
        ("currents stay near or below 10 A", "peak |I1| [A]", "peak_I1", d),
        ("", "peak |I2| [A]", "peak_I2", d),
        ("currents keep oscillating (elliptic orbit)", "RMS current, last orbit [A]", "late_current_rms", d),
        ("I1, I2 of opposite signs almost always", "fraction of time", "opposite_sign_fraction", d),
        ("MF: errors converge in about one orbit", "2 % settling time [orbits]", "error_settling_orbits", m),
        ("", "final |e| [rad]", "error_final", m),
        ("MF: currents of similar size", "peak |I1| [A]", "peak_I1", m),
        ("", "peak |I2| [A]", "peak_I2", m),
        ("MF: opposite signs almost always", "fraction of time", "opposite_sign_fraction", m),
    ]
    table = Table(title=f"Paper claims vs measured ({orbits:g} orbits)")
    table.add_column("paper reports")
    table.add_column("measured figure")
    table.add_column("continuous (ideal)", justify="right")
    table.add_column("continuous, 10 A sat.", justify="right")
    table.add_column(f"env, dt = {sampled['dt']:g} s", justify="right")
    for claim, figure, key, res in rows:
        table.add_row(
            claim,
            figure,
            _fmt(res["continuous"][key]),
            _fmt(res["continuous_saturated_10A"][key]),
            _fmt(res["sampled"][key]),
        )
    console.print(table)
    console.print(
        "continuous (ideal): the law evaluated at every RK4 stage, unsaturated, as in the paper; "
        "10 A sat.: the same, currents clipped at 10 A; env: the environment's sampled-data loop "
        "(current held over each step, clipped at 10 A)."
    )
    (out / "paper-claims.json").write_text(json.dumps(results, indent=2))
    console.print(
        f"wrote {out}/paper-decoupling.csv, paper-model-following.csv, the two PNG figures, paper-claims.json"
    )
    return results


# ------------------------------------------------------------------------- env
def command_env(args, console) -> dict[str, Any]:
    import gymnasium as gym
    from rich.table import Table

    import edt_gym  # noqa: F401
    from edt_gym import scenarios

    if args.scenario is not None:
        try:
            scenario = scenarios.get(args.scenario)
        except ValueError as e:
            raise CLIError(str(e)) from None
        if args.task is not None and args.task != scenario.task:
            raise CLIError(f"--task {args.task} contradicts --scenario {args.scenario} (task {scenario.task})")
        env_kwargs = scenario.env_kwargs()
        args.task = scenario.task
    else:
        args.task = args.task or "stabilize"
        env_kwargs = {"task": args.task}

    def factory():
        return gym.make("EDTDoublePendulum-v0", **env_kwargs)

    probe = factory()
    max_current = probe.unwrapped.max_current
    probe.close()
    policies = {name: make_policy(name, args.task, max_current, args.seed) for name in args.policy}
    report: dict[str, Any] = {"task": args.task, "episodes": args.episodes, "seed": args.seed, "policies": {}}
    if args.scenario is not None:
        report["scenario"] = args.scenario
    firsts = {}
    for name, policy in policies.items():  # names may be paths: keep them as given
        if args.sequential:
            summary, results = evaluate_policy_metrics(
                factory, policy, args.episodes, args.seed, progress=not args.quiet, label=name
            )
        else:
            summary, results = evaluate_batched(
                env_kwargs, policy, args.episodes, args.seed, progress=not args.quiet, label=name
            )
        report["policies"][name] = summary
        firsts[name] = results[0].trace
    where = args.scenario or args.task
    table = Table(title=f"{where}: {args.episodes} episodes, seeds {args.seed}…{args.seed + args.episodes - 1}")
    for col in ("policy", "return (mean ± std)", "final error [rad]", "settling [s]", "peak |I| [A]", "∫I² dt [A²s]"):
        table.add_column(col, justify="right" if col != "policy" else "left")
    table.add_column("success", justify="right")
    for name, s in report["policies"].items():
        table.add_row(
            name,
            f"{s['mean_return']:.1f} ± {s['std_return']:.1f}",
            _fmt(s["mean_final_error"]),
            _fmt(s["mean_settling_time"], 4),
            _fmt(s["mean_peak_current"]),
            _fmt(s["mean_current_sq_integral"]),
            f"{100 * s['success_rate']:.0f} %",
        )
    console.print(table)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
        console.print(f"wrote {args.json}")
    if args.out:
        _episode_figure(args.task, args.out / f"env-{where}.png", firsts)
        console.print(f"wrote {args.out}/env-{where}.png")
    return report


def _episode_figure(task: str, path: Path, traces: dict[str, dict[str, np.ndarray]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
    for i, (name, tr) in enumerate(traces.items()):
        t = tr["t"] / NOMINAL_PERIOD
        err = angle_errors(task, tr["x"], tr["xm"])
        axes[0].plot(t, err[:, 0], color=f"C{i}", label=name)
        axes[1].plot(t, err[:, 1], color=f"C{i}", label=name)
        axes[2].step(t, tr["u"][:, 0], where="pre", color=f"C{i}", lw=1.0, label=f"{name} I1")
        axes[2].step(t, tr["u"][:, 1], where="pre", color=f"C{i}", lw=1.0, ls="--", label=f"{name} I2")
    axes[0].set_ylabel("angle error 1 [rad]")
    axes[1].set_ylabel("angle error 2 [rad]")
    axes[2].set_ylabel("current [A]")
    axes[2].set_xlabel("time [orbits of 7457 s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=7, ncol=2)
    fig.suptitle(f"First episode of each policy ({task})", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        raise CLIError(message)


def _writable_dir(value: str) -> Path:
    path = Path(value)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise argparse.ArgumentTypeError(f"cannot create directory {value!r}: {e.strerror}") from e
    if not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"directory {value!r} is not writable")
    return path


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
    if n <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {n}")
    return n


def _positive_float(value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be finite and positive, got {value}")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="edt-eval", description="Reproduce the paper and compare policies on EDTDoublePendulum-v0.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("paper", help="the paper's two simulations (continuous-time and sampled-data)")
    p.add_argument("--out", type=_writable_dir, default=Path("out/paper"), help="output directory")
    p.add_argument("--orbits", type=_positive_float, default=3.0, help="simulated orbits (default 3)")
    e = sub.add_parser("env", help="roll policies out through gymnasium.make")
    e.add_argument("--task", choices=("stabilize", "track"), help="default stabilize (or the scenario's task)")
    e.add_argument("--scenario", help="a named scenario of edt_gym.scenarios (sets the task and the env arguments)")
    e.add_argument(
        "--policy", action="append", required=True, help=f"one of {', '.join(POLICY_NAMES)} or a model .zip; repeatable"
    )
    e.add_argument("--episodes", type=_positive_int, default=10)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", help="write the summary as JSON to this file")
    e.add_argument("--out", type=_writable_dir, help="directory for plots of each policy's first episode")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument(
        "--sequential",
        action="store_true",
        help="episodes one by one through gymnasium.make (default: one batched rollout of the native vector env)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rich.console import Console

    from edt_gym.vector_env import prefer_sleeping_threads

    prefer_sleeping_threads()  # trained agents run torch in this process
    console = Console() if sys.stdout.isatty() else Console(width=150)
    try:
        args = build_parser().parse_args(argv)
        if args.command == "paper":
            command_paper(args.out, args.orbits, console)
        else:
            if args.json:
                parent = Path(args.json).resolve().parent
                if not parent.is_dir() or not os.access(parent, os.W_OK):
                    raise CLIError(f"cannot write --json file {args.json!r}: directory missing or not writable")
            for name in args.policy:
                if name not in POLICY_NAMES and not name.endswith(".zip"):
                    raise CLIError(f"unknown policy {name!r}; choose from {', '.join(POLICY_NAMES)}")
            command_env(args, console)
    except CLIError as e:
        print(f"edt-eval: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
