"""The cost of one decision (one ``predict`` on one observation) of the paper law, MPPI and shipped agents, in one run.

    python benchmarks/decision_cost.py [--scenario saturated track-saturated] [--agent models/NAME.zip ...]
        [--rounds 15] [--seed 90000] [--torch-threads 1] [--out docs/results/decision-cost.json [--overwrite]]

Per scenario: the observations of one closed-loop episode of the task's paper law (held-out seed ``--seed``); every
policy decides on them in episode order (so MPPI's warm start is the one it has in an episode), one observation per
``predict`` call, as a deployed controller would. The policies take turns, round after round (``--rounds``), so a
change in the machine's load hits all of them alike; each round times a block of calls (MPPI: 5, the others: 200)
and gives one per-call time. Reported: the median over rounds (µs) and its ratio to MPPI's median of the same run;
MPPI is registry-default (256 samples x 30 steps, planned around the paper law; its rollouts use numba's threads,
all the machine's cores by default). The networks run on ``--torch-threads`` (default 1: for one observation more
threads only add synchronisation; at most the machine's CPUs). Agents are loaded as data, all before the first
measurement (:func:`edt_lab.agents.bundle.load_agent`; observation normalisation and, for a residual agent, its
base law are part of its decision). Each ``--agent``'s scenario must be one of ``--scenario``; ``--out`` must not
be one of their files. Machine-dependent: compare the ratios, not the microseconds, across machines.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.registry import make_policy, paper_law_name
from edt_gym import scenarios
from edt_lab.seeds import HELD_OUT_SEED, is_held_out

try:  # python -m benchmarks.decision_cost
    from benchmarks import _cli
except ImportError:  # python benchmarks/decision_cost.py
    import _cli

MPPI_BLOCK = 5  # decisions per timed block (MPPI: ~10 ms each)
FAST_BLOCK = 200  # decisions per timed block (laws and networks: ~10-100 µs each)


def episode_observations(config: Any, law: Any, seed: int) -> np.ndarray:
    """The observations (T, obs_dim) of one closed-loop episode of ``law`` on episode ``seed``."""
    env = gym.make("EDTDoublePendulum-v0", config=config)
    obs, _ = env.reset(seed=seed)
    if hasattr(law, "reset"):
        law.reset()
    seen, done = [obs], False
    while not done:
        action, _ = law.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        if not done:
            seen.append(obs)
    env.close()
    return np.array(seen)


class _Decider:
    """One policy deciding on the episode's observations in order, wrapping around at the end."""

    def __init__(self, policy: Any, observations: np.ndarray, block: int) -> None:
        self.policy, self.observations, self.block = policy, observations, block
        self.k, self.state = 0, None
        if hasattr(policy, "reset"):
            policy.reset()

    def timed_block(self) -> float:
        """Seconds per decision over one block of ``block`` decisions."""
        t0 = time.perf_counter()
        for _ in range(self.block):
            start = self.k % len(self.observations) == 0
            action, self.state = self.policy.predict(
                self.observations[self.k % len(self.observations)],
                state=self.state,
                episode_start=np.array([start]),
                deterministic=True,
            )
            self.k += 1
        seconds = (time.perf_counter() - t0) / self.block
        if not np.all(np.isfinite(action)):
            raise RuntimeError("a policy returned a non-finite action")
        return seconds


def measure(deciders: dict[str, _Decider], rounds: int) -> dict[str, list[float]]:
    """Per policy, ``rounds`` per-decision times (s), the policies taking turns each round (one warm-up first)."""
    times: dict[str, list[float]] = {name: [] for name in deciders}
    for r in range(rounds + 1):
        for name, d in deciders.items():
            t = d.timed_block()
            if r:  # round 0 warms up caches and compiled code
                times[name].append(t)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", nargs="+", default=["saturated", "track-saturated"], choices=list(scenarios.SCENARIOS)
    )
    parser.add_argument("--agent", nargs="*", type=Path, default=[], help="shipped bundles (.zip) to time")
    parser.add_argument("--rounds", type=_cli.positive_int, default=15)
    parser.add_argument("--seed", type=_cli.nonnegative_int, default=HELD_OUT_SEED, help="held-out episode seed")
    parser.add_argument(
        "--torch-threads", type=_cli.thread_count, default=1, help="torch intra-op threads (1..the machine's CPUs)"
    )
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON (.json)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    args = parser.parse_args(argv)
    if args.out is not None:
        _cli.check_output(parser, args.out, args.overwrite, suffix=".json")
    if not is_held_out(args.seed, 1):
        parser.error(f"--seed {args.seed} is not a held-out seed")
    agents = _cli.agent_bundles(parser, args.agent, args.scenario)
    if args.out is not None:
        inputs = [("--agent's file", f) for _, path in agents.values() for f in _cli.bundle_files(path)]
        _cli.check_not_inputs(parser, [("--out", args.out)], inputs)
    loaded = _cli.load_agents(parser, agents)  # before the first measurement: a bad bundle costs no run

    import torch

    torch.set_num_threads(args.torch_threads)
    start = time.perf_counter()
    results: dict[str, Any] = {}
    for name in args.scenario:
        config = scenarios.get(name).config
        law_name = paper_law_name(config.task)
        observations = episode_observations(config, make_policy(law_name, config), args.seed)
        kinds: dict[str, dict[str, Any]] = {law_name: {"algo": None}, "mppi": {"algo": None}}
        policies: dict[str, tuple[Any, int]] = {
            law_name: (make_policy(law_name, config), FAST_BLOCK),
            "mppi": (make_policy("mppi", config, seed=args.seed), MPPI_BLOCK),
        }
        for stem, (scenario, _) in agents.items():
            if scenario == name:
                agent = loaded[stem]
                policies[stem] = (agent, FAST_BLOCK)
                kinds[stem] = {k: agent.config[k] for k in ("algo", "residual")}
                kinds[stem]["net_arch"] = agent.config["policy"]["policy_kwargs"].get("net_arch")
        deciders = {p: _Decider(policy, observations, block) for p, (policy, block) in policies.items()}
        times = measure(deciders, args.rounds)
        mppi_median = statistics.median(times["mppi"])
        rows = {}
        for p, ts in times.items():
            med = statistics.median(ts)
            rows[p] = {
                "median_us": 1e6 * med,
                "min_us": 1e6 * min(ts),
                "max_us": 1e6 * max(ts),
                "fraction_of_mppi": med / mppi_median,
                "decisions": deciders[p].k,
                **kinds[p],  # what the time belongs to: algorithm, residual base, network (agents)
            }
        results[name] = {"policies": rows, "observations": len(observations)}
    print("| scenario | policy | decision median [µs] | range over rounds [µs] | fraction of MPPI's |")
    print("|---|---|---:|---:|---:|")
    for name, res in results.items():
        for p, row in res["policies"].items():
            print(
                f"| {name} | {p} | {row['median_us']:.4g} | {row['min_us']:.4g}–{row['max_us']:.4g} "
                f"| {row['fraction_of_mppi']:.2g} |"
            )
    if args.out is not None:
        _cli.write_timed_json(
            args.out,
            "benchmarks/decision_cost.py",
            argv,
            start,
            {"results": results},
            seed=args.seed,
            rounds=args.rounds,
            threads={
                "torch": torch.get_num_threads(),
                "numba": int(os.environ.get("NUMBA_NUM_THREADS", "0")) or os.cpu_count(),
            },
            load_average=list(os.getloadavg()),
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
