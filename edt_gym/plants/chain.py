"""The chain plants: massive, flexible tethers as chains of rigid links with lumped masses (docs/model.md E5).

One row of the plant table per chain size and model: ``chain_plant((N1, N2), three_d)`` registers (once) the plant
"chain-<N1>x<N2>" (planar) or "chain-3d-<N1>x<N2>" (out of the orbit plane, E4 + E5).  Its state is
:mod:`edt_gym.physics.chain`'s x = [q, dq/dt] (2 nq,), q = [Rc, eta, psi_1..psi_L] (+ phi_1..phi_L in 3-D),
L = N1 + N2.  :class:`edt_gym.config.EnvConfig` picks it when ``params.is_chain`` (``tether_links``,
``tether_density``); ``plant="chain-1x1"`` forces it on the rigid parameters (the same equations as the planar
plant, another code).

What the task sees of a flexible tether are its **chords** (satellite 0 to 1, 1 to 2; docs/model.md E5): the planar
view (``planar``) carries the chord angles and rates in the theta slots, so the task's observation, its cost and
the paper's laws read chords.

Pieces (the protocol of :mod:`edt_gym.plants`):

- block: structure of arrays like the rigid plants' (row r, lane i at r * lanes + i), ``block_rows`` rows: the
  state (2 nq), the held currents (2), the time (1), the row's packed parameters (:func:`pack`: the rigid models'
  layout.N_PACKED entries, then :func:`edt_gym.physics.chain.pack_chain`'s) and the chain's scratch
  (:func:`edt_gym.physics.chain.work_size` rows).  ``integrate`` is
  :func:`edt_gym.physics.chain_block.chain_block_integrator` for the chain's size: RK4 whose derivative is the
  chain's equations traced into straight-line code of one lane, one SIMD loop over the lanes per stage; a lane
  gives :func:`edt_gym.physics.chain.chain_rk4`'s bits for its row, whatever the width.
- cost: the task's terms on the chords plus the **shape term** added to the angle term,

      reward_angle <- ... + sum_j wrap(a_j - A_k(j))^2 / s^2  [3-D: + sum_j (phi_j - E_k(j))^2 / s^2],

  a_j the in-plane angle of link j (psi_1 + ... + psi_j), A_k its tether's chord angle (theta1, theta1 + theta2),
  phi_j the link's elevation, E_k its chord's, s = ``shape_error_scale`` (rad, EnvConfig; default 0.1).  3-D:
  also the out-of-plane plant's roll terms on the chord elevations (``roll_error_scale``,
  ``roll_rate_error_scale``).
- termination: "crash" when a lumped mass is not above the Earth's radius, "escape", "tumbling" by the rigid bounds
  on the chords (3-D: also the roll bounds on the chord elevations and their rates), and "slack"
  (:data:`edt_gym.termination.STATUS_SLACK`) when a link's tension (Newton's law on the masses beyond it, with the
  step's currents at its end) is below 0: a link in compression is outside the rigid-link model's validity.
- observation (after the task's entries and the realistic model's extras): in 3-D first the chords' roll entries
  exactly as the out-of-plane plant's 6 (cos E1, sin E1, cos E2, sin E2, dE1 / n, dE2 / n), then per link j its
  deviation angle from its chord a_j - A_k (rad, wrapped, bound +-pi) and its rate (/ n, +-50) [3-D: then the
  elevation deviation phi_j - E_k (rad, +-pi) and its rate (/ n, +-50)].
- ``decode``: the rigid state of the chords, (8,) planar, (12,) 3-D (what the laws read), not the chain state;
  ``decode_full`` rebuilds the chain state from it and the shape entries (what a planner's rollouts start from),
  ``rigid_rows`` is the chords' rigid state of a batch of chain states (the view a law of the rigid plants reads).
- start: a straight chain at the rigid draw (:func:`edt_gym.physics.chain.straight_chain_state`; 3-D: the rolls
  drawn as the out-of-plane plant's, every link of a tether at its tether's roll).
- ``info``: ``min_tension`` (N, the smallest link tension at the step's end with its currents), ``sag`` (2,) m
  and ``chords``: the rigid state of the chords, (8,) planar (layout.STATE_NAMES), (12,) 3-D
  (layout.STATE3D_NAMES), what an evaluation measures the task's angle errors on.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from edt_gym import termination
from edt_gym.observation import RATE_SCALE
from edt_gym.physics import kernel, layout
from edt_gym.physics.chain import _work_offsets as chain_work_offsets
from edt_gym.physics.chain import (
    chain_circuit,
    chain_kinematics,
    chain_sag,
    chord_values,
    pack_chain,
    straight_chain_state,
    work_size,
)
from edt_gym.physics.chain_block import chain_block_integrator, tensions_function
from edt_gym.physics.params import MAX_TETHER_LINKS, EDTParams
from edt_gym.plants import PLANTS, Plant, register_plant
from edt_gym.plants.out_of_plane import ROLL_OBS_SIZE, ROLL_RATE_BOUND, draw_rolls, state_3d
from edt_gym.plants.out_of_plane import _decode as _decode_rolls
from edt_gym.termination import ROLL_TUMBLE_ANGLE, TUMBLE_ANGLE, TUMBLE_RATE, _wrap

__all__ = [
    "SHAPE_RATE_BOUND",
    "ChainPlant",
    "chain_plant",
    "chain_plant_name",
    "parse_chain_plant_name",
]

#: Observation bound of the links' deviation rates from their chords, units of n.
SHAPE_RATE_BOUND = 50.0
N_RIGID = layout.N_PACKED  # the rigid models' packed entries at the head of a row's parameters
_JIT = {"cache": True, "nogil": True}
_NAME = re.compile(r"chain(-3d)?-(\d+)x(\d+)")


def chain_plant_name(links: tuple[int, int], three_d: bool) -> str:
    """The table name of the chain plant of ``links`` = (N1, N2): "chain-N1xN2" or "chain-3d-N1xN2"."""
    return f"chain-{'3d-' if three_d else ''}{int(links[0])}x{int(links[1])}"


def parse_chain_plant_name(name: str) -> tuple[tuple[int, int], bool] | None:
    """((N1, N2), three_d) of a chain plant's name (:func:`chain_plant_name`), or None for another name."""
    m = _NAME.fullmatch(name) if isinstance(name, str) else None
    if m is None:
        return None
    return (int(m.group(2)), int(m.group(3))), m.group(1) is not None


# ------------------------------------------------------------------ compiled helpers (any chain size)
@nb.njit(**_JIT)
def _chords(x, p, three_d, ch):
    """The chords' angles and rates of state ``x`` with the row's parameters ``p`` into ``ch`` (8,): theta1,
    theta2, phi1, phi2, dtheta1, dtheta2, dphi1, dphi2 (:func:`edt_gym.physics.chain.chord_values`)."""
    v = chord_values(x, p[N_RIGID:], three_d)
    for r in range(8):
        ch[r] = v[r]


@nb.njit(**_JIT)
def _masses(x, p, three_d, nl, nw, pos):
    """Positions (m) of the chain's L + 1 lumped masses of state ``x`` into ``pos`` (L + 1, 3), on the local axes
    (radial, along-track, orbit normal) from the Earth's centre (chain_kinematics)."""
    work = np.empty(nw)
    vel = np.empty((nl + 1, 3))
    chain_kinematics(x, p[:N_RIGID], p[N_RIGID:], three_d, work, pos, vel)


@nb.njit(**_JIT)
def _status_row(x, p, three_d, nl, nw):
    """Termination code of a chain state (module docstring) but "slack" (the plant's ``status`` adds that, from
    the links' tensions)."""
    prm, cp = p[:N_RIGID], p[N_RIGID:]
    work = np.empty(nw)
    pos = np.empty((nl + 1, 3))
    vel = np.empty((nl + 1, 3))
    chain_kinematics(x, prm, cp, three_d, work, pos, vel)
    d = math.inf
    for i in range(nl + 1):
        d = min(d, pos[i, 0] * pos[i, 0] + pos[i, 1] * pos[i, 1] + pos[i, 2] * pos[i, 2])
    if not (math.sqrt(d) > prm[layout.P_EARTH_RADIUS]):  # also NaN
        return termination.STATUS_CRASH
    if x[0] > termination.ESCAPE_RADIUS:
        return termination.STATUS_ESCAPE
    ch = chord_values(x, cp, three_d)
    th1, th2, dth1, dth2 = ch[0], ch[1], ch[4], ch[5]
    if abs(_wrap(th1 - math.pi)) > TUMBLE_ANGLE or abs(_wrap(th1 + th2 - math.pi)) > TUMBLE_ANGLE:
        return termination.STATUS_TUMBLING
    if abs(dth1) > TUMBLE_RATE or abs(dth2) > TUMBLE_RATE:
        return termination.STATUS_TUMBLING
    if three_d:
        if abs(_wrap(ch[2])) > ROLL_TUMBLE_ANGLE or abs(_wrap(ch[3])) > ROLL_TUMBLE_ANGLE:
            return termination.STATUS_TUMBLING
        if abs(ch[6]) > TUMBLE_RATE or abs(ch[7]) > TUMBLE_RATE:
            return termination.STATUS_TUMBLING
    return termination.STATUS_OK


@nb.njit(**{**_JIT, "inline": "always"})
def _deviation(x, ch, j, n1, nl, nq, three_d):
    """Link ``j``'s (0-based) deviation from its tether's chord: (a_j - A, da_j - dA, phi_j - E, dphi_j - dE)
    (rad, rad/s; the angle wrapped into (-pi, pi]; planar: the elevation entries 0)."""
    a = 0.0
    da = 0.0
    for r in range(j + 1):
        a += x[2 + r]
        da += x[nq + 2 + r]
    if j < n1:
        ca, cr = ch[0], ch[4]
    else:
        ca, cr = ch[0] + ch[1], ch[4] + ch[5]
    de = 0.0
    dde = 0.0
    if three_d:
        tether = 0 if j < n1 else 1
        de = x[2 + nl + j] - ch[2 + tether]
        dde = x[nq + 2 + nl + j] - ch[6 + tether]
    return _wrap(a - ca), da - cr, de, dde


@nb.njit(**_JIT)
def _cost_row(ca, cr, x, p, weights, three_d, n1, nl, nq):
    """The chain's terms added to the angle and rate terms (module docstring; weights: roll, roll rate (rad/s),
    shape (rad))."""
    ch = chord_values(x, p[N_RIGID:], three_d)
    shape = 0.0
    for j in range(nl):
        dev, _rate, edev, _erate = _deviation(x, ch, j, n1, nl, nq, three_d)
        shape += dev * dev + edev * edev
    ca += shape / (weights[2] * weights[2])
    if three_d:
        p1, p2 = _wrap(ch[2]), _wrap(ch[3])
        ca += (p1 * p1 + p2 * p2) / (weights[0] * weights[0])
        cr += (ch[6] * ch[6] + ch[7] * ch[7]) / (weights[1] * weights[1])
    return ca, cr


@nb.njit(**_JIT)
def _observe_row(obs, j, k, x, p, low, high, three_d, n1, nl, nq):
    """The chain's own observation entries of row ``j`` from ``k`` (module docstring), clipped to the bounds."""
    ch = chord_values(x, p[N_RIGID:], three_d)
    r = k
    if three_d:
        s, c = kernel.sincos(ch[2])
        obs[j, r] = c
        obs[j, r + 1] = s
        s, c = kernel.sincos(ch[3])
        obs[j, r + 2] = c
        obs[j, r + 3] = s
        obs[j, r + 4] = ch[6] / RATE_SCALE
        obs[j, r + 5] = ch[7] / RATE_SCALE
        r += ROLL_OBS_SIZE
    for link in range(nl):
        dev, rate, edev, erate = _deviation(x, ch, link, n1, nl, nq, three_d)
        obs[j, r] = dev
        obs[j, r + 1] = rate / RATE_SCALE
        r += 2
        if three_d:
            obs[j, r] = edev
            obs[j, r + 1] = erate / RATE_SCALE
            r += 2
    for q in range(k, r):
        if obs[j, q] > high[q]:
            obs[j, q] = high[q]
        elif not obs[j, q] >= low[q]:  # below, or NaN
            obs[j, q] = low[q]


@nb.njit(**_JIT)
def _rigid_rows(xs, prms, three_d, nq, rigid):
    """The chords' rigid state of each row into ``rigid`` (N, 8) planar, (N, 12) 3-D: Rc, eta, the chord angles
    (and elevations), dRc, deta, their rates (layout.STATE_NAMES / STATE3D_NAMES)."""
    nc = 4 if three_d else 2  # chord coordinates after Rc, eta
    for i in range(xs.shape[0]):
        ch = chord_values(xs[i], prms[i, N_RIGID:], three_d)
        rigid[i, 0], rigid[i, 1] = xs[i, 0], xs[i, 1]
        rigid[i, 2 + nc], rigid[i, 3 + nc] = xs[i, nq], xs[i, nq + 1]
        for r in range(nc):
            rigid[i, 2 + r] = ch[r]
            rigid[i, 4 + nc + r] = ch[4 + r]


# ------------------------------------------------------------------ one plant's pieces
@dataclass(frozen=True, eq=False, repr=False)
class ChainPlant(Plant):
    """A chain plant's table row (:class:`edt_gym.plants.Plant`) with its size: ``links`` (N1, N2) and ``three_d``.

    Pickled (and deep-copied) as :func:`chain_plant` of its size, so that a process that has not built it yet
    (a subprocess vector environment) builds and registers it.
    """

    links: tuple[int, int] = (1, 1)
    three_d: bool = False

    def __reduce__(self) -> tuple[Any, tuple[tuple[int, int], bool]]:
        return chain_plant, (self.links, self.three_d)


class _Links:
    """The links of a chain (what :func:`edt_gym.physics.chain.straight_chain_state` reads of its parameters)."""

    def __init__(self, links: tuple[int, int]) -> None:
        self.tether_links = links


def _state_names(nl: int, three_d: bool) -> tuple[str, ...]:
    q = ["rc", "eta", *(f"psi{j}" for j in range(1, nl + 1))]
    if three_d:
        q += [f"phi{j}" for j in range(1, nl + 1)]
    return (*q, *(f"d{name}" for name in q))


def _build(links: tuple[int, int], three_d: bool) -> ChainPlant:
    n1, n2 = links
    nl = n1 + n2
    nq = 2 + (2 * nl if three_d else nl)
    ns = 2 * nq
    n_chain = len(pack_chain(EDTParams(tether_links=links, tether_density=(1.0e-3, 1.0e-3))))
    n_packed = N_RIGID + n_chain
    nw = work_size(nl, three_d)
    ou, ot, op = ns, ns + 2, ns + 3  # first rows of the currents, the time, the packed row; the scratch after
    ow = op + n_packed
    block_rows = ow + nw
    name = chain_plant_name(links, three_d)
    inline = {**_JIT, "inline": "always"}

    # the block: structure of arrays (row r, lane i at r * lanes + i), its integrators compiled for the chain's size
    ork = ow + chain_work_offsets(nl, nq - 2, nq)[13]  # the chain scratch's RK4 buffers: the stage point, the sums
    integrate, rk4_one = chain_block_integrator(links, three_d, kernel.LANES, (0, ou, ot, op, ow), ork, ork + ns)

    @nb.njit(**inline)
    def load(w, lanes, i, xs, j, prms, i1, i2, t):
        for r in range(ns):
            w[r * lanes + i] = xs[j, r]
        w[ou * lanes + i] = i1
        w[(ou + 1) * lanes + i] = i2
        w[ot * lanes + i] = t
        for r in range(n_packed):
            w[(op + r) * lanes + i] = prms[j, r]

    @nb.njit(**_JIT)
    def integrate_one(w, h, nsub):
        rk4_one(w, h, nsub)

    @nb.njit(**inline)
    def finite(w, lanes, i):
        ok = True
        for r in range(ns):
            ok = ok and math.isfinite(w[r * lanes + i])
        return ok

    @nb.njit(**inline)
    def store(w, lanes, i, xs, j):
        for r in range(ns):
            xs[j, r] = w[r * lanes + i]

    @nb.njit(**inline)
    def planar(xs, j, prms):
        ch = chord_values(xs[j], prms[j, N_RIGID:], three_d)
        return xs[j, 0], xs[j, 1], ch[0], ch[1], xs[j, nq], xs[j, nq + 1], ch[4], ch[5]

    tensions = tensions_function(links, three_d)  # tensions(x, p, i1, i2, t): the L link tensions (N), a tuple

    @nb.njit(**inline)
    def status(xs, j, prms, i1, i2, t):
        code = _status_row(xs[j], prms[j], three_d, nl, nw)
        if code != termination.STATUS_OK:
            return code
        tension = tensions(xs[j], prms[j], i1, i2, t)  # at the step's currents, at its end
        for r in range(nl):
            if not (tension[r] >= 0.0):
                return termination.STATUS_SLACK
        return code

    @nb.njit(**_JIT)
    def info_rows(xs, us, ts, prms, min_tension, sag, rigid):
        """Row by row: the smallest link tension (N) at the row's currents and time, the two sags (m) and the
        chords' rigid state ``rigid`` (:func:`_rigid_rows`)."""
        work = np.empty(nw)
        _rigid_rows(xs, prms, three_d, nq, rigid)
        for i in range(xs.shape[0]):
            tension = tensions(xs[i], prms[i], us[i, 0], us[i, 1], ts[i])
            low = math.inf
            for r in range(nl):
                low = min(low, tension[r])
            min_tension[i] = low
            sag[i, 0], sag[i, 1] = chain_sag(xs[i], prms[i, :N_RIGID], prms[i, N_RIGID:], three_d, work)

    @nb.njit(**inline)
    def cost(ca, cr, xs, j, prms, weights):
        return _cost_row(ca, cr, xs[j], prms[j], weights, three_d, n1, nl, nq)

    @nb.njit(**inline)
    def circuit_row(xs, j, t, prms, circ, alt, log_ne, imax):
        work = np.empty(nw)
        pos = np.empty((nl + 1, 3))
        vel = np.empty((nl + 1, 3))
        return chain_circuit(xs[j], t, prms[j, :N_RIGID], prms[j, N_RIGID:], three_d, circ, alt, log_ne, imax,
                             work, pos, vel)  # fmt: skip

    @nb.njit(**inline)
    def observe(obs, j, k, xs, prms, low, high):
        _observe_row(obs, j, k, xs[j], prms[j], low, high, three_d, n1, nl, nq)

    # ------------------------------------------------------------ Python side
    per_link = 4 if three_d else 2
    n_obs = (ROLL_OBS_SIZE if three_d else 0) + per_link * nl
    high = [1.0, 1.0, 1.0, 1.0, ROLL_RATE_BOUND, ROLL_RATE_BOUND] if three_d else []
    high += [math.pi, SHAPE_RATE_BOUND] * (per_link // 2) * nl
    size = _Links(links)

    def pack(params: EDTParams, field: Any) -> np.ndarray:
        if not isinstance(params, EDTParams) or params.tether_links != links:
            got = params.tether_links if isinstance(params, EDTParams) else type(params).__name__
            raise ValueError(f"the {name!r} plant needs params with tether_links={links}, got {got}")
        return np.concatenate([kernel.pack_params(params.as_array(), field), pack_chain(params)])

    def weights(config: Any) -> np.ndarray:
        return np.array([config.roll_error_scale, config.roll_rate_error_scale * RATE_SCALE,
                         config.shape_error_scale], dtype=np.float64)  # fmt: skip

    def embed(x8: np.ndarray, extras: tuple[float, ...]) -> np.ndarray:
        rigid = state_3d(x8, *extras) if three_d else np.asarray(x8, dtype=np.float64)
        return straight_chain_state(size, rigid)  # type: ignore[arg-type]  # it reads tether_links only

    def check_state(x: np.ndarray, prm: np.ndarray) -> list[str]:
        x = np.ascontiguousarray(x, dtype=np.float64)
        code = _status_row(x, np.ascontiguousarray(prm, dtype=np.float64), three_d, nl, nw)
        if code == termination.STATUS_CRASH:
            return ["a lumped mass of the chain is below the Earth's radius"]
        if code == termination.STATUS_TUMBLING:
            what = "chord angles within +-pi/2 of the vertical and chord rates within +-10 n"
            if three_d:
                what += ", chord elevations within +-pi/3 rad and their rates within +-10 n"
            return [f"the chords must lie within the tumbling bounds ({what})"]
        return []

    def decode(planar_state: np.ndarray, entries: np.ndarray) -> np.ndarray:
        if three_d:
            return _decode_rolls(planar_state, entries[..., :ROLL_OBS_SIZE])
        return np.array(planar_state, dtype=np.float64)

    def rigid_rows(xs: np.ndarray, prms: np.ndarray) -> np.ndarray:
        """The chords' rigid states (N, 8) planar, (N, 12) 3-D of chain states ``xs`` (N, ns) (:func:`_rigid_rows`)."""
        xs = np.ascontiguousarray(np.atleast_2d(xs), dtype=np.float64)
        prms = np.ascontiguousarray(np.broadcast_to(prms, (xs.shape[0], n_packed)), dtype=np.float64)
        rigid = np.empty((xs.shape[0], 12 if three_d else 8))
        _rigid_rows(xs, prms, three_d, nq, rigid)
        return rigid

    def decode_full(rigid: np.ndarray, entries: np.ndarray) -> np.ndarray:
        """The chain state(s) (..., ns) of the chords' rigid state(s) ``rigid`` (..., 8) or (..., 12) (what
        ``decode`` gives) and the plant's own observation entries (..., n_obs): link j's angle is its chord's
        plus its observed deviation (and, 3-D, its elevation the chord's plus its deviation), each rate alike;
        exact up to the observation's float32 rounding (and its clipping of the rates at +-50 n)."""
        rigid = np.asarray(rigid, dtype=np.float64)
        lead = rigid.shape[:-1]
        rigid = rigid.reshape(-1, rigid.shape[-1])
        e = np.asarray(entries, dtype=np.float64).reshape(rigid.shape[0], n_obs)
        e = e[:, ROLL_OBS_SIZE:] if three_d else e
        nc = 4 if three_d else 2
        th1, th2 = rigid[:, 2], rigid[:, 3]
        dth1, dth2 = rigid[:, 2 + nc + 2], rigid[:, 3 + nc + 2]
        counts = [n1, n2]
        chord = np.repeat(np.stack([th1, th1 + th2], axis=-1), counts, axis=-1)
        chord_rate = np.repeat(np.stack([dth1, dth1 + dth2], axis=-1), counts, axis=-1)
        a = chord + e[:, 0::per_link]
        da = chord_rate + e[:, 1::per_link] * RATE_SCALE
        x = np.empty((rigid.shape[0], ns))
        x[:, 0:2] = rigid[:, 0:2]
        x[:, nq : nq + 2] = rigid[:, 2 + nc : 4 + nc]
        x[:, 2 : 2 + nl] = np.diff(a, axis=-1, prepend=0.0)
        x[:, nq + 2 : nq + 2 + nl] = np.diff(da, axis=-1, prepend=0.0)
        if three_d:
            el = np.repeat(rigid[:, 4:6], counts, axis=-1)
            del_ = np.repeat(rigid[:, 10:12], counts, axis=-1)
            x[:, 2 + nl : 2 + 2 * nl] = el + e[:, 2::per_link]
            x[:, nq + 2 + nl : nq + 2 + 2 * nl] = del_ + e[:, 3::per_link] * RATE_SCALE
        return x.reshape(*lead, ns)

    def planar_state(x: np.ndarray, prm: np.ndarray) -> np.ndarray:
        """The chords' planar view (8,): Rc, eta, the chord angles, dRc, deta, the chord rates."""
        ch = np.empty(8)
        _chords(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(prm, dtype=np.float64), three_d, ch)
        return np.array([x[0], x[1], ch[0], ch[1], x[nq], x[nq + 1], ch[4], ch[5]])

    def shape(x: np.ndarray, prm: np.ndarray) -> np.ndarray:
        """The lumped masses' positions (L + 1, 3) m, mother satellite first (what the renderer draws)."""
        pos = np.empty((nl + 1, 3))
        _masses(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(prm, dtype=np.float64), three_d, nl,
                nw, pos)  # fmt: skip
        return pos

    def rolls(x: np.ndarray) -> tuple[float, float] | None:
        if not three_d:
            return None
        out = []
        for first, count in ((0, n1), (n1, n2)):  # equal links within a tether: the chord is the sum of e_j
            a = np.cumsum(x[2 : 2 + nl])[first : first + count]
            ph = x[2 + nl + first : 2 + nl + first + count]
            cx, cy, cz = np.sum(np.cos(ph) * np.cos(a)), np.sum(np.cos(ph) * np.sin(a)), np.sum(np.sin(ph))
            out.append(float(math.atan2(cz, math.hypot(cx, cy))))
        return out[0], out[1]

    def info(xs: np.ndarray, currents: np.ndarray, ts: np.ndarray, prms: np.ndarray) -> dict[str, np.ndarray]:
        n = xs.shape[0]
        min_tension, sag, rigid = np.empty(n), np.empty((n, 2)), np.empty((n, 12 if three_d else 8))
        info_rows(xs, currents, ts, prms, min_tension, sag, rigid)
        return {"min_tension": min_tension, "sag": sag, "chords": rigid}

    planar_index = np.array([0, 1, 2, 2 + n1, nq, nq + 1, nq + 2, nq + 2 + n1])  # the first links: a straight chain
    block = ("rolls and shape" if three_d else "shape", n_obs)
    return ChainPlant(
        name=name,
        state_names=_state_names(nl, three_d),
        planar_index=planar_index,
        block_rows=block_rows,
        load=load,
        integrate=integrate,
        integrate_one=integrate_one,
        finite=finite,
        store=store,
        planar=planar,
        status=status,
        cost=cost,
        circuit=circuit_row,
        observe=observe,
        observation_block=block,
        observation_high=np.array(high, dtype=np.float32),
        weights=weights,
        draw=draw_rolls if three_d else (lambda rng, ranges: ()),
        embed=embed,
        check_state=check_state,
        decode=decode,
        rolls=rolls,
        model_options={"out_of_plane": three_d, "chain": True},
        pack=pack,
        full_field=three_d,
        extensions=("E4", "E5") if three_d else ("E5",),
        scenarios="*flexible-3d" if three_d else "massive, flexible",
        info=info,
        kind="out-of-plane" if three_d else "planar",
        planar_state=planar_state,
        decodes_state=False,
        rigid_rows=rigid_rows,
        decode_full=decode_full,
        shape=shape,
        links=links,
        three_d=three_d,
    )


def chain_plant(links: tuple[int, int], three_d: bool = False) -> Plant:
    """The chain plant of ``links`` = (N1, N2) links per tether, planar or (``three_d``) out of the orbit plane,
    registered in the plant table on first use (module docstring).

    Raises:
        TypeError / ValueError: ``links`` not two ints in [1, MAX_TETHER_LINKS], ``three_d`` not a bool.
    """
    if not isinstance(three_d, (bool, np.bool_)):
        raise TypeError(f"three_d must be a bool, got {type(three_d).__name__}")
    if not isinstance(links, (tuple, list)) or len(links) != 2:
        raise ValueError(f"links must be a pair (N1, N2), got {links!r}")
    for k, n in enumerate(links):
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
            raise TypeError(f"links[{k}] must be an int, got {type(n).__name__} {n!r}")
        if not 1 <= n <= MAX_TETHER_LINKS:
            raise ValueError(f"links[{k}] must be in [1, {MAX_TETHER_LINKS}], got {n!r}")
    links = (int(links[0]), int(links[1]))
    three_d = bool(three_d)
    known = PLANTS.get(chain_plant_name(links, three_d))
    if known is not None:
        return known
    return register_plant(_build(links, three_d))
