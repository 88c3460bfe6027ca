"""The physics of the double-pendulum EDT: numpy and numba only (never gymnasium, SB3 or torch).

- :mod:`~edt_gym.physics.layout`: the named rows of states and parameter vectors;
- :mod:`~edt_gym.physics.params`: :class:`EDTParams`, :class:`Field`, :class:`Circuit` (frozen, validated);
- :mod:`~edt_gym.physics.validation`: argument checks shared by every layer;
- :mod:`~edt_gym.physics.field`: the geomagnetic field's geometry and its entries of the packed parameters (E1);
- :mod:`~edt_gym.physics.kernel`: the one copy of the equations of motion and the field factor (numba, SIMD blocks);
- :mod:`~edt_gym.physics.circuit`: the tether circuit: motional EMF, supplies and the plasma bound (E2, E3);
- :mod:`~edt_gym.physics.model`: :class:`EDTModel`, the Python API ``f(x) + g(x) u`` over the kernel;
- :mod:`~edt_gym.physics.simulate`: open- and closed-loop simulation with a continuous controller.
"""

from edt_gym.physics.model import EDTModel
from edt_gym.physics.params import Circuit, EDTParams, Field
from edt_gym.physics.simulate import SimulationResult, simulate

__all__ = ["Circuit", "EDTModel", "EDTParams", "Field", "SimulationResult", "simulate"]
