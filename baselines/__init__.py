"""Baseline policies: the paper's two nonlinear controllers and trivial references.

Every policy implements Stable-Baselines3's ``predict`` protocol on the
environment's observations, so it is evaluated exactly like a trained agent.
"""

from baselines.decoupling import DecouplingController
from baselines.model_following import ModelFollowingController
from baselines.policy import ControllerPolicy, RandomPolicy, ZeroPolicy

__all__ = ["ControllerPolicy", "DecouplingController", "ModelFollowingController", "RandomPolicy", "ZeroPolicy"]
