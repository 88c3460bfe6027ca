"""edt-gym: libration control of a double-pendulum electrodynamic tether, as a Gymnasium environment.

Importing the package registers ``EDTDoublePendulum-v0`` and one id per named scenario
(``edt_gym/Saturated-v0``, ``edt_gym/Inclined3D-v0``, ...; :data:`edt_gym.scenarios.ENV_IDS`).
"""

from pathlib import Path

from gymnasium.envs.registration import register

from edt_gym._cache import drop_stale_caches, install_compile_notice

drop_stale_caches(Path(__file__).parent)  # before anything compiled is loaded
install_compile_notice()  # says on stderr when numba compiles the kernels (first use; see edt_gym._cache)

from edt_gym.config import EnvConfig  # noqa: E402
from edt_gym.env import EDTDoublePendulumEnv  # noqa: E402
from edt_gym.physics.model import EDTModel  # noqa: E402
from edt_gym.physics.params import Circuit, EDTParams, Field  # noqa: E402
from edt_gym.physics.simulate import SimulationResult  # noqa: E402
from edt_gym.transition import RandomRanges  # noqa: E402
from edt_gym.vector_env import EDTDoublePendulumVectorEnv  # noqa: E402

__all__ = [
    "ENV_ID",
    "Circuit",
    "EDTDoublePendulumEnv",
    "EDTDoublePendulumVectorEnv",
    "EDTModel",
    "EDTParams",
    "EnvConfig",
    "Field",
    "RandomRanges",
    "SimulationResult",
    "__version__",
]
__version__ = "0.1.0"

ENV_ID = "EDTDoublePendulum-v0"

register(
    id=ENV_ID,
    entry_point="edt_gym.env:EDTDoublePendulumEnv",
    vector_entry_point="edt_gym.vector_env:EDTDoublePendulumVectorEnv",
    # no max_episode_steps: the environment truncates after `episode_orbits` orbital periods itself
)

from edt_gym import scenarios as _scenarios  # noqa: E402

_scenarios.register_ids()  # edt_gym/Saturated-v0, edt_gym/Inclined3D-v0, ... (one id per scenario)
