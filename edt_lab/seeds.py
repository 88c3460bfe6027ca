"""The project's episode seeds, once: which seeds train, select, evaluate during training and report results.

=====================================  ==========================================================================
training                               ``seed + rank`` per training environment (sweeps: seeds 0 .. N-1)
model selection (validation)           :data:`VALIDATION_EPISODES` episodes from :data:`VALIDATION_SEED`
planner distillation (distill.py)      from :data:`DISTILL_SEED` + s x :data:`DISTILL_SEED_BLOCK` (seed s)
offline-RL datasets                    from :data:`DATASET_SEED` (episode k: ``DATASET_SEED + k``)
held-out results (edt-eval, sweeps)    from :data:`HELD_OUT_SEED`, below :data:`EVAL_SEED_OFFSET`
train.py's evaluation callback         ``seed +`` :data:`EVAL_SEED_OFFSET` on
=====================================  ==========================================================================

:func:`is_held_out` says whether a block of episodes lies in the held-out range.  The command-line helpers
of the benchmark scripts that report on these seeds are in ``benchmarks/_cli.py``.
"""

from __future__ import annotations

__all__ = [
    "DATASET_SEED",
    "DISTILL_SEED",
    "DISTILL_SEED_BLOCK",
    "EVAL_SEED_OFFSET",
    "HELD_OUT_SEED",
    "VALIDATION_EPISODES",
    "VALIDATION_SEED",
    "is_held_out",
]

DATASET_SEED = 10_000  # first episode seed of the offline-RL datasets (training-range seeds)
DISTILL_SEED = 20_000  # first episode seed of the distillation's labelling rounds (training episodes)
DISTILL_SEED_BLOCK = 10_000  # distillation episode seeds per training seed
VALIDATION_SEED = 50_000  # first model-selection (validation) episode seed
VALIDATION_EPISODES = 50  # model selection: seeds VALIDATION_SEED .. VALIDATION_SEED + 49
HELD_OUT_SEED = 90_000  # first held-out episode seed
EVAL_SEED_OFFSET = 1_000_000  # train.py's evaluation callback: seeds seed + EVAL_SEED_OFFSET on; held-out ends here


def is_held_out(first_seed: int, episodes: int) -> bool:
    """Whether the ``episodes`` seeds ``first_seed, first_seed + 1, ...`` all lie in
    [:data:`HELD_OUT_SEED`, :data:`EVAL_SEED_OFFSET`)."""
    return HELD_OUT_SEED <= first_seed and first_seed + episodes <= EVAL_SEED_OFFSET
