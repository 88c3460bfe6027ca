"""The shipped agents of the realistic scenarios against every paper-based law, on the held-out seeds.

    python benchmarks/realistic_agents.py [--episodes 100] [--first-seed 90000]
                                          [--out docs/results-realistic-agents.json]

For every shipped model trained on ``realistic`` or ``track-realistic`` (``models/*.zip`` whose config names
one of them: the residual and the pure PPO agents), the agent and the paper-based laws of its scenario -- the
paper's laws for the task, the field-informed and the constrained ones (``baselines.registry``'s laws for the
realistic plant, given the scenario's field and circuit) -- are rolled out on the same ``--episodes``
episodes seeded ``first-seed``, ``first-seed + 1``, ... (batched, ``baselines.evaluate.evaluate_batched``).
These seeds were used neither in training (seeds 0-2 plus rank) nor in selection (50000-50049).  Prints a
Markdown table (return, final error, success, the supplies' energy) and writes the summaries as JSON;
``tests/test_models.py`` asserts that each agent beats the best of the laws on return and final error.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import sys
from pathlib import Path
from typing import Any

from baselines.agent import load_agent
from baselines.evaluate import evaluate_batched
from baselines.registry import make_policy, paper_based_names
from edt_gym import scenarios

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("realistic", "track-realistic")


def paper_based_laws(scenario: str) -> tuple[str, ...]:
    """The paper's laws valid for the scenario's task, then the registry's laws for the realistic plant (the same
    list as ``sweep.py``'s baselines and selection)."""
    return paper_based_names(scenarios.get(scenario).task, realistic=True)


def realistic_models(models: Path) -> dict[str, list[Path]]:
    """{scenario: the shipped models trained on it}, for the realistic scenarios."""
    out: dict[str, list[Path]] = {}
    for path in sorted(models.glob("*.zip")):
        cfg = path.with_suffix(".json")
        if cfg.is_file() and (scenario := json.loads(cfg.read_text()).get("scenario")) in SCENARIOS:
            out.setdefault(scenario, []).append(path)
    return out


def compare(scenario: str, paths: list[Path], episodes: int, first_seed: int) -> dict[str, Any]:
    """Every paper-based law and every agent of ``paths`` on the same held-out episodes of ``scenario``."""
    spec = scenarios.get(scenario)
    kwargs = spec.env_kwargs()
    laws = {}
    for name in paper_based_laws(scenario):
        policy = make_policy(name, spec.max_current, task=spec.task, env_kwargs=kwargs)
        laws[name], _ = evaluate_batched(kwargs, policy, episodes, first_seed)
    agents = {}
    for path in paths:
        agent = load_agent(path)
        summary, _ = evaluate_batched(kwargs, agent, episodes, first_seed)
        agents[path.name] = {"seed": agent.config.get("seed"), "residual": agent.config.get("residual"), **summary}
    best = max(laws, key=lambda n: laws[n]["mean_return"])
    return {"laws": laws, "best_law": best, "agents": agents}


def markdown(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| scenario | policy | return | final error [rad] | success | supply energy [MJ] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for scenario, r in results.items():
        rows = [(name, m) for name, m in r["laws"].items()]
        rows += [(f"`{name}` (seed {m['seed']})", m) for name, m in r["agents"].items()]
        for name, m in rows:
            label = f"{name} (best law)" if name == r["best_law"] else name
            ret = f"{m['mean_return']:,.0f}".replace(",", " ").replace("-", "−")
            lines.append(
                f"| {scenario} | {label} | {ret} | {m['mean_final_error']:.3f} "
                f"| {100 * m['success_rate']:.0f} % | {m['mean_supply_energy'] / 1e6:.1f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--first-seed", type=int, default=90_000)
    parser.add_argument("--models", type=Path, default=ROOT / "models")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results-realistic-agents.json")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    args = parser.parse_args(argv)
    if args.out.exists() and not args.overwrite:
        parser.error(f"--out {str(args.out)!r} exists; pass --overwrite to replace it")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if not 90_000 <= args.first_seed <= 1_000_000 - args.episodes:
        parser.error(
            "--first-seed must keep the episodes in [90000, 1000000): lower seeds are training or validation "
            f"seeds, higher ones train.py's evaluation seeds; got {args.first_seed}"
        )
    if args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} is a directory")
    found = realistic_models(args.models)
    if not found:
        parser.error(f"no shipped model of {' or '.join(SCENARIOS)} in {args.models}")
    results = {scenario: compare(scenario, paths, args.episodes, args.first_seed) for scenario, paths in found.items()}
    print(markdown(results))
    meta = {
        "command": " ".join(["python", "benchmarks/realistic_agents.py", *(sys.argv[1:] if argv is None else argv)]),
        "date": f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%dT%H:%M:%SZ}",
        "machine": f"{platform.machine()}, {platform.processor() or platform.platform()}",
        "episodes": args.episodes,
        "seeds": [args.first_seed, args.first_seed + args.episodes - 1],
    }
    args.out.write_text(json.dumps({"meta": meta, **results}, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
