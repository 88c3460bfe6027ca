"""The suite's references: per scenario and held-out episode, the best known open-loop current sequence.

A reference knows its episode (the seed fixes the start and every per-episode draw of the plant) and the
deterministic plant, and searches the open-loop sequence of normalised currents that maximises the
environment's own return (:func:`edt_lab.evaluation.trajopt.optimise_episode`), warm-started from the better
of the scenario's baseline law and MPPI planned around the paper's law, and searched again from MPPI planned
around the baseline law where that planner beats the first search (``benchmarks/suite_references.py``).  It is
an oracle, a headroom bound no policy is
expected to reach; on the noisy scenarios the noise enters the observations only, so it does not change an
open-loop sequence's return.

A reference file is data (``numpy.load(..., allow_pickle=False)``, never code): for each scenario ``NAME``
of its ``scenarios`` array, ``NAME.seeds`` (E,) int64, ``NAME.actions`` (E, T, 2) float64 (the normalised
currents of each of the episode's T steps), ``NAME.returns`` (E,) the reference's returns and
``NAME.law_returns`` (E,) the baseline law's, ``NAME.mppi_returns`` (E,) MPPI's planned around the paper's law
and ``NAME.mppi_base_returns`` (E,) MPPI's planned around the baseline law (the same run where the baseline is
the paper's law; nan where MPPI was not run), all float64; ``suite`` the suite version.  :func:`load_references`
checks every array (names, shapes, dtypes, finite values, actions in [-1, 1], the reference above the law on
every episode, and at least both MPPI's) and :func:`replay_returns` steps the actions through the environment again.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edt_gym.config import EnvConfig

__all__ = ["ScenarioReference", "load_references", "policy_actions", "replay_returns", "save_references"]

#: The largest reference file read (bytes): a suite of 20 scenarios x 100 episodes x 1000 steps is ~32 MB.
MAX_REFERENCE_BYTES = 64 * 2**20
# per scenario, in ScenarioReference's order
_ARRAYS = ("seeds", "actions", "returns", "law_returns", "mppi_returns", "mppi_base_returns")


@dataclass(frozen=True)
class ScenarioReference:
    """The reference of one scenario: its episodes' seeds, actions (E, T, 2), returns, the law's and MPPI's."""

    name: str
    seeds: np.ndarray
    actions: np.ndarray
    returns: np.ndarray
    law_returns: np.ndarray
    mppi_returns: np.ndarray
    mppi_base_returns: np.ndarray

    def __post_init__(self) -> None:
        where = f"reference of {self.name!r}"
        e = len(self.seeds)
        if self.seeds.dtype != np.int64 or self.seeds.ndim != 1 or e == 0 or len(np.unique(self.seeds)) != e:
            raise ValueError(f"{where}: seeds must be distinct int64 episode seeds (E,)")
        if self.actions.dtype != np.float64 or self.actions.ndim != 3 or self.actions.shape[0] != e:
            raise ValueError(f"{where}: actions must be float64 of shape (E, T, 2), got {self.actions.shape}")
        if self.actions.shape[2] != 2 or not np.all(np.abs(self.actions) <= 1.0):
            raise ValueError(f"{where}: actions must be (E, T, 2) normalised currents in [-1, 1]")
        for key in ("returns", "law_returns"):
            a = getattr(self, key)
            if a.dtype != np.float64 or a.shape != (e,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{where}: {key} must be (E,) finite float64")
        for key in ("mppi_returns", "mppi_base_returns"):
            m = getattr(self, key)
            if m.dtype != np.float64 or m.shape != (e,) or np.any(np.isinf(m)):
                raise ValueError(f"{where}: {key} must be (E,) float64, finite or nan (not run)")
            if np.any(self.returns < np.where(np.isnan(m), -np.inf, m)):
                raise ValueError(f"{where}: the reference must be at least MPPI's return on every episode ({key})")
        if not np.all(self.returns > self.law_returns):
            k = int(np.argmin(self.returns - self.law_returns))
            raise ValueError(
                f"{where}: the reference must beat the baseline law on every episode; seed {self.seeds[k]}: "
                f"{self.returns[k]:.6g} <= {self.law_returns[k]:.6g}"
            )

    def check_law_returns(self, seeds: np.ndarray | range, law_returns: np.ndarray, baseline: str) -> np.ndarray:
        """The reference's returns on ``seeds``, after checking that its baseline returns there are ``law_returns``
        (a fresh run of the scenario's ``baseline`` law; ``ValueError`` for a stale file or another suite's)."""
        idx = self.index(seeds)
        if not np.allclose(self.law_returns[idx], law_returns, rtol=1e-9, atol=1e-9):
            raise ValueError(
                f"{self.name}: the reference file's baseline returns are not {baseline}'s on these episodes "
                "(a stale reference file, or another suite)"
            )
        return self.returns[idx]

    def index(self, seeds: np.ndarray | range) -> np.ndarray:
        """Positions of ``seeds`` in the reference (``ValueError`` naming a seed it does not have)."""
        where = {int(s): k for k, s in enumerate(self.seeds)}
        missing = [int(s) for s in seeds if int(s) not in where]
        if missing:
            raise ValueError(f"the reference of {self.name!r} has no episode of seed {missing[0]}")
        return np.array([where[int(s)] for s in seeds], dtype=np.int64)


def save_references(path: str | Path, suite_version: int, references: dict[str, ScenarioReference]) -> None:
    """Write ``references`` (validated on construction) to the ``.npz`` file ``path``."""
    arrays: dict[str, np.ndarray] = {
        "suite": np.array(suite_version, dtype=np.int64),
        "scenarios": np.array(sorted(references), dtype=np.str_),
    }
    for name, ref in references.items():
        for key in _ARRAYS:
            arrays[f"{name}.{key}"] = getattr(ref, key)
    np.savez_compressed(path, **arrays)


def load_references(path: str | Path, suite_version: int) -> dict[str, ScenarioReference]:
    """The references in ``path`` (made for suite ``suite_version``), every array checked (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no reference file {str(path)!r}")
    if path.stat().st_size > MAX_REFERENCE_BYTES:
        raise ValueError(f"{path.name}: larger than {MAX_REFERENCE_BYTES // 2**20} MiB, not a reference file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as e:
        raise ValueError(f"{path.name}: not a readable reference file ({type(e).__name__})") from None
    if "suite" not in arrays or "scenarios" not in arrays:
        raise ValueError(f"{path.name}: not a reference file (no 'suite' or 'scenarios' array)")
    if arrays["suite"].shape != () or int(arrays["suite"]) != suite_version:
        raise ValueError(f"{path.name}: made for suite v{arrays['suite']}, not v{suite_version}: versions never mix")
    names = [str(n) for n in arrays["scenarios"].ravel()]
    expected = {"suite", "scenarios"} | {f"{n}.{k}" for n in names for k in _ARRAYS}
    if set(arrays) != expected:
        raise ValueError(f"{path.name}: unexpected or missing arrays {sorted(set(arrays) ^ expected)[:4]}")
    out = {}
    for n in names:
        try:
            out[n] = ScenarioReference(n, *(arrays[f"{n}.{k}"] for k in _ARRAYS))
        except ValueError as e:
            raise ValueError(f"{path.name}: {e}") from None
    return out


def replay_returns(config: EnvConfig, seeds: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The returns (E,) of the open-loop ``actions`` (E, T, 2) on the episodes ``seeds`` of ``config``.

    One native vector env of E rows, row k reset with ``seeds[k]`` (its own start and draws), autoreset off; a
    row that ends early earns nothing after its last step, as in the environment.
    """
    from gymnasium.vector import AutoresetMode

    from edt_gym.vector_env import EDTDoublePendulumVectorEnv

    seeds = np.asarray(seeds, dtype=np.int64)
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] != len(seeds) or a.shape[2] != 2:
        raise ValueError(f"actions must have shape (E, T, 2) with E = {len(seeds)}, got {a.shape}")
    venv = EDTDoublePendulumVectorEnv(len(seeds), config=config, autoreset_mode=AutoresetMode.DISABLED)
    try:
        venv.reset(seed=[int(s) for s in seeds])
        ret = np.zeros(len(seeds))
        for k in range(a.shape[1]):
            _, r, _, _, _ = venv.step(a[:, k])
            ret += r
    finally:
        venv.close()
    if not np.all(np.isfinite(ret)):
        raise ValueError("a replayed return is not finite")
    return ret


def policy_actions(config: EnvConfig, seed: int, policy) -> np.ndarray:
    """The normalised currents (T, 2) that ``policy`` applies on episode ``seed`` of ``config`` (one single env;
    float32 values, as the environment receives them; zeros after an early end, which earn nothing)."""
    import gymnasium as gym

    env = gym.make("EDTDoublePendulum-v0", config=config)
    steps = config.max_episode_steps
    out = np.zeros((steps, 2), dtype=np.float64)
    obs, _ = env.reset(seed=int(seed))
    if hasattr(policy, "reset"):
        policy.reset()
    state = None
    for k in range(steps):
        action, state = policy.predict(obs, state=state, episode_start=np.array([k == 0]), deterministic=True)
        a = np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)
        out[k] = a
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    env.close()
    return out
