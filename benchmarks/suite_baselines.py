"""The suite's baseline per scenario: the best law of the tier on the VALIDATION episodes (never the held-out ones).

For every scenario of the suite (``edt_lab/suite/v<N>.json``) every candidate law
(:func:`edt_lab.suite.candidate_laws`: the paper's law for the task, the field-informed and constrained laws on
a plant with a field or a circuit, the 3-D allocation on the out-of-plane plant) flies the validation episodes
(:data:`edt_lab.seeds.VALIDATION_SEED` on, :data:`edt_lab.seeds.VALIDATION_EPISODES` of them) in the native
vector env; the law of the highest mean return is the scenario's baseline.  ``tests/lab/test_suite.py`` checks
that the suite's baselines are these choices.

    python benchmarks/suite_baselines.py [--suite 1] [--scenarios NAME ...] --out docs/results/suite-baselines.json

About 6 minutes on the 2-core machine for suite v1 (the 3-D scenarios take most of it).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

try:  # python -m benchmarks.suite_baselines
    from benchmarks import _cli
except ImportError:  # python benchmarks/suite_baselines.py
    import _cli

from baselines.registry import make_policy
from edt_lab.evaluation.rollout import evaluate_batched
from edt_lab.seeds import VALIDATION_EPISODES, VALIDATION_SEED
from edt_lab.suite import SUITE_VERSION, candidate_laws, load_suite


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="suite_baselines.py", description=__doc__.splitlines()[0])
    parser.add_argument("--suite", type=_cli.positive_int, default=SUITE_VERSION, help="suite version")
    parser.add_argument("--scenarios", nargs="+", default=None, help="a subset of the suite's scenarios")
    parser.add_argument("--out", type=Path, required=True, help="the result file (.json)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    try:
        suite = load_suite(args.suite)
        if args.scenarios:
            suite = suite.subset(args.scenarios)
    except ValueError as e:
        parser.error(str(e))
    out = _cli.check_output(parser, args.out, args.overwrite, suffix=".json")
    start = time.perf_counter()
    results = {}
    for scenario in suite.scenarios:
        config = scenario.config
        laws = {}
        for name in candidate_laws(config):
            policy = make_policy(name, config)
            summary, _ = evaluate_batched({"config": config}, policy, VALIDATION_EPISODES, VALIDATION_SEED)
            laws[name] = {k: summary[k] for k in ("mean_return", "mean_final_error", "success_rate")}
            print(f"{scenario.name:20s} {name:28s} return {summary['mean_return']:10.1f}", file=sys.stderr)
        best = max(laws, key=lambda n: laws[n]["mean_return"])
        results[scenario.name] = {"best": best, "laws": laws}
    _cli.write_timed_json(
        out,
        "benchmarks/suite_baselines.py",
        argv,
        start,
        {"results": results},
        suite=suite.version,
        seeds=[VALIDATION_SEED, VALIDATION_SEED + VALIDATION_EPISODES - 1],
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
