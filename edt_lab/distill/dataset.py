"""The labelled datasets of the planner's distillation: one ``.npz`` per DAgger round, written atomically.

A round file ``round-NNN.npz`` holds plain arrays only (loaded with ``allow_pickle=False``):

=================  ===========  ======================================================================
``obs``            (n, d) f32   the observations the executed policy visited (live steps only)
``actions``        (n, 2) f32   the planner's normalised currents at those observations (the labels)
``seeds``          (E,) i64     the round's episode seeds
``expert_rows``    (E,) bool    episodes the planner executed (the rest the student executed)
``round``, ``beta`` scalars      the round's index and its planner share
=================  ===========  ======================================================================

A round is written only when it is complete (temporary file, then ``os.replace``), so an interrupted
labelling job leaves the finished rounds and nothing half-written; the next run continues from them.

A round file is read back as data and checked in full before any work (:func:`load_round`): exactly these six
arrays with these dtypes and shapes, finite, labels within the action space [-1, 1] and, given the
:class:`RoundSpec` of the distillation that resumes from it, the round's index, planner share and episode
seeds, observations of the scenario's length within its observation space, and a plausible number of labels
(at least one and at most ``max_episode_steps`` per episode).  Any defect is a ``ValueError`` naming the file.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ROUND_ARRAYS", "Round", "RoundSpec", "check_round_paths", "load_round", "load_rounds", "round_path"]
__all__ += ["save_round"]

#: The arrays of a round file and their dtypes and dimensions (``None``: the number of labels n).
ROUND_ARRAYS = {
    "obs": (np.dtype(np.float32), 2),
    "actions": (np.dtype(np.float32), 2),
    "seeds": (np.dtype(np.int64), 1),
    "expert_rows": (np.dtype(np.bool_), 1),
    "round": (np.dtype(np.int64), 0),
    "beta": (np.dtype(np.float64), 0),
}
#: Without a :class:`RoundSpec`, the largest array a round file may hold (bytes, uncompressed).
MAX_ARRAY_BYTES = 1 << 30


@dataclass(frozen=True)
class Round:
    """One round's labels (arrays as in the module docstring)."""

    index: int
    beta: float
    obs: np.ndarray
    actions: np.ndarray
    seeds: np.ndarray
    expert_rows: np.ndarray


@dataclass(frozen=True)
class RoundSpec:
    """What round ``index`` of a distillation holds: its planner share ``beta``, its episode ``seeds`` (E,), the
    observation space's bounds ``obs_low`` / ``obs_high`` (d,) and the episodes' length ``max_steps`` (steps)."""

    index: int
    beta: float
    seeds: np.ndarray
    obs_low: np.ndarray
    obs_high: np.ndarray
    max_steps: int

    @property
    def max_labels(self) -> int:
        """The most labels the round can hold: every episode runs to its end."""
        return len(self.seeds) * self.max_steps


def round_path(work: Path, index: int) -> Path:
    """The file of round ``index`` in the folder ``work``."""
    return Path(work) / f"round-{index:03d}.npz"


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp.npz")


def save_round(work: Path, r: Round) -> Path:
    """Write round ``r`` to :func:`round_path` atomically; returns the path."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    path = round_path(work, r.index)
    tmp = _tmp_path(path)
    np.savez(
        tmp,
        obs=np.asarray(r.obs, np.float32),
        actions=np.asarray(r.actions, np.float32),
        seeds=np.asarray(r.seeds, np.int64),
        expert_rows=np.asarray(r.expert_rows, bool),
        round=np.int64(r.index),
        beta=np.float64(r.beta),
    )
    os.replace(tmp, path)
    return path


def _read_arrays(path: Path, spec: RoundSpec | None) -> dict[str, np.ndarray]:
    """The six arrays of ``path`` (names, dtypes and sizes checked before they are read)."""
    name = f"round file {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{name} is not a file")
    if spec is None:
        limit = MAX_ARRAY_BYTES
    else:
        limit = spec.max_labels * max(len(spec.obs_low), 2) * 4 + 4096
    try:
        with zipfile.ZipFile(path) as z:
            members = {i.filename: i.file_size for i in z.infolist()}
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as e:
        raise ValueError(f"{name} is not a readable .npz (truncated?): {e}") from None
    want = {f"{k}.npy" for k in ROUND_ARRAYS}
    if set(members) != want:
        extra, missing = sorted(set(members) - want), sorted(want - set(members))
        raise ValueError(
            f"{name} must hold exactly the arrays {', '.join(ROUND_ARRAYS)} (missing {missing}, extra {extra})"
        )
    big = [k for k, size in members.items() if size > limit]
    if big:
        raise ValueError(f"{name}: {big[0]} has {members[big[0]]:,} bytes, more than a round holds ({limit:,})")
    arrays = {}
    try:
        f = np.load(path, allow_pickle=False)
    except Exception as e:  # a damaged file in any way; never code (allow_pickle=False)
        why = " ".join(f"{type(e).__name__}: {e}".split())
        raise ValueError(f"{name} is not a readable .npz (truncated?): {why}") from None
    with f:
        for key in ROUND_ARRAYS:
            try:
                arrays[key] = f[key]
            except Exception as e:  # a damaged npy header or data, an object array (never unpickled)
                why = " ".join(f"{type(e).__name__}: {e}".split())
                raise ValueError(f"{name}: the array {key!r} cannot be read as plain data: {why}") from None
    for key, (dtype, ndim) in ROUND_ARRAYS.items():
        a = arrays[key]
        if a.dtype != dtype or a.ndim != ndim:
            raise ValueError(f"{name}: {key!r} must be a {ndim}-d {dtype} array, got {a.ndim}-d {a.dtype}")
    return arrays


def load_round(path: Path, spec: RoundSpec | None = None) -> Round:
    """Read and check a round file (module docstring); ``spec``: the round the distillation expects there.

    ``ValueError`` naming the file on any defect.
    """
    path = Path(path)
    name = f"round file {str(path)!r}"
    a = _read_arrays(path, spec)
    obs, actions, seeds, expert = a["obs"], a["actions"], a["seeds"], a["expert_rows"]
    index, beta = int(a["round"]), float(a["beta"])
    n = len(obs)
    if n < 1 or actions.shape != (n, 2):
        raise ValueError(f"{name}: obs (n, d) and actions (n, 2) must hold the same n >= 1 labels")
    if expert.shape != seeds.shape or len(seeds) < 1:
        raise ValueError(f"{name}: seeds and expert_rows must hold one entry per episode")
    for key, values in (("obs", obs), ("actions", actions)):
        if not np.isfinite(values).all():
            raise ValueError(f"{name}: {key!r} holds non-finite values")
    if not (np.isfinite(beta) and 0.0 <= beta <= 1.0):
        raise ValueError(f"{name}: 'beta' must be in [0, 1], got {beta!r}")
    if np.abs(actions).max() > 1.0:
        raise ValueError(
            f"{name}: 'actions' (the planner's normalised currents) must lie in [-1, 1], got up to "
            f"{np.abs(actions).max():.3g}"
        )
    if spec is not None:
        if index != spec.index:
            raise ValueError(f"{name} holds round {index}, not {spec.index}")
        if len(seeds) != len(spec.seeds) or not np.array_equal(seeds, spec.seeds):
            raise ValueError(
                f"{name} was labelled on other episodes (seeds {seeds[:3].tolist()}..., this distillation's round "
                f"{spec.index} uses {spec.seeds[:3].tolist()}...): it belongs to another distillation"
            )
        if beta != spec.beta:
            raise ValueError(f"{name} has planner share beta {beta!r}, round {spec.index} here has {spec.beta!r}")
        if spec.index == 0 and not expert.all():
            raise ValueError(f"{name}: round 0 is the planner's own data, but some episodes were not executed by it")
        d = len(spec.obs_low)
        if obs.shape[1] != d:
            raise ValueError(f"{name}: observations of {obs.shape[1]} entries, the scenario's have {d}")
        low, high = spec.obs_low.astype(np.float32), spec.obs_high.astype(np.float32)
        outside = ~((obs >= low) & (obs <= high)).all(axis=0)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"{name}: observation entry {k} leaves the observation space [{low[k]:g}, {high[k]:g}] "
                f"(range {obs[:, k].min():.3g} .. {obs[:, k].max():.3g})"
            )
        if not len(seeds) <= n <= spec.max_labels:
            raise ValueError(
                f"{name}: {n} labels for {len(seeds)} episodes of at most {spec.max_steps} steps: not a labelling round"
            )
    return Round(index, beta, obs.copy(), actions.copy(), seeds.copy(), expert.copy())


def check_round_paths(work: Path, rounds: int) -> None:
    """``ValueError`` if a round file's path (or its temporary file's) in ``work`` is taken by something that is
    not a file (a folder): the round could not be written there after its labelling."""
    for k in range(rounds):
        for path in (round_path(work, k), _tmp_path(round_path(work, k))):
            if (path.exists() or path.is_symlink()) and not path.is_file():
                raise ValueError(f"round file {str(path)!r} is not a file (a folder?); remove it")


def load_rounds(work: Path, rounds: int, spec=None) -> list[Round]:
    """The finished rounds 0, 1, ... (at most ``rounds``) in ``work``, up to the first one missing.

    ``spec``: a function of the round index giving its :class:`RoundSpec` (each file is checked against it).
    ``ValueError`` if a round file is damaged or not this distillation's, or if a later round's file exists
    after a missing one (it cannot continue this distillation).
    """
    work = Path(work)
    check_round_paths(work, rounds)
    out = []
    for k in range(rounds):
        path = round_path(work, k)
        if not path.exists():
            later = [round_path(work, j) for j in range(k + 1, rounds) if round_path(work, j).exists()]
            if later:
                raise ValueError(
                    f"round file {str(later[0])!r} exists but round {k} before it is missing: it cannot continue "
                    "this distillation; remove it or use another --work"
                )
            break
        out.append(load_round(path, None if spec is None else spec(k)))
        if spec is None and out[-1].index != k:
            raise ValueError(f"round file {str(path)!r} holds round {out[-1].index}, not {k}")
    return out
