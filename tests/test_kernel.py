"""The compiled kernel against independent evaluations."""

import numpy as np
import pytest
from scipy.integrate import quad
from symbolic_eom import symbolic_affine

from edt_gym import kernel
from edt_gym.dynamics import EDTModel
from edt_gym.params import EDTParams


def _quad_j(p, e, sa, sb):
    val, _ = quad(lambda s: np.linalg.norm(p + s * e) ** -3, sa, sb, epsabs=0.0, epsrel=1e-13, limit=200)
    return val


@pytest.mark.parametrize(
    "angle",
    [np.pi, 0.0, np.pi / 2, -np.pi / 2, 1.5707, 1.5709, 2.0, 3.1, np.pi - 1e-9, 0.3],
)
@pytest.mark.parametrize("halves", [(0.0, 25_000.0), (25_000.0, 50_000.0)])
def test_half_tether_integral_matches_quadrature(angle, halves):
    # radial (c2 -> 0), horizontal (segment passes its nearest point) and generic tethers
    p = np.array([6.6e6, 1.2e3])
    e = np.array([np.cos(angle), np.sin(angle)])
    got = kernel.half_tether_integral(p[0], p[1], e[0], e[1], *halves)
    np.testing.assert_allclose(got, _quad_j(p, e, *halves), rtol=1e-12, atol=0)


def test_half_tether_integral_symmetric_segment_branch():
    # a segment centred on its nearest point: MODEL.md's form is 0/0 there, the other branch is exact
    p = np.array([7.0e6, 0.0])
    e = np.array([0.0, 1.0])
    got = kernel.half_tether_integral(p[0], p[1], e[0], e[1], -25_000.0, 25_000.0)
    np.testing.assert_allclose(got, _quad_j(p, e, -25_000.0, 25_000.0), rtol=1e-12)


def _random_states(rng, n):
    return np.column_stack(
        [
            rng.uniform(6.5e6, 1.0e7, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0, 2 * np.pi, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-2e3, 2e3, n),
            rng.uniform(5e-4, 1.5e-3, n),
            rng.uniform(-3e-3, 3e-3, n),
            rng.uniform(-3e-3, 3e-3, n),
        ]
    )


@pytest.mark.parametrize("params", [EDTParams(), EDTParams(m0=500.0, m1=120.0, m2=30.0, l1=20_000.0, l2=70_000.0)])
def test_fast_kernel_equals_symbolic_lagrangian(params):
    model = EDTModel(params)
    rng = np.random.default_rng(7)
    for x in _random_states(rng, 12):
        f_sym, g_sym = symbolic_affine(x, params)
        f, g = model.affine(x)
        # f's radial row is a difference of ~10 m/s^2 terms: compare each row on its own scale
        np.testing.assert_allclose(f, f_sym, rtol=1e-10, atol=1e-12 * np.abs(f_sym).max())
        np.testing.assert_allclose(g, g_sym, rtol=1e-10, atol=1e-12 * np.abs(g_sym).max())


def test_rhs_is_exactly_affine_in_u():
    model = EDTModel()
    rng = np.random.default_rng(3)
    xs = _random_states(rng, 50)
    us = rng.uniform(-10, 10, (50, 2))
    f, g = model.affine(xs)
    dx = model.rhs(xs, us)
    np.testing.assert_array_equal(dx[:, :4], xs[:, 4:])
    np.testing.assert_allclose(dx[:, 4:], f + np.einsum("nij,nj->ni", g, us), rtol=1e-15, atol=0)
    # superposition: rhs(u + w) - rhs(w) = g u, and rhs(0) = f
    w = rng.uniform(-10, 10, (50, 2))
    lhs = model.rhs(xs, us + w) - model.rhs(xs, w)
    np.testing.assert_allclose(lhs[:, 4:], np.einsum("nij,nj->ni", g, us), rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(model.rhs(xs, np.zeros(2))[:, 4:], f)


def test_batch_equals_single():
    model = EDTModel()
    xs = _random_states(np.random.default_rng(5), 6)
    f, g = model.affine(xs)
    for i, x in enumerate(xs):
        fi, gi = model.affine(x)
        np.testing.assert_array_equal(fi, f[i])
        np.testing.assert_array_equal(gi, g[i])
    assert f.shape == (6, 4) and g.shape == (6, 4, 2)


def test_rk4_batch_equals_single():
    model = EDTModel()
    prm = model.packed_params
    xs = _random_states(np.random.default_rng(9), 4)
    us = np.random.default_rng(1).uniform(-10, 10, (4, 2))
    batch = xs.copy()
    kernel.rk4_plant_batch(batch, us, prm, 5.0, 6)
    for i in range(4):
        one = xs[i].copy()
        kernel.rk4_plant(one, us[i, 0], us[i, 1], prm, 5.0, 6)
        np.testing.assert_array_equal(one, batch[i])
