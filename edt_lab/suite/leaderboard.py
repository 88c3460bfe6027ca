"""The leaderboard: Markdown tables generated from committed ``edt-eval benchmark`` reports.

Each entry is a report of one ``edt-eval benchmark`` run, committed as ``NAME.json`` (the deterministic result) and
``NAME.md`` (its tables, headed by the command, the machine, the date and the wall time) in one folder
(``docs/results/leaderboard/``).  :func:`leaderboard_page` builds the results page's tables from them,
:func:`headline_table` the README's; ``benchmarks/leaderboard.py`` writes both between their markers
(:func:`replace_block`), and a test regenerates them and compares.  Nothing here runs an episode: every figure is
read from the reports.
"""

from __future__ import annotations

import json
import re
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "README_COLUMNS",
    "REPORTS",
    "Entry",
    "generated_pages",
    "headline_table",
    "leaderboard_page",
    "load_entries",
    "references_table",
    "replace_block",
]

_HEADER = re.compile(r"^`(?P<command>edt-eval benchmark [^`]+)` — (?P<machine>.+), (?P<date>\S+), (?P<wall>\d+) s\.$")


@dataclass(frozen=True)
class Entry:
    """One committed benchmark report: its name, result (``benchmark.json``) and run record (``benchmark.md``)."""

    name: str
    result: dict[str, Any]
    command: str
    machine: str
    date: str
    wall_clock_s: int


def load_entries(folder: str | Path) -> list[Entry]:
    """The reports ``NAME.json`` + ``NAME.md`` of ``folder``, sorted by name (``ValueError`` naming a bad one)."""
    folder = Path(folder)
    entries = []
    for path in sorted(folder.glob("*.json")):
        md = path.with_suffix(".md")
        if not md.is_file():
            raise ValueError(f"{path.name}: no report {md.name} beside it (the command that produced it)")
        header = md.read_text(encoding="utf-8").splitlines()
        match = _HEADER.match(header[2] if len(header) > 2 else "")
        if match is None:
            raise ValueError(f"{md.name}: its third line is not edt-eval benchmark's run record")
        result = json.loads(path.read_text(encoding="utf-8"))
        command = match["command"]
        words = shlex.split(command)
        given = [a for k, a in enumerate(words) if k and words[k - 1] == "--policy"]
        if given != result["settings"]["policies"]:
            raise ValueError(f"{path.name}: its policies are not those of the command in {md.name}")
        entries.append(Entry(path.stem, result, command, match["machine"], match["date"], int(match["wall"])))
    if not entries:
        raise ValueError(f"no benchmark report (*.json) in {str(folder)!r}")
    versions = {e.result["suite"] for e in entries}
    if len(versions) != 1:
        raise ValueError(f"the reports are of several suite versions {sorted(versions)}: versions never mix")
    return entries


def _f(v: float | None, digits: int = 2) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _ci(pair: list[float] | None, digits: int = 2) -> str:
    return "" if pair is None else f" [{pair[0]:.{digits}f}, {pair[1]:.{digits}f}]"


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _command(entry: Entry) -> str:
    return f"`{entry.command}` ({entry.machine}, {entry.date[:10]}, {entry.wall_clock_s / 60:.0f} min)"


def _aggregate_rows(entry: Entry) -> list[str]:
    agg = entry.result["aggregate"]
    n = len(agg["scenarios"])
    rows = [(label, m, n) for label, m in agg["methods"].items()]
    rows += [(label, m, len(m["scenarios"])) for label, m in agg.get("partial", {}).items()]
    rows.sort(key=lambda r: (-r[1]["iqm"], r[0]))
    out = []
    for label, m, k in rows:
        out.append(
            f"| {label} | {k} of {n} | {m.get('episodes', '—')} | {_f(m['iqm'])}{_ci(m['iqm_ci'])} "
            f"| {_f(m['mean'])}{_ci(m['mean_ci'])} | {_f(m['optimality_gap'])}{_ci(m['optimality_gap_ci'])} "
            f"| {_f(m['p_improvement'])} |"
        )
    return out


def _labels(entry: Entry) -> list[str]:
    labels: list[str] = []
    for block in entry.result["scenarios"].values():
        labels += [m for m in block["policies"] if m not in labels]
    return labels


def _score_matrix(entry: Entry, labels: list[str]) -> list[str]:
    head = "| scenario | baseline law, its return | " + " | ".join(labels) + " |"
    rule = "|---|---|" + "---:|" * len(labels)
    lines = [head, rule]
    for name, block in entry.result["scenarios"].items():
        law = block["policies"].get("baseline")
        law_text = f"{block['baseline']}" + ("" if law is None else f", {law['return_iqm']:.0f}")
        cells = []
        for label in labels:
            row = block["policies"].get(label)
            if row is None:
                cells.append("")
            elif "score_iqm" in row:
                cells.append(_f(row["score_iqm"]))
            else:
                cells.append(f"({row['return_iqm']:.0f})")
        lines.append(f"| `{name}` | {law_text} | " + " | ".join(cells) + " |")
    return lines


def leaderboard_page(entries: list[Entry]) -> str:
    """The leaderboard page's generated part: per report, its command, the suite aggregates and the scores."""
    out: list[str] = []
    for entry in entries:
        agg = entry.result["aggregate"]
        out += [
            f"### {entry.name}",
            "",
            f"Produced by {_command(entry)}.",
            "",
            f"Over the suite v{entry.result['suite']} ({_count(len(agg['scenarios']), 'scenario')} with a reference; "
            "normalised score 0 = each scenario's best law, 1 = the reference; IQM, mean and optimality gap with "
            "95 % stratified-bootstrap CIs, P(improvement) over the law; rliable):",
            "",
            "| policy | scenarios | runs × episodes | IQM | mean | optimality gap | P(improvement) |",
            "|---|---:|---:|---:|---:|---:|---:|",
            *_aggregate_rows(entry),
            "",
            "Per scenario, the normalised score's IQM over the held-out episodes (and training seeds); a return in "
            "parentheses where no reference covers the scenario, empty where the policy does not fly it:",
            "",
            *_score_matrix(entry, _labels(entry)),
            "",
        ]
    return "\n".join(out).rstrip()


def headline_table(entries: list[Entry], columns: dict[str, str]) -> str:
    """The README's table: per scenario, the baseline law's and the reference's return IQM and the normalised
    score IQM of the policies ``columns`` ({label in the reports: column heading}), from the first report that
    has each label; the suite aggregate (IQM) as the last row."""
    sources: dict[str, Entry] = {}
    for label in columns:
        for entry in entries:
            if any(label in b["policies"] for b in entry.result["scenarios"].values()):
                sources[label] = entry
                break
        else:
            raise ValueError(f"no report has the policy {label!r}")
    first = entries[0].result
    lines = [
        "| scenario | baseline law (return) | " + " | ".join(columns.values()) + " | reference (return) |",
        "|---|---|" + "---:|" * len(columns) + "---:|",
    ]
    for name, block in first["scenarios"].items():
        law = block["policies"].get("baseline")
        ref = block["policies"].get("reference")
        cells = []
        for label in columns:
            row = sources[label].result["scenarios"].get(name, {}).get("policies", {}).get(label)
            cells.append("" if row is None or "score_iqm" not in row else _f(row["score_iqm"]))
        law_ret = "—" if law is None else f"{law['return_iqm']:.0f}"
        ref_ret = "—" if ref is None else f"{ref['return_iqm']:.0f}"
        lines.append(f"| `{name}` | {block['baseline']} ({law_ret}) | " + " | ".join(cells) + f" | {ref_ret} |")
    cells = []
    for label in columns:
        agg = sources[label].result["aggregate"]
        m = agg["methods"].get(label) or agg.get("partial", {}).get(label)
        if m is None:
            cells.append("")
        else:
            k = len(m.get("scenarios", agg["scenarios"]))
            cells.append(f"**{_f(m['iqm'])}**" + ("" if k == len(agg["scenarios"]) else f" ({k})"))
    lines.append("| **IQM over the suite** | 0 | " + " | ".join(cells) + " | 1 |")
    return "\n".join(lines)


def references_table(suite: Any, references: dict[str, Any]) -> str:
    """docs/benchmark.md's table of the reference file: per scenario of ``suite`` (a :class:`edt_lab.suite.Suite`)
    the mean returns of the baseline law, both MPPI planners and the reference over its episodes
    (``references``: :func:`edt_lab.suite.reference.load_references`)."""
    import numpy as np

    lines = [
        "| scenario | episodes | baseline law | MPPI around the paper's law | MPPI around the baseline law "
        "| reference | its search (L-BFGS-B iterations) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s in suite.scenarios:
        ref = references.get(s.name)
        if ref is None:
            lines.append(f"| `{s.name}` | — | | | | not computed yet | |")
            continue
        lines.append(
            f"| `{s.name}` | {len(ref.seeds)} | {s.baseline} {np.mean(ref.law_returns):.0f} "
            f"| {np.mean(ref.mppi_returns):.0f} | {np.mean(ref.mppi_base_returns):.0f} "
            f"| **{np.mean(ref.returns):.0f}** | {s.reference_iterations} |"
        )
    return "\n".join(lines)


def replace_block(text: str, marker: str, block: str) -> str:
    """``text`` with the lines between ``<!-- MARKER: ... -->`` and ``<!-- /MARKER -->`` replaced by ``block``."""
    start = text.find(f"<!-- {marker}:")
    end = text.find(f"<!-- /{marker} -->")
    if start < 0 or end < start:
        raise ValueError(f"no <!-- {marker}: ... --> ... <!-- /{marker} --> block")
    head = text.index("\n", start) + 1
    return text[:head] + block.rstrip() + "\n" + text[end:]


#: The committed reports, relative to the repository's root.
REPORTS = Path("docs") / "results" / "leaderboard"
#: The README's columns: {policy label in the reports: heading}.
README_COLUMNS = {
    "decoupling": "decoupling (paper)",
    "mppi": "MPPI",
    "mppi-baseline": "MPPI around the law",
    "residual-ppo": "shipped residual agent",
}


def generated_pages(root: str | Path) -> dict[Path, str]:
    """The leaderboard page (``docs/leaderboard.md``) and the README of the repository ``root`` with their
    generated blocks made again from the reports in ``root / REPORTS``, and docs/benchmark.md's table of the
    package's reference file: {path: new text}."""
    root = Path(root)
    entries = load_entries(root / REPORTS)
    from edt_lab.suite import load_suite
    from edt_lab.suite.cli import default_references
    from edt_lab.suite.reference import load_references

    page, readme, bench = root / "docs" / "leaderboard.md", root / "README.md", root / "docs" / "benchmark.md"
    suite = load_suite()
    path = default_references(suite.version)
    refs = load_references(path, suite.version) if path is not None else {}
    return {
        bench: replace_block(bench.read_text(encoding="utf-8"), "suite-references", references_table(suite, refs)),
        page: replace_block(page.read_text(encoding="utf-8"), "leaderboard", leaderboard_page(entries)),
        readme: replace_block(
            readme.read_text(encoding="utf-8"), "leaderboard-headline", headline_table(entries, README_COLUMNS)
        ),
    }
