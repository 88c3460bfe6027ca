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
from edt_gym.physics.model import MAX_TIME, EDTModel
from edt_gym.physics.validation import real, short_repr

__all__ = ["MAX_SIMULATED_STEPS", "SimulationResult", "simulate"]

#: Largest number of RK4 steps of one :func:`simulate` call (t_final / step): a Python loop of four feedback calls
#: per step (10 million steps are hours).
MAX_SIMULATED_STEPS = 10_000_000

Feedback = Callable[..., np.ndarray]


class SimulationResult(NamedTuple):
    """Samples of a closed-loop run.

    Attributes:
        t: sample times, s, shape (K,).
        x: plant states, shape (K, 8) (the out-of-plane model: (K, 12), layout.STATE3D_NAMES), SI.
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
        model: the plant (its ``rhs(x, u, t)``; the same kernel as the environment), planar or out-of-plane
            (``EDTModel(out_of_plane=True)``: states of 12 entries, the feedback gets them).
        x0: initial plant state (``model.state_size``,): 8, or 12 out of the plane.
        t_final: end time, s (a whole number of steps; rounded up), at most ``MAX_SIMULATED_STEPS`` steps and
            ``edt_gym.physics.model.MAX_TIME``.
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
        ValueError: bad shapes, non-positive times, more than ``MAX_SIMULATED_STEPS`` steps, a non-positive
            ``max_current``, or a non-finite feedback output (one line each; arrays are not echoed).
        TypeError: ``model`` is not an ``EDTModel``, or a number argument is not a real number.
    """
    if not isinstance(model, EDTModel):
        raise TypeError(f"model must be an edt_gym.physics.model.EDTModel, got {type(model).__name__}")
    n_x = model.state_size  # 8, or 12 out of the plane
    x = _vector("x0", x0, n_x)
    t_final = real("t_final", t_final, gt=0.0, le=MAX_TIME, unit="s")
    step = real("step", step, gt=0.0, unit="s")
    sample_interval = real("sample_interval", sample_interval, ge=step, unit="s", why="at least step")
    max_current = real("max_current", max_current, gt=0.0, unit="A", why="math.inf: no limit", finite=False)
    limited = math.isfinite(max_current)
    tracking = xm0 is not None
    xm = _vector("xm0", xm0, layout.N_REFERENCE) if tracking else None

    n_steps = math.ceil(t_final / step - 1e-9)
    if n_steps > MAX_SIMULATED_STEPS:
        raise ValueError(
            f"t_final / step = {t_final:g} s / {step:g} s makes {n_steps:,} RK4 steps, more than "
            f"{MAX_SIMULATED_STEPS:,}: take a larger step or a shorter t_final"
        )
    every = max(1, round(sample_interval / step))
    width = n_x + layout.N_REFERENCE if tracking else n_x

    def law(t: float, y: np.ndarray) -> np.ndarray:
        u = feedback(t, y[:n_x], y[n_x:]) if tracking else feedback(t, y)
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (2,) or not np.isfinite(u).all():
            raise ValueError(f"feedback must return a finite vector of shape (2,), got {short_repr(u)} at t = {t} s")
        if model.circuit is not None:
            lo, hi = model.current_bounds(y[:n_x], t, max_current)
            return np.minimum(np.maximum(u, lo), hi)
        if limited:
            return np.clip(u, -max_current, max_current)
        return u

    def deriv(t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = np.empty(width)
        d[:n_x] = model.rhs(y[:n_x], u, t)
        if tracking:
            d[n_x:] = model.reference_rhs(y[n_x:], t)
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
    return SimulationResult(np.array(ts), yy[:, :n_x], np.array(us), yy[:, n_x:] if tracking else None)


def _vector(name: str, value: object, n: int) -> np.ndarray:
    """``value`` as a finite float64 vector of shape (n,); ``ValueError`` naming ``name`` (the shape, not the
    values, in the message)."""
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a finite vector of shape ({n},) of real numbers") from None
    if v.shape != (n,):
        raise ValueError(f"{name} must be a finite vector of shape ({n},), got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be a finite vector of shape ({n},); it has non-finite entries")
    return v
