"""Per scenario, every method beside the MPPI planner and the trajectory-optimisation reference, on the same episodes.

    python benchmarks/planner_gap.py [--scenario saturated track-saturated] --sweep SUMMARY ... \\
        [--runs LABEL=GLOB ...] [--trajopt docs/results/trajopt-reference.json] \\
        [--decision-cost docs/results/decision-cost.json] [--work runs/planner-gap] \\
        [--out docs/results/planner-gap.json [--overwrite]]

Rows, per scenario:

- every policy of each ``--sweep`` summary (``summary.json`` of ``sweep.py``, or its folder): the paper's laws,
  MPPI and the trained policies (over the sweep's training seeds).  A label found in several summaries (the laws,
  MPPI) is taken from the first one that has it.
- each ``--runs LABEL=GLOB``: the ``train.py`` run folders (or shipped bundles, ``models/NAME.zip``) matching GLOB
  (``{scenario}`` is replaced by the scenario's name), one training seed each, e.g. the distilled policies of
  ``distill.py`` and their fine-tuned continuations. Each run's final ``model.zip`` (loaded as data) flies the
  sweeps' held-out episodes; the per-episode values are cached in ``--work`` (keyed by the digests of the model,
  config and statistics files). With ``--select-checkpoint`` each run flies instead the one of its saved models
  (final, EvalCallback's best, ``checkpoints/``) with the best mean return on the validation episodes (seeds
  50000-50049), as the shipped agents are chosen (``edt_lab.sweep.evaluate.select_checkpoint``).
- the trajectory-optimisation reference (``benchmarks/trajopt_reference.py``'s JSON): return only, on its
  episodes, which must be MPPI's.

Columns: on MPPI's episodes (the first n of the held-out ones, like for like for every row) IQM [95 % CI] of the
return and final error, success rate, and the share of the way from the paper law to the reference
((R - R_law) / (R_ref - R_law) of the means); on all held-out episodes the same three; then the training cost
(wall time and env-steps per run, planner labels for distilled policies; their env-steps count the planner's
rollouts, their wall time is not recorded in the run and shows as "—") and the cost of one decision (µs, and
as a fraction of MPPI's, from ``benchmarks/decision_cost.py``'s JSON of one run, matched by algorithm, residual
base and network).  IQM: the 25 % trimmed mean over episodes x seeds; CIs: percentile bootstrap stratified by
training seed (``edt_lab.sweep.stats``).  The paper law's returns on the reference's episodes must equal the
sweep's (both are deterministic): a mismatch means the files are of different episodes, and stops the script.
Writes ``--out`` (JSON) and the tables beside it (``.md``).
"""

from __future__ import annotations

import glob
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines.registry import paper_law_name
from edt_gym import scenarios
from edt_lab.sweep.evaluate import METRICS, eval_key, evaluate_cached, model_inputs, select_checkpoint
from edt_lab.sweep.stats import aggregate
from edt_lab.training.recipe import merge_recipe, parse_overrides

try:  # python -m benchmarks.planner_gap
    from benchmarks import _cli
except ImportError:  # python benchmarks/planner_gap.py
    import _cli

SAME = ("return", "final_error", "success")
BOOT = {"confidence": 0.95, "n_resamples": 2000, "seed": 0}


class GapError(ValueError):
    """Inputs that do not fit together (other episodes, a missing scenario, an unreadable file)."""


def read_summary(path: Path) -> dict[str, Any]:
    """A sweep's ``summary.json`` (``path`` or ``path/summary.json``)."""
    file = path / "summary.json" if path.is_dir() else path
    try:
        data = json.loads(file.read_text())
        _ = (data["config"]["test_seeds"], data["scenarios"])  # the keys this script reads
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise GapError(f"--sweep {str(path)!r} is not a readable sweep summary ({e})") from None
    data["_path"] = str(file)
    return data


def _row_from_sweep(label: str, p: dict[str, Any], summary: dict[str, Any], scenario: str) -> dict[str, Any]:
    cfg = summary["config"]
    row: dict[str, Any] = {
        "label": label,
        "kind": p["kind"],
        "source": summary["_path"],
        "seeds": p["seeds"] if p["runs"] else None,
        "episodes": p["episodes"],
        "all": {m: p["metrics"][m] for m in SAME},
        "same": p.get("on_mppi_episodes", {}).get("metrics"),
        "train_wall_time_s": p["train_wall_time_s"],
    }
    if p["kind"] in ("rl", "residual"):
        algo, _, base = label.partition("+")
        hp = merge_recipe(algo, scenario, parse_overrides(cfg.get("hyperparams") or []))
        row["algo"], row["residual"] = algo, base or "none"
        row["net_arch"] = (hp.get("policy_kwargs") or {}).get("net_arch")
        row["env_steps"] = cfg["timesteps"] if cfg["timesteps"] is not None else hp.get("n_timesteps")
    return row


def _model_config(model: Path) -> dict[str, Any]:
    """The config beside ``model`` (``NAME.zip`` -> ``NAME.json``): a run's final model, a checkpoint, a bundle."""
    from edt_lab.agents.bundle import config_path

    try:
        return json.loads(config_path(model).read_text())
    except (OSError, ValueError) as e:
        raise GapError(f"model {str(model)!r} has no readable config ({e})") from None


def _distilled(config: dict[str, Any]) -> dict[str, Any] | None:
    """The ``distilled`` entry of a run, or of the model it was resumed from (a fine-tuned distilled policy)."""
    from edt_lab.agents.bundle import config_path

    for _ in range(8):  # a chain of resumed runs, bounded
        if config.get("distilled"):
            return config["distilled"]
        origin = config.get("resumed_from")
        if not origin or not config_path(Path(origin)).is_file():
            return None
        config = _model_config(Path(origin))
    return None


def _row_from_runs(
    label: str,
    pattern: str,
    scenario: str,
    episodes: int,
    seed: int,
    n_same: int | None,
    work: Path,
    select: bool = False,
) -> dict[str, Any] | None:
    """The row of the runs or bundles of ``scenario`` that ``pattern`` matches (None if it matches none)."""
    from edt_lab.agents.bundle import config_path, load_agent

    matches = sorted(Path(f) for f in glob.glob(pattern.replace("{scenario}", scenario)))
    # a run folder (its final model.zip, or with select its best saved model) or a bundle file (models/NAME.zip),
    # of this scenario (a pattern may match other scenarios' runs too: they are not this row's)
    found: list[tuple[Path, Path, dict[str, Any]]] = []
    for f in matches:
        if (f / "model.zip").is_file():  # a run folder: its config must be there
            found.append((f, f / "model.zip", _model_config(f / "model.zip")))
        elif f.suffix == ".zip" and f.is_file() and config_path(f).is_file():
            found.append((f, f, _model_config(f)))
    found = [(f, m, c) for f, m, c in found if c.get("scenario") == scenario]
    if not found:
        return None
    env_kwargs = scenarios.get(scenario).env_kwargs()
    per_seed: dict[str, list[list[float]]] = {m: [] for m in METRICS}
    walls, steps, labels, configs, chosen = [], [], [], [], {}
    folders = [f for f, _, _ in found]
    where = work / scenario / label.replace("/", "_")
    for folder, model, config in found:
        bundle = folder.suffix == ".zip"
        configs.append(config)
        if select and not bundle:  # the saved model of the best validation return (seeds 50000-, not held out)
            model, means = select_checkpoint(
                folder, env_kwargs, where / f"{folder.parent.name}-{folder.name}-validation"
            )
            chosen[str(folder)] = {"model": str(model), "validation_mean_returns": means}
        key = {**eval_key(env_kwargs, episodes, test_seed=seed), **model_inputs(model)}
        cache = where / f"{folder.parent.name}-{folder.stem}-{model.stem}.json"
        values = evaluate_cached(cache, key, lambda m=model: load_agent(m), env_kwargs, episodes, seed)
        for m in METRICS:
            per_seed[m].append(values[m])
        distilled = _distilled(config)
        # a distilled run's model.json times its export (the critic warm-up) only, not the labelling rounds
        walls.append(None if distilled else float(config.get("wall_time_s") or 0.0))
        planner_steps = distilled["planner_env_steps"] if distilled else 0
        steps.append(int(config.get("timesteps_done") or config.get("timesteps") or 0) + planner_steps)
        labels.append(distilled["labels"] if distilled else 0)
    return {
        "label": label,
        "kind": "runs",
        "source": [str(f) for f in folders],
        "chosen_on_validation": chosen or None,
        "seeds": len(folders),
        "episodes": episodes,
        "all": {m: aggregate(per_seed[m], **BOOT) for m in SAME},
        "same": {m: aggregate([v[:n_same] for v in per_seed[m]], **BOOT) for m in SAME} if n_same else None,
        "train_wall_time_s": None if None in walls else statistics.fmean(walls),
        "env_steps": statistics.fmean(steps),
        "planner_labels": statistics.fmean(labels) if any(labels) else None,
        "algo": configs[0]["algo"],
        "residual": configs[0]["residual"],
        "net_arch": configs[0]["policy"]["policy_kwargs"].get("net_arch"),
    }


def _cost(row: dict[str, Any], costs: dict[str, Any] | None) -> dict[str, Any] | None:
    """The decision cost of the row's policy: by name for the laws and MPPI, by algorithm/base/network for agents."""
    if costs is None:
        return None
    if row["kind"] in ("base", "mppi"):
        return costs.get(row["label"])
    if row["kind"] not in ("rl", "residual", "runs"):
        return None
    for c in costs.values():
        if c.get("algo") is not None and (c["algo"], c["residual"]) == (row["algo"], row["residual"]):
            if json.dumps(c.get("net_arch")) == json.dumps(row["net_arch"]):
                return c
    return None


def build(args) -> dict[str, Any]:
    summaries = [read_summary(p) for p in args.sweep]
    first, last = summaries[0]["config"]["test_seeds"]
    for s in summaries[1:]:
        if s["config"]["test_seeds"] != [first, last]:
            raise GapError(f"{s['_path']} is of held-out seeds {s['config']['test_seeds']}, not {[first, last]}")
    trajopt = json.loads(args.trajopt.read_text()) if args.trajopt else None
    cost_data = json.loads(args.decision_cost.read_text()) if args.decision_cost else None
    out: dict[str, Any] = {}
    matched: set[str] = set()
    for scenario in args.scenario:
        task = scenarios.get(scenario).task
        law = paper_law_name(task)
        rows: dict[str, dict[str, Any]] = {}
        for s in summaries:
            for label, p in (s["scenarios"].get(scenario) or {}).get("policies", {}).items():
                if label not in rows or (rows[label]["same"] is None and "on_mppi_episodes" in p):
                    rows[label] = _row_from_sweep(label, p, s, scenario)
        if law not in rows or "mppi" not in rows:
            raise GapError(f"no --sweep summary has both the {law} law and MPPI on {scenario!r}")
        n_same = rows["mppi"]["episodes"]
        for spec in args.runs:
            label, pattern = spec
            row = _row_from_runs(
                label, pattern, scenario, last - first + 1, first, n_same, args.work, args.select_checkpoint
            )
            if row is not None:
                rows[label] = row
                matched.add(label)
        share_ref = None
        if trajopt is not None:
            ref = trajopt["results"].get(scenario)
            if ref is None:
                raise GapError(f"--trajopt {str(args.trajopt)!r} has no {scenario!r}")
            lo, hi = trajopt["meta"]["seeds"]
            if [lo, hi] != [first, first + n_same - 1]:
                raise GapError(f"--trajopt episodes {lo}..{hi} are not MPPI's {first}..{first + n_same - 1}")
            ref_law = statistics.fmean(ref["policies"][law]["returns"])
            sweep_law = rows[law]["same"]["return"]["mean"] if rows[law]["same"] else None
            if sweep_law is None or not np.isclose(ref_law, sweep_law, rtol=1e-9, atol=1e-6):
                raise GapError(f"the {law} law's mean return on the reference's episodes is {ref_law:.6g} there "
                               f"but {sweep_law} in the sweep: other episodes or another environment")  # fmt: skip
            returns = ref["policies"]["reference"]["returns"]
            rows["reference"] = {
                "label": "reference",
                "kind": "reference",
                "source": str(args.trajopt),
                "seeds": None,
                "episodes": len(returns),
                "same": {"return": aggregate([returns], **BOOT)},
                "all": None,
                "train_wall_time_s": None,
                "optimiser_wall_time_s_per_episode": ref["reference_wall_time_s"],
                "optimiser_env_steps_per_episode": ref["reference_env_steps"],
            }
            share_ref = (ref_law, statistics.fmean(returns))
        costs = (cost_data or {}).get("results", {}).get(scenario, {}).get("policies") if cost_data else None
        for row in rows.values():
            same = row.get("same")
            row["share_of_way"] = (
                (same["return"]["mean"] - share_ref[0]) / (share_ref[1] - share_ref[0])
                if share_ref is not None and same is not None and share_ref[1] > share_ref[0]
                else None
            )
            row["decision"] = _cost(row, costs)
        out[scenario] = {"task": task, "mppi_episodes": n_same, "held_out": [first, last], "rows": rows}
    for label, pattern in args.runs:
        if label not in matched:
            raise GapError(f"--runs {label}={pattern}: no run folder or bundle of any --scenario matches")
    return out


def _ci(stats: dict[str, Any] | None, which: str = "iqm", digits: int = 4, percent: bool = False) -> str:
    if stats is None:
        return "—"
    f = 100.0 if percent else 1.0
    v, (lo, hi) = stats[which] * f, stats[f"{which}_ci"]
    return f"{v:.{digits}g} [{lo * f:.{digits}g}, {hi * f:.{digits}g}]" + (" %" if percent else "")


def _num(v: Any, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def markdown(results: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [f"# Learned policies against the planner ({meta['date']})", "", f"Command: `{meta['command']}`", ""]
    for scenario, sc in results.items():
        n, (first, last) = sc["mppi_episodes"], sc["held_out"]
        lines += [
            f"## {scenario}",
            "",
            f"On MPPI's episodes (seeds {first}–{first + n - 1}; every row on the same ones; "
            "trained policies: all their training seeds):",
            "",
            "| policy | seeds | return IQM [95 % CI] | final error IQM [rad] | success | share of the way to the "
            "reference | decision [µs] (of MPPI's) |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for row in sc["rows"].values():
            same, d = row["same"], row["decision"]
            cost = "—" if d is None else f"{d['median_us']:.3g} ({d['fraction_of_mppi']:.2g})"
            lines.append(
                f"| {row['label']} | {row['seeds'] or '—'} | {_ci(same and same.get('return'))} "
                f"| {_ci(same and same.get('final_error'), digits=3)} "
                f"| {_ci(same and same.get('success'), 'mean', 3, True)} | {_num(row['share_of_way'], '.2f')} "
                f"| {cost} |"
            )
        lines += [
            "",
            f"On all held-out episodes (seeds {first}–{last}) and what training cost (per run):",
            "",
            "| policy | seeds × episodes | return IQM [95 % CI] | final error IQM [rad] | success | train time "
            "| env-steps | planner labels |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for row in sc["rows"].values():
            if row["all"] is None:
                continue
            a = row["all"]
            lines.append(
                f"| {row['label']} | {row['seeds'] or '–'} × {row['episodes']} | {_ci(a['return'])} "
                f"| {_ci(a['final_error'], digits=3)} | {_ci(a['success'], 'mean', 3, True)} "
                f"| {_num(row['train_wall_time_s'], '.0f')} s | {_num(row.get('env_steps'), '.3g')} "
                f"| {_num(row.get('planner_labels'), '.0f')} |"
            )
        lines.append("")
    return "\n".join(lines)


def _runs_spec(text: str) -> tuple[str, str]:
    import argparse

    label, sep, pattern = text.partition("=")
    if not sep or not label or not pattern:
        raise argparse.ArgumentTypeError(f"must be LABEL=GLOB, got {text!r}")
    return label, pattern


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", nargs="+", default=["saturated", "track-saturated"], choices=list(scenarios.SCENARIOS)
    )
    parser.add_argument("--sweep", nargs="+", type=Path, required=True, help="sweep summaries (or their folders)")
    parser.add_argument("--runs", nargs="*", type=_runs_spec, default=[], help="LABEL=GLOB of train.py run folders")
    parser.add_argument(
        "--select-checkpoint",
        action="store_true",
        help="--runs: each run's saved model (final, best, checkpoints) of the best validation return",
    )
    parser.add_argument("--trajopt", type=Path, default=None, help="benchmarks/trajopt_reference.py's JSON")
    parser.add_argument("--decision-cost", type=Path, default=None, help="benchmarks/decision_cost.py's JSON")
    parser.add_argument("--work", type=Path, default=Path("runs/planner-gap"), help="evaluation cache of --runs")
    parser.add_argument("--out", type=Path, default=Path("docs/results/planner-gap.json"))
    parser.add_argument("--overwrite", action="store_true", help="replace existing --out files")
    args = parser.parse_args(argv)
    _cli.check_output(parser, args.out, args.overwrite, suffix=".json")
    _cli.check_output(parser, args.out.with_suffix(".md"), args.overwrite, flag="--out (.md)")
    for flag, path in (("--trajopt", args.trajopt), ("--decision-cost", args.decision_cost)):
        if path is not None and not path.is_file():
            parser.error(f"{flag} {str(path)!r} is not a file")
    start = time.perf_counter()
    try:
        results = build(args)
    except (GapError, ValueError) as e:  # incl. a JSON file that does not parse
        _cli.fail(parser.prog, str(e))
    _cli.write_timed_json(args.out, "benchmarks/planner_gap.py", argv, start, {"results": results})
    meta = json.loads(args.out.read_text())["meta"]
    md = markdown(results, meta)
    args.out.with_suffix(".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
