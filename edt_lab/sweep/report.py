"""The sweep's summary: per scenario and policy the aggregates of every metric, as JSON, Markdown and a figure.

``OUT/summary.json`` records the settings its numbers depend on (:data:`SUMMARY_SETTINGS`); a summary of a
sweep with other settings is not replaced without ``--overwrite`` (:func:`check_summary`).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

from edt_lab.seeds import VALIDATION_EPISODES, VALIDATION_SEED
from edt_lab.sweep.evaluate import METRICS, json_default
from edt_lab.sweep.runs import SweepError, SweepSettings
from edt_lab.sweep.stats import aggregate

__all__ = [
    "METRIC_TITLES",
    "SUMMARY_SETTINGS",
    "check_summary",
    "summarise",
    "summary_figure",
    "summary_markdown",
    "summary_settings",
]

METRIC_TITLES = {
    "return": "return",
    "final_error": "final error [rad]",
    "success": "success rate",
    "current_sq_integral": "∫(I1² + I2²) dt [A² s]",
}
#: The summary's settings that must agree with an existing OUT/summary.json (else --overwrite).
SUMMARY_SETTINGS = ("algo", "scenarios", "residuals", "seeds", "timesteps", "hyperparams", "episodes", "test_seeds")
SUMMARY_SETTINGS += ("bootstrap", "mppi")
#: The metrics also aggregated on MPPI's episodes (``on_mppi_episodes``) when the planner ran on fewer.
SAME_EPISODE_METRICS = ("return", "final_error", "success")


def summary_settings(settings: SweepSettings) -> dict[str, Any]:
    """The settings a summary's numbers depend on (``config`` keys :data:`SUMMARY_SETTINGS` of summary.json)."""
    return {
        "algo": settings.algo,
        "scenarios": [s.name for s in settings.scenarios],
        "residuals": list(settings.residuals),
        "seeds": settings.seeds,
        "timesteps": settings.timesteps,
        "hyperparams": list(settings.hyperparams),
        "episodes": settings.episodes,
        "test_seeds": [settings.test_seed, settings.test_seed + settings.episodes - 1],
        "bootstrap": {
            "confidence": 0.95,
            "n_resamples": settings.bootstrap,
            "seed": 0,
            "method": "percentile, stratified by training seed (episodes resampled within each seed)",
        },
        "mppi": None if settings.no_mppi else {"episodes": settings.mppi_episodes, "options": settings.mppi_options},
    }


def check_summary(out: Path, settings: SweepSettings) -> None:
    """SweepError unless ``out`` has no summary, or one of a sweep with the same settings, or ``--overwrite``.

    A rerun of the same command refreshes its summary; another sweep's summary is not replaced silently.
    """
    path = out / "summary.json"
    if settings.overwrite or not (path.exists() or path.is_symlink()):
        return
    try:
        old = json.loads(path.read_text())["config"]
        old = {k: old[k] for k in SUMMARY_SETTINGS if k in old}
    except (OSError, ValueError, KeyError, TypeError):
        raise SweepError(f"{path} is not a readable sweep summary; use another --out or --overwrite") from None
    new = json.loads(json.dumps(summary_settings(settings), default=json_default))
    changed = [k for k in SUMMARY_SETTINGS if k in old and old[k] != new[k]]
    if changed:
        k = changed[0]
        raise SweepError(
            f"{path} is the summary of a sweep with other settings ({', '.join(changed)}: {k} was {old[k]!r}, "
            f"now {new[k]!r}); use another --out or --overwrite to replace it"
        )


def summarise(table: dict[str, dict[str, Any]], settings: SweepSettings) -> dict[str, Any]:
    """The JSON summary: per scenario and policy, :func:`aggregate` of every metric."""
    recorded = summary_settings(settings)
    boot = {k: v for k, v in recorded["bootstrap"].items() if k != "method"}
    out: dict[str, Any] = {}
    for name, sc in table.items():
        policies = {}
        order = {"base": 0, "mppi": 1, "rl": 2, "residual": 3}
        for label, p in sorted(sc["policies"].items(), key=lambda item: order[item[1]["kind"]]):
            walls = [w for w in p["wall"] if w is not None]
            policies[label] = {
                "kind": p["kind"],
                "runs": p["runs"],
                "seeds": len(p["per_seed"]["return"]),
                "episodes": p.get("episodes", settings.episodes),
                "train_wall_time_s": float(np.mean(walls)) if walls else None,
                "metrics": {m: aggregate(p["per_seed"][m], **boot) for m in METRICS},
            }
        fewer = [p.get("episodes", settings.episodes) for p in sc["policies"].values() if p["kind"] == "mppi"]
        if fewer and fewer[0] < settings.episodes:  # the costly planner ran on the first n episodes only
            n = fewer[0]
            for label, p in sc["policies"].items():
                first = {m: [v[:n] for v in p["per_seed"][m]] for m in SAME_EPISODE_METRICS}
                policies[label]["on_mppi_episodes"] = {
                    "episodes": n,
                    **{m: float(np.mean(first[m])) for m in SAME_EPISODE_METRICS},  # means (the keys' old meaning)
                    "metrics": {m: aggregate(first[m], **boot) for m in SAME_EPISODE_METRICS},
                }
        out[name] = {"task": sc["task"], "policies": policies}
    return {
        "config": {
            **recorded,
            "iqm": "25 % trimmed mean over all episodes x seeds (rliable's aggregate_iqm)",
            "command": " ".join(sys.argv),
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        },
        "scenarios": out,
    }


def _ci_text(stats: dict[str, Any], which: str, digits: int = 4, percent: bool = False) -> str:
    f = 100.0 if percent else 1.0
    v, (lo, hi) = stats[which] * f, (stats[f"{which}_ci"][0] * f, stats[f"{which}_ci"][1] * f)
    unit = " %" if percent else ""
    return f"{v:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]{unit}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """The summary as Markdown: one table per scenario."""
    c = summary["config"]
    lines = [
        f"# Sweep summary ({c['algo']}, {c['date']})",
        "",
        f"Held-out episodes: seeds {c['test_seeds'][0]}..{c['test_seeds'][1]} ({c['episodes']} per policy and seed). "
        "Values: IQM (25 % trimmed mean over all episodes x training seeds) or mean, with 95 % percentile-bootstrap "
        "CIs stratified by training seed. Per-seed means show the spread between training seeds.",
        "",
        f"Command: `{c['command']}`",
    ]
    for name, sc in summary["scenarios"].items():
        lines += [
            "",
            f"## {name} ({sc['task']})",
            "",
            "| policy | seeds | return IQM [95 % CI] | return mean [95 % CI] | return per seed | final error IQM [rad] "
            "| success rate | ∫I² dt IQM [A² s] | train time / run |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for label, p in sc["policies"].items():
            m = p["metrics"]
            shown = label if p["episodes"] == c["episodes"] else f"{label} (first {p['episodes']} episodes)"
            wall = p["train_wall_time_s"]
            trained = p["kind"] in ("rl", "residual")
            per_seed = ", ".join(f"{v:.4g}" for v in m["return"]["per_seed_mean"]) if trained else "—"
            lines.append(
                f"| {shown} | {p['seeds'] if p['runs'] else '—'} | {_ci_text(m['return'], 'iqm')} "
                f"| {_ci_text(m['return'], 'mean')} | {per_seed} | {_ci_text(m['final_error'], 'iqm', 3)} "
                f"| {_ci_text(m['success'], 'mean', 3, percent=True)} | {_ci_text(m['current_sq_integral'], 'iqm', 3)} "
                f"| {f'{wall:.0f} s' if wall is not None else '—'} |"
            )
        same = {label: p["on_mppi_episodes"] for label, p in sc["policies"].items() if "on_mppi_episodes" in p}
        if same:
            n = next(iter(same.values()))["episodes"]
            lines += [
                "",
                f"On MPPI's episodes (the first {n} of each seed's), like for like:",
                "",
                "| policy | return IQM [95 % CI] | final error IQM [rad] | success rate |",
                "|---|---:|---:|---:|",
            ]
            for label, v in same.items():
                m = v["metrics"]
                lines.append(
                    f"| {label} | {_ci_text(m['return'], 'iqm')} | {_ci_text(m['final_error'], 'iqm', 3)} "
                    f"| {_ci_text(m['success'], 'mean', 3, percent=True)} |"
                )
        picks = summary.get("selection", {}).get(name, {})
        if picks:
            lines += [
                "",
                f"Selected on validation seeds {VALIDATION_SEED}..{VALIDATION_SEED + VALIDATION_EPISODES - 1}:",
            ]
            for label, pick in picks.items():
                v, b = pick["validation"][pick["chosen"]], pick["base_validation"]
                lines.append(
                    f"- {label}: `{pick['chosen']}`, wins {pick['wins'][pick['chosen']]}/3 against {pick['base']} "
                    f"(return {v['return']:.4g} vs {b['return']:.4g}, final error {v['final_error']:.3g} vs "
                    f"{b['final_error']:.3g} rad, success {100 * v['success']:.0f} vs {100 * b['success']:.0f} %)"
                )
    return "\n".join(lines) + "\n"


def summary_figure(summary: dict[str, Any], path: Path) -> None:
    """Per scenario (rows) and metric (columns): each policy's IQM (success: mean) with its 95 % CI as error bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"base": "0.55", "mppi": "C4", "rl": "C0", "residual": "C1"}
    scen = summary["scenarios"]
    c_episodes = summary["config"]["episodes"]
    most = max(len(sc["policies"]) for sc in scen.values())
    width = max(4.2, 0.5 * most)  # per panel: room for the tick labels of many policies
    fig, axes = plt.subplots(
        len(scen), len(METRICS), figsize=(width * len(METRICS), 3.3 * len(scen)), squeeze=False, constrained_layout=True
    )
    for row, (name, sc) in enumerate(scen.items()):
        labels = list(sc["policies"])
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            which = "mean" if metric == "success" else "iqm"
            vals = np.array([sc["policies"][lb]["metrics"][metric][which] for lb in labels])
            cis = np.array([sc["policies"][lb]["metrics"][metric][f"{which}_ci"] for lb in labels]).reshape(-1, 2)
            yerr = np.stack([vals - cis[:, 0], cis[:, 1] - vals]).clip(min=0.0)
            kinds = [sc["policies"][lb]["kind"] for lb in labels]
            ax.bar(range(len(labels)), vals, yerr=yerr, capsize=4, color=[colours[k] for k in kinds])
            ticks = [
                lb if sc["policies"][lb]["episodes"] == c_episodes else f"{lb} (first {sc['policies'][lb]['episodes']})"
                for lb in labels
            ]
            ax.set_xticks(range(len(labels)), ticks, rotation=35, ha="right", rotation_mode="anchor", fontsize=8)
            ax.set_title(f"{name}: {METRIC_TITLES[metric]} ({'mean' if which == 'mean' else 'IQM'})", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
    fig.suptitle(
        "Held-out evaluation, 95 % bootstrap CIs (grey: paper-based laws, purple: MPPI, blue: RL, orange: residual)"
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)
