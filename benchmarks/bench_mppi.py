"""Return and cost of the MPPI planning reference per scenario, beside the paper's law on the same seeds.

For each scenario: E episodes (seeds ``--seed``, ``--seed`` + 1, ...) of :class:`baselines.mppi.MPPIPolicy`
in one batched rollout (``edt_lab.evaluation.evaluate_batched``), and of the scenario's paper law
(decoupling for "stabilize", model-following for "track") on the same seeds.  Printed per policy:
mean return, mean final angle error (rad), success rate, and for MPPI its cost: transition rows
stepped per decision and episode (K x H x iterations), wall time per decision and episode (ms; the
batch's decision time divided by E) and per episode (s; the run's time divided by E).

    python benchmarks/bench_mppi.py [--scenario nominal saturated ...] [--episodes 8] [--seed 90000]
        [--episode-orbits 2] [--samples 256] [--horizon 30] [--sigma 0.3] [--temperature 1]
        [--iterations 1] [--base {auto,none,decoupling,model-following}] [--json FILE [--overwrite]]

``--base auto`` (default) plans around the scenario's paper law.  Run it from the repository root
(``python -m benchmarks.bench_mppi ...`` imports the checkout's code).  Cost: at the defaults a
decision is K x H = 7680 transition rows per episode; on the shared 2-core machine of
2026-12-14 (load ~12) that took ~60 ms per episode-decision in a batch of 8, i.e. ~8 s per
episode of 0.5 orbit (125 decisions).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines.mppi import MPPIPolicy
from baselines.registry import make_policy, paper_law_name
from edt_gym import scenarios
from edt_gym.config import EnvConfig
from edt_lab.evaluation import evaluate_batched
from edt_lab.seeds import HELD_OUT_SEED

try:  # python -m benchmarks.bench_mppi
    from benchmarks import _cli
except ImportError:  # python benchmarks/bench_mppi.py
    import _cli

DEFAULT_SCENARIOS = ("nominal", "saturated", "mismatch", "noisy", "coarse", "track-saturated")


class _Timed:
    """Wraps a policy and accumulates the wall time (s) and number of its ``predict`` calls."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.seconds = 0.0
        self.calls = 0

    def reset(self) -> None:
        self.policy.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        t0 = time.perf_counter()
        out = self.policy.predict(observation, state, episode_start, deterministic)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


def _row(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: summary[k] for k in ("mean_return", "std_return", "mean_final_error", "success_rate")} | {
        "mean_current_sq_integral": summary["mean_current_sq_integral"]
    }


def policies(name: str, args: argparse.Namespace) -> tuple[dict[str, Any], str, Any, str | None, MPPIPolicy]:
    """``(env_kwargs, law name, law, MPPI's base, MPPI)`` of scenario ``name``; ``ValueError`` for arguments
    that do not fit it (e.g. ``--base model-following`` on a stabilising scenario).  Cheap: no episode runs."""
    spec = scenarios.get(name)
    env_kwargs = spec.env_kwargs()
    if args.episode_orbits is not None:
        env_kwargs["episode_orbits"] = args.episode_orbits
    law_name = paper_law_name(spec.task)
    law = make_policy(law_name, EnvConfig(**env_kwargs))  # reads a 3-D observation's pitch entries (observes_rolls)
    base = {"auto": law_name, "none": None}.get(args.base, args.base)
    mppi = MPPIPolicy(
        env_kwargs,
        samples=args.samples,
        horizon=args.horizon,
        sigma=args.sigma,
        temperature=args.temperature,
        iterations=args.iterations,
        base=base,
        seed=args.policy_seed,
    )
    return env_kwargs, law_name, law, base, mppi


def run_scenario(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Both policies on ``args.episodes`` episodes of scenario ``name``; their summaries and MPPI's cost."""
    env_kwargs, law_name, law, base, mppi = policies(name, args)
    out: dict[str, Any] = {"env_kwargs": {k: repr(v) for k, v in env_kwargs.items()}, "policies": {}}
    t0 = time.perf_counter()
    law_summary, _ = evaluate_batched(env_kwargs, law, args.episodes, args.seed)
    out["policies"][law_name] = _row(law_summary) | {"wall_s_per_episode": (time.perf_counter() - t0) / args.episodes}
    timed = _Timed(mppi)
    t0 = time.perf_counter()
    summary, _ = evaluate_batched(env_kwargs, timed, args.episodes, args.seed)
    wall = time.perf_counter() - t0
    out["policies"]["mppi"] = _row(summary) | {
        "base": base,
        "env_steps_per_decision": mppi.env_steps_per_decision,
        "ms_per_decision": 1e3 * timed.seconds / max(timed.calls, 1) / args.episodes,
        "ms_per_batched_decision": 1e3 * timed.seconds / max(timed.calls, 1),
        "decisions": timed.calls,
        "wall_s_per_episode": wall / args.episodes,
    }
    out["mppi"] = repr(mppi)
    return out


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    from rich.console import Console
    from rich.table import Table

    p = _cli.Parser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", nargs="+", default=list(DEFAULT_SCENARIOS), help="scenario names")
    p.add_argument("--episodes", type=_cli.positive_int, default=8)
    p.add_argument("--seed", type=_cli.nonnegative_int, default=HELD_OUT_SEED, help="seed of the first episode")
    p.add_argument(
        "--episode-orbits", type=_cli.positive_float, default=None, help="shorter episodes (default: the scenario's)"
    )
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--horizon", type=int, default=30)
    p.add_argument("--sigma", type=float, default=0.3)
    p.add_argument("--temperature", type=float, default=1.0)
    p.add_argument("--iterations", type=int, default=1)
    p.add_argument("--base", default="auto", choices=("auto", "none", "decoupling", "model-following"))
    p.add_argument("--policy-seed", type=_cli.nonnegative_int, default=0, help="MPPI's seed")
    p.add_argument("--json", help="write the results as JSON to this file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    args = p.parse_args(argv)
    if args.json:
        _cli.check_output(p, args.json, args.overwrite, flag="--json")
    try:  # every scenario's policies built as its run builds them, before any long run
        for name in args.scenario:
            policies(name, args)
    except (ValueError, TypeError) as e:
        p.error(f"--scenario {name}: {e}" if name in scenarios.SCENARIOS else str(e))

    console = Console(width=160)
    report: dict[str, Any] = {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        "episodes": args.episodes,
        "seed": args.seed,
        "scenarios": {},
    }
    table = Table(title=f"MPPI vs the paper's law: {args.episodes} episodes, seeds {args.seed}…")
    for col in ("scenario", "policy", "return (mean ± std)", "final error [rad]", "success", "∫I² dt [A²s]"):
        table.add_column(col)
    for col in ("env-steps / decision", "ms / decision", "s / episode"):
        table.add_column(col, justify="right")
    for name in args.scenario:
        with console.status(f"[bold]{name}…"):
            res = run_scenario(name, args)
        report["scenarios"][name] = res
        for pname, s in res["policies"].items():
            table.add_row(
                name,
                pname if pname != "mppi" else f"mppi (base {s['base']})",
                f"{s['mean_return']:.1f} ± {s['std_return']:.1f}",
                _fmt(s["mean_final_error"]),
                f"{100 * s['success_rate']:.0f} %",
                _fmt(s["mean_current_sq_integral"]),
                _fmt(s.get("env_steps_per_decision")),
                _fmt(s.get("ms_per_decision")),
                _fmt(s["wall_s_per_episode"]),
            )
        console.print(f"{name}: done", style="dim")
    console.print(table)
    console.print(f"{report['machine']}, {report['date']}; ms / decision = the batch's decision time / episodes")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, default=lambda o: np.asarray(o).tolist()))
        console.print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
