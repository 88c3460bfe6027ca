"""Continuous-time closed-loop simulation (the paper's kind of simulation).

Time is an argument everywhere, as in python-control's ``nlsys`` (``updfcn(t, x, u, params)``):
the plant's right-hand side is ``model.rhs(x, u, t)`` and the feedback is ``feedback(t, x)``
(or ``feedback(t, x, xm)``), both evaluated at each stage's own time.

The feedback law is evaluated at every stage of a classical fixed-step RK4
integrator, so a control law that cancels the drift does so along the whole
trajectory -- unlike an environment step, which holds the current over the
control interval (docs/model.md, "Controllers").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from edt_gym.physics import layout
from edt_gym.physics.model import EDTModel
from edt_gym.physics.validation import real

__all__ = ["SimulationResult", "simulate"]

Feedback = Callable[..., np.ndarray]


class SimulationResult(NamedTuple):
    """Samples of a closed-loop run.

    Attributes:
        t: sample times, s, shape (K,).
        x: plant states, shape (K, 8), SI.
        u: currents (A) applied at the samples, shape (K, 2): the feedback's, limited by ``max_current``
            and, with a circuit, projected onto the feasible intervals.
        xm: reference states, shape (K, 4), or None when no reference was simulated.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    xm: np.ndarray | None


def simulate(
    model: EDTModel,
    x0: np.ndarray,
    t_final: float,
    feedback: Feedback,
    *,
    xm0: np.ndarray | None = None,
    step: float = 1.0,
    sample_interval: float = 10.0,
    max_current: float = math.inf,
) -> SimulationResult:
    """Integrate the closed loop from ``x0`` (8,) over ``[0, t_final]`` s with RK4 steps of ``step`` s.

    Args:
        model: the plant (its ``rhs(x, u, t)``; the same kernel as the environment).
        x0: initial plant state (8,).
        t_final: end time, s (a whole number of steps; rounded up).
        feedback: ``feedback(t, x) -> u`` (A, shape (2,)), or with a reference
            ``feedback(t, x, xm) -> u``; evaluated at every RK4 stage.
        xm0: initial state (4,) of the unforced circular reference model, integrated alongside.
        step: RK4 step, s.
        sample_interval: spacing of the returned samples, s (a multiple of ``step``; rounded).
        max_current: current limit, A (default: none, the paper's ideal law).  The feedback's currents are
            clipped to +-max_current and, when the model has a circuit (docs/model.md E2, E3), projected
            onto the feasible intervals at each stage's own state and time -- the continuous-time
            counterpart of the environment's projection at the start of each step.
    Raises:
        ValueError: bad shapes, non-positive times, a non-positive ``max_current``, or a non-finite feedback
            output.
        TypeError: ``max_current`` is not a real number.
    """
    x = np.array(x0, dtype=np.float64)
    if x.shape != (8,) or not np.isfinite(x).all():
        raise ValueError(f"x0 must be a finite vector of shape (8,), got {x0!r}")
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final must be finite and positive, got {t_final!r}")
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be finite and positive, got {step!r}")
    if not (math.isfinite(sample_interval) and sample_interval >= step):
        raise ValueError(f"sample_interval must be at least step, got {sample_interval!r}")
    max_current = real("max_current", max_current, gt=0.0, unit="A", why="math.inf: no limit", finite=False)
    limited = math.isfinite(max_current)
    tracking = xm0 is not None
    xm = np.array(xm0, dtype=np.float64) if tracking else None
    if tracking and (xm.shape != (4,) or not np.isfinite(xm).all()):
        raise ValueError(f"xm0 must be a finite vector of shape (4,), got {xm0!r}")

    n_steps = math.ceil(t_final / step - 1e-9)
    every = max(1, round(sample_interval / step))
    width = layout.N_STATE + layout.N_REFERENCE if tracking else layout.N_STATE

    def law(t: float, y: np.ndarray) -> np.ndarray:
        u = feedback(t, y[: layout.N_STATE], y[layout.N_STATE :]) if tracking else feedback(t, y)
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (2,) or not np.isfinite(u).all():
            raise ValueError(f"feedback must return a finite vector of shape (2,), got {u!r} at t = {t} s")
        if model.circuit is not None:
            lo, hi = model.current_bounds(y[: layout.N_STATE], t, max_current)
            return np.minimum(np.maximum(u, lo), hi)
        if limited:
            return np.clip(u, -max_current, max_current)
        return u

    def deriv(t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = np.empty(width)
        d[: layout.N_STATE] = model.rhs(y[: layout.N_STATE], u, t)
        if tracking:
            d[layout.N_STATE :] = model.reference_rhs(y[layout.N_STATE :], t)
        return d

    y = np.concatenate([x, xm]) if tracking else x
    ts, ys, us = [], [], []
    t = 0.0
    for k in range(n_steps + 1):
        u1 = law(t, y)
        if k % every == 0 or k == n_steps:
            ts.append(t)
            ys.append(y.copy())
            us.append(u1)
        if k == n_steps:
            break
        k1 = deriv(t, y, u1)
        y2 = y + 0.5 * step * k1
        k2 = deriv(t + 0.5 * step, y2, law(t + 0.5 * step, y2))
        y3 = y + 0.5 * step * k2
        k3 = deriv(t + 0.5 * step, y3, law(t + 0.5 * step, y3))
        y4 = y + step * k3
        k4 = deriv(t + step, y4, law(t + step, y4))
        y = y + step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t = (k + 1) * step
    yy = np.array(ys)
    return SimulationResult(
        np.array(ts), yy[:, : layout.N_STATE], np.array(us), yy[:, layout.N_STATE :] if tracking else None
    )
