"""The interquartile mean and stratified percentile-bootstrap confidence intervals (``edt-eval env``, the sweep).

Here rather than in :mod:`edt_lab.sweep` because the evaluation uses them too and the sweep builds on the evaluation;
:mod:`edt_lab.sweep.stats` re-exports these names.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["MIN_BOOTSTRAP", "aggregate", "iqm", "stratified_bootstrap_ci"]

MIN_BOOTSTRAP = 100  # resamples: a 95 % percentile interval from fewer is mostly the sample's extremes


def iqm(scores: Any) -> float:
    """Interquartile mean of all entries of ``scores`` (any shape): the 25 % trimmed mean.

    The definition of rliable's ``metrics.aggregate_iqm``: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``,
    which cuts ``int(0.25 n)`` of the n sorted values from each end (IQM of 1..8 = mean of 3..6 = 4.5).
    """
    from scipy.stats import trim_mean

    x = np.asarray(scores, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("scores must not be empty")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite")
    return float(trim_mean(x, 0.25))


def _pooled(statistic: str) -> Callable[..., np.ndarray]:
    """A vectorised bootstrap statistic of the pooled strata (samples concatenated along the last axis)."""
    from scipy.stats import trim_mean

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = np.concatenate(samples, axis=axis)
        if statistic == "iqm":
            return trim_mean(pooled, 0.25, axis=axis)
        return np.mean(pooled, axis=axis)

    return stat


def stratified_bootstrap_ci(
    strata: Sequence[Any],
    statistic: str = "iqm",
    *,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
    batch: int | None = None,
) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``statistic`` ("iqm" or "mean") of the pooled ``strata``, resampled per stratum.

    ``strata``: one 1-D array of scores per stratum (here: the held-out episodes of one training seed), each of at
    least 2 entries.  Each bootstrap replicate resamples every stratum with replacement to its own size
    (``scipy.stats.bootstrap`` with one sample per stratum, ``paired=False``), pools them and takes the
    statistic; the interval holds the central ``confidence`` of the replicates.  Deterministic for ``seed``
    (and ``batch``).  ``batch``: resamples per vectorised call (None: all at once, memory n_resamples x the pooled
    size; give one to bound the memory of many scores).  Returns (low, high).
    """
    from scipy.stats import bootstrap

    if statistic not in ("iqm", "mean"):
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be positive, got {n_resamples}")
    if batch is not None and batch < 1:
        raise ValueError(f"batch must be positive or None, got {batch}")
    data = tuple(np.asarray(s, dtype=float).ravel() for s in strata)
    if not data:
        raise ValueError("strata must not be empty")
    for k, s in enumerate(data):
        if s.size < 2:
            raise ValueError(f"stratum {k} has {s.size} score(s); the bootstrap needs at least 2 per stratum")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"stratum {k} has non-finite scores")
    rng_arg = "rng" if "rng" in inspect.signature(bootstrap).parameters else "random_state"  # SciPy < 1.15
    res = bootstrap(
        data,
        _pooled(statistic),
        n_resamples=n_resamples,
        vectorized=True,
        paired=False,
        axis=-1,
        confidence_level=confidence,
        method="percentile",
        batch=batch,
        **{rng_arg: np.random.default_rng(seed)},
    )
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    point = float(_pooled(statistic)(*data))
    # replicates of a constant stratum can differ from it by rounding only; keep the point inside its interval
    return min(low, point), max(high, point)


def aggregate(
    per_seed: Sequence[Any], *, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """Mean, IQM and their bootstrap CIs of one metric over all episodes x training seeds.

    ``per_seed``: one 1-D array of per-episode values per training seed (a baseline has one "seed").
    """
    pooled = np.concatenate([np.asarray(s, dtype=float).ravel() for s in per_seed])
    kw = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed}
    return {
        "mean": float(pooled.mean()),
        "mean_ci": list(stratified_bootstrap_ci(per_seed, "mean", **kw)),
        "iqm": iqm(pooled),
        "iqm_ci": list(stratified_bootstrap_ci(per_seed, "iqm", **kw)),
        "std": float(pooled.std()),
        "per_seed_mean": [float(np.mean(s)) for s in per_seed],
        "n": int(pooled.size),
    }
