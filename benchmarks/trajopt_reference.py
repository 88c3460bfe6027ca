"""The trajectory-optimisation reference on held-out episodes, and every policy's share of the way to it.

    python benchmarks/trajopt_reference.py [--scenario saturated track-saturated] [--episodes 20]
        [--first-seed 90000] [--iterations 60] [--work runs/trajopt] [--agent models/NAME.zip ...]
        [--out docs/results/trajopt-reference.json]

Per scenario and held-out episode (seeds ``first-seed`` on; never used in training or selection): the task's
paper law (decoupling, or model-following on "track"), MPPI (registry defaults, seeded with ``first-seed`` as
``sweep.py`` seeds it, so these are the sweep's MPPI episodes) and the reference of
:mod:`edt_lab.evaluation.trajopt`: L-BFGS-B over the open-loop sequence, warm-started from MPPI's closed-loop
actions, stepped through the environment's own vector env.  Each finished episode is written to
``--work/<scenario>/<seed>.npz`` (data only: the two action sequences and the returns) before the next starts,
so an interrupted run resumes where it stopped (same arguments) and recomputes nothing.

Then each ``--agent`` bundle (loaded as data; its scenario must be one of ``--scenario``) flies the same
episodes.  Per policy: mean and median return, and its share of the way from the paper law to the reference,
(R - R_law) / (R_ref - R_law) of the means (1: as good as the reference; 0: the law; negative: worse than the
law), with the median of the per-episode shares.  Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from baselines.registry import make_policy, paper_law_name
from edt_gym import scenarios
from edt_lab.agents.bundle import load_agent
from edt_lab.evaluation.trajopt import check_deterministic, optimise_episode
from edt_lab.seeds import HELD_OUT_SEED, is_held_out

try:  # python -m benchmarks.trajopt_reference
    from benchmarks import _cli
except ImportError:  # python benchmarks/trajopt_reference.py
    import _cli


def closed_loop(env, policy, seed: int) -> tuple[float, np.ndarray]:
    """The return and the normalised actions (T, 2) of ``policy`` on episode ``seed`` of ``env``."""
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    ret, actions, done, state, start = 0.0, [], False, None, True
    while not done:
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        start = False
        actions.append(np.asarray(action, dtype=np.float64).reshape(2))
        obs, reward, terminated, truncated, _ = env.step(action)
        ret += float(reward)
        done = terminated or truncated
    return ret, np.array(actions)


def reference_episode(scenario: str, seed: int, mppi, iterations: int, work: Path) -> dict[str, float]:
    """One episode's law, MPPI and reference returns; read from ``work`` if done before, else computed and saved."""
    path = work / scenario / f"{seed}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as f:
            if int(f["iterations"]) == iterations:
                return {k: float(f[k]) for k in ("law", "mppi", "reference", "wall_time", "env_steps")}
    config = scenarios.get(scenario).config
    env = gym.make("EDTDoublePendulum-v0", config=config)
    law, _ = closed_loop(env, make_policy(paper_law_name(config.task), config), seed)
    mppi_ret, mppi_actions = closed_loop(env, mppi, seed)
    env.close()
    res = optimise_episode(config, seed, mppi_actions, iterations=iterations)
    rec = {"law": law, "mppi": mppi_ret, "reference": res.ret, "wall_time": res.wall_time, "env_steps": res.env_steps}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, mppi_actions=mppi_actions, reference_actions=res.actions, iterations=iterations, **rec)
    tmp.replace(path)
    return rec


def share(policy: list[float], law: list[float], ref: list[float]) -> tuple[float, float]:
    """The share of the means and the median of the per-episode shares (episodes where ref > law)."""
    gap = statistics.fmean(ref) - statistics.fmean(law)
    of_means = (statistics.fmean(policy) - statistics.fmean(law)) / gap if gap > 0 else float("nan")
    per = [(p - a) / (r - a) for p, a, r in zip(policy, law, ref, strict=True) if r - a > 1e-9]
    return of_means, (statistics.median(per) if per else float("nan"))


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", nargs="+", default=["saturated", "track-saturated"], choices=list(scenarios.SCENARIOS)
    )
    parser.add_argument("--episodes", type=_cli.positive_int, default=20)
    parser.add_argument("--first-seed", type=_cli.nonnegative_int, default=HELD_OUT_SEED)
    parser.add_argument("--iterations", type=_cli.nonnegative_int, default=60)
    parser.add_argument("--work", type=Path, default=Path("runs/trajopt"), help="per-episode results (resumable)")
    parser.add_argument("--agent", nargs="*", type=Path, default=[], help="shipped bundles (.zip) to compare")
    parser.add_argument("--out", type=Path, default=Path("docs/results/trajopt-reference.json"))
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    args = parser.parse_args(argv)
    _cli.check_output(parser, args.out, args.overwrite, suffix=".json")
    if not is_held_out(args.first_seed, args.episodes):
        parser.error(f"--first-seed {args.first_seed} with --episodes {args.episodes} leaves the held-out seeds")
    if args.work.exists() and not args.work.is_dir():
        parser.error(f"--work {str(args.work)!r} is not a folder")
    agents = _cli.agent_bundles(parser, args.agent, args.scenario)
    for name in args.scenario:
        try:
            check_deterministic(scenarios.get(name).config)
        except ValueError as exc:
            parser.error(f"--scenario {name}: {exc}")
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    start = time.perf_counter()
    results: dict[str, dict] = {}
    for name in args.scenario:
        config = scenarios.get(name).config
        mppi = make_policy("mppi", config, seed=args.first_seed)
        recs = []
        for seed in seeds:
            recs.append(reference_episode(name, seed, mppi, args.iterations, args.work))
            print(
                f"{name} {seed}: law {recs[-1]['law']:.0f}, mppi {recs[-1]['mppi']:.0f}, "
                f"reference {recs[-1]['reference']:.0f}",
                flush=True,
            )
        law = [r["law"] for r in recs]
        ref = [r["reference"] for r in recs]
        policies = {paper_law_name(config.task): law, "mppi": [r["mppi"] for r in recs], "reference": ref}
        env = gym.make("EDTDoublePendulum-v0", config=config)
        for stem, (scenario, path) in agents.items():
            if scenario == name:
                agent = load_agent(path)
                policies[stem] = [closed_loop(env, agent, s)[0] for s in seeds]
        env.close()
        rows = {}
        for pname, rets in policies.items():
            of_means, median_share = share(rets, law, ref)
            rows[pname] = {
                "mean_return": statistics.fmean(rets),
                "median_return": statistics.median(rets),
                "share_of_means": of_means,
                "median_episode_share": median_share,
                "returns": rets,
            }
        results[name] = {
            "policies": rows,
            "reference_wall_time_s": statistics.fmean(r["wall_time"] for r in recs),
            "reference_env_steps": statistics.fmean(r["env_steps"] for r in recs),
        }
    print("| scenario | policy | mean return | median return | share of the way (means) | median episode share |")
    print("|---|---|---:|---:|---:|---:|")
    for name, res in results.items():
        for pname, m in res["policies"].items():
            print(
                f"| {name} | {pname} | {m['mean_return']:.0f} | {m['median_return']:.0f} "
                f"| {m['share_of_means']:.2f} | {m['median_episode_share']:.2f} |"
            )
    _cli.write_timed_json(
        args.out,
        "benchmarks/trajopt_reference.py",
        argv,
        start,
        {"results": results},
        seeds=[seeds[0], seeds[-1]],
        iterations=args.iterations,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
