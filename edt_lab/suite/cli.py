"""``edt-eval benchmark``: the command line of :mod:`edt_lab.suite.benchmark` (JSON + Markdown + PNG reports).

    edt-eval benchmark --policy decoupling --policy mppi --policy models/residual-decoupling-saturated.zip \
        [--scenarios saturated coarse] [--suite 1] [--references FILE] [--mppi-episodes 5] [--jobs 2] --out DIR

writes ``DIR/benchmark.json`` (deterministic: the same policies give the same file), ``DIR/benchmark.md`` (the
tables, with the command, machine, date and wall time) and, where the reference covers the scenarios,
``DIR/benchmark.png`` (rliable's performance profiles) and ``DIR/benchmark-intervals.png``.  Progress goes to
stderr.  Every argument, model and the reference file are checked before the first episode.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import shlex
import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["REPORT_NAMES", "add_benchmark_parser", "command_benchmark", "default_references", "markdown_report"]

#: The report files in ``--out``.
REPORT_NAMES = ("benchmark.json", "benchmark.md", "benchmark.png", "benchmark-intervals.png")


def default_references(version: int) -> Path | None:
    """The package's reference file of suite ``version`` (``edt_lab/suite/v<N>-references.npz``), if shipped."""
    path = Path(str(resources.files("edt_lab.suite").joinpath(f"v{version}-references.npz")))
    return path if path.is_file() else None


def add_benchmark_parser(sub: Any, formatter: type, debug: dict[str, Any]) -> argparse.ArgumentParser:
    """The ``benchmark`` subcommand of ``edt-eval`` (``sub``: its subparsers)."""
    from edt_lab.suite import SUITE_VERSION

    b = sub.add_parser(
        "benchmark",
        help="score policies on the benchmark suite against each tier's best law and the reference",
        description=__doc__.split("\n\n")[0],
        formatter_class=formatter,
    )
    b.add_argument(
        "--policy",
        action="append",
        required=True,
        help="a law name, 'baseline' (each scenario's), 'mppi' (around the paper's law), 'mppi-baseline' (around "
        "each scenario's baseline), 'reference', a shipped agent's name (edt-eval agents), or agent bundles: "
        "NAME.zip, LABEL=A.zip,B.zip (training seeds), a path or name with {scenario}; repeatable",
    )
    b.add_argument("--scenarios", nargs="+", default=None, help="a subset of the suite's scenarios")
    b.add_argument("--suite", type=int, default=SUITE_VERSION, help="the suite's version")
    b.add_argument("--references", default=None, help="the reference file (default: the package's for the suite)")
    b.add_argument(
        "--mppi-episodes", type=int, default=5, help="episodes MPPI (either base) flies per scenario (it is slow)"
    )
    b.add_argument(
        "--jobs", type=int, default=1, help="scenarios run at once in worker processes (the same report for any N)"
    )
    b.add_argument("--out", required=True, help="the report folder (created)")
    b.add_argument("--overwrite", action="store_true", help="replace an earlier report in --out")
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.add_argument("--debug", **debug)
    return b


def _fmt(v: float | None, digits: int = 4) -> str:
    return "—" if v is None else f"{v:.{digits}g}"


def _ci(pair: list[float] | None, digits: int = 4) -> str:
    return "" if pair is None else f" [{_fmt(pair[0], digits)}, {_fmt(pair[1], digits)}]"


def markdown_report(result: dict[str, Any], meta: dict[str, Any]) -> str:
    """The Markdown tables of a benchmark result (per scenario, then the aggregates)."""
    lines = [
        f"# edt-gym benchmark, suite v{result['suite']}",
        "",
        f"`{meta['command']}` — {meta['machine']}, {meta['date']}, {meta['wall_clock_s']:.0f} s.",
        "",
    ]
    agg = result["aggregate"]
    if agg["methods"]:
        lines += [
            f"## Over the suite ({len(agg['scenarios'])} scenarios with a reference)",
            "",
            "Normalised score: 0 = each scenario's best law, 1 = the reference; IQM, mean and optimality gap with "
            "95 % stratified-bootstrap CIs, P(improvement) over the law (rliable).",
            "",
            "| policy | IQM | mean | optimality gap | P(improvement) |",
            "|---|---:|---:|---:|---:|",
        ]
        n = len(agg["scenarios"])
        rows = [(name, m) for name, m in agg["methods"].items()]
        rows += [(f"{name} ({len(m['scenarios'])} of {n} scenarios)", m) for name, m in agg.get("partial", {}).items()]
        for name, m in rows:
            lines.append(
                f"| {name} | {_fmt(m['iqm'], 3)}{_ci(m['iqm_ci'], 3)} | {_fmt(m['mean'], 3)}{_ci(m['mean_ci'], 3)} "
                f"| {_fmt(m['optimality_gap'], 3)}{_ci(m['optimality_gap_ci'], 3)} "
                f"| {_fmt(m['p_improvement'], 3)}{_ci(m['p_improvement_ci'], 3)} |"
            )
        lines.append("")
    else:
        lines += [f"_{agg.get('note', 'no aggregate')}_", ""]
    for name, block in result["scenarios"].items():
        ref = "reference covers it" if block["reference"] else "no reference yet: no normalised score"
        lines += [
            f"## {name} (`{block['env_id']}`)",
            "",
            f"Baseline {block['baseline']}; held-out seeds {block['seeds'][0]}–{block['seeds'][1]}; {ref}.",
            "",
            "| policy | runs × episodes | return IQM [95 % CI] | final error IQM, rad | success "
            "| score IQM [95 % CI] |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for label, row in block["policies"].items():
            score = f"{_fmt(row.get('score_iqm'), 3)}{_ci(row.get('score_iqm_ci'), 3)}" if "score_iqm" in row else "—"
            lines.append(
                f"| {label} | {row['runs']} × {row['episodes']} "
                f"| {row['return_iqm']:.0f}{_ci(row['return_iqm_ci'], 5)} "
                f"| {_fmt(row['final_error_iqm'], 3)} | {100 * row['success_rate']:.0f} % | {score} |"
            )
        lines.append("")
    return "\n".join(lines)


def command_benchmark(args: argparse.Namespace, argv: list[str]) -> dict[str, Any]:
    """Run ``edt-eval benchmark`` (arguments checked first, one-line ``CLIError`` / ``ValueError`` otherwise)."""
    import numpy as np

    from edt_lab.evaluation.cli import CLIError, check_new_file, prepare_dir
    from edt_lab.suite import load_suite
    from edt_lab.suite.benchmark import parse_methods, run_benchmark
    from edt_lab.suite.reference import load_references
    from edt_lab.suite.score import plot_aggregates

    if not 1 <= args.mppi_episodes <= 100:
        raise CLIError(f"--mppi-episodes must be in [1, 100], got {args.mppi_episodes}")
    if not 1 <= args.jobs <= (os.cpu_count() or 1):
        raise CLIError(f"--jobs must be in [1, {os.cpu_count() or 1}] (this machine's cores), got {args.jobs}")
    try:  # every input checked before the first episode; a bad one is one line
        suite = load_suite(args.suite)
        if args.scenarios:
            suite = suite.subset(args.scenarios)
        methods = parse_methods(args.policy)
        ref_path = Path(args.references) if args.references else default_references(suite.version)
        references = load_references(ref_path, suite.version) if ref_path is not None else {}
    except ValueError as e:
        raise CLIError(str(e)) from None
    out = prepare_dir(args.out, "--out")
    for name in REPORT_NAMES:
        existing = out / name
        if existing.exists() and name == "benchmark.json" and args.overwrite:
            try:
                old = json.loads(existing.read_text())["suite"]
            except (OSError, ValueError, KeyError, TypeError):
                old = None
            if old != suite.version:
                raise CLIError(f"--out {str(out)!r} holds a report of another suite (v{old}); versions never mix")
        check_new_file(existing, "--out report", args.overwrite)

    def say(text: str) -> None:
        if not args.quiet:
            print(f"edt-eval benchmark: {text}", file=sys.stderr, flush=True)

    start = time.perf_counter()
    try:
        result = run_benchmark(
            suite,
            methods,
            references,
            mppi_episodes=args.mppi_episodes,
            progress=None if args.quiet else say,
            jobs=args.jobs,
        )
    except ValueError as e:  # a model that does not fit its scenario, a stale reference file
        raise CLIError(str(e)) from None
    result["settings"] = {  # what decides the figures (the JSON holds no date, time or path: reruns give it again)
        "policies": list(args.policy),
        "mppi_episodes": args.mppi_episodes,
        "references_sha256": None if ref_path is None else hashlib.sha256(ref_path.read_bytes()).hexdigest(),
    }
    meta = {
        "command": shlex.join(["edt-eval", *argv]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_clock_s": time.perf_counter() - start,
    }
    (out / "benchmark.json").write_text(json.dumps(result, indent=1, sort_keys=False) + "\n")
    (out / "benchmark.md").write_text(markdown_report(result, meta) + "\n")
    agg = result["aggregate"]
    if agg["methods"]:
        matrices = {}
        for m in agg["methods"]:
            cols = [np.array(result["scenarios"][n]["policies"][m]["scores"]).reshape(-1) for n in agg["scenarios"]]
            matrices[m] = np.stack(cols, axis=1)
        plot_aggregates(matrices, agg["methods"], out / "benchmark.png")
    print(f"wrote {out / 'benchmark.json'}, {out / 'benchmark.md'} ({meta['wall_clock_s']:.0f} s)")
    return result
