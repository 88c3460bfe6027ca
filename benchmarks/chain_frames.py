"""A frame strip of the chain: the environment's own rendering of one held-out episode, policy by policy.

For each ``--policy`` (a law of the registry or a model ``.zip``) the scenario's episode of ``--seed`` is flown
and the environment's ``rgb_array`` frame is taken (its pitch view: the tethers through the chain's lumped masses,
each tether's bow to scale with its drawn length) at ``--frames`` evenly spaced times from the start
to the end of the episode; the frames are laid out one row per policy, one column per time.  Writes the PNG and,
beside it, a JSON of what was drawn (command, machine, date, per frame the time, the sags and the smallest
tension).

    python benchmarks/chain_frames.py --scenario flexible --seed 90000 --policy decoupling --policy chain-damping \
        --policy models/residual-chain-damping-flexible.zip --frames 5 --out docs/results/flexible-frames.png
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

try:  # python -m benchmarks.chain_frames
    from benchmarks import _cli
except ImportError:  # python benchmarks/chain_frames.py
    import _cli

from baselines.registry import POLICIES, make_policy
from edt_gym import scenarios
from edt_gym.rendering import view_rects
from edt_lab.agents.agent import load_agent
from edt_lab.seeds import HELD_OUT_SEED


def _policy(name: str, env):
    if name in POLICIES:
        return make_policy(name, env.unwrapped.config)
    if name.endswith(".zip") and Path(name).is_file():
        return load_agent(name)
    raise ValueError(f"--policy {name!r}: not a law ({', '.join(POLICIES)}) nor a model .zip file")


def frames(scenario: str, seed: int, policy_name: str, count: int) -> list[dict]:
    """``count`` frames (rgb arrays with their time, sags, smallest tension) of one episode of ``policy_name``."""
    env = scenarios.make(scenario, render_mode="rgb_array")
    if "sag" not in env.reset(seed=seed)[1]:
        raise ValueError(f"--scenario {scenario!r} is not a chain plant's (no sag to draw)")
    policy = _policy(policy_name, env)
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    steps = env.unwrapped.max_episode_steps
    wanted = {round(k * steps / (count - 1)) for k in range(count)}
    out, state, first, k, done = [], None, True, 0, False
    while True:
        if k in wanted or done:
            out.append({"t": float(info["t"]), "sag": [float(s) for s in info["sag"]],
                        "min_tension": float(info["min_tension"]), "frame": env.render()})  # fmt: skip
        if done or k >= steps:
            break
        action, state = policy.predict(obs, state=state, episode_start=np.array([first]), deterministic=True)
        first = False
        obs, _reward, terminated, truncated, info = env.step(action)
        done = bool(terminated or truncated)
        k += 1
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="chain_frames.py", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="flexible", choices=("massive", "flexible", "flexible-3d",
                                                                    "realistic-flexible-3d"))  # fmt: skip
    parser.add_argument("--seed", type=_cli.nonnegative_int, default=HELD_OUT_SEED, help="the episode's seed")
    parser.add_argument("--policy", action="append", required=True, help="a law's name or a model .zip (repeat)")
    parser.add_argument("--frames", type=_cli.positive_int, default=5, help="frames per policy (at least 2)")
    parser.add_argument("--out", type=Path, required=True, help="the PNG (a JSON of the frames beside it)")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier result")
    args = parser.parse_args(argv)
    if args.frames < 2:
        parser.error(f"--frames must be at least 2, got {args.frames}")
    out = _cli.check_output(parser, args.out, args.overwrite, suffix=".png")
    meta_out = _cli.check_output(parser, out.with_suffix(".json"), args.overwrite)
    for name in args.policy:
        if name not in POLICIES and not (name.endswith(".zip") and Path(name).is_file()):
            parser.error(f"--policy {name!r}: not a law nor a model .zip file")
    start = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = {name: frames(args.scenario, args.seed, name, args.frames) for name in args.policy}
    cols = max(len(v) for v in rows.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.9 * cols, 2.4 * len(rows)), squeeze=False)
    for r, (name, shots) in enumerate(rows.items()):
        for c in range(cols):
            ax = axes[r, c]
            ax.set_axis_off()
            if c >= len(shots):
                continue
            shot = shots[c]
            left, top, width, height = view_rects(args.scenario.endswith("3d"))["pitch"]
            ax.imshow(shot["frame"][top : top + height, left : left + width])  # the pitch view
            ax.set_title(f"t = {shot['t'] / 3600:.1f} h, sag {max(shot['sag']) / 1e3:.1f} km, "
                         f"T_min {shot['min_tension']:.2f} N", fontsize=7)  # fmt: skip
        axes[r, 0].text(-0.04, 0.5, Path(name).stem, transform=axes[r, 0].transAxes, rotation=90, ha="right",
                        va="center", fontsize=8)  # fmt: skip
    fig.suptitle(f"{args.scenario}, held-out seed {args.seed}: the chain as the environment renders it", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    drawn = {name: [{k: v for k, v in s.items() if k != "frame"} for s in shots] for name, shots in rows.items()}
    _cli.write_timed_json(meta_out, "benchmarks/chain_frames.py", argv, start, {"frames": drawn},
                          scenario=args.scenario, seed=args.seed)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
