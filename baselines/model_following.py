"""Model-following decoupling control (paper Eqs. 11-26; docs/model.md, "Controllers").

The plant (elliptic orbit, state xP (8,)) follows the circular-orbit reference
model (state xM = (thetaM1, thetaM2, dthetaM1, dthetaM2)).  With the output
error e = thetaM - thetaP (Eq. 13, wrapped), QP = gP[2:4, :] (Eq. 21) and
QM = gM (Eq. 22):

    uP = QP^-1 [fM - fP[2:4] + z] + QP^-1 QM uM     (Eqs. 14, 23, 24)
    z  = KP e + KD de                                (Eq. 25)

which gives d^2 e = -KP e - KD de (Eq. 26) while unsaturated.  Gains:
KP = 1.0e-6 s^-2, KD = 1.0e-3 s^-1 (poles 1e-3 (-0.5 +- j sqrt(3)/2) rad/s).
QP is the decoupling matrix b of :mod:`baselines.decoupling` and is solved the
same way.  The reference is unforced (uM = 0) in the paper; a nonzero uM is
supported.  The plant's and the reference's models take the time t (s); because
gravity and the paper's aligned dipole are axisymmetric, fM, gM, fP and gP do not
depend on it there, so the policy API (which sees no time, t = 0) is exact.
"""

from __future__ import annotations

import numpy as np

from baselines.policy import ControllerPolicy
from edt_gym.observation import DecodedObservation
from edt_gym.physics import layout
from edt_gym.physics.model import REFERENCE_RADIUS, wrap_angle
from edt_gym.physics.params import EDTParams

__all__ = ["PAPER_KD", "PAPER_KP", "ModelFollowingController"]

PAPER_KP = 1.0e-6  # s^-2
PAPER_KD = 1.0e-3  # s^-1


class ModelFollowingController(ControllerPolicy):
    """The paper's model-following decoupling controller.

    Args:
        params: the controller's model of plant and reference (default: the paper's).
        kp, kd: gains of z (Eq. 25), one value or one per output, s^-2 and s^-1.
        max_current: saturation of each current, A (``math.inf`` for the ideal law).
        action_scale: amperes per unit of normalised action (the environment's ``max_current``).
        reference_radius: radius of the reference model's circular orbit, m.
        cond_limit: condition number of QP above which the least-squares fallback is used.
    """

    needs_reference = True

    def __init__(
        self,
        params: EDTParams | None = None,
        kp: float | tuple[float, float] = PAPER_KP,
        kd: float | tuple[float, float] = PAPER_KD,
        max_current: float = 10.0,
        action_scale: float | None = None,
        reference_radius: float = REFERENCE_RADIUS,
        cond_limit: float = 1e6,
    ) -> None:
        super().__init__(params, kp, kd, max_current, action_scale, cond_limit, reference_radius)

    def unsaturated_currents(
        self, x: np.ndarray, xm: np.ndarray, t: float | np.ndarray = 0.0, um: np.ndarray | None = None
    ) -> np.ndarray:
        """uP (A) before saturation for plant state(s) (8,)/(N, 8), reference state(s) (4,)/(N, 4), time(s) t (s)."""
        xs = np.asarray(x, dtype=np.float64)
        xms = np.asarray(xm, dtype=np.float64)
        single = xs.ndim == 1
        xs = xs.reshape(-1, layout.N_STATE)
        xms = np.broadcast_to(xms.reshape(-1, layout.N_REFERENCE), (xs.shape[0], layout.N_REFERENCE))
        fp, gp = self.model.affine(xs, t)
        fm, gm = self.model.reference_affine(np.ascontiguousarray(xms), t)
        e = wrap_angle(xms[:, layout.THETAM1 : layout.THETAM2 + 1] - xs[:, layout.CONTROLLED])
        de = xms[:, layout.DTHETAM1 : layout.DTHETAM2 + 1] - xs[:, layout.DTHETA1 : layout.DTHETA2 + 1]
        rhs = fm - fp[:, layout.CONTROLLED] + self.kp * e + self.kd * de
        if um is not None:
            rhs = rhs + np.einsum("nij,nj->ni", gm, np.broadcast_to(np.asarray(um, dtype=np.float64), (xs.shape[0], 2)))
        u = self.solve(gp[:, layout.CONTROLLED, :], rhs)
        return u[0] if single else u

    def currents(
        self, x: np.ndarray, xm: np.ndarray, t: float | np.ndarray = 0.0, um: np.ndarray | None = None
    ) -> np.ndarray:
        """Saturated currents (A), shape (2,) or (N, 2)."""
        return self.saturate(self.unsaturated_currents(x, xm, t, um))

    def currents_from_decoded(self, decoded: DecodedObservation) -> np.ndarray:
        return self.currents(decoded.state, decoded.reference)
