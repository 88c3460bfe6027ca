"""Where a chain plant's vector-environment step goes: the whole step and its pieces, per row, in one process.

For the 4 x 4 chain (``--3d``: the 3-D chain) at N = ``--envs`` environments on one thread, the median over
``--rounds`` of: the whole ``step`` (random actions), the plant's integration block alone (8 rows per block,
the step's currents held), ``info`` alone (the smallest tension, the sags, the chords' rigid state) and, through
the one-row functions of :mod:`edt_gym.physics.chain`, the chords and the tensions.  Prints microseconds per
row; ``--out`` writes them as JSON (command, machine, date).

    python benchmarks/bench_chain_pieces.py [--3d] [--envs 1024] [--rounds 5] [--seconds 1.0] [--out FILE.json]
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numba as nb
import numpy as np

try:  # python -m benchmarks.bench_chain_pieces
    from benchmarks import _cli
except ImportError:  # python benchmarks/bench_chain_pieces.py
    import _cli

from edt_gym import scenarios
from edt_gym.physics import chain, kernel, layout
from edt_gym.plants.chain import chain_plant
from edt_gym.vector_env import EDTDoublePendulumVectorEnv


@nb.njit(cache=False)
def _integrate_blocks(w, xs, prms, us, h, nsub, load, integrate, lanes):
    for b in range(xs.shape[0] // lanes):
        for i in range(lanes):
            j = b * lanes + i
            load(w, lanes, i, xs, j, prms, us[j, 0], us[j, 1], 0.0)
        integrate(w, lanes, h, nsub)


def _per_row(fn, rows: int, seconds: float) -> float:
    """Microseconds per row of ``fn()`` (which handles ``rows`` rows), over about ``seconds``."""
    fn()
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return elapsed / n / rows * 1e6


def measure(three_d: bool, envs: int, rounds: int, seconds: float) -> dict[str, list[float]]:
    lam = scenarios.CONDUCTOR_DENSITY
    env = EDTDoublePendulumVectorEnv(
        num_envs=envs, num_threads=1, tether_links=(4, 4), tether_density=(lam, lam), out_of_plane=three_d
    )
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (envs, 2)).astype(np.float32)
    for _ in range(3):
        env.step(actions)
    plant = chain_plant((4, 4), three_d)
    xs, prms = np.ascontiguousarray(env._x), np.ascontiguousarray(env._prm)
    us = np.ascontiguousarray(env._currents, dtype=np.float64)
    ts = np.ascontiguousarray(env._t, dtype=np.float64)
    lanes = kernel.LANES
    w = np.zeros(plant.block_rows * lanes)
    h, nsub = env.config.dt / env.config.nsub, env.config.nsub
    prm, cp = prms[0, : layout.N_PACKED].copy(), prms[0, layout.N_PACKED :].copy()
    nl = 8
    chords, tensions = np.empty((envs, 8)), np.empty((envs, 2 * nl))
    pieces = {
        "step": lambda: env.step(actions),
        "integrate": lambda: _integrate_blocks(w, xs, prms, us, h, nsub, plant.load, plant.integrate, lanes),
        "info": lambda: plant.info(xs, us, ts, prms),
        "chain_chords": lambda: chain._batch_views(xs, us, ts, prm, cp, three_d, 0, chords),
        "chain_tensions": lambda: chain._batch_views(xs, us, ts, prm, cp, three_d, 3, tensions),
    }
    out: dict[str, list[float]] = {k: [] for k in pieces}
    for r in range(rounds):
        for name, fn in pieces.items():
            out[name].append(_per_row(fn, envs, seconds))
        print(f"round {r + 1}/{rounds} done", flush=True)
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="bench_chain_pieces.py", description=__doc__.splitlines()[0])
    parser.add_argument("--3d", dest="three_d", action="store_true", help="the 3-D chain (E4 + E5)")
    parser.add_argument("--envs", type=_cli.positive_int, default=1024, help="environments (a multiple of 8)")
    parser.add_argument("--rounds", type=_cli.positive_int, default=5, help="timed rounds")
    parser.add_argument("--seconds", type=_cli.positive_float, default=1.0, help="timing per piece [s]")
    parser.add_argument("--out", type=Path, help="write the figures as JSON")
    args = parser.parse_args(argv)
    if args.envs % kernel.LANES:
        parser.error(f"--envs must be a multiple of {kernel.LANES}, got {args.envs}")
    out = _cli.check_output(parser, args.out, overwrite=True, suffix=".json") if args.out else None
    start = time.perf_counter()
    rates = measure(args.three_d, args.envs, args.rounds, args.seconds)
    medians = {k: statistics.median(v) for k, v in rates.items()}
    print(f"{'3-D chain' if args.three_d else 'chain'} 4 x 4, N = {args.envs}, one thread: us per row (medians)")
    for k, v in medians.items():
        print(f"  {k:<15}{v:8.3f}")
    if out is not None:
        _cli.write_timed_json(out, "benchmarks/bench_chain_pieces.py", argv, start,
                              {"us_per_row": rates, "medians": medians}, three_d=args.three_d, envs=args.envs,
                              rounds=args.rounds, seconds=args.seconds)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
