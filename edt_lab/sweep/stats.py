"""The sweep's statistics: the IQM and stratified bootstrap CIs (moved to :mod:`edt_lab.evaluation.stats`,
which ``edt-eval env`` uses too; the names stay importable from here)."""

from edt_lab.evaluation.stats import MIN_BOOTSTRAP, aggregate, iqm, stratified_bootstrap_ci

__all__ = ["MIN_BOOTSTRAP", "aggregate", "iqm", "stratified_bootstrap_ci"]
