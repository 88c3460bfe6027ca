"""Running policies on edt-gym and reporting on them: metrics, rollouts, the paper's reproduction, figures, edt-eval.

- :mod:`edt_lab.evaluation.metrics`: angle errors, settling time, :class:`EpisodeMetrics`, summaries;
- :mod:`edt_lab.evaluation.rollout`: :func:`run_episode`, :func:`evaluate_policy_metrics`, :func:`evaluate_batched`;
- :mod:`edt_lab.evaluation.paper`: the paper's scenarios, sampled run, claims, CSV;
- :mod:`edt_lab.evaluation.figures`: matplotlib figures;
- :mod:`edt_lab.evaluation.cli`: the ``edt-eval`` command (also ``python -m edt_lab.evaluation``).
"""

from edt_lab.evaluation.metrics import SETTLE_TOL, EpisodeMetrics, angle_errors, settling_time, summarise
from edt_lab.evaluation.paper import paper_claims, run_paper_sampled, run_paper_scenario
from edt_lab.evaluation.rollout import evaluate_batched, evaluate_policy_metrics, run_episode

__all__ = [
    "SETTLE_TOL",
    "EpisodeMetrics",
    "angle_errors",
    "evaluate_batched",
    "evaluate_policy_metrics",
    "paper_claims",
    "run_episode",
    "run_paper_sampled",
    "run_paper_scenario",
    "settling_time",
    "summarise",
]
