"""The geomagnetic field's geometry (docs/model.md E1) and its entries of the packed parameters.

The field reaches the compiled code once: :func:`pack_field` gives its entries of the kernel's
packed parameter vector (:data:`edt_gym.physics.layout.FIELD_NAMES`, appended by
:func:`edt_gym.physics.kernel.pack_params`), and both the Lorentz force
(:func:`edt_gym.physics.kernel.field_factor`) and the tether circuit's EMF
(:func:`edt_gym.physics.circuit.tether_emf`) read them there.  Pure Python (numpy): the compiled
readers live with the equations that use them.

E1 (:class:`edt_gym.physics.params.Field`): the orbit plane embedded in an Earth-centred inertial frame
by the axes ``ex``, ``ey`` (the model's planar x and y) and the orbit normal ``h``; the geomagnetic north
pole N(t) = (sin b cos a, sin b sin a, cos b), a(t) = pole_phase + omega_E t, and the Earth's moment
m = -N.  On the orbit plane B.h = kappa(t) mu_m / r^3 exactly, kappa(t) = cos b cos i - sin b sin i
sin(a(t) - node) = kappa0 + kappa1 sin(field_phase0 + omega_E t).
"""

from __future__ import annotations

import math

import numpy as np

from edt_gym.physics import layout
from edt_gym.physics.params import EARTH_ROTATION_RATE, Field

__all__ = ["field_axes", "field_terms", "pack_field"]


def field_axes(field: Field) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's planar axes ``ex``, ``ey`` and the orbit normal ``h`` in the inertial frame (docs/model.md E1).

    p = (cos node, sin node, 0), h = (sin i sin node, -sin i cos node, cos i), q = h x p,
    ex = cos w p + sin w q, ey = cos w q - sin w p (w = perigee argument).  Each of shape (3,).
    """
    ci, si = math.cos(field.inclination), math.sin(field.inclination)
    cn, sn = math.cos(field.node), math.sin(field.node)
    cw, sw = math.cos(field.perigee_argument), math.sin(field.perigee_argument)
    p = np.array([cn, sn, 0.0])
    h = np.array([si * sn, -si * cn, ci])
    q = np.cross(h, p)
    return cw * p + sw * q, cw * q - sw * p, h


def pack_field(field: Field) -> np.ndarray:
    """The field's entries (layout.N_FIELD,) of the packed parameters, in the order of layout.FIELD_NAMES.

    The axes ``ex``, ``ey`` and Z.h of :func:`field_axes`, sin and cos of the tilt, the pole phase and the
    terms (kappa0, kappa1, field_phase0, omega_e) of the field factor; the phases reduced into [-pi, pi].
    ``Field()`` (the paper's aligned dipole) gives kappa0 = 1 and kappa1 = +0.0: kappa = 1 exactly.

    Raises:
        TypeError: ``field`` is not a :class:`edt_gym.physics.params.Field`.
    """
    if not isinstance(field, Field):
        raise TypeError(f"field must be an edt_gym.physics.params.Field, got {type(field).__name__}")
    ex, ey, h = field_axes(field)
    values = {
        "ex_x": ex[0], "ex_y": ex[1], "ex_z": ex[2],
        "ey_x": ey[0], "ey_y": ey[1], "ey_z": ey[2],
        "h_z": h[2],
        "sin_tilt": math.sin(field.tilt),
        "cos_tilt": math.cos(field.tilt),
        "pole_phase": math.remainder(field.pole_phase, 2.0 * math.pi),
        "kappa0": math.cos(field.tilt) * math.cos(field.inclination),
        "kappa1": 0.0 - math.sin(field.tilt) * math.sin(field.inclination),  # +0.0 for the paper
        "field_phase0": math.remainder(field.pole_phase - field.node, 2.0 * math.pi),
        "omega_e": EARTH_ROTATION_RATE,
    }  # fmt: skip
    return np.array([values[name] for name in layout.FIELD_NAMES], dtype=np.float64)


def field_terms(field: Field) -> tuple[float, float, float, float]:
    """(kappa0, kappa1, field_phase0, omega_e) of kappa(t) = kappa0 + kappa1 sin(field_phase0 + omega_e t).

    The field factor's entries of :func:`pack_field` (the same floats), as a tuple.
    """
    f = pack_field(field)
    start = layout.P_KAPPA0 - layout.FIELD_START
    return (float(f[start]), float(f[start + 1]), float(f[start + 2]), float(f[start + 3]))
