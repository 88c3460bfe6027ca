"""Named layouts of the arrays the kernel, the environments and the controllers share (pure Python).

One place for every index: the plant state, the reference state, the currents and the kernel's
packed parameter vector.  The compiled code (``numba``) reads these module-level ints as
compile-time constants, so naming an index costs nothing.  Changing this file changes compiled
code: it is one of ``edt_gym._cache.COMPILED_MODULES``.

Plant state ``x`` (8,): [Rc, eta, theta1, theta2, dRc, deta, dtheta1, dtheta2] in m, rad, rad,
rad, m/s, rad/s, rad/s, rad/s (docs/model.md; the generalised coordinates q = x[:N_COORD] and
their rates x[N_COORD:]).  Reference state ``xM`` (4,): [thetaM1, thetaM2, dthetaM1, dthetaM2]
in rad and rad/s.  Currents ``u`` (2,): [I1, I2] in A.

Packed parameters (:data:`PARAM_NAMES`, built by :func:`edt_gym.physics.kernel.pack_params`): the 8
physical values of ``EDTParams.as_array()`` followed by constants derived from them, so that the
hot path has no divisions by parameters, then the field's entries (:data:`FIELD_NAMES`, built by
:func:`edt_gym.physics.field.pack_field`): the one copy of the field in the compiled code, read by
the Lorentz force (the field factor) and by the circuit (the EMF).  A richer model appends its own
entries to :data:`PARAM_NAMES` and gives their values in ``pack_params``; the kernel's tuple
builders follow the list.
"""

from __future__ import annotations

__all__ = [
    "CONTROLLED",
    "DETA",
    "DRC",
    "DTHETA1",
    "DTHETA2",
    "DTHETAM1",
    "DTHETAM2",
    "ETA",
    "FIELD_NAMES",
    "FIELD_START",
    "I1",
    "I2",
    "N_COORD",
    "N_CURRENT",
    "N_FIELD",
    "N_PACKED",
    "N_PHYSICAL",
    "N_REFERENCE",
    "N_STATE",
    "PARAM_INDEX",
    "PARAM_NAMES",
    "RC",
    "REFERENCE_NAMES",
    "STATE_NAMES",
    "THETA1",
    "THETA2",
    "THETAM1",
    "THETAM2",
]

# ------------------------------------------------------------ plant state
#: Names of the plant state's entries, in order.
STATE_NAMES = ("rc", "eta", "theta1", "theta2", "drc", "deta", "dtheta1", "dtheta2")
RC, ETA, THETA1, THETA2, DRC, DETA, DTHETA1, DTHETA2 = range(8)
N_STATE = 8
#: Number of generalised coordinates q (Rc, eta, theta1, theta2); their rates follow them.
N_COORD = 4
#: The controlled outputs (theta1, theta2) as a slice of the coordinates q, and of the state.
CONTROLLED = slice(THETA1, THETA2 + 1)

# -------------------------------------------------------- reference state
#: Names of the reference state's entries, in order.
REFERENCE_NAMES = ("thetam1", "thetam2", "dthetam1", "dthetam2")
THETAM1, THETAM2, DTHETAM1, DTHETAM2 = range(4)
N_REFERENCE = 4

# --------------------------------------------------------------- currents
I1, I2 = range(2)
N_CURRENT = 2

# ------------------------------------------------- packed parameter vector
#: Names of the field's entries of the packed parameter vector (its last ones), in order: everything the
#: compiled code knows of the field (docs/model.md E1), read by the Lorentz force and by the circuit alike.
FIELD_NAMES = (
    "ex_x",  # the model's planar x axis (eta = 0) in the inertial frame, X component
    "ex_y",
    "ex_z",
    "ey_x",  # the model's planar y axis in the inertial frame
    "ey_y",
    "ey_z",
    "h_z",  # Z.h = cos(inclination): the orbit normal's inertial Z component
    "sin_tilt",  # sin of the dipole's tilt from the Earth's axis
    "cos_tilt",
    "pole_phase",  # rad, the pole's right ascension at t = 0, reduced into [-pi, pi]
    "kappa0",  # cos(tilt) cos(inclination); 1 for the paper
    "kappa1",  # -sin(tilt) sin(inclination); 0 for the paper
    "field_phase0",  # rad, pole_phase - node, reduced into [-pi, pi]
    "omega_e",  # rad/s, the Earth's rotation rate
)
N_FIELD = len(FIELD_NAMES)
#: Names of the packed parameter vector's entries, in order (units: kg, m, m^3/s^2, T m^3, then derived).
PARAM_NAMES = (
    # EDTParams.as_array()
    "m0",  # kg, mother satellite
    "m1",  # kg, subsatellite 1
    "m2",  # kg, subsatellite 2
    "l1",  # m, tether 1
    "l2",  # m, tether 2
    "mu",  # m^3/s^2, Earth's gravitational parameter
    "mu_m",  # T m^3, Earth's magnetic dipole strength
    "earth_radius",  # m
    # derived
    "inv_mt",  # 1/kg, 1 / M
    "r01",  # (m1 + m2) / M
    "r0m",  # m0 / M
    "r2m",  # m2 / M
    "r3m",  # (m0 + m1) / M
    "a11",  # kg m^2, m0 (m1 + m2) l1^2 / M
    "a22",  # kg m^2, m2 (m0 + m1) l2^2 / M
    "a12c",  # kg m^2, m0 m2 l1 l2 / M (A12 / cos theta2)
    "mu_m0",  # m^3 kg/s^2, mu m0
    "mu_m1",  # mu m1
    "mu_m2",  # mu m2
    "half_l1",  # m, l1 / 2
    "half_l2",  # m, l2 / 2
    # the field (docs/model.md E1; edt_gym.physics.field.pack_field): the orbit plane's axes in the inertial
    # frame, the geomagnetic pole and the field factor kappa(t) = kappa0 + kappa1 sin(field_phase0 + omega_e t)
    *FIELD_NAMES,
)
N_PHYSICAL = 8
N_PACKED = len(PARAM_NAMES)
#: Index of the field's first entry: the field's entries are ``PARAM_NAMES[FIELD_START:]``.
FIELD_START = N_PACKED - N_FIELD
#: Index of each packed parameter by name.
PARAM_INDEX = {name: k for k, name in enumerate(PARAM_NAMES)}

# Indices of the packed parameters as compile-time constants for the kernel (P_<NAME>), checked against
# PARAM_NAMES below so that the two cannot drift apart.
(
    P_M0, P_M1, P_M2, P_L1, P_L2, P_MU, P_MU_M, P_EARTH_RADIUS,
    P_INV_MT, P_R01, P_R0M, P_R2M, P_R3M, P_A11, P_A22, P_A12C, P_MU_M0, P_MU_M1, P_MU_M2, P_HALF_L1, P_HALF_L2,
    P_EX_X, P_EX_Y, P_EX_Z, P_EY_X, P_EY_Y, P_EY_Z, P_H_Z, P_SIN_TILT, P_COS_TILT, P_POLE_PHASE,
    P_KAPPA0, P_KAPPA1, P_FIELD_PHASE0, P_OMEGA_E,
) = range(N_PACKED)  # fmt: skip
for _name, _k in PARAM_INDEX.items():
    if globals()[f"P_{_name.upper()}"] != _k:  # pragma: no cover (an edit of the list without the names)
        raise ImportError(f"edt_gym.physics.layout: P_{_name.upper()} does not match PARAM_NAMES")
del _name, _k

# ------------------------------------------------ 3-D plant state (docs/model.md E4)
# The out-of-plane model (edt_gym.physics.out_of_plane) adds the tethers' elevations phi1, phi2 out of the orbit
# plane (rad, positive toward the orbit normal h): q = [Rc, eta, theta1, theta2, phi1, phi2], x = [q, dq/dt].
# The planar names above keep their meaning; the first four coordinates sit at the same indices, the rates move.
#: Names of the 3-D plant state's entries, in order (m, rad, rad, rad, rad, rad, then their rates).
STATE3D_NAMES = (
    "rc", "eta", "theta1", "theta2", "phi1", "phi2",
    "drc", "deta", "dtheta1", "dtheta2", "dphi1", "dphi2",
)  # fmt: skip
#: Number of 3-D generalised coordinates and of 3-D state entries.
N_COORD3D = 6
N_STATE3D = 12
#: Indices of the out-of-plane angles and of every rate in the 3-D state.
PHI1, PHI2 = 4, 5
DRC3D, DETA3D, DTHETA1_3D, DTHETA2_3D, DPHI1, DPHI2 = range(6, 12)
#: The tethers' elevations (phi1, phi2) as a slice of the 3-D coordinates, and of the 3-D state.
OUT_OF_PLANE = slice(PHI1, PHI2 + 1)
__all__ += [
    "DETA3D",
    "DPHI1",
    "DPHI2",
    "DRC3D",
    "DTHETA1_3D",
    "DTHETA2_3D",
    "N_COORD3D",
    "N_STATE3D",
    "OUT_OF_PLANE",
    "PHI1",
    "PHI2",
    "STATE3D_NAMES",
]
if STATE3D_NAMES.index("dphi2") != DPHI2 or STATE3D_NAMES[N_COORD3D + RC] != "drc":  # pragma: no cover
    raise ImportError("edt_gym.physics.layout: the 3-D state's indices do not match STATE3D_NAMES")
