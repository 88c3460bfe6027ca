"""The trajectory-optimisation reference on held-out episodes, and every policy's share of the way to it.

    python benchmarks/trajopt_reference.py [--scenario saturated track-saturated] [--episodes 20]
        [--first-seed 90000] [--iterations 60] [--work runs/trajopt] [--agent models/NAME.zip ...]
        [--out docs/results/trajopt-reference.json [--overwrite]]

Per scenario and held-out episode (seeds ``first-seed`` on; never used in training or selection): the task's
paper law (decoupling, or model-following on "track"), MPPI (registry defaults, seeded with ``first-seed`` as
``sweep.py`` seeds it, so these are the sweep's MPPI episodes) and the reference of
:mod:`edt_lab.evaluation.trajopt`: L-BFGS-B over the open-loop sequence, warm-started from MPPI's closed-loop
actions, stepped through the environment's own vector env.  Each finished episode is written to
``--work/<scenario>/<seed>-<key digest>.npz`` (data only: the two action sequences, the returns and the key)
before the next starts, so an interrupted run resumes where it stopped and recomputes nothing.  The key is
every input that changes the episode's result: the scenario's configuration (its digest), the episode seed,
the law, MPPI's seed and options and the optimiser's iterations and step; a run with other inputs computes
its own episodes beside the others' (it never reuses a stale one, never replaces one).  A cached episode
that cannot be read, lacks a key or holds non-finite values stops the run in one line naming the file,
before any work (delete it to recompute it).

Then each ``--agent`` bundle (loaded as data, every one before the first episode; its scenario must be one
of ``--scenario``) flies the same episodes.  Per policy: mean and median return, and its share of the way
from the paper law to the reference, (R - R_law) / (R_ref - R_law) of the means (1: as good as the
reference; 0: the law; negative: worse than the law), with the median of the per-episode shares over the
episodes where the reference beats the law (their number is written too).  When the reference's mean
return is not above the law's (the law beats MPPI by more than the optimiser gains, e.g. with
``--iterations 0``), there is no way to share: the share is written as ``null`` beside a ``share_note``
saying why, and shown as "—" (likewise the median share if no episode's reference beats the law).  The
JSON never holds NaN.  ``--out`` must not be one of the run's inputs (an ``--agent`` bundle's file).
Prints a Markdown table and writes JSON.
"""

from __future__ import annotations

import json
import math
import statistics
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.registry import make_policy, paper_law_name
from edt_gym import scenarios
from edt_lab.evaluation.trajopt import check_deterministic, optimise_episode
from edt_lab.seeds import HELD_OUT_SEED, is_held_out
from edt_lab.sweep.evaluate import settings_digest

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


VALUES = ("law", "mppi", "reference", "wall_time", "env_steps")  # the per-episode numbers of a cached episode
MPPI_OPTIONS = ("samples", "horizon", "sigma", "temperature", "iterations", "terminal_weight", "base", "max_current")
STEP = 1e-4  # the optimiser's finite-difference step (optimise_episode's default), part of the key


class CacheError(ValueError):
    """A cached episode of ``--work`` that cannot be used (unreadable, keys missing, non-finite, another key)."""


def episode_key(config: Any, seed: int, mppi: Any, iterations: int) -> dict[str, Any]:
    """Every input that changes an episode's result: the scenario's configuration (SHA-256 of its JSON), the
    episode seed, the paper law, MPPI's seed and options, the optimiser's iterations and step."""
    return {
        "env_sha256": settings_digest(config.to_json()),
        "seed": int(seed),
        "law": paper_law_name(config.task),
        "mppi": {"seed": getattr(mppi, "seed", None), **{k: getattr(mppi, k, None) for k in MPPI_OPTIONS}},
        "iterations": int(iterations),
        "step": STEP,
    }


def cache_path(work: Path, scenario: str, key: dict[str, Any]) -> Path:
    """``work/<scenario>/<seed>-<first 16 hex digits of the key's digest>.npz``."""
    return work / scenario / f"{key['seed']}-{settings_digest(key)[:16]}.npz"


def read_cached(path: Path, key: dict[str, Any], steps: int) -> dict[str, float] | None:
    """The cached episode's numbers (None if ``path`` does not exist); ``CacheError`` naming the file if it
    cannot be read, lacks a key, holds another key, non-finite numbers or action sequences not of ``steps``."""
    if not path.exists():
        return None
    where = f"cached episode {str(path)!r}"
    try:
        with np.load(path, allow_pickle=False) as f:
            names = set(f.files)
            missing = sorted({*VALUES, "key", "mppi_actions", "reference_actions"} - names)
            if missing:
                raise CacheError(f"{where} lacks {', '.join(missing)}; delete it to recompute the episode")
            stored = json.loads(str(f["key"]))
            rec = {k: float(f[k]) for k in VALUES}
            actions = [np.asarray(f[k]) for k in ("mppi_actions", "reference_actions")]
    except CacheError:
        raise
    except (OSError, ValueError, TypeError, EOFError, zipfile.BadZipFile, RecursionError) as e:
        raise CacheError(f"{where} cannot be read ({e}); delete it to recompute the episode") from None
    if stored != json.loads(json.dumps(key)):
        raise CacheError(f"{where} holds another episode's key; delete it to recompute the episode")
    if not all(math.isfinite(v) for v in rec.values()):
        raise CacheError(f"{where} holds a non-finite number; delete it to recompute the episode")
    mppi_actions, reference_actions = actions
    good = reference_actions.shape == (steps, 2) and mppi_actions.ndim == 2 and mppi_actions.shape[1] == 2
    if not (good and len(mppi_actions) <= steps and all(np.all(np.isfinite(a)) for a in actions)):
        raise CacheError(f"{where}: its actions are not {steps} finite pairs; delete it to recompute the episode")
    return rec


def reference_episode(scenario: str, seed: int, mppi, iterations: int, work: Path) -> dict[str, float]:
    """One episode's law, MPPI and reference returns; read from ``work`` if done before with the same key
    (:func:`episode_key`), else computed and saved there (atomically)."""
    config = scenarios.get(scenario).config
    key = episode_key(config, seed, mppi, iterations)
    path = cache_path(work, scenario, key)
    rec = read_cached(path, key, config.max_episode_steps)
    if rec is not None:
        return rec
    env = gym.make("EDTDoublePendulum-v0", config=config)
    law, _ = closed_loop(env, make_policy(paper_law_name(config.task), config), seed)
    mppi_ret, mppi_actions = closed_loop(env, mppi, seed)
    env.close()
    res = optimise_episode(config, seed, mppi_actions, iterations=iterations, step=STEP)
    rec = {"law": law, "mppi": mppi_ret, "reference": res.ret, "wall_time": res.wall_time, "env_steps": res.env_steps}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp, mppi_actions=mppi_actions, reference_actions=res.actions, iterations=iterations, key=json.dumps(key), **rec
    )
    tmp.replace(path)
    return rec


def share(policy: list[float], law: list[float], ref: list[float]) -> tuple[float | None, float | None, int]:
    """The share of the means, the median of the per-episode shares and the number of episodes it is over.

    The share of the means is None when the reference's mean return is not above the law's; the per-episode
    shares are over the episodes where the reference beats the law (their median None if there is none).
    Never NaN.
    """
    gap = statistics.fmean(ref) - statistics.fmean(law)
    of_means = (statistics.fmean(policy) - statistics.fmean(law)) / gap if gap > 0 else None
    per = [(p - a) / (r - a) for p, a, r in zip(policy, law, ref, strict=True) if r - a > 1e-9]
    return of_means, (statistics.median(per) if per else None), len(per)


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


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
    _cli.check_work_folder(parser, args.work)
    agents = _cli.agent_bundles(parser, args.agent, args.scenario)
    inputs = [("--agent's file", f) for _, path in agents.values() for f in _cli.bundle_files(path)]
    _cli.check_not_inputs(parser, [("--out", args.out)], inputs)
    for name in args.scenario:
        try:
            check_deterministic(scenarios.get(name).config)
        except ValueError as exc:
            parser.error(f"--scenario {name}: {exc}")
    loaded = _cli.load_agents(parser, agents)  # before the first episode: a bad bundle costs no run
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    mppis = {name: make_policy("mppi", scenarios.get(name).config, seed=args.first_seed) for name in args.scenario}
    try:  # every cached episode checked before the first is computed
        for name in args.scenario:
            config = scenarios.get(name).config
            for seed in seeds:
                key = episode_key(config, seed, mppis[name], args.iterations)
                read_cached(cache_path(args.work, name, key), key, config.max_episode_steps)
    except CacheError as exc:
        _cli.fail(parser.prog, str(exc))
    start = time.perf_counter()
    results: dict[str, dict] = {}
    for name in args.scenario:
        config = scenarios.get(name).config
        mppi = mppis[name]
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
        for stem, (scenario, _) in agents.items():
            if scenario == name:
                policies[stem] = [closed_loop(env, loaded[stem], s)[0] for s in seeds]
        env.close()
        rows = {}
        for pname, rets in policies.items():
            of_means, median_share, counted = share(rets, law, ref)
            rows[pname] = {
                "mean_return": statistics.fmean(rets),
                "median_return": statistics.median(rets),
                "share_of_means": of_means,
                "median_episode_share": median_share,
                "episodes_in_median_share": counted,
                "returns": rets,
            }
        results[name] = {
            "policies": rows,
            "reference_wall_time_s": statistics.fmean(r["wall_time"] for r in recs),
            "reference_env_steps": statistics.fmean(r["env_steps"] for r in recs),
        }
        gap = statistics.fmean(ref) - statistics.fmean(law)
        if gap <= 0:
            results[name]["share_note"] = (
                f"the reference's mean return is {-gap:.6g} below the {paper_law_name(config.task)} law's or equal: "
                "no share of the way (null)"
            )
            print(f"note: {name}: {results[name]['share_note']}", flush=True)
    print("| scenario | policy | mean return | median return | share of the way (means) | median episode share |")
    print("|---|---|---:|---:|---:|---:|")
    for name, res in results.items():
        for pname, m in res["policies"].items():
            print(
                f"| {name} | {pname} | {m['mean_return']:.0f} | {m['median_return']:.0f} "
                f"| {_fmt(m['share_of_means'])} | {_fmt(m['median_episode_share'])} |"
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
