"""The tether circuit of the realistic model: motional EMF, supplies and current bounds (docs/model.md E2, E3).

Compiled scalar functions (numba, SI units: m, s, rad, V, A, ohm, W) and a
batched numpy front end, :class:`CircuitModel`.  No gymnasium here.

* **E1** (:class:`edt_gym.physics.params.Field`, :mod:`edt_gym.physics.field`): the field's geometry
  reaches the compiled code once, as the field entries of the kernel's packed parameters
  (:func:`edt_gym.physics.field.pack_field`); the EMF reads the field factor kappa(t)
  (:func:`edt_gym.physics.kernel.field_factor`, the Lorentz force's) and the pole N(t)
  (:func:`pole_direction`) from them.
* **E2** (:class:`edt_gym.physics.params.Circuit`): the motional EMF of each straight
  tether, EMF_k = integral ((v - v_pl) x B) . dl with v_pl = omega_E Z x r,
  by docs/model.md's in-plane reduction (with n = e x h, B_in = B - (B.h) h,
  w = (omega_E Z x r).h)

      ((v - v_pl) x B) . e = -(B.h) (v - omega_E cos i (h x r)) . n - w (B_in . n)

  integrated by 8-point Gauss-Legendre quadrature (the integrand is analytic
  along the tether, its nearest singularity r = 0 lies ~2 r / l tether
  half-lengths away: for l = 50 km at r > 6400 km the rule's error is below
  1e-20 relative); the resistance R = resistivity l / area; the interval of
  currents whose supply power P = R I^2 - EMF I stays <= max_power,
  [(EMF - d) / (2 R), (EMF + d) / (2 R)], d = sqrt(EMF^2 + 4 R max_power)
  (:func:`power_interval`, evaluated without cancellation), intersected with
  [-I_max, I_max].
* **E3** (``Circuit.plasma``): |I_k| <= I_max min(1, N_e(h_k) / N_e(h_ref)),
  h_k the altitude of tether k's midpoint above R_E, N_e interpolated
  log-linearly in the shipped profile ``edt_gym/physics/data/electron_density.csv``
  (:func:`load_electron_density`; beyond the table's ends the end values are
  held).  An engineering bound, not a plasma-contactor model.

The state is the plant's ``x = [Rc, eta, theta1, theta2, dRc, deta, dtheta1,
dtheta2]``; the satellites' planar inertial positions are docs/model.md's
P_k = Rc (cos eta, sin eta) + rho_k and their velocities the time derivatives
of those (rigid straight tethers: position and velocity linear along each).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numba as nb
import numpy as np

from edt_gym.physics import kernel, layout
from edt_gym.physics.kernel import sincos
from edt_gym.physics.params import Circuit, EDTParams, Field, plant_arguments
from edt_gym.physics.validation import real

__all__ = [
    "DENSITY_COLUMNS",
    "N_CIRCUIT",
    "CircuitModel",
    "DensityProfile",
    "circuit_batch",
    "circuit_row",
    "electron_density",
    "load_electron_density",
    "pack_circuit",
    "pole_direction",
    "power_interval",
    "project_current",
    "satellite_motion",
    "supply_power",
    "tether_emf",
]

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
_INLINE = {**_JIT, "inline": "always"}  # inlined into their callers (the transition's rows; no array increfs)


# ------------------------------------------------------------------ the field along the tethers (E1)
@nb.njit(**_INLINE)
def pole_direction(t: float, prms: np.ndarray, j: int) -> tuple[float, float, float]:
    """The geomagnetic north pole N(t) (unit vector, inertial frame X, Y, Z) at time ``t`` (s).

    ``prms[j]``: the packed parameters (their field entries, :func:`edt_gym.physics.field.pack_field`).
    """
    sa, ca = sincos(prms[j, layout.P_POLE_PHASE] + prms[j, layout.P_OMEGA_E] * t)
    sb = prms[j, layout.P_SIN_TILT]
    return sb * ca, sb * sa, prms[j, layout.P_COS_TILT]


# ------------------------------------------------------------------ packed circuit (E2, E3)
C_RESISTIVITY = 0  # ohm m
C_AREA = 1  # m^2
C_MAX_POWER = 2  # W (inf: unlimited)
C_COROTATION = 3  # 1.0: plasma co-rotates with the Earth, 0.0: v_pl = 0
C_PLASMA = 4  # 1.0: E3's density bound
C_LOG_NE_REF = 5  # ln N_e(reference_altitude), ln(m^-3)
N_CIRCUIT = 6

#: Header of the electron-density table.
DENSITY_COLUMNS = ("altitude_km", "electron_density_m3")


class DensityProfile(NamedTuple):
    """An electron-density profile: altitudes (m, strictly increasing) and densities (m^-3, positive), each (K,)."""

    altitude: np.ndarray
    density: np.ndarray


def _check_profile(altitude: np.ndarray, density: np.ndarray, source: str) -> DensityProfile:
    alt = np.ascontiguousarray(altitude, dtype=np.float64)
    ne = np.ascontiguousarray(density, dtype=np.float64)
    if alt.ndim != 1 or alt.shape != ne.shape or alt.size < 2:
        raise ValueError(f"{source}: need two columns of equal length >= 2, got shapes {alt.shape} and {ne.shape}")
    if not (np.isfinite(alt).all() and (np.diff(alt) > 0.0).all()):
        raise ValueError(f"{source}: altitudes must be finite and strictly increasing")
    if not (np.isfinite(ne).all() and (ne > 0.0).all()):
        raise ValueError(f"{source}: electron densities must be finite and positive")
    return DensityProfile(alt, ne)


def load_electron_density(path: str | Path | None = None) -> DensityProfile:
    """Read an electron-density table (CSV, header ``altitude_km,electron_density_m3``) into SI units.

    ``path`` defaults to the package's ``edt_gym/physics/data/electron_density.csv`` (source and processing in
    ``edt_gym/physics/data/README.md``).  A plain-text parse (no code from the file runs).

    Raises:
        FileNotFoundError: no such file.
        ValueError: wrong header, unparsable numbers, altitudes not strictly increasing, densities not
            finite and positive, fewer than two rows.
    """
    if path is None:
        source = resources.files("edt_gym.physics") / "data" / "electron_density.csv"
        if not source.is_file():
            raise FileNotFoundError(f"the electron-density table {source} is missing from the installation")
        text = source.read_text(encoding="utf-8")
        name = "edt_gym/physics/data/electron_density.csv"
    else:
        name = str(path)
        text = Path(path).read_text(encoding="utf-8")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines or tuple(c.strip() for c in lines[0].split(",")) != DENSITY_COLUMNS:
        raise ValueError(f"{name}: the header must be {','.join(DENSITY_COLUMNS)}")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != 2:
            raise ValueError(f"{name}: row {number} must have 2 columns, got {len(cells)}")
        try:
            rows.append((float(cells[0]), float(cells[1])))
        except ValueError:
            raise ValueError(f"{name}: row {number} is not two numbers: {line!r}") from None
    table = np.array(rows, dtype=np.float64).reshape(-1, 2)
    return _check_profile(1000.0 * table[:, 0], table[:, 1], name)


@nb.njit(**_INLINE)
def interpolate(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """Piecewise-linear interpolation of (xp, fp) at x, the end values held beyond them (numpy.interp's values).

    ``xp`` strictly increasing, K >= 2 entries; a bisection, written out so that it inlines into the
    transition (no library call on shared arrays).
    """
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return fp[lo] + (fp[hi] - fp[lo]) * ((x - xp[lo]) / (xp[hi] - xp[lo]))


@nb.njit(**_JIT)
def electron_density(altitude: float, table_altitude: np.ndarray, table_log_density: np.ndarray) -> float:
    """N_e (m^-3) at ``altitude`` (m), log-linear between the table's rows, the end values held beyond them."""
    return math.exp(interpolate(altitude, table_altitude, table_log_density))


def pack_circuit(
    circuit: Circuit | None, profile: DensityProfile | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Packed circuit vector (N_CIRCUIT,) and the density table (altitudes m, ln N_e), each (K,).

    ``circuit`` None is the paper's actuator: no power limit and no plasma bound (the EMF is still computed,
    with co-rotation).  ``profile`` (only used when ``circuit.plasma``) defaults to the shipped table.
    """
    if circuit is None:
        circuit = Circuit()
    if not isinstance(circuit, Circuit):
        raise TypeError(f"circuit must be an edt_gym.physics.params.Circuit or None, got {type(circuit).__name__}")
    out = np.empty(N_CIRCUIT)
    out[C_RESISTIVITY] = circuit.resistivity
    out[C_AREA] = circuit.area
    out[C_MAX_POWER] = circuit.max_power
    out[C_COROTATION] = 1.0 if circuit.corotation else 0.0
    out[C_PLASMA] = 1.0 if circuit.plasma else 0.0
    if circuit.plasma:
        if profile is None:
            profile = load_electron_density()
        profile = _check_profile(profile.altitude, profile.density, "profile")
        alt = profile.altitude.copy()
        log_ne = np.log(profile.density)
        out[C_LOG_NE_REF] = math.log(electron_density(circuit.reference_altitude, alt, log_ne))
    else:
        alt = np.array([0.0, 1.0])
        log_ne = np.zeros(2)
        out[C_LOG_NE_REF] = 0.0
    return out, alt, log_ne


# ------------------------------------------------------------------ kinematics and EMF (E2)
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


@nb.njit(**_INLINE)
def satellite_motion(x0, x1, x2, x3, x4, x5, x6, x7, m0, m1, m2, l1, l2):
    """Planar inertial positions and velocities of the three satellites and the tether unit vectors.

    State x0..x7 = (Rc, eta, theta1, theta2, dRc, deta, dtheta1, dtheta2) (m, rad, m/s, rad/s), masses (kg),
    tether lengths (m).  P_k = Rc (cos eta, sin eta) + rho_k (docs/model.md) and V_k = dP_k/dt.  Returns 16 floats:
    p0x, p0y, p1x, p1y, p2x, p2y (m), v0x, v0y, v1x, v1y, v2x, v2y (m/s), e1x, e1y, e2x, e2y.
    """
    inv_m = 1.0 / (m0 + m1 + m2)
    k1 = (m1 + m2) * l1 * inv_m
    k2 = m2 * l2 * inv_m
    w1 = x5 + x6
    w2 = w1 + x7
    se, ce = sincos(x1)
    s1, c1 = sincos(x1 + x2)
    s2, c2 = sincos(x1 + x2 + x3)
    p0x = x0 * ce - (k1 * c1 + k2 * c2)
    p0y = x0 * se - (k1 * s1 + k2 * s2)
    v0x = x4 * ce - x0 * x5 * se + (k1 * w1 * s1 + k2 * w2 * s2)
    v0y = x4 * se + x0 * x5 * ce - (k1 * w1 * c1 + k2 * w2 * c2)
    p1x = p0x + l1 * c1
    p1y = p0y + l1 * s1
    v1x = v0x - l1 * w1 * s1
    v1y = v0y + l1 * w1 * c1
    p2x = p1x + l2 * c2
    p2y = p1y + l2 * s2
    v2x = v1x - l2 * w2 * s2
    v2y = v1y + l2 * w2 * c2
    return (p0x, p0y, p1x, p1y, p2x, p2y, v0x, v0y, v1x, v1y, v2x, v2y, c1, s1, c2, s2)


@nb.njit(**_INLINE)
def tether_emf(ax, ay, vax, vay, vbx, vby, ex, ey, length, t, prms, j, mu_m, corotation):
    """Motional EMF (V) of a straight tether from planar point a (m) along unit vector e for ``length`` m.

    Its ends move with velocities v_a, v_b (m/s; linear in between).  Positive drives current along e.
    docs/model.md E2's in-plane reduction, 8-point Gauss-Legendre along the tether; ``corotation``: the plasma
    moves with v_pl = omega_E Z x r (else v_pl = 0); ``mu_m`` in T m^3; ``prms[j]`` the packed parameters,
    whose field entries (:func:`edt_gym.physics.field.pack_field`) give the field along the tether.
    """
    kappa = kernel.field_factor(t, kernel.param_row(prms, j))
    nlx, nly, nlz = pole_direction(t, prms, j)
    # Earth's moment m = -N, its in-plane components along ex, ey
    mx = -(nlx * prms[j, layout.P_EX_X] + nly * prms[j, layout.P_EX_Y] + nlz * prms[j, layout.P_EX_Z])
    my = -(nlx * prms[j, layout.P_EY_X] + nly * prms[j, layout.P_EY_Y] + nlz * prms[j, layout.P_EY_Z])
    om = prms[j, layout.P_OMEGA_E] if corotation else 0.0
    zx = prms[j, layout.P_EX_Z]  # Z.ex
    zy = prms[j, layout.P_EY_Z]  # Z.ey
    zh = prms[j, layout.P_H_Z]  # Z.h = cos i
    nx = ey  # n = e x h
    ny = -ex
    mn = mx * nx + my * ny
    dvx = vbx - vax
    dvy = vby - vay
    acc = 0.0
    for q in range(_GL_NODES.shape[0]):
        frac = 0.5 * (1.0 + _GL_NODES[q])
        s = length * frac
        rx = ax + s * ex
        ry = ay + s * ey
        vx = vax + frac * dvx
        vy = vay + frac * dvy
        r2 = rx * rx + ry * ry
        ir3 = 1.0 / (r2 * math.sqrt(r2))
        bh = kappa * mu_m * ir3
        # (v - omega_E cos i (h x r)) . n, h x r = (-ry, rx)
        vn = vx * nx + vy * ny - om * zh * (rx * ny - ry * nx)
        w = om * (ry * zx - rx * zy)  # (omega_E Z x r) . h
        bn = mu_m * ir3 * (3.0 * (mx * rx + my * ry) * (rx * nx + ry * ny) / r2 - mn)
        acc += _GL_WEIGHTS[q] * (-bh * vn - w * bn)
    return 0.5 * length * acc


# ------------------------------------------------------------------ supplies and bounds (E2, E3)
@nb.njit(**_JIT)
def power_interval(emf: float, resistance: float, max_power: float) -> tuple[float, float]:
    """Currents (A) whose supply power R I^2 - EMF I is <= ``max_power`` (W): (lo, hi) (docs/model.md E2).

    The roots (EMF -+ d) / (2 R), d = sqrt(EMF^2 + 4 R max_power); the one of EMF's sign as written, the
    other as -2 max_power / (EMF + sign(EMF) d) (their product is -max_power / R), free of cancellation.
    ``max_power = inf`` gives (-inf, inf).
    """
    if max_power == math.inf:
        return -math.inf, math.inf
    d = math.sqrt(emf * emf + 4.0 * resistance * max_power)
    s = emf + d if emf >= 0.0 else emf - d
    if s == 0.0:
        return 0.0, 0.0
    big = s / (2.0 * resistance)
    small = -2.0 * max_power / s
    return min(big, small), max(big, small)


@nb.njit(**_JIT)
def supply_power(current: float, emf: float, resistance: float) -> float:
    """Power the supply delivers (W) at ``current`` (A): P = V I = R I^2 - EMF I (negative: generating)."""
    return resistance * current * current - emf * current


@nb.njit(**_JIT)
def project_current(command: float, lo: float, hi: float) -> float:
    """The current applied for a commanded one: its projection onto [lo, hi] (A)."""
    return min(max(command, lo), hi)


@nb.njit(**_INLINE)
def circuit_row(x0, x1, x2, x3, x4, x5, x6, x7, t, prms, j, circ, alt, log_ne, imax):
    """EMFs (V) and feasible currents (A) of both tethers: (emf1, emf2, lo1, hi1, lo2, hi2).

    State x0..x7 (SI) at time ``t`` (s); ``prms[j]`` the packed parameters (masses kg, lengths m, mu_m T m^3,
    the Earth's radius m and the field, layout.PARAM_NAMES); ``circ`` the packed circuit with its density
    table ``alt`` (m), ``log_ne``; ``imax`` the current limit (A).  Per tether: the power interval
    (:func:`power_interval`) intersected with [-I_k, I_k], I_k = ``imax`` or, with E3,
    imax min(1, N_e(h_k) / N_e(h_ref)), h_k = |midpoint| - R_E.  The interval always contains 0.
    """
    l1 = prms[j, layout.P_L1]
    l2 = prms[j, layout.P_L2]
    mu_m = prms[j, layout.P_MU_M]
    p0x, p0y, p1x, p1y, p2x, p2y, v0x, v0y, v1x, v1y, v2x, v2y, e1x, e1y, e2x, e2y = satellite_motion(
        x0, x1, x2, x3, x4, x5, x6, x7, prms[j, layout.P_M0], prms[j, layout.P_M1], prms[j, layout.P_M2], l1, l2
    )
    corot = circ[C_COROTATION] != 0.0
    emf1 = tether_emf(p0x, p0y, v0x, v0y, v1x, v1y, e1x, e1y, l1, t, prms, j, mu_m, corot)
    emf2 = tether_emf(p1x, p1y, v1x, v1y, v2x, v2y, e2x, e2y, l2, t, prms, j, mu_m, corot)
    r1 = math.sqrt(0.25 * ((p0x + p1x) ** 2 + (p0y + p1y) ** 2))
    r2 = math.sqrt(0.25 * ((p1x + p2x) ** 2 + (p1y + p2y) ** 2))
    return feasible_currents(emf1, emf2, r1, r2, l1, l2, prms[j, layout.P_EARTH_RADIUS], circ, alt, log_ne, imax)


@nb.njit(**_INLINE)
def feasible_currents(emf1, emf2, r1, r2, l1, l2, earth_radius, circ, alt, log_ne, imax):
    """(emf1, emf2, lo1, hi1, lo2, hi2): each tether's power interval (:func:`power_interval`, EMF ``emf_k`` V,
    length ``l_k`` m) intersected with [-I_k, I_k], I_k = ``imax`` or, with E3, imax min(1, N_e(h_k) / N_e(h_ref))
    at the altitude h_k = ``r_k`` - ``earth_radius`` of the tether's midpoint (m).  The one copy of E2/E3's bounds
    for the planar and the out-of-plane tethers."""
    lim1 = imax
    lim2 = imax
    if circ[C_PLASMA] != 0.0:
        ref = circ[C_LOG_NE_REF]
        lim1 = imax * min(1.0, math.exp(interpolate(r1 - earth_radius, alt, log_ne) - ref))
        lim2 = imax * min(1.0, math.exp(interpolate(r2 - earth_radius, alt, log_ne) - ref))
    lo1, hi1 = power_interval(emf1, circ[C_RESISTIVITY] * l1 / circ[C_AREA], circ[C_MAX_POWER])
    lo2, hi2 = power_interval(emf2, circ[C_RESISTIVITY] * l2 / circ[C_AREA], circ[C_MAX_POWER])
    return emf1, emf2, max(lo1, -lim1), min(hi1, lim1), max(lo2, -lim2), min(hi2, lim2)


@nb.njit(**_JIT)
def circuit_batch(xs, ts, prms, circ, alt, log_ne, max_current, emf, lo, hi):
    """:func:`circuit_row` for states ``xs`` (N, 8) at times ``ts`` (N,) into ``emf``, ``lo``, ``hi`` (N, 2).

    ``prms`` (1, N_PACKED): the packed parameters of every state (edt_gym.physics.kernel.pack_params).
    """
    for i in range(xs.shape[0]):
        emf[i, 0], emf[i, 1], lo[i, 0], hi[i, 0], lo[i, 1], hi[i, 1] = circuit_row(
            xs[i, 0], xs[i, 1], xs[i, 2], xs[i, 3], xs[i, 4], xs[i, 5], xs[i, 6], xs[i, 7], ts[i],
            prms, 0, circ, alt, log_ne, max_current,
        )  # fmt: skip


# ------------------------------------------------------------------ batched front end
def _as_states(x: object) -> tuple[np.ndarray, bool]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 8:
        return np.ascontiguousarray(arr.reshape(1, 8)), True
    if arr.ndim == 2 and arr.shape[1] == 8:
        return np.ascontiguousarray(arr), False
    raise ValueError(f"x must have shape (8,) or (N, 8), got {arr.shape}")


def _as_times(t: object, n: int) -> np.ndarray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, n)):
        raise ValueError(f"t must be a scalar or have shape ({n},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("t must be finite")
    return np.ascontiguousarray(np.broadcast_to(arr.reshape(-1) if arr.ndim else arr, (n,)))


class CircuitModel:
    """Field factor, EMFs, supply powers and current bounds of docs/model.md E1-E3, batched.

    Args:
        params: the physical parameters (default: the paper's).
        field: E1 geometry (default ``Field()``: the paper's aligned dipole, kappa = 1).
        circuit: E2/E3 circuit (None: the paper's actuator, bounds [-I_max, I_max]; EMFs still computed with
            co-rotation and the default conductor).
        profile: electron-density table for E3 (default: the shipped one, read only if ``circuit.plasma``).

    States ``x`` are (8,) or (N, 8), times ``t`` (s) a scalar or (N,); results have the batch shape.
    """

    def __init__(
        self,
        params: EDTParams | None = None,
        field: Field | None = None,
        circuit: Circuit | None = None,
        profile: DensityProfile | None = None,
    ) -> None:
        params, field, circuit = plant_arguments(params, field, circuit)
        self.params = params
        self.field = field
        self.circuit = circuit
        self._prm = kernel.pack_params(params.as_array(), field).reshape(1, layout.N_PACKED)
        self._circ, self._alt, self._log_ne = pack_circuit(circuit, profile)

    def __repr__(self) -> str:
        return f"CircuitModel(params={self.params!r}, field={self.field!r}, circuit={self.circuit!r})"

    @property
    def resistances(self) -> np.ndarray:
        """R_k = resistivity l_k / area (ohm), shape (2,) (default conductor when ``circuit`` is None)."""
        c = self.circuit if self.circuit is not None else Circuit()
        return np.array([c.resistance(self.params.l1), c.resistance(self.params.l2)])

    def field_factor(self, t: float | np.ndarray) -> float | np.ndarray:
        """kappa(t) (docs/model.md E1: B.h = kappa mu_m / r^3) at time(s) ``t`` (s), scalar or (N,): a float or (N,).

        1.0 for the paper's aligned dipole (:func:`edt_gym.physics.kernel.field_factor`, the one formula).
        """
        ts = np.asarray(t, dtype=np.float64)
        if ts.ndim > 1:
            raise ValueError(f"t must be a scalar or have shape (N,), got {ts.shape}")
        flat = np.ascontiguousarray(ts.reshape(-1))
        out = np.empty(flat.shape[0])
        kernel.field_factor_rows(flat, self._prm, out)
        return float(out[0]) if ts.ndim == 0 else out

    def field_phase(self, t: float | np.ndarray) -> float | np.ndarray:
        """a(t) - node (rad, wrapped into (-pi, pi]): with tilt and inclination it determines kappa(t)."""
        ts = np.asarray(t, dtype=np.float64)
        phase = self._prm[0, layout.P_FIELD_PHASE0] + self._prm[0, layout.P_OMEGA_E] * ts
        wrapped = np.pi - np.mod(np.pi - phase, 2.0 * np.pi)
        return float(wrapped) if ts.ndim == 0 else wrapped

    def equivalent_time(self, phase: float | np.ndarray) -> float | np.ndarray:
        """A time t in [0, 2 pi / omega_E) (s) with ``field_phase(t) = phase`` (rad).

        kappa(t), the pole N(t) and so the EMF are periodic in t with the sidereal day 2 pi / omega_E, so a
        controller that sees the field phase (not the clock) evaluates the field exactly at this t.
        """
        ph = np.asarray(phase, dtype=np.float64)
        t = np.mod(ph - self._prm[0, layout.P_FIELD_PHASE0], 2.0 * np.pi) / self._prm[0, layout.P_OMEGA_E]
        return float(t) if ph.ndim == 0 else t

    def emf(self, x: np.ndarray, t: float | np.ndarray = 0.0) -> np.ndarray:
        """EMFs (V) of the two tethers, (2,) or (N, 2); positive drives current along e_k."""
        return self.bounds_and_emf(x, t, math.inf)[2]

    def bounds_and_emf(
        self, x: np.ndarray, t: float | np.ndarray, max_current: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lo, hi, emf): feasible currents (A) and EMFs (V), each (2,) or (N, 2)."""
        real("max_current", max_current, gt=0.0, unit="A", why="math.inf allowed", finite=False)
        xs, single = _as_states(x)
        n = xs.shape[0]
        lo, hi, emf = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        ts = _as_times(t, n)
        circuit_batch(xs, ts, self._prm, self._circ, self._alt, self._log_ne, float(max_current), emf, lo, hi)
        return (lo[0], hi[0], emf[0]) if single else (lo, hi, emf)

    def current_bounds(self, x: np.ndarray, t: float | np.ndarray, max_current: float) -> tuple[np.ndarray, np.ndarray]:
        """Feasible current intervals (lo, hi) in A, each (2,) or (N, 2) (docs/model.md E2, E3)."""
        lo, hi, _emf = self.bounds_and_emf(x, t, max_current)
        return lo, hi

    def supply_power(self, x: np.ndarray, t: float | np.ndarray, currents: np.ndarray) -> np.ndarray:
        """Power the supplies deliver (W), R I^2 - EMF I, for currents (A) (2,) or (N, 2)."""
        emf = self.emf(x, t)
        u = np.asarray(currents, dtype=np.float64)
        if u.shape[-1:] != (2,):
            raise ValueError(f"currents must have shape (2,) or (N, 2), got {u.shape}")
        return self.resistances * u * u - emf * u

    def project(self, x: np.ndarray, t: float | np.ndarray, command: np.ndarray, max_current: float) -> np.ndarray:
        """The applied currents (A): the commanded ones projected onto the feasible intervals."""
        lo, hi = self.current_bounds(x, t, max_current)
        return np.minimum(np.maximum(np.asarray(command, dtype=np.float64), lo), hi)
