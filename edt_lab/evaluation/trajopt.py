"""The trajectory-optimisation reference: the best open-loop current sequence found for one known episode.

A policy sees the state; this reference knows the whole episode in advance (its seed, hence its start, and
the deterministic plant of the scenario) and searches the open-loop sequence of normalised currents
a (T, 2) in [-1, 1] that maximises the episode's return.  The return is the environment's own: every
candidate is stepped through the native vector environment (:class:`edt_gym.vector_env.EDTDoublePendulumVectorEnv`,
autoreset disabled, every row reset with the episode's seed), so there is no second copy of the physics, the
reward or the termination.  The search is bounded L-BFGS-B (``scipy.optimize.minimize``) on -return with
gradients by forward finite differences (backward at the upper bound), the 2 T perturbed sequences stepped in
batches of rows, each from the step it changes on (:meth:`EpisodeReturns.perturbed`: the unchanged prefix is
restored from a snapshot, which halves the cost and changes no bit).  It starts from a given sequence (e.g.
MPPI's closed-loop actions on the same episode), and keeps the best sequence it has stepped, so its return is
never below the start's.

The result is the best *known* return of the episode, a lower bound of the optimum: the return landscape of a
chaotic libration with a termination is not convex, and L-BFGS finds a local optimum near its start.

Only deterministic scenarios make sense for a comparison with what a policy could know (no observation noise,
no per-episode parameter or field-phase draws: those are fixed by the seed too, but a policy could not know
them); :func:`check_deterministic` says which.  ``oracle=True`` lifts the check: the suite's references
(:mod:`edt_lab.suite.reference`) are an oracle that knows the episode's draws (the noise enters the
observations only, so an open-loop sequence's return does not depend on it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from gymnasium.vector import AutoresetMode
from scipy.optimize import minimize

from edt_gym.config import EnvConfig
from edt_gym.vector_env import EDTDoublePendulumVectorEnv

__all__ = ["EpisodeReturns", "TrajectoryResult", "check_deterministic", "optimise_episode"]


def check_deterministic(config: EnvConfig) -> None:
    """``ValueError`` if ``config``'s episodes hold randomness beyond the start (noise, spreads, phases)."""
    if config.observation_noise > 0.0:
        raise ValueError("the trajectory reference needs a noiseless environment (observation_noise > 0)")
    if config.param_spread:
        raise ValueError("the trajectory reference needs a fixed plant (param_spread is set)")


class EpisodeReturns:
    """Returns of open-loop action sequences on one episode (``config``, ``seed``), stepped in batches.

    ``rows``: the vector environment's width (sequences are stepped ``rows`` at a time).
    """

    def __init__(self, config: EnvConfig, seed: int, rows: int = 1024, *, oracle: bool = False) -> None:
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        if isinstance(rows, bool) or not isinstance(rows, int) or rows < 1:
            raise ValueError(f"rows must be a positive integer, got {rows!r}")
        if not oracle:
            check_deterministic(config)
        self.config = config
        self.seed = int(seed)
        self.steps = config.max_episode_steps
        self.rows = rows
        self._venvs: dict[int, EDTDoublePendulumVectorEnv] = {}
        self.env_steps = 0  # env-steps taken so far (rows x steps)

    def _venv(self, n: int) -> EDTDoublePendulumVectorEnv:
        if n not in self._venvs:
            self._venvs[n] = EDTDoublePendulumVectorEnv(
                n, config=self.config, autoreset_mode=AutoresetMode.DISABLED, num_threads="auto"
            )
        return self._venvs[n]

    def __call__(self, actions: np.ndarray) -> np.ndarray:
        """Returns (B,) of the sequences ``actions`` (B, T, 2) (or one (T, 2) -> shape (1,)).

        Rows that end early (termination) earn nothing after their last step, as in the environment.
        """
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim == 2:
            a = a[None]
        if a.ndim != 3 or a.shape[1:] != (self.steps, 2):
            raise ValueError(f"actions must have shape (B, {self.steps}, 2), got {a.shape}")
        out = np.empty(len(a))
        for lo in range(0, len(a), self.rows):
            chunk = a[lo : lo + self.rows]
            n = len(chunk)
            venv = self._venv(n)
            venv.reset(seed=[self.seed] * n)
            ret = np.zeros(n)
            for k in range(self.steps):
                _, r, _, _, _ = venv.step(chunk[:, k])
                ret += r
            self.env_steps += n * self.steps
            out[lo : lo + n] = ret
        return out

    def perturbed(self, actions: np.ndarray, h: np.ndarray, group: int = 256) -> np.ndarray:
        """Returns (1 + 2 T,) of ``actions`` (T, 2) and of each sequence with one entry j of its flat form moved by
        ``h[j]``: equal bit for bit to ``self`` of those 1 + 2 T sequences, at about half the cost.

        A sequence changed at step k follows the unchanged one up to k, so it is stepped from there: the
        unchanged episode is stepped once on one row, with a snapshot
        (:meth:`~edt_gym.vector_env.EDTDoublePendulumVectorEnv.snapshot`) and the return so far (summed in the
        same order) at the first step of every ``group`` of perturbed entries; each group is restored from its
        snapshot and stepped to the end.
        """
        x = np.asarray(actions, dtype=np.float64)
        if x.shape != (self.steps, 2):
            raise ValueError(f"actions must have shape ({self.steps}, 2), got {x.shape}")
        dim = x.size
        h = np.asarray(h, dtype=np.float64)
        if h.shape != (dim,):
            raise ValueError(f"h must have shape ({dim},), got {h.shape}")
        if isinstance(group, bool) or not isinstance(group, int) or group < 2 or group % 2:
            raise ValueError(f"group must be an even integer >= 2, got {group!r}")
        starts = list(range(0, dim, group))  # each group's first flat entry; its first step is lo // 2
        one = self._venv(1)
        one.reset(seed=[self.seed])
        snapshots, prefix = {}, {}
        ret = np.zeros(1)
        for k in range(self.steps):
            if 2 * k in starts:
                snapshots[k], prefix[k] = one.snapshot(0), ret.copy()
            _, r, _, _, _ = one.step(x[k][None])
            ret += r
        out = np.empty(dim + 1)
        out[0] = ret[0]
        self.env_steps += self.steps
        flat = x.ravel()
        for lo in starts:
            hi = min(lo + group, dim)
            n, k0 = hi - lo, lo // 2
            batch = np.repeat(flat[None], n, axis=0)
            batch[np.arange(n), np.arange(lo, hi)] += h[lo:hi]
            batch = batch.reshape(n, self.steps, 2)
            venv = self._venv(n)
            venv.restore(snapshots[k0])
            total = np.repeat(prefix[k0], n)
            for k in range(k0, self.steps):
                _, r, _, _, _ = venv.step(batch[:, k])
                total += r
            self.env_steps += n * (self.steps - k0)
            out[1 + lo : 1 + hi] = total
        return out

    def close(self) -> None:
        for venv in self._venvs.values():
            venv.close()
        self._venvs.clear()


@dataclass
class TrajectoryResult:
    """The reference of one episode: the best sequence found, its return, the start's return and the cost."""

    actions: np.ndarray  # (T, 2), normalised currents
    ret: float
    start_return: float
    iterations: int
    env_steps: int
    wall_time: float  # s
    history: list[float] = field(default_factory=list)  # best return after each evaluation of the gradient


def optimise_episode(
    config: EnvConfig,
    seed: int,
    start: np.ndarray,
    *,
    iterations: int = 30,
    step: float = 1e-4,
    rows: int = 1024,
    oracle: bool = False,
) -> TrajectoryResult:
    """Bounded L-BFGS-B from ``start`` (T, 2) on the episode ``seed`` of ``config``; see the module docstring.

    ``iterations``: L-BFGS-B iterations (each costs at least one gradient: 2 T + 1 rollouts of T steps);
    ``step``: the finite-difference step in normalised-current units; ``oracle``: see the module docstring.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
    if not (isinstance(step, (int, float)) and 0.0 < step < 0.5 and math.isfinite(step)):
        raise ValueError(f"step must be a float in (0, 0.5), got {step!r}")
    objective = EpisodeReturns(config, seed, rows, oracle=oracle)
    x0 = np.clip(np.asarray(start, dtype=np.float64), -1.0, 1.0)
    if x0.shape != (objective.steps, 2):
        raise ValueError(f"start must have shape ({objective.steps}, 2), got {np.shape(start)}")
    t0 = time.perf_counter()
    dim = x0.size
    best = {"ret": -math.inf, "x": x0.ravel().copy()}
    history: list[float] = []

    def fun_and_grad(flat: np.ndarray) -> tuple[float, np.ndarray]:
        flat = np.clip(flat, -1.0, 1.0)
        h = np.where(flat + step <= 1.0, step, -step)  # forward, or backward at the upper bound
        rets = objective.perturbed(flat.reshape(objective.steps, 2), h)
        k = int(np.argmax(rets))
        if rets[k] > best["ret"]:
            x = flat.copy()
            if k > 0:
                x[k - 1] += h[k - 1]
            best["ret"], best["x"] = float(rets[k]), x
        history.append(best["ret"])
        grad = (rets[1:] - rets[0]) / h
        return -float(rets[0]), -grad

    start_return = float(objective(x0)[0])
    if iterations > 0:
        minimize(
            fun_and_grad,
            x0.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=[(-1.0, 1.0)] * dim,
            options={"maxiter": iterations, "maxfun": 2 * iterations},
        )
    if start_return >= best["ret"]:
        best["ret"], best["x"] = start_return, x0.ravel().copy()
    result = TrajectoryResult(
        actions=best["x"].reshape(objective.steps, 2),
        ret=best["ret"],
        start_return=start_return,
        iterations=len(history),
        env_steps=objective.env_steps,
        wall_time=time.perf_counter() - t0,
        history=history,
    )
    objective.close()
    return result
