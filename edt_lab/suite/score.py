"""Normalised scores of the suite and their aggregates over scenarios (rliable).

Per episode, a policy's normalised score is ``(R - R_law) / (R_ref - R_law)`` (:func:`normalised_scores`):
0 is the scenario's baseline law (the best law of its tier), 1 the reference (:mod:`edt_lab.suite.reference`).
Over the suite, :func:`aggregate` gives what rliable (Agarwal et al. 2021, "Deep reinforcement learning at the
edge of the statistical precipice") recommends: the interquartile mean (IQM), the mean, the optimality gap
(the mean shortfall below 1, the reference) with stratified-bootstrap 95 % CIs, and the probability of
improvement over the baseline law; :func:`plot_aggregates` draws rliable's interval estimates and performance
profiles.  A method's score matrix is (runs, scenarios): one row per (training seed, held-out episode) pair,
episode k of every scenario having the same seed offset, so that the bootstrap resamples runs within each
scenario (rliable's stratified bootstrap).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BOOTSTRAP_REPS", "aggregate", "normalised_scores", "plot_aggregates", "score_matrix"]

#: Bootstrap replications of the aggregate CIs (rliable's default is 50 000; 2 000 keeps a suite run to seconds).
BOOTSTRAP_REPS = 2000
#: Replications of the probability of improvement's CI (rliable's Mann-Whitney statistic per replicate costs
#: ~100x an IQM: 500 keep it to seconds per method).
P_IMPROVEMENT_REPS = 500
#: Thresholds of the performance profiles (normalised score).
PROFILE_TAUS = np.linspace(-1.0, 1.25, 46)


def normalised_scores(returns: np.ndarray, law_returns: np.ndarray, ref_returns: np.ndarray) -> np.ndarray:
    """``(R - R_law) / (R_ref - R_law)`` per episode (arrays of one shape; the reference above the law on each)."""
    r, lo, hi = (np.asarray(a, dtype=np.float64) for a in (returns, law_returns, ref_returns))
    if not (r.shape == lo.shape == hi.shape):
        raise ValueError(f"returns, law_returns and ref_returns must share a shape, got {r.shape, lo.shape, hi.shape}")
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("returns must be finite")
    if not np.all(hi > lo):
        raise ValueError("the reference's return must be above the baseline law's on every episode")
    return (r - lo) / (hi - lo)


def score_matrix(per_scenario: Mapping[str, np.ndarray], scenarios: tuple[str, ...]) -> np.ndarray:
    """The (runs, scenarios) matrix of a method: each scenario's scores (seeds, episodes) flattened into runs."""
    cols = []
    for name in scenarios:
        a = np.asarray(per_scenario[name], dtype=np.float64)
        if a.ndim != 2:
            raise ValueError(f"{name}: scores must be (training seeds, episodes), got {a.shape}")
        cols.append(a.reshape(-1))
    if len({len(c) for c in cols}) != 1:
        raise ValueError("every scenario needs the same number of (seed, episode) runs for the aggregates")
    return np.stack(cols, axis=1)


class _seeded:
    """Seed numpy's global generator for a block and restore it after: rliable 1.2 draws its bootstrap indices
    from ``np.random`` (``StratifiedBootstrap.update_indices``) and ignores the ``random_state`` it is given."""

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def __enter__(self) -> None:
        self.state = np.random.get_state()  # noqa: NPY002 (rliable reads the legacy global generator)
        np.random.seed(self.seed)  # noqa: NPY002

    def __exit__(self, *exc: object) -> None:
        np.random.set_state(self.state)  # noqa: NPY002


def _funcs(x: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array(
        [metrics.aggregate_iqm(x), metrics.aggregate_mean(x), metrics.aggregate_optimality_gap(x, gamma=1.0)]
    )


def aggregate(
    scores: Mapping[str, np.ndarray], *, reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """rliable's aggregates of each method's (runs, scenarios) normalised-score matrix, with 95 % CIs.

    Returns ``{method: {"iqm": x, "iqm_ci": [lo, hi], "mean": ..., "mean_ci": ..., "optimality_gap": ...,
    "optimality_gap_ci": ..., "p_improvement": P(method > baseline law), "p_improvement_ci": ...}}``;
    the same ``seed`` gives the same figures.
    """
    from rliable import library as rly
    from rliable import metrics

    with _seeded(seed):
        point, ci = rly.get_interval_estimates(dict(scores), _funcs, reps=reps)
    pairs = {name: (m, np.zeros_like(m)) for name, m in scores.items()}  # the baseline law scores 0 everywhere
    with _seeded(seed):
        p_point, p_ci = rly.get_interval_estimates(
            pairs, metrics.probability_of_improvement, reps=min(reps, P_IMPROVEMENT_REPS)
        )
    out: dict[str, dict[str, Any]] = {}
    for name in scores:
        row: dict[str, Any] = {}
        for k, key in enumerate(("iqm", "mean", "optimality_gap")):
            row[key] = float(point[name][k])
            row[f"{key}_ci"] = [float(ci[name][0, k]), float(ci[name][1, k])]
        row["p_improvement"] = float(np.ravel(p_point[name])[0])
        row["p_improvement_ci"] = [float(np.ravel(p_ci[name][0])[0]), float(np.ravel(p_ci[name][1])[0])]
        out[name] = row
    return out


def plot_aggregates(
    scores: Mapping[str, np.ndarray],
    aggregates: Mapping[str, Mapping[str, Any]],
    path: str | Path,
    *,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> list[Path]:
    """rliable's interval estimates (IQM, mean, optimality gap; ``PATH-intervals.png``) of :func:`aggregate`'s
    ``aggregates`` (drawn, not bootstrapped again) and the performance profiles of ``scores`` (``path``), each a
    PNG; returns the two paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import plot_utils

    path = Path(path)
    intervals = path.with_name(path.stem + "-intervals.png")
    names = list(scores)
    keys = ("iqm", "mean", "optimality_gap")
    point = {m: np.array([aggregates[m][k] for k in keys]) for m in names}
    ci = {m: np.array([[aggregates[m][f"{k}_ci"][j] for k in keys] for j in (0, 1)]) for m in names}
    fig, _ = plot_utils.plot_interval_estimates(
        point, ci, metric_names=["IQM", "Mean", "Optimality gap"], algorithms=names, xlabel="normalised score"
    )
    fig.savefig(intervals, dpi=110, bbox_inches="tight")
    plt.close(fig)
    with _seeded(seed):
        profiles, profile_cis = rly.create_performance_profile(dict(scores), PROFILE_TAUS, reps=min(reps, 500))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    plot_utils.plot_performance_profiles(
        profiles, PROFILE_TAUS, performance_profile_cis=profile_cis, ax=ax, xlabel="normalised score τ"
    )
    ax.axvline(0.0, color="0.5", lw=0.8, ls=":")
    ax.axvline(1.0, color="0.5", lw=0.8, ls=":")
    ax.legend(names, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=min(4, len(names)), frameon=False)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return [path, intervals]
