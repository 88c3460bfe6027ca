"""Env-steps per second of vector environments at N = 1, 64, 1024, and the kernel's cost per RK4 stage.

Compared in one process, interleaved round by round:

- the native ``EDTDoublePendulumVectorEnv`` (``gymnasium.make_vec(...,
  vectorization_mode="vector_entry_point")``: one kernel call per step,
  multi-threaded from 64 environments on);
- ``SyncVectorEnv`` of the single environment (``vectorization_mode="sync"``);
- Acrobot-v1's best vector option: it has no vector entry point, so
  ``SyncVectorEnv`` (``AsyncVectorEnv`` is also timed at N <= --async-max, where
  one process per environment is still sensible on this machine).

Then the kernel itself: the time of one RK4 stage (one evaluation of the
equations of motion plus the RK4 update) against a loop doing the same count of
bare floating-point operations (sin/cos, sqrt, division, multiply-add) with no
dependencies between them.

    python benchmarks/bench_vector.py [--rounds 5] [--seconds 1.0] [--async-max 8]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time

import gymnasium as gym
import numba as nb
import numpy as np

import edt_gym  # noqa: F401  (registers the environment)
from edt_gym import kernel
from edt_gym.dynamics import EDTModel
from edt_gym.task import paper_initial_state

SIZES = (1, 64, 1024)


def _rate(env, actions, seconds: float) -> float:
    """Env-steps per second of ``env`` stepping through ``actions`` (cycled) for about ``seconds``."""
    n = env.num_envs
    env.step(actions[0])
    steps, t0 = 0, time.perf_counter()
    while True:
        for a in actions:
            env.step(a)
        steps += len(actions)
        el = time.perf_counter() - t0
        if el > seconds:
            return steps * n / el


def _envs(n: int, async_max: int):
    out = {
        "native": gym.make_vec("EDTDoublePendulum-v0", num_envs=n, vectorization_mode="vector_entry_point"),
        "sync (ours)": gym.make_vec("EDTDoublePendulum-v0", num_envs=n, vectorization_mode="sync"),
        "Acrobot sync": gym.make_vec("Acrobot-v1", num_envs=n, vectorization_mode="sync"),
    }
    if n <= async_max:
        out["Acrobot async"] = gym.make_vec("Acrobot-v1", num_envs=n, vectorization_mode="async")
    return out


# ---------------------------------------------------------------- kernel profile
@nb.njit(cache=False)
def _stages(x, prm, h, nsub):
    kernel.rk4_plant(x, 1.0, -1.0, prm, h, nsub)


@nb.njit(cache=False)
def _bare(n):
    # per iteration: 4 sin/cos, 5 sqrt, 9 divisions, 200 multiply/add -- the operation count of one stage
    acc = np.zeros(8)
    for i in range(n):
        x = 1.0 + i * 1e-9
        acc[0] += math.sin(x) + math.cos(x) + math.sin(x + 0.5) + math.cos(x + 0.5)
        acc[1] += math.sqrt(x) + math.sqrt(x + 1.0) + math.sqrt(x + 2.0) + math.sqrt(x + 3.0) + math.sqrt(x + 4.0)
        acc[2] += 1.0 / x + 2.0 / (x + 1.0) + 3.0 / (x + 2.0) + 4.0 / (x + 3.0) + 5.0 / (x + 4.0)
        acc[3] += 6.0 / (x + 5.0) + 7.0 / (x + 6.0) + 8.0 / (x + 7.0) + 9.0 / (x + 8.0)
        y = x
        for _ in range(25):  # 4 independent chains, 2 flops each per round: 200 flops
            acc[4] = acc[4] * 0.999 + y
            acc[5] = acc[5] * 0.998 + y
            acc[6] = acc[6] * 0.997 + y
            acc[7] = acc[7] * 0.996 + y
    return acc.sum()


def kernel_profile(rounds: int) -> tuple[float, float]:
    prm = EDTModel().packed_params
    x0 = paper_initial_state(False)[0]
    nsub = 200_000
    _stages(x0.copy(), prm, 0.01, 10)  # compile
    _bare(10)
    stage, bare = [], []
    for _ in range(rounds):
        x = x0.copy()
        t0 = time.perf_counter()
        _stages(x, prm, 1e-3, nsub)  # tiny steps: the state stays put, the work is the same
        stage.append((time.perf_counter() - t0) / (4 * nsub) * 1e9)
        t0 = time.perf_counter()
        _bare(nsub)
        bare.append((time.perf_counter() - t0) / nsub * 1e9)
    return statistics.median(stage), statistics.median(bare)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0, help="timing per measurement")
    parser.add_argument("--async-max", type=int, default=8)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numba {nb.__version__} ({nb.config.NUMBA_NUM_THREADS} threads)")  # fmt: skip
    rng = np.random.default_rng(0)
    table = {}
    for n in SIZES:
        envs = _envs(n, args.async_max)
        acts = {
            name: [
                rng.integers(0, 3, n) if name.startswith("Acrobot") else rng.uniform(-1, 1, (n, 2)).astype(np.float32)
                for _ in range(max(4, 2000 // n))
            ]
            for name in envs
        }
        for env in envs.values():
            env.reset(seed=0)
        rates = {name: [] for name in envs}
        for _ in range(args.rounds):
            for name, env in envs.items():
                rates[name].append(_rate(env, acts[name], args.seconds))
        for env in envs.values():
            env.close()
        table[n] = {name: statistics.median(r) for name, r in rates.items()}
        row = "  ".join(f"{name} {v:>11,.0f}" for name, v in table[n].items())
        print(f"N = {n:5d}: {row}  (env-steps/s, median of {args.rounds})")
    for n in SIZES:
        t = table[n]
        acro = max(v for k, v in t.items() if k.startswith("Acrobot"))
        print(
            f"N = {n:5d}: native / sync(ours) = {t['native'] / t['sync (ours)']:6.1f}x   "
            f"native / best Acrobot = {t['native'] / acro:6.1f}x"
        )
    stage, bare = kernel_profile(args.rounds)
    nsub = gym.make("EDTDoublePendulum-v0").unwrapped._nsub  # RK4 steps per default control interval
    per_step = stage * 4 * nsub
    print(f"kernel: {stage:.1f} ns per RK4 stage (single thread); bare operation count {bare:.1f} ns "
          f"-> {stage / bare:.2f}x the bare arithmetic; {per_step / 1000:.2f} us of stages per env-step")  # fmt: skip
    print("target: native at N = 1024 >= 20x sync(ours), around 1e6 env-steps/s")


if __name__ == "__main__":
    main()
