"""The suite's references: per scenario and held-out episode, the best known open-loop sequence (a resumable job).

For every episode of every scenario of the suite (``edt_lab/suite/v<N>.json``): the warm starts are the
scenario's baseline law's closed-loop actions and MPPI's (planned around the paper's law; ``--no-mppi`` skips
both MPPI runs), the better of them is refined by bounded L-BFGS-B through the environment
(:func:`edt_lab.evaluation.trajopt.optimise_episode`, ``--iterations``), and the best sequence's actions are
rounded to float32 (what a policy hands the environment) and replayed for the return that is kept.  Then MPPI
planned around the scenario's baseline law runs too (the same run where the baseline is the paper's law); where
it beats that reference, the search runs again from it and the better of the two is kept; last, every other law
of the tier flies the episode, and where the best of them beats the reference, the search runs from it too.
So the reference is at least every law of the tier and both planners on every episode.

Each episode's result is a file ``WORK/SCENARIO/SEED.npz`` (data) with the key of every setting that changes
it; a rerun skips the episodes done with the same key, and an episode done by an earlier version of the job
(before the second planner, or the other laws, were added) gets only the steps it misses, so the job resumes
where it stopped.  Several processes may work on the same scenarios: each claims an episode before computing it
(``SEED.claim``, the process id; a claim of a process that is gone is taken over) and skips those claimed by
others.  When every episode of a scenario is done, the scenarios complete so far are written to ``--out`` (the
package's reference file, ``edt_lab/suite/v<N>-references.npz``).

    python benchmarks/suite_references.py --work RUNS/suite-references --out edt_lab/suite/v1-references.npz \
        [--scenarios NAME ...] [--iterations N] [--episodes 20]

``--iterations`` defaults to each scenario's ``reference_iterations`` of the suite (60; 30 on the 3-D realistic
scenarios, whose steps cost the most).  About 1-3 minutes per episode on the 2-core machine (3-D scenarios the
longest; the gradient steps each perturbed sequence from the step it changes, :meth:`EpisodeReturns.perturbed`):
a whole suite of 10 x 20 episodes is a job of several hours, run in pieces (several processes, each with its own
``--out``, ``--reverse`` for one that starts from the last episodes, and a last run over all of them to write the
package's file).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

try:  # python -m benchmarks.suite_references
    from benchmarks import _cli
except ImportError:  # python benchmarks/suite_references.py
    import _cli

from baselines.registry import make_policy, paper_law_name
from edt_lab._io import pid_alive
from edt_lab.evaluation.trajopt import optimise_episode
from edt_lab.suite import SUITE_VERSION, SuiteScenario, candidate_laws, load_suite
from edt_lab.suite.reference import (
    ScenarioReference,
    load_references,
    policy_actions,
    replay_returns,
    save_references,
)

_FIRST_STEP_FIELDS = ("actions", "ret", "law_ret", "start_ret", "mppi_ret", "iterations", "wall_time", "key")
_SECOND_STEP_FIELDS = (*_FIRST_STEP_FIELDS, "mppi_base_ret")
_FIELDS = (*_SECOND_STEP_FIELDS, "laws_ret")  # a complete episode (all three steps)
_STEP_FIELDS = {1: _FIRST_STEP_FIELDS, 2: _SECOND_STEP_FIELDS, 3: _FIELDS}


def episode_key(scenario: SuiteScenario, iterations: int, mppi: bool, *, step: int = 3) -> str:
    """Digest of everything that changes an episode's reference after ``step`` (1-3) of its steps: the config,
    the law, the search, the planners, the other laws; the keys of files written by earlier versions of the job
    (step 1, step 2) are kept, so those files get only the steps they miss."""
    settings = {
        "suite": SUITE_VERSION,
        "scenario": scenario.name,
        "config": scenario.config.to_json(),
        "baseline": scenario.baseline,
        "iterations": iterations,
        "mppi": {"seed": 0, "base": "auto"} if mppi else None,
        "step": 1e-4,
    }
    if step >= 2:
        settings["mppi_around_baseline"] = {"seed": 0} if mppi else None
    if step >= 3:
        settings["other_laws"] = [law for law in candidate_laws(scenario.config) if law != scenario.baseline]
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def _read_episode(path: Path, keys: dict[int, str]) -> tuple[dict | None, int]:
    """(an episode file's fields, how many of the three steps it holds), or (None, 0): missing, of other settings
    or unreadable (then it is computed again)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            row = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError):
        return None, 0
    for step in (3, 2, 1):
        if set(row) == set(_STEP_FIELDS[step]) and str(row["key"]) == keys[step]:
            return row, step
    return None, 0


def _search(config, seed: int, start: np.ndarray, start_ret: float, iterations: int) -> tuple[np.ndarray, float, int]:
    """L-BFGS-B from ``start``; the best sequence rounded to float32 and replayed (the start if rounding lost)."""
    seeds = np.array([seed], dtype=np.int64)
    result = optimise_episode(config, seed, start, iterations=iterations, oracle=True)
    actions = result.actions.astype(np.float32).astype(np.float64)
    ret = float(replay_returns(config, seeds, actions[None])[0])
    if ret < start_ret:  # rounding to float32 lost the gain: keep the start, which a policy reaches exactly
        actions, ret = start, start_ret
    return actions, ret, result.iterations


def _flown(config, seed: int, policy) -> tuple[np.ndarray, float]:
    """``policy``'s closed-loop actions (T, 2) on episode ``seed`` and their open-loop return when replayed."""
    actions = policy_actions(config, seed, policy)
    return actions, float(replay_returns(config, np.array([seed], dtype=np.int64), actions[None])[0])


def _improve(row: dict, config, seed: int, start: np.ndarray, start_ret: float, iterations: int) -> None:
    """Where ``start`` beats the reference so far, search from it and keep the better (``row`` updated)."""
    if start_ret > float(row["ret"]):
        actions, ret, its = _search(config, seed, start, start_ret, iterations)
        row["iterations"] = np.int64(int(row["iterations"]) + its)
        if ret > float(row["ret"]):
            row["actions"], row["ret"] = actions, np.float64(ret)


def second_step(scenario: SuiteScenario, seed: int, row: dict, iterations: int, mppi: bool, key: str) -> dict:
    """MPPI around the baseline law, and a second search from it where it beats the first reference."""
    t0 = time.perf_counter()
    config = scenario.config
    row = dict(row)
    if not mppi:
        base_ret = float("nan")
    elif scenario.baseline == paper_law_name(config.task):  # MPPI's "auto" base: the first step's run
        base_ret = float(row["mppi_ret"])
    else:
        planned, base_ret = _flown(config, seed, make_policy("mppi", config, seed=0, base=scenario.baseline))
        _improve(row, config, seed, planned, base_ret, iterations)
    row["mppi_base_ret"] = np.float64(base_ret)
    row["wall_time"] = np.float64(float(row["wall_time"]) + time.perf_counter() - t0)
    row["key"] = np.str_(key)
    return row


def third_step(scenario: SuiteScenario, seed: int, row: dict, iterations: int, key: str) -> dict:
    """Every other law of the tier (:func:`edt_lab.suite.candidate_laws`), and a search from the best of them
    where it beats the reference so far: the reference is at least each law on its episode."""
    t0 = time.perf_counter()
    config = scenario.config
    row = dict(row)
    best, best_ret = None, -np.inf
    for law in candidate_laws(config):
        if law == scenario.baseline:
            continue
        actions, ret = _flown(config, seed, make_policy(law, config))
        if ret > best_ret:
            best, best_ret = actions, ret
    if best is not None:
        _improve(row, config, seed, best, best_ret, iterations)
    row["laws_ret"] = np.float64(best_ret if best is not None else np.nan)
    row["wall_time"] = np.float64(float(row["wall_time"]) + time.perf_counter() - t0)
    row["key"] = np.str_(key)
    return row


def first_step(scenario: SuiteScenario, seed: int, iterations: int, mppi: bool, key: str) -> dict:
    """An episode's first step (module docstring): the search from the better of the law and MPPI around the
    paper's law (``key``: the first step's)."""
    t0 = time.perf_counter()
    config = scenario.config
    law, law_ret = _flown(config, seed, make_policy(scenario.baseline, config))
    start, start_ret, mppi_ret = law, law_ret, float("nan")
    if mppi:
        planned, mppi_ret = _flown(config, seed, make_policy("mppi", config, seed=0))
        if mppi_ret > start_ret:
            start, start_ret = planned, mppi_ret
    actions, ret, its = _search(config, seed, start, start_ret, iterations)
    return {
        "actions": actions,
        "ret": np.float64(ret),
        "law_ret": np.float64(law_ret),
        "start_ret": np.float64(start_ret),
        "mppi_ret": np.float64(mppi_ret),
        "iterations": np.int64(its),
        "wall_time": np.float64(time.perf_counter() - t0),
        "key": np.str_(key),
    }


@contextlib.contextmanager
def _claim(path: Path):
    """Whether this process may compute the episode ``path`` (yields True or False): a claim file ``SEED.claim``
    made exclusively, holding the process id, removed afterwards; a claim of a process that is gone is taken."""
    claim = path.with_suffix(".claim")
    for _ in range(2):
        try:
            fd = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(claim.read_text() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid > 0 and pid_alive(pid):
                yield False
                return
            claim.unlink(missing_ok=True)  # a claim left by a process that stopped: taken over
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        try:
            yield True
        finally:
            claim.unlink(missing_ok=True)
        return
    yield False


def _write(path: Path, row: dict) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **row)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="suite_references.py", description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=None, help="a subset of the suite's scenarios")
    parser.add_argument("--episodes", type=_cli.positive_int, default=None, help="the first N of each scenario's")
    parser.add_argument(
        "--iterations",
        type=_cli.positive_int,
        default=None,
        help="L-BFGS-B iterations per episode (default: each scenario's reference_iterations in the suite, 60 or 30)",
    )
    parser.add_argument("--no-mppi", action="store_true", help="warm-start from the baseline law only")
    parser.add_argument(
        "--reverse",
        action="store_true",
        help="the episodes last to first (a second process on the same scenario meets the first in the middle)",
    )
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
        mppi = not args.no_mppi
        iterations = args.iterations or scenario.reference_iterations
        keys = {step: episode_key(scenario, iterations, mppi, step=step) for step in (1, 2, 3)}
        seeds = list(scenario.seeds)[: args.episodes]
        rows = {}
        for seed in reversed(seeds) if args.reverse else seeds:
            path = folder / f"{seed}.npz"
            row, done_steps = _read_episode(path, keys)
            if done_steps < 3:
                with _claim(path) as mine:
                    if not mine:
                        continue  # another process of the job works on it
                    row, done_steps = _read_episode(path, keys)  # it may have finished meanwhile
                    if done_steps < 1:
                        row = first_step(scenario, seed, iterations, mppi, keys[1])
                        _write(path, row)  # each step is kept if the job stops before the next
                    if done_steps < 2:
                        row = second_step(scenario, seed, row, iterations, mppi, keys[2])
                        _write(path, row)
                    if done_steps < 3:
                        row = third_step(scenario, seed, row, iterations, keys[3])
                        _write(path, row)
            rows[seed] = row
            print(
                f"{scenario.name} {seed}: law {float(row['law_ret']):.1f}, mppi {float(row['mppi_ret']):.1f}, "
                f"mppi around {scenario.baseline} {float(row['mppi_base_ret']):.1f}, "
                f"the other laws' best {float(row['laws_ret']):.1f}, "
                f"reference {float(row['ret']):.1f} ({float(row['wall_time']):.0f} s)",
                file=sys.stderr,
                flush=True,
            )
        left = [seed for seed in seeds if seed not in rows]
        if left:  # claimed by other processes: the last of them (or a rerun) writes the scenario
            for seed in left:
                row, done_steps = _read_episode(folder / f"{seed}.npz", keys)
                if done_steps == 3:
                    rows[seed] = row
            left = [seed for seed in seeds if seed not in rows]
            if left:
                print(f"{scenario.name}: {len(left)} episodes in other processes' hands", file=sys.stderr, flush=True)
                continue
        rows = [rows[seed] for seed in seeds]  # the suite's order
        done[scenario.name] = ScenarioReference(
            scenario.name,
            np.array(seeds, dtype=np.int64),
            np.stack([r["actions"] for r in rows]),
            np.array([float(r["ret"]) for r in rows]),
            np.array([float(r["law_ret"]) for r in rows]),
            np.array([float(r["mppi_ret"]) for r in rows]),
            np.array([float(r["mppi_base_ret"]) for r in rows]),
        )
        save_references(out, suite.version, done)
        print(f"wrote {out} ({', '.join(done)})", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
