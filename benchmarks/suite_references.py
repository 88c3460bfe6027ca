"""The suite's references: per scenario and held-out episode, the best known open-loop sequence (a resumable job).

For every episode of every scenario of the suite (``edt_lab/suite/v<N>.json``): the warm starts are the
scenario's baseline law's closed-loop actions and MPPI's (planned around the paper's law; ``--no-mppi`` skips
it), the better of them is refined by bounded L-BFGS-B through the environment
(:func:`edt_lab.evaluation.trajopt.optimise_episode`, ``--iterations``), and the best sequence's actions are
rounded to float32 (what a policy hands the environment) and replayed for the return that is kept.  Each
episode's result is a file ``WORK/SCENARIO/SEED.npz`` (data) with the key of every setting that changes it; a
rerun skips the episodes done with the same key, so the job resumes where it stopped.  When every episode of a
scenario is done, the scenarios complete so far are written to ``--out`` (the package's reference file,
``edt_lab/suite/v<N>-references.npz``).

    python benchmarks/suite_references.py --work RUNS/suite-references --out edt_lab/suite/v1-references.npz \
        [--scenarios NAME ...] [--iterations 60] [--episodes 20]

About 2-5 minutes per episode on the 2-core machine at 60 iterations (3-D scenarios the longest): a whole suite
of 10 x 20 episodes is a job of several hours, run in pieces.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

try:  # python -m benchmarks.suite_references
    from benchmarks import _cli
except ImportError:  # python benchmarks/suite_references.py
    import _cli

from baselines.registry import make_policy
from edt_lab.evaluation.trajopt import optimise_episode
from edt_lab.suite import SUITE_VERSION, SuiteScenario, load_suite
from edt_lab.suite.reference import (
    ScenarioReference,
    load_references,
    policy_actions,
    replay_returns,
    save_references,
)

_FIELDS = ("actions", "ret", "law_ret", "start_ret", "mppi_ret", "iterations", "wall_time", "key")


def episode_key(scenario: SuiteScenario, iterations: int, mppi: bool) -> str:
    """Digest of everything that changes an episode's reference (the config, the law, the search, MPPI's seed)."""
    settings = {
        "suite": SUITE_VERSION,
        "scenario": scenario.name,
        "config": scenario.config.to_json(),
        "baseline": scenario.baseline,
        "iterations": iterations,
        "mppi": {"seed": 0, "base": "auto"} if mppi else None,
        "step": 1e-4,
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def _read_episode(path: Path, key: str) -> dict | None:
    """An episode file of this key, or None (missing, another key, or unreadable: then it is recomputed)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if set(data.files) != set(_FIELDS) or str(data["key"]) != key:
                return None
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError):
        return None


def reference_episode(scenario: SuiteScenario, seed: int, iterations: int, mppi: bool, key: str) -> dict:
    """One episode's reference (module docstring)."""
    t0 = time.perf_counter()
    config = scenario.config
    seeds = np.array([seed], dtype=np.int64)
    law = policy_actions(config, seed, make_policy(scenario.baseline, config))
    law_ret = float(replay_returns(config, seeds, law[None])[0])
    start, start_ret, mppi_ret = law, law_ret, float("nan")
    if mppi:
        planned = policy_actions(config, seed, make_policy("mppi", config, seed=0))
        mppi_ret = float(replay_returns(config, seeds, planned[None])[0])
        if mppi_ret > start_ret:
            start, start_ret = planned, mppi_ret
    result = optimise_episode(config, seed, start, iterations=iterations, oracle=True)
    actions = result.actions.astype(np.float32).astype(np.float64)
    ret = float(replay_returns(config, seeds, actions[None])[0])
    if ret < start_ret:  # rounding to float32 lost the gain: keep the start, which a policy reaches exactly
        actions, ret = start, start_ret
    return {
        "actions": actions,
        "ret": np.float64(ret),
        "law_ret": np.float64(law_ret),
        "start_ret": np.float64(start_ret),
        "mppi_ret": np.float64(mppi_ret),
        "iterations": np.int64(result.iterations),
        "wall_time": np.float64(time.perf_counter() - t0),
        "key": np.str_(key),
    }


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="suite_references.py", description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=None, help="a subset of the suite's scenarios")
    parser.add_argument("--episodes", type=_cli.positive_int, default=None, help="the first N of each scenario's")
    parser.add_argument("--iterations", type=_cli.positive_int, default=60, help="L-BFGS-B iterations per episode")
    parser.add_argument("--no-mppi", action="store_true", help="warm-start from the baseline law only")
    parser.add_argument("--work", type=Path, required=True, help="folder of the per-episode results (resumable)")
    parser.add_argument("--out", type=Path, required=True, help="the reference file (.npz) of the complete scenarios")
    args = parser.parse_args(argv)
    try:
        suite = load_suite()
        if args.scenarios:
            suite = suite.subset(args.scenarios)
    except ValueError as e:
        parser.error(str(e))
    work = _cli.check_work_folder(parser, args.work)
    out = _cli.check_output(parser, args.out, overwrite=True, suffix=".npz")
    try:  # the scenarios an earlier run completed stay in the file
        done: dict[str, ScenarioReference] = load_references(out, suite.version) if out.exists() else {}
    except ValueError as e:
        parser.error(f"--out: {e}")
    for scenario in suite.scenarios:
        folder = work / scenario.name
        folder.mkdir(parents=True, exist_ok=True)
        key = episode_key(scenario, args.iterations, not args.no_mppi)
        seeds = list(scenario.seeds)[: args.episodes]
        rows = []
        for seed in seeds:
            path = folder / f"{seed}.npz"
            row = _read_episode(path, key)
            if row is None:
                row = reference_episode(scenario, seed, args.iterations, not args.no_mppi, key)
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, **row)
                tmp.replace(path)
            rows.append(row)
            print(
                f"{scenario.name} {seed}: law {float(row['law_ret']):.1f}, mppi {float(row['mppi_ret']):.1f}, "
                f"reference {float(row['ret']):.1f} ({float(row['wall_time']):.0f} s)",
                file=sys.stderr,
                flush=True,
            )
        done[scenario.name] = ScenarioReference(
            scenario.name,
            np.array(seeds, dtype=np.int64),
            np.stack([r["actions"] for r in rows]),
            np.array([float(r["ret"]) for r in rows]),
            np.array([float(r["law_ret"]) for r in rows]),
            np.array([float(r["mppi_ret"]) for r in rows]),
        )
        save_references(out, suite.version, done)
        print(f"wrote {out} ({', '.join(done)})", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
