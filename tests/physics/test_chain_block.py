"""The chain plants' SIMD block (edt_gym.physics.chain_block): the traced straight-line derivative gives every lane
the bits of the one-row RK4 (edt_gym.physics.chain.chain_rk4), at both widths, planar and 3-D."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edt_gym.physics import chain, chain_block, kernel, layout
from edt_gym.physics.params import EDTParams, Field
from edt_gym.plants.chain import chain_plant

LAM = 3.375e-3


def _rows(links: tuple[int, int], three_d: bool) -> tuple[int, int, int, int, int, int, int]:
    """The block's rows as the chain plant lays them out: state, currents, time, parameters, scratch; Y, K."""
    nl = sum(links)
    nq = 2 + (2 * nl if three_d else nl)
    ns = 2 * nq
    n_chain = len(chain.pack_chain(EDTParams(tether_links=links, tether_density=(LAM, LAM))))
    op = ns + 3
    ow = op + layout.N_PACKED + n_chain
    ork = ow + chain._work_offsets(nl, nq - 2, nq)[13]
    return 0, ns, ns + 2, op, ow, ork, ork + ns


def _lane_rows(links, three_d, rng, n):
    """``n`` random rows: states near the vertical with bent chains, currents, times and per-row parameters."""
    nl = sum(links)
    nq = 2 + (2 * nl if three_d else nl)
    field = Field(inclination=0.9, tilt=0.2)  # the field varies in time (planar: kappa1 != 0)
    xs, us, ts, prms, cps = [], [], [], [], []
    for _ in range(n):
        p = EDTParams(
            tether_links=links,
            tether_density=(LAM * rng.uniform(0.5, 1.5), LAM * rng.uniform(0.5, 1.5)),
            m1=50.0 * rng.uniform(0.8, 1.2),
        )
        x = np.zeros(2 * nq)
        x[0] = 7.0e6 + rng.normal() * 2.0e4
        x[1] = rng.uniform(0.0, 2.0 * math.pi)
        x[2] = math.pi + rng.normal() * 0.3
        x[3 : 2 + nl] = rng.normal(size=nl - 1) * 0.05
        if three_d:
            x[2 + nl : 2 + 2 * nl] = rng.normal(size=nl) * 0.2
        x[nq] = rng.normal() * 10.0
        x[nq + 1] = 1.1e-3 * rng.uniform(0.9, 1.1)
        x[nq + 2 :] = rng.normal(size=nq - 2) * 2e-4
        xs.append(x)
        us.append(rng.uniform(-10.0, 10.0, 2))
        ts.append(rng.uniform(0.0, 2.0e4))
        prms.append(kernel.pack_params(p.as_array(), field))
        cps.append(chain.pack_chain(p))
    return np.array(xs), np.array(us), np.array(ts), np.array(prms), np.array(cps)


@pytest.mark.parametrize(
    ("links", "three_d"),
    [
        ((4, 4), False),  # the plants' own sizes (their compiled code is shared through numba's cache)
        ((1, 1), True),
        pytest.param((2, 3), False, marks=pytest.mark.slow),
        pytest.param((1, 1), False, marks=pytest.mark.slow),
        pytest.param((2, 1), True, marks=pytest.mark.slow),
    ],
)
def test_every_lane_of_the_traced_block_gives_the_one_row_rk4s_bits(links, three_d):
    rng = np.random.default_rng(sum(links) + 10 * three_d)
    ox, ou, ot, op, ow, row_y, row_k = _rows(links, three_d)
    lanes = kernel.LANES
    integrate, one = chain_block.chain_block_integrator(links, three_d, lanes, (ox, ou, ot, op, ow), row_y, row_k)
    xs, us, ts, prms, cps = _lane_rows(links, three_d, rng, lanes)
    ns = xs.shape[1]
    rows = ow + chain.work_size(sum(links), three_d)
    h, nsub = 5.0, 6
    expected = xs.copy()
    work = np.empty(chain.work_size(sum(links), three_d))
    for i in range(lanes):
        chain.chain_rk4(expected[i], us[i, 0], us[i, 1], ts[i], h, nsub, prms[i], cps[i], three_d, work)
    assert np.all(np.isfinite(expected)) and not np.array_equal(expected, xs)

    def fill(width, lane_rows):
        w = np.full(rows * width, np.nan)  # the scratch's garbage must not matter
        for i, j in enumerate(lane_rows):
            w[np.arange(ns) * width + i] = xs[j]
            w[ou * width + i], w[(ou + 1) * width + i], w[ot * width + i] = us[j, 0], us[j, 1], ts[j]
            packed = np.concatenate([prms[j], cps[j]])
            w[(op + np.arange(packed.size)) * width + i] = packed
        return w

    w = fill(lanes, range(lanes))
    integrate(w, lanes, h, nsub)
    got = np.array([w[np.arange(ns) * lanes + i] for i in range(lanes)])
    np.testing.assert_array_equal(got, expected)
    for j in (0, lanes - 1):  # the one-lane integrator (a short last block, the single environment)
        w1 = fill(1, [j])
        one(w1, h, nsub)
        np.testing.assert_array_equal(w1[:ns], expected[j])


def test_the_trace_refuses_a_branch_on_a_traced_value():
    trace = chain_block._Trace()
    x = chain_block._Sym(trace, "x")
    y = x * 2.0 + 1.0
    assert trace.lines == ["v0 = x * (2.0)", "v1 = v0 + (1.0)"] and y.name == "v1"
    assert (x * 1.0) is x and (1.0 * x) is x  # the exact identities, folded
    with pytest.raises(TypeError, match="branch"):
        if y:  # what a lane form that branched on a value would do
            pass
    with pytest.raises(TypeError):
        _ = y > 0.0  # no comparisons either


def test_the_trace_refuses_a_scratch_row_read_before_it_is_written():
    trace = chain_block._Trace()
    block = chain_block._Block(trace, 10, range(20, 24), {})
    assert block[3].name == "v0" and block[21].name == "v1"  # state rows and the stage point load from w
    block[12] = 1.5
    assert block[12] == 1.5
    with pytest.raises(RuntimeError, match="scratch row 11"):
        block[11]


def test_the_chain_plants_integrate_through_the_traced_block():
    plant = chain_plant((4, 4))
    src = chain_block.block_derivative_source((4, 4), False, _rows((4, 4), False)[:5], _rows((4, 4), False)[5])
    assert src.startswith("def derivative(w, i, dt, arg):") and "for " not in src and "if " not in src
    assert plant.block_rows == _rows((4, 4), False)[4] + chain.work_size(8, False)


@pytest.mark.parametrize(
    ("links", "three_d"), [((4, 4), False), ((2, 1), True), pytest.param((1, 2), False, marks=pytest.mark.slow)]
)
def test_the_traced_tensions_give_chain_tensions_bits(links, three_d):
    rng = np.random.default_rng(7 + sum(links))
    xs, us, ts, prms, cps = _lane_rows(links, three_d, rng, 6)
    tensions = chain_block.tensions_function(links, three_d)
    nl = sum(links)
    work = np.empty(chain.work_size(nl, three_d))
    for i in range(len(xs)):
        expected, transverse = np.empty(nl), np.empty(nl)
        chain.chain_tensions(xs[i], us[i, 0], us[i, 1], ts[i], prms[i], cps[i], three_d, work, expected, transverse)
        got = np.array(_call_tensions(tensions, xs[i], np.concatenate([prms[i], cps[i]]), us[i, 0], us[i, 1], ts[i]))
        np.testing.assert_array_equal(got, expected)
        assert np.all(expected > 0.0) and transverse.max() <= 1e-9 * expected.max()


def _call_tensions(fn, x, p, i1, i2, t):
    """The inlined traced function called from a compiled caller (as the plant's status and info call it)."""
    import numba as nb

    @nb.njit(cache=False)
    def call(x, p, i1, i2, t):
        return fn(x, p, i1, i2, t)

    return call(x, p, i1, i2, t)
