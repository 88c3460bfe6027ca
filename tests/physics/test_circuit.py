"""edt_gym.physics.circuit (docs/model.md E1-E3) against independent computations.

The EMF is recomputed here by plain 3-D vector algebra: the orbit plane rotated
into the inertial frame by R3(node) R1(i) R3(perigee argument), the satellites'
velocities by complex-step differentiation of their positions, the full tilted
dipole B = mu_m (3 (m.r^) r^ - m) / r^3 and v_pl = omega_E Z x r, and 48-point
Gauss-Legendre quadrature of ((v - v_pl) x B) . e along each tether -- no
in-plane reduction, no shared code with the module.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from edt_gym.physics.circuit import (
    CircuitModel,
    DensityProfile,
    electron_density,
    interpolate,
    load_electron_density,
    power_interval,
    supply_power,
)
from edt_gym.physics.field import field_terms
from edt_gym.physics.params import EARTH_ROTATION_RATE, REFERENCE_TILT, Circuit, EDTParams, Field, dipole_tilt

OMEGA_E = 7.2921159e-5  # rad/s, docs/model.md E1
PAPER_X0 = np.array([6.6e6, 0.0, math.pi, 0.2, 0.0, 1.28994e-3, 0.0, 0.0])


def _rot3(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot1(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _frame(field: Field) -> np.ndarray:
    """Columns: the orbit plane's x, y axes and its normal in the inertial frame (classical 3-1-3 rotation)."""
    return _rot3(field.node) @ _rot1(field.inclination) @ _rot3(field.perigee_argument)


def _planar_positions(q: np.ndarray, p: EDTParams) -> np.ndarray:
    """P0, P1, P2 (3, 2) in the orbit plane from q = (Rc, eta, theta1, theta2); works on complex q."""
    rc, eta, th1, th2 = q
    mt = p.m0 + p.m1 + p.m2
    e1 = np.array([np.cos(eta + th1), np.sin(eta + th1)])
    e2 = np.array([np.cos(eta + th1 + th2), np.sin(eta + th1 + th2)])
    p0 = rc * np.array([np.cos(eta), np.sin(eta)]) - ((p.m1 + p.m2) * p.l1 * e1 + p.m2 * p.l2 * e2) / mt
    p1 = p0 + p.l1 * e1
    return np.array([p0, p1, p1 + p.l2 * e2])


def _planar_velocities(x: np.ndarray, p: EDTParams) -> np.ndarray:
    """dP_k/dt (3, 2) by complex-step differentiation along q' = x[4:] (exact to rounding)."""
    step = 1e-30
    return np.imag(_planar_positions(x[:4] + 1j * step * x[4:], p)) / step


def _dipole(r: np.ndarray, t: float, field: Field, mu_m: float) -> np.ndarray:
    """B (T) of the tilted dipole at inertial points r (K, 3)."""
    a = field.pole_phase + OMEGA_E * t
    north = np.array([math.sin(field.tilt) * math.cos(a), math.sin(field.tilt) * math.sin(a), math.cos(field.tilt)])
    m = -north
    rn = np.linalg.norm(r, axis=1, keepdims=True)
    rh = r / rn
    return mu_m / rn**3 * (3.0 * (rh @ m)[:, None] * rh - m)


def _emf_3d(x: np.ndarray, t: float, field: Field, p: EDTParams, corotation: bool) -> np.ndarray:
    """EMF of each tether (V) by 3-D vector algebra and 48-point Gauss-Legendre quadrature."""
    frame = _frame(field)
    pos = _planar_positions(x[:4], p) @ frame[:, :2].T  # (3, 3) inertial
    vel = _planar_velocities(x, p) @ frame[:, :2].T
    nodes, weights = np.polynomial.legendre.leggauss(48)
    frac = 0.5 * (nodes + 1.0)[:, None]
    out = np.empty(2)
    for k, length in enumerate((p.l1, p.l2)):
        r = pos[k] + frac * (pos[k + 1] - pos[k])
        v = vel[k] + frac * (vel[k + 1] - vel[k])
        v_pl = OMEGA_E * np.cross(np.array([0.0, 0.0, 1.0]), r) if corotation else 0.0
        e = (pos[k + 1] - pos[k]) / length
        integrand = np.cross(v - v_pl, _dipole(r, t, field, p.mu_m)) @ e
        out[k] = 0.5 * length * np.sum(weights * integrand)
    return out


def _random_field(rng: np.random.Generator) -> Field:
    return Field(
        inclination=rng.uniform(0.0, math.pi),
        node=rng.uniform(-math.pi, math.pi),
        perigee_argument=rng.uniform(-math.pi, math.pi),
        tilt=rng.uniform(0.0, math.pi),
        pole_phase=rng.uniform(-math.pi, math.pi),
    )


def _random_state(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [
            rng.uniform(6.8e6, 9.9e6),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(0.0, 2.0 * math.pi),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(-1500.0, 1500.0),
            rng.uniform(0.6e-3, 1.4e-3),
            rng.uniform(-3e-3, 3e-3),
            rng.uniform(-3e-3, 3e-3),
        ]
    )


# ------------------------------------------------------------------ E1: the field
def test_earth_rotation_rate_and_reference_tilt():
    assert EARTH_ROTATION_RATE == OMEGA_E
    # IGRF-14, 2025.0: g10 = -29350.0, g11 = -1410.3, h11 = 4545.5 nT
    b0 = math.sqrt(29350.0**2 + 1410.3**2 + 4545.5**2)
    assert REFERENCE_TILT == pytest.approx(math.acos(29350.0 / b0), rel=1e-15)
    assert math.degrees(REFERENCE_TILT) == pytest.approx(9.21, abs=0.01)
    assert math.degrees(dipole_tilt(-29404.8, -1450.9, 4652.5)) == pytest.approx(9.41, abs=0.01)  # IGRF-13 2020


def test_paper_field_factor_is_exactly_one():
    model = CircuitModel()
    t = np.random.default_rng(0).uniform(0.0, 1e6, 50)
    assert np.array_equal(model.field_factor(t), np.ones(50))
    assert model.field_factor(123.0) == 1.0


@pytest.mark.parametrize("seed", range(5))
def test_field_along_normal_is_kappa_mu_over_r_cubed(seed):
    rng = np.random.default_rng(seed)
    field = _random_field(rng)
    model = CircuitModel(field=field)
    frame = _frame(field)
    for _ in range(20):
        t = rng.uniform(0.0, 2e5)
        radius = rng.uniform(6.4e6, 2e7)
        angle = rng.uniform(-math.pi, math.pi)
        r = radius * (math.cos(angle) * frame[:, 0] + math.sin(angle) * frame[:, 1])
        b_h = _dipole(r[None, :], t, field, model.params.mu_m)[0] @ frame[:, 2]
        assert model.field_factor(t) * model.params.mu_m / radius**3 == pytest.approx(b_h, rel=1e-12, abs=1e-20)


def test_field_terms():
    assert field_terms(Field()) == (1.0, 0.0, 0.0, OMEGA_E)
    k0, k1, phase0, omega = field_terms(Field(inclination=0.5, tilt=0.1, node=0.3, pole_phase=7.0))
    assert (k0, k1) == (math.cos(0.1) * math.cos(0.5), -math.sin(0.1) * math.sin(0.5))
    assert phase0 == pytest.approx(7.0 - 0.3 - 2.0 * math.pi, abs=1e-15) and omega == OMEGA_E


def test_field_factor_varies_only_with_tilt_and_inclination():
    assert Field().is_paper and not Field().kappa_varies
    assert not Field(inclination=0.5).kappa_varies
    assert Field(inclination=0.5, tilt=0.1).kappa_varies
    model = CircuitModel(field=Field(inclination=0.5))
    assert np.allclose(model.field_factor(np.linspace(0, 1e5, 7)), math.cos(0.5), rtol=0, atol=1e-16)
    tilted = CircuitModel(field=Field(inclination=0.5, tilt=0.1, node=0.3, pole_phase=1.1))
    t = np.linspace(0.0, 86164.0, 9)
    expected = math.cos(0.1) * math.cos(0.5) - math.sin(0.1) * math.sin(0.5) * np.sin(1.1 + OMEGA_E * t - 0.3)
    assert np.allclose(tilted.field_factor(t), expected, rtol=1e-14, atol=0)
    phase = tilted.field_phase(t)
    assert np.allclose(np.sin(phase), np.sin(1.1 + OMEGA_E * t - 0.3), rtol=0, atol=1e-12)


# ------------------------------------------------------------------ E2: EMF
@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("corotation", [True, False])
def test_emf_equals_3d_quadrature(seed, corotation):
    rng = np.random.default_rng(100 + seed)
    params = EDTParams() if seed < 4 else EDTParams(l1=rng.uniform(1e4, 2e5), l2=rng.uniform(1e4, 2e5), m2=80.0)
    field = _random_field(rng)
    model = CircuitModel(params, field, Circuit(corotation=corotation))
    for _ in range(10):
        x = _random_state(rng)
        t = rng.uniform(0.0, 2e5)
        expected = _emf_3d(x, t, field, params, corotation)
        got = model.emf(x, t)
        scale = 8000.0 * params.mu_m / x[0] ** 3 * max(params.l1, params.l2)  # v B l, V
        assert np.all(np.abs(got - expected) <= 1e-9 * np.abs(expected) + 1e-12 * scale), (got, expected)


def test_emf_batch_equals_rows():
    rng = np.random.default_rng(7)
    model = CircuitModel(field=_random_field(rng))
    xs = np.array([_random_state(rng) for _ in range(6)])
    ts = rng.uniform(0.0, 1e5, 6)
    batch = model.emf(xs, ts)
    assert batch.shape == (6, 2)
    assert np.array_equal(batch, np.array([model.emf(x, t) for x, t in zip(xs, ts, strict=True)]))
    with pytest.raises(ValueError, match="x must have shape"):
        model.emf(np.zeros(7), 0.0)
    with pytest.raises(ValueError, match="t must"):
        model.emf(xs, np.zeros(5))


def test_paper_initial_state_emf_and_interval():
    model = CircuitModel(circuit=Circuit(max_power=5000.0))
    emf = model.emf(PAPER_X0, 0.0)
    assert np.all((-11.5e3 < emf) & (emf < -11.3e3)), emf
    assert np.allclose(emf, _emf_3d(PAPER_X0, 0.0, Field(), EDTParams(), True), rtol=1e-9, atol=0)
    assert np.allclose(model.resistances, 1128.0, rtol=1e-15)
    lo, hi = model.current_bounds(PAPER_X0, 0.0, 10.0)
    assert np.array_equal(lo, [-10.0, -10.0])
    assert np.all((0.41 < hi) & (hi < 0.43)), hi
    assert np.allclose(model.supply_power(PAPER_X0, 0.0, hi), 5000.0, rtol=1e-12)


# ------------------------------------------------------------------ E2: supplies
def test_power_interval_ends_give_max_power():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        emf = rng.uniform(-2e4, 2e4) * rng.choice([1.0, 1e-6])
        resistance = rng.uniform(50.0, 5000.0)
        pmax = rng.uniform(0.0, 1e5)
        lo, hi = power_interval(emf, resistance, pmax)
        assert lo <= 0.0 <= hi
        for end in (lo, hi):
            rounding = 4e-16 * (pmax + abs(emf * end) + resistance * end * end)
            assert abs(supply_power(end, emf, resistance) - pmax) <= rounding
        width = hi - lo
        assert supply_power(lo - 1e-6 * width - 1e-9, emf, resistance) > pmax
        assert supply_power(hi + 1e-6 * width + 1e-9, emf, resistance) > pmax
        assert supply_power(lo + 0.3 * width, emf, resistance) <= pmax


def test_power_interval_limits():
    assert power_interval(-1e4, 1000.0, math.inf) == (-math.inf, math.inf)
    assert power_interval(0.0, 1000.0, 0.0) == (0.0, 0.0)
    lo, hi = power_interval(-1e4, 1000.0, 0.0)  # no supply power: only the EMF's own (generating) currents
    assert (lo, hi) == (-10.0, 0.0)


@pytest.mark.parametrize("circuit", [None, Circuit(), Circuit(max_power=math.inf, corotation=False)])
def test_unlimited_power_gives_max_current(circuit):
    rng = np.random.default_rng(11)
    model = CircuitModel(field=_random_field(rng), circuit=circuit)
    xs = np.array([_random_state(rng) for _ in range(5)])
    lo, hi = model.current_bounds(xs, rng.uniform(0, 1e4, 5), 10.0)
    assert np.array_equal(lo, np.full((5, 2), -10.0)) and np.array_equal(hi, np.full((5, 2), 10.0))


def test_projection_onto_the_interval():
    model = CircuitModel(circuit=Circuit(max_power=5000.0))
    lo, hi = model.current_bounds(PAPER_X0, 0.0, 10.0)
    applied = model.project(PAPER_X0, 0.0, np.array([5.0, -3.0]), 10.0)
    assert np.array_equal(applied, [hi[0], -3.0])
    assert np.array_equal(model.project(PAPER_X0, 0.0, np.array([-50.0, 50.0]), 10.0), [lo[0], hi[1]])
    with pytest.raises(ValueError, match="max_current"):
        model.current_bounds(PAPER_X0, 0.0, -1.0)
    with pytest.raises(TypeError, match="max_current"):
        model.current_bounds(PAPER_X0, 0.0, True)


# ------------------------------------------------------------------ E3: plasma density
SYNTHETIC = DensityProfile(np.array([0.0, 200e3, 400e3, 1000e3, 5000e3]), np.array([1e10, 1e11, 1e12, 1e11, 1e9]))


def test_density_is_log_linear_and_held_at_the_ends():
    alt, log_ne = SYNTHETIC.altitude, np.log(SYNTHETIC.density)
    assert electron_density(300e3, alt, log_ne) == pytest.approx(math.sqrt(1e11 * 1e12), rel=1e-13)
    assert electron_density(700e3, alt, log_ne) == pytest.approx(math.sqrt(1e12 * 1e11), rel=1e-13)
    assert electron_density(400e3, alt, log_ne) == pytest.approx(1e12, rel=1e-14)
    assert electron_density(9e6, alt, log_ne) == pytest.approx(1e9, rel=1e-14)
    assert electron_density(-1e5, alt, log_ne) == pytest.approx(1e10, rel=1e-14)


def test_interpolation_equals_numpy_interp():
    rng = np.random.default_rng(12)
    xp = np.cumsum(rng.uniform(1.0, 50.0, 40))
    fp = rng.normal(size=40)
    for x in np.concatenate([rng.uniform(xp[0] - 30, xp[-1] + 30, 500), xp]):
        assert interpolate(x, xp, fp) == pytest.approx(np.interp(x, xp, fp), rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("rc", [6.6e6, 6.9e6, 7.5e6, 9.9e6])
def test_plasma_bound_at_the_tether_midpoints(rc):
    params = EDTParams()
    model = CircuitModel(params, circuit=Circuit(plasma=True), profile=SYNTHETIC)
    x = np.array([rc, 0.3, 2.9, 0.4, 0.0, 1.1e-3, 0.0, 0.0])
    pos = _planar_positions(x[:4], params)
    lim = []
    for k in range(2):
        h = np.linalg.norm(0.5 * (pos[k] + pos[k + 1])) - params.earth_radius
        ne = math.exp(np.interp(h, SYNTHETIC.altitude, np.log(SYNTHETIC.density)))
        lim.append(10.0 * min(1.0, ne / 1e12))
    lo, hi = model.current_bounds(x, 0.0, 10.0)
    assert np.allclose(hi, lim, rtol=1e-12, atol=0) and np.allclose(lo, -np.array(lim), rtol=1e-12, atol=0)
    assert np.all(hi < 10.0)  # every altitude here differs from 400 km


def test_plasma_and_power_bounds_combine():
    model = CircuitModel(circuit=Circuit(max_power=5000.0, plasma=True), profile=SYNTHETIC)
    power_only = CircuitModel(circuit=Circuit(max_power=5000.0))
    plasma_only = CircuitModel(circuit=Circuit(plasma=True), profile=SYNTHETIC)
    lo, hi = model.current_bounds(PAPER_X0, 0.0, 10.0)
    lo_p, hi_p = power_only.current_bounds(PAPER_X0, 0.0, 10.0)
    lo_d, hi_d = plasma_only.current_bounds(PAPER_X0, 0.0, 10.0)
    assert np.array_equal(lo, np.maximum(lo_p, lo_d)) and np.array_equal(hi, np.minimum(hi_p, hi_d))


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_density_loader(tmp_path):
    good = _write(tmp_path / "ne.csv", "altitude_km,electron_density_m3\n100,1e10\n400,1.5e12\n2000,3e10\n")
    prof = load_electron_density(good)
    assert np.array_equal(prof.altitude, [100e3, 400e3, 2000e3])
    assert np.array_equal(prof.density, [1e10, 1.5e12, 3e10])
    bad = {
        "header": "altitude,density\n100,1e10\n200,1e11\n",
        "strictly increasing": "altitude_km,electron_density_m3\n100,1e10\n100,1e11\n",
        "finite and positive": "altitude_km,electron_density_m3\n100,1e10\n200,-1e11\n",
        "not two numbers": "altitude_km,electron_density_m3\n100,1e10\n200,abc\n",
        "2 columns": "altitude_km,electron_density_m3\n100,1e10,3\n200,1e11\n",
        "length >= 2": "altitude_km,electron_density_m3\n100,1e10\n",
    }
    for match, text in bad.items():
        with pytest.raises(ValueError, match=match):
            load_electron_density(_write(tmp_path / "bad.csv", text))
    with pytest.raises(FileNotFoundError):
        load_electron_density(tmp_path / "missing.csv")


def test_shipped_density_profile():
    prof = load_electron_density()  # the default: the table shipped in edt_gym/physics/data/
    assert prof.altitude[0] <= 200e3 and prof.altitude[-1] >= 3600e3
    ne_ref = electron_density(400e3, prof.altitude, np.log(prof.density))
    assert 1e11 < ne_ref < 1e13


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"inclination": -0.1}, ValueError, "inclination"),
        ({"tilt": 4.0}, ValueError, "tilt"),
        ({"node": math.nan}, ValueError, "node"),
        ({"pole_phase": math.inf}, ValueError, "pole_phase"),
        ({"perigee_argument": "0"}, TypeError, "perigee_argument"),
        ({"tilt": True}, TypeError, "tilt"),
    ],
)
def test_field_validation(kwargs, error, match):
    with pytest.raises(error, match=match):
        Field(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"resistivity": 0.0}, ValueError, "resistivity"),
        ({"area": -1.0}, ValueError, "area"),
        ({"area": math.inf}, ValueError, "area"),
        ({"max_power": -1.0}, ValueError, "max_power"),
        ({"max_power": math.nan}, ValueError, "max_power"),
        ({"corotation": 1}, TypeError, "corotation"),
        ({"plasma": "yes"}, TypeError, "plasma"),
        ({"reference_altitude": 0.0}, ValueError, "reference_altitude"),
    ],
)
def test_circuit_validation(kwargs, error, match):
    with pytest.raises(error, match=match):
        Circuit(**kwargs)


def test_circuit_predicates_and_replace():
    assert Circuit().is_unlimited and not Circuit().limits_power
    assert Circuit(max_power=5000.0).limits_power and not Circuit(plasma=True).is_unlimited
    assert Circuit(max_power=np.float64(5000.0)).max_power == 5000.0
    assert Circuit().replace(max_power=1.0) == Circuit(max_power=1.0)
    assert Field().replace(tilt=0.1).tilt == 0.1
    with pytest.raises(TypeError, match="no field"):
        Circuit().replace(power=1.0)
    with pytest.raises(TypeError, match="field must be"):
        CircuitModel(field="tilted")
    with pytest.raises(TypeError, match="circuit must be"):
        CircuitModel(circuit=5000.0)
