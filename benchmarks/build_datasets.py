"""The suite's offline-RL datasets in Minari's format (edt_lab.datasets), one dataset at a time (a resumable job).

For each scenario of ``--scenarios`` and each policy of ``--policies`` (expert = MPPI, medium = the scenario's
shipped agent, random = uniform random currents), ``--episodes`` episodes on the seeds 10000 on are recorded by
``minari.DataCollector`` and written as the dataset ``edt-gym/<scenario>/<policy>-v0`` under ``--out`` (the
``MINARI_DATASETS_PATH`` root: load them with ``MINARI_DATASETS_PATH=DIR`` and ``minari.load_dataset(id)``).  A
complete dataset of the same settings is skipped, a partial one (an interrupted build) rebuilt, one of other
settings refused unless ``--overwrite``; every argument, agent and the reference file are checked before the
first episode, and an error is one line (exit status 2).  The reference scores of a scenario (its baseline law
and its reference on the held-out episodes; where the reference file does not cover it, the law and the best of
MPPI and the shipped agent on the first ``--ref-mppi-episodes`` of them, default all 20) are computed once and
kept under ``DIR/.edt-gym-ref-scores``.

    python benchmarks/build_datasets.py --out RUNS/datasets [--scenarios saturated track-saturated inclined-3d] \
        [--policies expert medium random] [--episodes 100] [--references edt_lab/suite/v1-references.npz]

Expected time on the 2-core machine (shared, measured 2026-12-22 under load): per episode, random 0.1-0.3 s,
medium 1-2 s (``saturated``, ``track-saturated``) and 6 s (``inclined-3d``), expert (MPPI, one decision 0.12 s,
0.17 s on ``inclined-3d``) about 1 min (``saturated``, ``track-saturated``, 498 steps) and 3 min
(``inclined-3d``, 995 steps); plus, once per scenario that the reference file does not cover, MPPI on its 20
held-out episodes (batched, about 50 s an episode of ``saturated``, 25 s of ``track-saturated``, 2.5 min of
``inclined-3d``: 15-50 min; ``--ref-mppi-episodes N`` takes the first N only, a rougher normalisation).
So 100 episodes of random and medium on the three core scenarios take about 15 min; 100 expert episodes of
them about 8 hours (run it in pieces: ``--policies expert --scenarios saturated``, ...).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

try:  # python -m benchmarks.build_datasets
    from benchmarks import _cli
except ImportError:  # python benchmarks/build_datasets.py
    import _cli

from edt_lab import datasets
from edt_lab._cli import EXIT_INTERRUPTED
from edt_lab.suite import SUITE_VERSION, load_suite
from edt_lab.suite.reference import load_references

PROG = "build_datasets.py"
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_REFERENCES = ROOT / "edt_lab" / "suite" / f"v{SUITE_VERSION}-references.npz"
CORE = ("saturated", "track-saturated", "inclined-3d")


def _bounded(top: int, what: str):
    def parse(text: str) -> int:
        value = _cli.positive_int(text)
        if value > top:
            raise argparse.ArgumentTypeError(f"must be at most {top} ({what}), got {value}")
        return value

    return parse


def parser() -> argparse.ArgumentParser:
    suite = load_suite()
    p = _cli.Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    refs = DEFAULT_REFERENCES.relative_to(ROOT)
    episodes = _bounded(datasets.MAX_EPISODES, "episodes of one dataset")
    ref_mppi = _bounded(datasets.MAX_REF_MPPI_EPISODES, "the held-out episodes")
    add = p.add_argument
    add("--out", type=Path, required=True, help="the MINARI_DATASETS_PATH root the datasets go to")
    add(
        "--scenarios",
        nargs="+",
        choices=suite.names,
        default=list(CORE),
        metavar="NAME",
        help=f"suite scenarios (default: {' '.join(CORE)}; any of {', '.join(suite.names)})",
    )
    add("--policies", nargs="+", choices=datasets.POLICIES, default=list(datasets.POLICIES), help="default: all")
    add("--episodes", type=episodes, default=100, help=f"episodes per dataset (1-{datasets.MAX_EPISODES})")
    add("--references", type=Path, default=None, help=f"the suite's reference file (default: {refs} if it exists)")
    add("--no-references", action="store_true", help="use no reference file (MPPI for ref_max_score)")
    add(
        "--ref-mppi-episodes",
        type=ref_mppi,
        default=None,
        help="where no reference covers a scenario, its ref scores on its first N held-out episodes (default: all 20)",
    )
    add("--models", type=Path, default=ROOT / "models", help="folder of the shipped agents (medium)")
    add("--overwrite", action="store_true", help="rebuild a dataset built with other settings")
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    suite = load_suite()
    _cli.check_work_folder(p, args.out, "--out")
    scenarios = [suite.get(n) for n in dict.fromkeys(args.scenarios)]
    policies = list(dict.fromkeys(args.policies))
    if args.references is not None and args.no_references:
        p.error("--references and --no-references exclude each other")
    refs = {}
    ref_file = args.references if args.references is not None else DEFAULT_REFERENCES
    if not args.no_references and (args.references is not None or ref_file.is_file()):
        try:
            refs = load_references(ref_file, suite.version)
        except ValueError as e:
            p.error(f"--references: {e}")
    if not args.models.is_dir():
        p.error(f"--models {str(args.models)!r} is not a folder")
    agents = {}
    if "medium" in policies:
        for s in scenarios:
            try:
                agents[s.name] = datasets.medium_agent(s.name, args.models)
            except ValueError as e:
                p.error(f"--scenarios {s.name}: {e} (leave medium out of --policies for it)")
    # every dataset's state before the first episode: one of other settings is never replaced silently
    for s in scenarios:
        for policy in policies:
            did = datasets.dataset_id(s.name, policy)
            try:
                skey = datasets.score_key(s, refs.get(s.name), args.ref_mppi_episodes, args.models)
                key = datasets.build_key(s, policy, args.episodes, agents.get(s.name) if policy == "medium" else None)
                status = datasets.dataset_status(args.out, did, key, skey)
            except ValueError as e:
                p.error(str(e))
            if status == "other" and not args.overwrite:
                p.error(f"dataset {did} in {str(args.out)!r} was built with other settings; --overwrite rebuilds it")

    def say(text: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)

    done = []
    for s in scenarios:
        ref = refs.get(s.name)

        def scores(s=s, ref=ref):
            return datasets.cached_ref_scores(
                args.out, s, ref, mppi_episodes=args.ref_mppi_episodes, models=args.models, progress=say
            )

        for policy in policies:
            t0 = time.perf_counter()
            try:
                status = datasets.build_dataset(
                    s,
                    policy,
                    args.episodes,
                    args.out,
                    scores,
                    reference=ref,
                    mppi_episodes=args.ref_mppi_episodes,
                    models=args.models,
                    overwrite=args.overwrite,
                    progress=say,
                )
            except ValueError as e:
                _cli.fail(PROG, str(e))
            done.append(f"{datasets.dataset_id(s.name, policy)}: {status} ({time.perf_counter() - t0:.0f} s)")
            print(done[-1], flush=True)
    print(f"{len(done)} datasets under {args.out} (MINARI_DATASETS_PATH={args.out})")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; rerun the same command to resume (complete datasets are skipped)", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
