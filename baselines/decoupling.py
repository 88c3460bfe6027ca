"""Decoupling control (paper Eqs. 6-10; docs/model.md, "Controllers").

Outputs h = (theta1, theta2) have relative degree 2, so with
a(x) = f[2:4] and b(x) = g[2:4, :] (paper Eq. 7) the law

    u = b(x)^-1 (-a(x) + v),   v1 = -KP1 wrap(theta1 - pi) - KD1 dtheta1,
                               v2 = -KP2 wrap(theta2)      - KD2 dtheta2

(paper Eqs. 8, 10) gives d^2 theta = v exactly (Eq. 9) while the current is
not saturated.  Gains: KP = 2.5e-6 s^-2, KD = 1.0e-3 s^-1 (the paper prints
"A/rad", but they act on angular accelerations).

Conditioning of b: over a 1-degree grid of all (theta1, theta2) and orbit
radii 6600-9900 km its 2-norm condition number lies between 2.1 and 7.0 (the
largest with both tethers pointing up, theta1 = theta2 = 0; 6.7 at the target
theta1 = pi, theta2 = 0): ``python benchmarks/conditioning.py``.  The solve is
therefore a plain batched linear solve; should b ever be worse conditioned
than ``cond_limit`` (only possible with degenerate parameters) the least-
squares (pseudo-inverse) solution is used instead and counted in
``fallbacks``.
"""

from __future__ import annotations

import numpy as np

from baselines.policy import ControllerPolicy
from edt_gym.observation import DecodedObservation
from edt_gym.physics import layout
from edt_gym.physics.model import wrap_angle
from edt_gym.physics.params import EDTParams

__all__ = ["PAPER_KD", "PAPER_KP", "DecouplingController"]

PAPER_KP = 2.5e-6  # s^-2
PAPER_KD = 1.0e-3  # s^-1


class DecouplingController(ControllerPolicy):
    """The paper's decoupling controller, as physical-units law and as an SB3-style policy.

    Args:
        params: the controller's plant model (default: the paper's).
        kp, kd: PD gains of the fictitious inputs (Eq. 10), one value or one per tether, s^-2 and s^-1.
        max_current: saturation of each current, A (``math.inf`` for the ideal law).
        action_scale: amperes per unit of normalised action (the environment's ``max_current``).
        cond_limit: condition number of b above which the least-squares fallback is used.
    """

    def __init__(
        self,
        params: EDTParams | None = None,
        kp: float | tuple[float, float] = PAPER_KP,
        kd: float | tuple[float, float] = PAPER_KD,
        max_current: float = 10.0,
        action_scale: float | None = None,
        cond_limit: float = 1e6,
    ) -> None:
        super().__init__(params, kp, kd, max_current, action_scale, cond_limit)

    def fictitious_input(self, x: np.ndarray) -> np.ndarray:
        """v of paper Eq. 10 (rad/s^2) for state(s) (N, 8)."""
        e = np.stack([wrap_angle(x[:, layout.THETA1] - np.pi), wrap_angle(x[:, layout.THETA2])], axis=-1)
        return -self.kp * e - self.kd * x[:, layout.DTHETA1 : layout.DTHETA2 + 1]

    def unsaturated_currents(self, x: np.ndarray, t: float | np.ndarray = 0.0) -> np.ndarray:
        """u = b^-1 (-a + v) (A) before saturation, for state(s) (8,) or (N, 8) at time(s) t (s)."""
        xs = np.asarray(x, dtype=np.float64)
        single = xs.ndim == 1
        xs = xs.reshape(-1, layout.N_STATE) if xs.shape[-1:] == (layout.N_STATE,) else xs
        f, g = self.model.affine(xs, t)
        u = self.solve(g[:, layout.CONTROLLED, :], -f[:, layout.CONTROLLED] + self.fictitious_input(xs))
        return u[0] if single else u

    def currents(self, x: np.ndarray, t: float | np.ndarray = 0.0) -> np.ndarray:
        """Saturated currents (A), shape (2,) or (N, 2), for plant state(s) (8,) or (N, 8) at time(s) t (s).

        ``t`` reaches the model's g(x, t) (docs/model.md E1); the paper's model ignores it.
        """
        return self.saturate(self.unsaturated_currents(x, t))

    def currents_from_decoded(self, decoded: DecodedObservation) -> np.ndarray:
        return self.currents(decoded.state)  # an observation carries no time: t = 0 (exact for the paper)
