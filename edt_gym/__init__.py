"""edt-gym: libration control of a double-pendulum electrodynamic tether, as a Gymnasium environment.

Importing the package registers ``EDTDoublePendulum-v0``.
"""

from gymnasium.envs.registration import register

from edt_gym.dynamics import EDTModel
from edt_gym.env import EDTDoublePendulumEnv
from edt_gym.params import EDTParams

__all__ = ["EDTDoublePendulumEnv", "EDTModel", "EDTParams", "__version__"]
__version__ = "0.1.0"

ENV_ID = "EDTDoublePendulum-v0"

register(
    id=ENV_ID,
    entry_point="edt_gym.env:EDTDoublePendulumEnv",
    vector_entry_point="edt_gym.vector_env:EDTDoublePendulumVectorEnv",
    # no max_episode_steps: the environment truncates after `episode_orbits` orbital periods itself
)
