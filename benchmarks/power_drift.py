"""How far the supply power drifts within a step from the start-of-step value the environment charges and limits.

    python benchmarks/power_drift.py [--scenario realistic] [--policy decoupling] [--episodes 5] [--first-seed 90000]

The environment takes each step's feasible currents and supply power at the EMF of the step's start
(docs/model.md E2) and holds the current over the step.  This rolls out ``--policy`` on ``--episodes``
held-out episodes and, on every step where a supply was at its power limit (start-of-step power within
1 % of ``max_power``), evaluates the power of the same current at the step's end, with the EMF of the new
state and time.  Prints the median, 90th and 99th percentiles and the maximum of
(P_end - max_power) / max_power.
"""

from __future__ import annotations

import sys

import numpy as np

from baselines.registry import make_policy, policy_names
from edt_gym import EnvConfig, scenarios
from edt_lab.seeds import HELD_OUT_SEED

try:  # python -m benchmarks.power_drift
    from benchmarks import _cli
except ImportError:  # python benchmarks/power_drift.py
    import _cli


def drift(scenario: str, policy_name: str, episodes: int, first_seed: int) -> np.ndarray:
    """(P_end - max_power) / max_power of every supply at its limit at a step's start (1-D array)."""
    spec = scenarios.get(scenario)
    kwargs = spec.env_kwargs()
    max_power = kwargs["circuit"].max_power
    env = scenarios.make(scenario)
    base = env.unwrapped
    policy = make_policy(policy_name, EnvConfig(**kwargs))
    out = []
    for seed in range(first_seed, first_seed + episodes):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            at_limit = info["supply_power"] > 0.99 * max_power
            if at_limit.any():  # the same currents at the step's end: its state and time info["t"]
                end = base.model.supply_power(info["state"], info["t"], info["currents"])
                out.extend((end[at_limit] - max_power) / max_power)
            done = terminated or truncated
    env.close()
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", default="realistic", choices=sorted(scenarios.SCENARIOS), help="a scenario with a circuit"
    )
    parser.add_argument("--policy", default="decoupling", choices=policy_names(), help="a policy of the registry")
    parser.add_argument("--episodes", type=_cli.positive_int, default=5, help="held-out episodes")
    parser.add_argument(
        "--first-seed", type=_cli.nonnegative_int, default=HELD_OUT_SEED, help="seed of the first episode"
    )
    args = parser.parse_args(argv)
    kwargs = scenarios.get(args.scenario).env_kwargs()
    if kwargs.get("circuit") is None or not np.isfinite(kwargs["circuit"].max_power):
        parser.error(f"scenario {args.scenario!r} has no power-limited circuit")
    try:  # the policy as drift() builds it, before any episode
        make_policy(args.policy, EnvConfig(**kwargs))
    except (ValueError, TypeError) as e:
        parser.error(f"--policy {args.policy} on --scenario {args.scenario}: {e}")
    d = drift(args.scenario, args.policy, args.episodes, args.first_seed)
    if d.size == 0:
        print("no step had a supply at its power limit")
        return 0
    q50, q90, q99 = np.percentile(d, [50, 90, 99])
    print(
        f"{args.scenario} / {args.policy}, {args.episodes} episodes from seed {args.first_seed}: {d.size} supply-steps "
        f"at the power limit; (P_end - Pmax) / Pmax median {q50:+.4f}, 90 % {q90:+.4f}, 99 % {q99:+.4f}, "
        f"max {d.max():+.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
