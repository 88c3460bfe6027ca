"""The paper's two simulations (Figs. 2 and 3): continuous-time and sampled-data runs, the claims, the CSVs.

Scenarios (docs/model.md, "Paper scenarios"): decoupling control (Eqs. 6-10) from theta1 = pi, theta2 = 0.2 rad;
model-following decoupling control (Eqs. 11-26) from theta1 = 0.9 pi, theta2 = 0.2 rad tracking the circular
reference model.  Time in s, angles in rad, currents in A.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from baselines.decoupling import DecouplingController
from baselines.model_following import ModelFollowingController
from baselines.registry import make_policy
from edt_gym.env import NOMINAL_PERIOD
from edt_gym.physics.model import wrap_angle
from edt_gym.physics.simulate import SimulationResult, simulate
from edt_gym.transition import paper_initial_state
from edt_lab.evaluation.metrics import settling_time
from edt_lab.evaluation.rollout import run_episode

__all__ = [
    "MAX_ORBITS",
    "PAPER_COLUMNS",
    "PAPER_KINDS",
    "REFERENCE_COLUMNS",
    "paper_claims",
    "run_paper_sampled",
    "run_paper_scenario",
    "write_csv",
]

PAPER_KINDS = ("decoupling", "model-following")
PAPER_COLUMNS = ["t", "Rc", "eta", "theta1", "theta2", "dRc", "deta", "dtheta1", "dtheta2", "I1", "I2"]
REFERENCE_COLUMNS = ["thetaM1", "thetaM2", "dthetaM1", "dthetaM2"]
MAX_ORBITS = 50.0  # bound of ``edt-eval paper --orbits`` (50 orbits: ~10 min of simulation)


def _check(kind: str, orbits: float) -> None:
    if kind not in PAPER_KINDS:
        raise ValueError(f"kind must be one of {', '.join(PAPER_KINDS)}, got {kind!r}")
    if not (isinstance(orbits, (int, float)) and math.isfinite(orbits) and 0 < orbits <= MAX_ORBITS):
        raise ValueError(f"orbits must be in (0, {MAX_ORBITS:g}], got {orbits!r}")


def run_paper_scenario(kind: str, orbits: float, max_current: float = math.inf, step: float = 1.0) -> SimulationResult:
    """Continuous-time closed loop of the paper's scenario ``kind`` ("decoupling" or "model-following").

    The law is evaluated at every RK4 stage (``step`` in s) over ``orbits`` nominal periods (7457 s),
    its currents clipped at ``max_current`` (A; inf: unsaturated, as in the paper).
    """
    _check(kind, orbits)
    tracking = kind == "model-following"
    x0, xm0 = paper_initial_state(tracking)
    if tracking:
        ctrl = ModelFollowingController(max_current=max_current, action_scale=10.0)
        return simulate(
            ctrl.model, x0, orbits * NOMINAL_PERIOD, lambda t, x, xm: ctrl.currents(x, xm, t), xm0=xm0, step=step
        )
    ctrl = DecouplingController(max_current=max_current, action_scale=10.0)
    return simulate(ctrl.model, x0, orbits * NOMINAL_PERIOD, lambda t, x: ctrl.currents(x), step=step)


def run_paper_sampled(kind: str, orbits: float, dt: float | None = None) -> dict[str, np.ndarray]:
    """The same scenario through the environment at its control interval ``dt`` (s; current held over a step).

    Returns the trace: t (L+1,), x (L+1, 8), xm (L+1, 4), u (L+1, 2) (the current in force from each
    sample onward) and dt.
    """
    import gymnasium as gym

    import edt_gym  # noqa: F401  (registers the environment)

    _check(kind, orbits)
    task = "track" if kind == "model-following" else "stabilize"
    kwargs = {"task": task, "initial_state": "paper", "episode_orbits": orbits}
    if dt is not None:
        kwargs["dt"] = dt
    env = gym.make("EDTDoublePendulum-v0", **kwargs)
    policy = make_policy(kind, env.unwrapped.config, seed=0)
    m = run_episode(env, policy, 0)
    trace = dict(m.trace)
    # the current in force from each sample onward (the trace's u[k] is the one applied up to sample k)
    trace["u"] = np.vstack([trace["u"][1:], trace["u"][-1:]])
    trace["dt"] = env.unwrapped.dt
    env.close()
    return trace


def paper_claims(kind: str, t: np.ndarray, x: np.ndarray, u: np.ndarray, xm: np.ndarray | None) -> dict[str, float]:
    """The measured figures behind the paper's claims (docs/model.md, "What the paper reports").

    ``t`` (N,) s, ``x`` (N, 8), ``u`` (N, 2) A, ``xm`` (N, 4) or None.  Settling times in orbits.
    """
    orbit = NOMINAL_PERIOD
    both = np.abs(u).min(axis=1) > 1e-3  # both currents are flowing
    opposite = float(np.mean((u[:, 0] * u[:, 1] < 0)[both])) if both.any() else math.nan
    late = t >= t[-1] - orbit
    out: dict[str, float] = {"peak_I1": float(np.abs(u[:, 0]).max()), "peak_I2": float(np.abs(u[:, 1]).max())}
    out["opposite_sign_fraction"] = opposite
    out["late_current_rms"] = float(np.sqrt(np.mean(u[late] ** 2)))
    if kind == "decoupling":
        out["theta1_max_deviation"] = float(np.abs(wrap_angle(x[:, 2] - np.pi)).max())
        err2 = np.abs(wrap_angle(x[:, 3]))
        out["theta2_settling_orbits"] = settling_time(t, err2, 0.02 * abs(x[0, 3])) / orbit
        out["theta2_final"] = float(err2[-1])
    else:
        err = np.linalg.norm(wrap_angle(xm[:, :2] - x[:, 2:4]), axis=-1)
        out["error_settling_orbits"] = settling_time(t, err, 0.02 * err[0]) / orbit
        out["error_final"] = float(err[-1])
    return out


def write_csv(path: Path, columns: Sequence[str], rows: np.ndarray) -> None:
    """Write ``rows`` (N, len(columns)) with a header, 12 significant digits."""
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([f"{v:.12g}" for v in row])
