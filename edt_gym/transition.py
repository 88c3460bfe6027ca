"""The control tasks as pure functions: transition, cost, termination, initial states.

Shared by :class:`edt_gym.env.EDTDoublePendulumEnv` and the vector environment
(one compiled copy).  The physics comes from :mod:`edt_gym.physics.kernel`.

Cost of one step (dimensionless), with errors e_k and error rates de_k:

* "stabilize": e1 = wrap(theta1 - pi), e2 = wrap(theta2), de_k = dtheta_k;
* "track": e_k = wrap(thetaM_k - theta_k), de_k = dthetaM_k - dtheta_k;

    c = (e1^2 + e2^2) / SIGMA_ANGLE^2 + (de1^2 + de2^2) / SIGMA_RATE^2
        + RHO_CURRENT (I1^2 + I2^2) / I_REF^2,

capped at COST_CAP, and the reward is r = -min(c, COST_CAP) * dt / DT_REF.
With a circuit (docs/model.md E2) the currents' term charges the supplies' power
instead: I_k^2 -> max(P_k, 0) / R_k, P_k = R_k I_k^2 - EMF_k I_k.
The I^2 term is the ohmic loss, normalised by a fixed 10 A so that it has the
same meaning whatever ``max_current`` is; the dt factor makes the return an
approximation of the time integral of the cost, comparable across ``dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
from numba.core import types as nb_types
from numba.extending import overload

from edt_gym.observation import RATE_SCALE, encode_row, observation_bounds
from edt_gym.physics import circuit, kernel, layout
from edt_gym.physics.circuit import DensityProfile, pack_circuit
from edt_gym.physics.model import REFERENCE_RADIUS, orbit_state
from edt_gym.physics.params import Circuit, Field
from edt_gym.physics.validation import real

__all__ = [
    "COST_CAP",
    "DT_REF",
    "REWARD_TERMS",
    "RHO_CURRENT",
    "ROLL_TUMBLE_ANGLE",
    "SIGMA_ANGLE",
    "SIGMA_RATE",
    "STATUS_NAMES",
    "RandomRanges",
    "TransitionConfig",
    "TransitionState",
    "draw_field",
    "make_transition_config",
    "make_transition_state",
    "paper_initial_state",
    "refresh_row",
    "refresh_rows",
    "sample_initial_state",
]

SIGMA_ANGLE = 0.1  # rad, angle error of unit cost
SIGMA_RATE = 0.1 * RATE_SCALE  # rad/s (8.4e-5), rate error of unit cost
RHO_CURRENT = 0.05  # weight of the ohmic term
I_REF = 10.0  # A, current of unit ohmic term (the paper's 10 A)
COST_CAP = 100.0  # per-step cost cap (an angle error of 1 rad on one tether)
DT_REF = 30.0  # s, the default control interval: reward = -cost at dt = DT_REF
TUMBLE_ANGLE = 0.5 * math.pi  # rad, a tether past the local horizontal is tumbling
TUMBLE_RATE = 10.0 * RATE_SCALE  # rad/s, a tether spinning faster is tumbling
#: rad, out_of_plane=True (docs/model.md E4): a tether rolled further out of the orbit plane is tumbling
ROLL_TUMBLE_ANGLE = math.pi / 3.0
ESCAPE_RADIUS = 2.0 * REFERENCE_RADIUS  # m, beyond this the orbit left the modelled region

STATUS_OK, STATUS_TUMBLING, STATUS_CRASH, STATUS_ESCAPE, STATUS_DIVERGED = 0, 1, 2, 3, 4
#: Termination reasons by status code, as reported in ``info["termination"]``.  "diverged": the
#: integration produced a non-finite state (the step is then reported from the pre-step state).
STATUS_NAMES = {
    STATUS_TUMBLING: "tumbling",
    STATUS_CRASH: "crash",
    STATUS_ESCAPE: "escape",
    STATUS_DIVERGED: "diverged",
}
#: The reward's terms, in the order of ``TransitionState.reward_terms``' columns and as ``info`` keys.
REWARD_TERMS = ("reward_angle", "reward_rate", "reward_current", "reward_termination")


@nb.njit(cache=True, nogil=True)
def _wrap(a):
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@nb.njit(cache=True, nogil=True)
def min_radius(rc, th1, th2, prm):
    """Smallest distance (m) of the three satellites from Earth's centre (local frame, docs/model.md positions)."""
    m0, m1, m2, l1, l2 = prm[layout.P_M0], prm[layout.P_M1], prm[layout.P_M2], prm[layout.P_L1], prm[layout.P_L2]
    mt = m0 + m1 + m2
    s1, c1 = kernel.sincos(th1)
    s2, c2 = kernel.sincos(th1 + th2)
    px = rc - ((m1 + m2) * l1 * c1 + m2 * l2 * c2) / mt
    py = -((m1 + m2) * l1 * s1 + m2 * l2 * s2) / mt
    d = px * px + py * py
    px += l1 * c1
    py += l1 * s1
    d = min(d, px * px + py * py)
    px += l2 * c2
    py += l2 * s2
    return math.sqrt(min(d, px * px + py * py))


@nb.njit(cache=True, nogil=True, inline="always")
def cost_terms(th1, th2, dth1, dth2, m0, m1, m2, m3, tracking, i1, i2, angle_scale, rate_scale, current_weight):
    """The three uncapped cost terms (angle, rate, current) of a state and currents (module docstring).

    Plant angles (rad) and rates (rad/s), reference m0..m3 (rad, rad/s), currents (A);
    ``angle_scale`` (rad) and ``rate_scale`` (rad/s) are the errors of unit cost, ``current_weight``
    the weight of the ohmic term (normalised by I_REF).
    """
    if tracking:
        e1 = _wrap(m0 - th1)
        e2 = _wrap(m1 - th2)
        d1 = m2 - dth1
        d2 = m3 - dth2
    else:
        e1 = _wrap(th1 - math.pi)
        e2 = _wrap(th2)
        d1 = dth1
        d2 = dth2
    return (
        (e1 * e1 + e2 * e2) / (angle_scale * angle_scale),
        (d1 * d1 + d2 * d2) / (rate_scale * rate_scale),
        current_weight * (i1 * i1 + i2 * i2) / (I_REF * I_REF),
    )


@nb.njit(cache=True, nogil=True)
def step_cost(th1, th2, dth1, dth2, m0, m1, m2, m3, tracking, i1, i2):
    """Uncapped dimensionless cost of a state (plant angles and rates, reference m0..m3) and currents (A).

    With the default weights (SIGMA_ANGLE, SIGMA_RATE, RHO_CURRENT).
    """
    ca, cr, ci = cost_terms(
        th1, th2, dth1, dth2, m0, m1, m2, m3, tracking, i1, i2, SIGMA_ANGLE, SIGMA_RATE, RHO_CURRENT
    )
    return ca + cr + ci


@nb.njit(cache=True, nogil=True, inline="always")
def _capped_terms(ca, cr, ci, cost, cap):
    """The terms scaled so that they sum to min(cost, cap): unchanged below the cap, else in proportion.

    An infinite term (an overflowing error) takes the cap alone (shared among infinite terms).
    """
    if cost <= cap:
        return ca, cr, ci
    if math.isfinite(cost):
        f = cap / cost
        return ca * f, cr * f, ci * f
    n = (ca == math.inf) + (cr == math.inf) + (ci == math.inf)
    if n == 0:  # finite terms whose sum overflowed
        ha, hr, hi = 0.5 * ca, 0.5 * cr, 0.5 * ci
        f = cap / (ha + hr + hi)
        return ha * f, hr * f, hi * f
    share = cap / n
    return (share if ca == math.inf else 0.0, share if cr == math.inf else 0.0, share if ci == math.inf else 0.0)


@nb.njit(cache=True, nogil=True)
def status(rc, th1, th2, dth1, dth2, prm):
    """Termination status code of a plant state: STATUS_OK, _TUMBLING, _CRASH or _ESCAPE."""
    if not (min_radius(rc, th1, th2, prm) > prm[layout.P_EARTH_RADIUS]):  # also catches NaN
        return STATUS_CRASH
    if rc > ESCAPE_RADIUS:
        return STATUS_ESCAPE
    if abs(_wrap(th1 - math.pi)) > TUMBLE_ANGLE or abs(_wrap(th1 + th2 - math.pi)) > TUMBLE_ANGLE:
        return STATUS_TUMBLING
    if abs(dth1) > TUMBLE_RATE or abs(dth2) > TUMBLE_RATE:
        return STATUS_TUMBLING
    return STATUS_OK


@nb.njit(cache=True, nogil=True)
def action_to_currents(a0, a1, max_current):
    """Clip a normalised action (a0, a1) to [-1, 1] and scale it to currents (A): (I1, I2, clipped)."""
    clipped = False
    if a0 > 1.0:
        a0 = 1.0
        clipped = True
    elif a0 < -1.0:
        a0 = -1.0
        clipped = True
    if a1 > 1.0:
        a1 = 1.0
        clipped = True
    elif a1 < -1.0:
        a1 = -1.0
        clipped = True
    return a0 * max_current, a1 * max_current, clipped


@nb.njit(cache=True, nogil=True)
def actions_finite(actions):
    """True if every entry of the (N, 2) action array is finite."""
    for i in range(actions.shape[0]):
        for k in range(actions.shape[1]):
            if not math.isfinite(actions[i, k]):
                return False
    return True


class TransitionConfig(NamedTuple):
    """The constants of the compiled transition of one environment (all its rows): :func:`make_transition_config`."""

    tracking: bool  # task "track"
    max_current: float  # A, current of a unit action
    reference_radius: float  # m, the reference model's circular orbit a_m
    h: float  # s, RK4 substep
    nsub: int  # RK4 substeps per control interval
    dt: float  # s, control interval
    dt_scale: float  # dt / DT_REF
    max_steps: int  # steps of an episode
    low: np.ndarray  # (n_obs,) float32, observation bounds
    high: np.ndarray
    angle_error_scale: float  # rad, angle error of unit cost
    rate_error_scale_rad_s: float  # rad/s, rate error of unit cost
    current_cost_weight: float  # weight of the ohmic term
    cost_cap: float  # per-step cost cap
    has_circuit: bool  # E2/E3 (docs/model.md): currents projected onto the feasible intervals, supply power as cost
    packed_circuit: np.ndarray  # (circuit.N_CIRCUIT,) packed circuit (edt_gym.physics.circuit.pack_circuit)
    density_altitude: np.ndarray  # (K,) m, E3's electron-density table
    density_log: np.ndarray  # (K,) ln(N_e / m^-3)
    n_base: int  # observation entries before the extras
    obs_bounds: bool  # the observation carries lo1, hi1, lo2, hi2 / max_current (with a circuit)
    obs_phase: bool  # the observation carries cos, sin of a(t) - node (when kappa varies)


def make_transition_config(
    tracking: bool,
    max_current: float,
    reference_radius: float,
    dt: float,
    max_substep: float,
    max_steps: int,
    angle_error_scale: float = SIGMA_ANGLE,
    rate_error_scale_rad_s: float = SIGMA_RATE,
    current_cost_weight: float = RHO_CURRENT,
    cost_cap: float = COST_CAP,
    circuit: Circuit | None = None,
    field_varies: bool = False,
    profile: DensityProfile | None = None,
) -> TransitionConfig:
    """The one place the transition's constants are derived (the arguments validated by the caller).

    Args:
        tracking: task "track" (else "stabilize").
        max_current: A per unit action.
        reference_radius: m.
        dt: control interval, s.
        max_substep: largest RK4 step, s: ``nsub = ceil(dt / max_substep)`` steps of ``h = dt / nsub``.
        max_steps: steps of an episode.
        angle_error_scale: rad; rate_error_scale_rad_s: rad/s; current_cost_weight; cost_cap: the reward's
            weights (module docstring: SIGMA_ANGLE, SIGMA_RATE, RHO_CURRENT, COST_CAP).
        circuit: docs/model.md E2/E3 (None: the paper's actuator); its bounds are then observed.
        field_varies: kappa(t) varies (E1): the field phase is observed.
        profile: E3's electron-density table (default: the shipped one, read if ``circuit.plasma``).
    """
    nsub = max(1, math.ceil(dt / max_substep - 1e-9))
    low, high = observation_bounds(tracking)
    n_base = low.shape[0]
    n_extra = (4 if circuit is not None else 0) + (2 if field_varies else 0)
    if n_extra:
        low = np.concatenate([low, np.full(n_extra, -1.0, dtype=np.float32)])
        high = np.concatenate([high, np.full(n_extra, 1.0, dtype=np.float32)])
    circ, alt, log_ne = pack_circuit(circuit, profile)
    return TransitionConfig(
        bool(tracking), float(max_current), float(reference_radius), dt / nsub, int(nsub), float(dt),
        dt / DT_REF, int(max_steps), low, high, float(angle_error_scale), float(rate_error_scale_rad_s),
        float(current_cost_weight), float(cost_cap), circuit is not None, circ, alt, log_ne, int(n_base),
        circuit is not None, bool(field_varies),
    )  # fmt: skip


class TransitionState(NamedTuple):
    """The per-row state and outputs of the compiled transition (N rows; see :func:`make_transition_state`).

    Inputs advanced in place: ``x`` (N, 8) plant states (layout.STATE_NAMES, SI), ``xm`` (N, 4)
    reference states, ``t`` (N,) s, ``steps`` (N,) int64, ``prm`` (N, N_PACKED) packed parameters.
    Outputs of the last step: ``obs`` (N, n_obs) float32, ``currents`` (N, 2) A, ``status`` (N,)
    int64 (STATUS_*), ``clipped`` (N,) bool, ``reward`` (N,), ``terminated`` (N,), ``truncated`` (N,),
    ``reward_terms`` (N, 4) (REWARD_TERMS; each row sums to the reward up to rounding).
    The realistic model (docs/model.md E1-E3; the field is in ``prm``'s field entries,
    :func:`edt_gym.physics.field.pack_field`): at the row's current state and time ``emf`` (N, 2) V and
    ``bounds`` (N, 4) = lo1, hi1, lo2, hi2 A (the feasible currents of the next step; with a circuit,
    else 0 and +-max_current); of the last step ``command`` (N, 2) the commanded currents (A, before
    the projection onto the bounds; ``currents`` are the applied ones) and ``power`` (N, 2) the
    supplies' power (W, R I^2 - EMF I at the step's start; 0 without a circuit).
    """

    x: np.ndarray
    xm: np.ndarray
    t: np.ndarray
    steps: np.ndarray
    prm: np.ndarray
    obs: np.ndarray
    currents: np.ndarray
    status: np.ndarray
    clipped: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    reward_terms: np.ndarray
    # the realistic model's rows; the empty defaults serve a transition without field phase and circuit
    # (checked by transition_batch), so that a caller building the bundle by hand for the paper's model works
    emf: np.ndarray = np.zeros((0, 2))
    bounds: np.ndarray = np.zeros((0, 4))
    command: np.ndarray = np.zeros((0, layout.N_CURRENT))
    power: np.ndarray = np.zeros((0, 2))


def make_transition_state(n: int, n_obs: int, prm: np.ndarray) -> TransitionState:
    """Zeroed arrays for ``n`` rows with ``n_obs`` observation entries, every row's packed parameters ``prm``
    (N_PACKED,; their field entries included: edt_gym.physics.kernel.pack_params)."""
    return TransitionState(
        np.zeros((n, layout.N_STATE)), np.zeros((n, layout.N_REFERENCE)), np.zeros(n), np.zeros(n, dtype=np.int64),
        np.tile(np.asarray(prm, dtype=np.float64), (n, 1)), np.zeros((n, n_obs), dtype=np.float32),
        np.zeros((n, layout.N_CURRENT)), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_), np.zeros(n),
        np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.bool_), np.zeros((n, len(REWARD_TERMS))),
        np.zeros((n, 2)), np.zeros((n, 4)), np.zeros((n, layout.N_CURRENT)), np.zeros((n, 2)),
    )  # fmt: skip


# Field indices of the bundles in the compiled code, which receives them as plain tuples (see transition_batch).
(
    CFG_TRACKING, CFG_MAX_CURRENT, CFG_REFERENCE_RADIUS, CFG_H, CFG_NSUB, CFG_DT, CFG_DT_SCALE, CFG_MAX_STEPS,
    CFG_LOW, CFG_HIGH, CFG_ANGLE_ERROR_SCALE, CFG_RATE_ERROR_SCALE_RAD_S, CFG_CURRENT_COST_WEIGHT, CFG_COST_CAP,
    CFG_HAS_CIRCUIT, CFG_PACKED_CIRCUIT, CFG_DENSITY_ALTITUDE, CFG_DENSITY_LOG, CFG_N_BASE, CFG_OBS_BOUNDS,
    CFG_OBS_PHASE,
) = range(len(TransitionConfig._fields))  # fmt: skip
(
    S_X, S_XM, S_T, S_STEPS, S_PRM, S_OBS, S_CURRENTS, S_STATUS, S_CLIPPED, S_REWARD, S_TERMINATED, S_TRUNCATED,
    S_REWARD_TERMS, S_EMF, S_BOUNDS, S_COMMAND, S_POWER,
) = range(len(TransitionState._fields))  # fmt: skip
for _prefix, _bundle in (("CFG", TransitionConfig), ("S", TransitionState)):
    for _k, _field in enumerate(_bundle._fields):
        if globals()[f"{_prefix}_{_field.upper()}"] != _k:  # pragma: no cover (a field added without its index)
            raise ImportError(f"edt_gym.transition: {_prefix}_{_field.upper()} does not match {_bundle.__name__}")
del _prefix, _bundle, _k, _field


@nb.njit(cache=True, nogil=True)
def _refresh_row(cfg, st, j):
    """EMFs and feasible currents of row ``j`` at its state and time, and the observation's extra entries.

    With a circuit: ``emf[j]``, ``bounds[j]`` from :func:`edt_gym.physics.circuit.circuit_row` -- the bounds of the
    next step, taken at its start and held over it; else bounds +-max_current.  Then the extras after
    the ``n_base`` observation entries: the bounds / max_current (with a circuit), and cos, sin of the
    field phase a(t) - node (when kappa varies).
    """
    x, p, imax = st[S_X], st[S_PRM], cfg[CFG_MAX_CURRENT]
    if cfg[CFG_HAS_CIRCUIT]:
        e1, e2, lo1, hi1, lo2, hi2 = circuit.circuit_row(
            x[j, layout.RC], x[j, layout.ETA], x[j, layout.THETA1], x[j, layout.THETA2], x[j, layout.DRC],
            x[j, layout.DETA], x[j, layout.DTHETA1], x[j, layout.DTHETA2], st[S_T][j], p, j,
            cfg[CFG_PACKED_CIRCUIT], cfg[CFG_DENSITY_ALTITUDE], cfg[CFG_DENSITY_LOG], imax,
        )  # fmt: skip
        store_refresh(cfg, st, j, e1, e2, lo1, hi1, lo2, hi2)
    else:
        store_refresh(cfg, st, j, 0.0, 0.0, -imax, imax, -imax, imax)


@nb.njit(cache=True, nogil=True, inline="always")
def store_refresh(cfg, st, j, e1, e2, lo1, hi1, lo2, hi2):
    """Store row ``j``'s EMFs (with a circuit) and feasible currents of the next step, and the observation's extra
    entries after the ``n_base`` ones: the bounds / max_current (with a circuit), cos and sin of the field phase
    a(t) - node (when kappa varies).  Returns the index of the observation entry after them.  Shared by the
    planar and the out-of-plane refresh (edt_gym.transition3d)."""
    bounds, imax, obs, p = st[S_BOUNDS], cfg[CFG_MAX_CURRENT], st[S_OBS], st[S_PRM]
    if cfg[CFG_HAS_CIRCUIT]:
        st[S_EMF][j, 0] = e1
        st[S_EMF][j, 1] = e2
    bounds[j, 0], bounds[j, 1], bounds[j, 2], bounds[j, 3] = lo1, hi1, lo2, hi2
    k = cfg[CFG_N_BASE]
    if cfg[CFG_OBS_BOUNDS]:
        for r in range(4):
            obs[j, k + r] = bounds[j, r] / imax
        k += 4
    if cfg[CFG_OBS_PHASE]:
        s, c = kernel.sincos(p[j, layout.P_FIELD_PHASE0] + p[j, layout.P_OMEGA_E] * st[S_T][j])
        obs[j, k] = c
        obs[j, k + 1] = s
        k += 2
    return k


def refresh_row(cfg: TransitionConfig, st: TransitionState, j: int) -> None:
    """Row ``j``'s EMFs, bounds and observation extras (:func:`_refresh_row`), after a reset wrote its state."""
    _refresh_row(tuple(cfg), tuple(st), j)


@nb.njit(cache=True, nogil=True)
def _refresh_all(cfg, st):
    """:func:`_refresh_row` of every row of ``st`` (plain tuples, as in :func:`_transition_serial`)."""
    for j in range(st[S_X].shape[0]):
        _refresh_row(cfg, st, j)


def refresh_rows(cfg: TransitionConfig, st: TransitionState) -> None:
    """:func:`refresh_row` of every row, in one compiled loop (e.g. after a planner wrote N start states)."""
    _check_rows(cfg, st)
    _refresh_all(tuple(cfg), tuple(st))


@nb.njit(cache=True, nogil=True, inline="always")
def _applied_currents(cfg, st, j, i1, i2):
    """The commanded currents i1, i2 (A) projected onto row ``j``'s feasible intervals (with a circuit)."""
    if cfg[CFG_HAS_CIRCUIT]:
        b = st[S_BOUNDS]
        i1 = min(max(i1, b[j, 0]), b[j, 1])
        i2 = min(max(i2, b[j, 2]), b[j, 3])
    return i1, i2


@nb.njit(cache=True, nogil=True)
def _transition_block(b0, w, cfg, st, actions, active):
    """One control interval of the environments (rows) ``b0 .. b0 + LANES - 1`` (fewer at the end) that are active.

    A full block of rows goes through one SIMD block of :func:`edt_gym.physics.kernel.rk4_block`, the rows of
    a short last block one at a time through :func:`edt_gym.physics.kernel.rk4_single` (same bits).  ``w`` is
    a flat work array of ``kernel.BLOCK_ROWS * kernel.LANES`` values.  The vector environment runs this
    for N >= LANES rows; fewer rows (the single environment: N = 1) go through :func:`_rows_transition`'s
    loop, which runs the same compiled row functions and :func:`edt_gym.physics.kernel.rk4_single`, as the
    short last block here does.
    ``cfg``, ``st``: a :class:`TransitionConfig` and a :class:`TransitionState` as plain tuples
    (fields read as ``cfg[CFG_<FIELD>]``, ``st[S_<FIELD>]``); st's x, xm, t and steps are advanced in
    place for the active rows; the others are left untouched and get reward 0, not
    terminated, not truncated.  actions (N, 2): normalised, finite (checked by the caller), held over
    the interval; active (N,) bool.  Rows are read and written by index -- no array views -- so that
    threads never share a reference count.
    """
    # (lanes a run-time int64: a literal 1 at one call site made numba compile the row functions twice)
    if st[S_X].shape[0] - b0 >= kernel.LANES:
        lanes, count = kernel.LANES, 1
    else:
        lanes, count = 1, st[S_X].shape[0] - b0
    for k in range(count):
        _load_rows(b0 + k, lanes, w, cfg, st, actions)
        kernel.integrate(w, lanes, cfg[CFG_H], cfg[CFG_NSUB])
        if cfg[CFG_TRACKING]:
            kernel.integrate_reference(w, lanes, cfg[CFG_REFERENCE_RADIUS], cfg[CFG_H], cfg[CFG_NSUB])
        _finish_rows(b0 + k, lanes, w, cfg, st, actions, active)


def _rows_transition(tracking: bool):
    """The transition of fewer than LANES rows, one at a time through the one-lane integrators (compiled lazily).

    The same row functions and one-lane integrators as :func:`_transition_block`'s short last block,
    so the same bits; it compiles neither the LANES-wide SIMD integrators nor, for ``tracking=False``
    (a compile-time constant of the closure), the reference model's, which saves their compile time
    where only the single environment runs (e.g. ``edt-eval paper``).
    """

    @nb.njit(cache=True, nogil=True)
    def transition_rows(cfg, st, actions, active):
        """One control interval of every active row of ``st`` (arguments as :func:`_transition_serial`'s)."""
        w = np.empty(kernel.BLOCK_ROWS)
        lanes = w.shape[0] // kernel.BLOCK_ROWS  # 1, a run-time int64 as in _transition_block
        actions = _as_float64(actions)
        for j in range(st[S_X].shape[0]):
            _load_rows(j, lanes, w, cfg, st, actions)
            kernel.rk4_single(w, cfg[CFG_H], cfg[CFG_NSUB])
            if tracking:
                kernel.rk4_reference_single(w, cfg[CFG_REFERENCE_RADIUS], cfg[CFG_H], cfg[CFG_NSUB])
            _finish_rows(j, lanes, w, cfg, st, actions, active)

    return transition_rows


_transition_rows_stabilize = _rows_transition(False)
_transition_rows_track = _rows_transition(True)


@nb.njit(cache=True, nogil=True)
def _load_rows(b0, lanes, w, cfg, st, actions):
    """Lanes ``0 .. lanes - 1`` of block ``w`` from rows ``b0 ..``: state, parameters, applied currents, time(s)."""
    for i in range(lanes):
        j = b0 + i
        c1, c2, _clip = action_to_currents(actions[j, 0], actions[j, 1], cfg[CFG_MAX_CURRENT])
        i1, i2 = _applied_currents(cfg, st, j, c1, c2)
        kernel.load_lane(w, lanes, i, st[S_X], j, st[S_PRM], i1, i2, st[S_T][j])
        if cfg[CFG_TRACKING]:
            for r in range(layout.N_REFERENCE):
                w[(kernel.ROW_M + r) * lanes + i] = st[S_XM][j, r]
            w[kernel.ROW_T * lanes + i] = st[S_T][j]


@nb.njit(cache=True, nogil=True)
def _finish_rows(b0, lanes, w, cfg, st, actions, active):
    """Rows ``b0 .. b0 + lanes - 1`` after block ``w`` (width ``lanes``) was integrated (:func:`_finish_row`)."""
    for i in range(lanes):
        _finish_row(b0 + i, lanes, i, w, cfg, st, actions, active)


@nb.njit(cache=True, nogil=True, inline="always")
def _finite4(a, b, c, d):
    """True if all four values are finite."""
    return math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)


@nb.njit(cache=True, nogil=True, inline="always")
def _finish_row(j, lanes, i, w, cfg, st, actions, active):
    """Row ``j`` after its lane ``i`` of block ``w`` (width ``lanes``) was integrated: state, observation, reward.

    A non-finite integrated state (plant or reference) ends the episode as STATUS_DIVERGED: the
    row keeps its pre-step state, reports the observation of it and the worst per-step reward
    plus the terminal lump, all in ``reward_terms``' termination column.
    """
    xs, xms, terms = st[S_X], st[S_XM], st[S_REWARD_TERMS]
    if not active[j]:
        store_inactive(st, j, terms)
        return
    o = kernel.ROW_X * lanes + i
    q0, q1, q2, q3 = w[o], w[o + lanes], w[o + 2 * lanes], w[o + 3 * lanes]
    v0, v1, v2, v3 = w[o + 4 * lanes], w[o + 5 * lanes], w[o + 6 * lanes], w[o + 7 * lanes]
    finite = _finite4(q0, q1, q2, q3) and _finite4(v0, v1, v2, v3)
    if cfg[CFG_TRACKING]:
        o = kernel.ROW_M * lanes + i
        m0, m1, m2, m3 = w[o], w[o + lanes], w[o + 2 * lanes], w[o + 3 * lanes]
        finite = finite and _finite4(m0, m1, m2, m3)
    else:
        m0, m1 = xms[j, layout.THETAM1], xms[j, layout.THETAM2]
        m2, m3 = xms[j, layout.DTHETAM1], xms[j, layout.DTHETAM2]
    c1, c2, clip = action_to_currents(actions[j, 0], actions[j, 1], cfg[CFG_MAX_CURRENT])
    i1, i2 = _applied_currents(cfg, st, j, c1, c2)
    st[S_CURRENTS][j, layout.I1] = i1
    st[S_CURRENTS][j, layout.I2] = i2
    st[S_CLIPPED][j] = clip
    # the cost's actuation: the currents (ohmic loss), or with a circuit the supplies' power as equivalent
    # currents sqrt(max(P_k, 0) / R_k) (the supply's energy over the step; the EMF of the step's start)
    a1, a2 = i1, i2
    if cfg[CFG_HAS_CIRCUIT]:
        st[S_COMMAND][j, layout.I1] = c1
        st[S_COMMAND][j, layout.I2] = c2
        circ, prm, emf = cfg[CFG_PACKED_CIRCUIT], st[S_PRM], st[S_EMF]
        r1 = circ[circuit.C_RESISTIVITY] * prm[j, layout.P_L1] / circ[circuit.C_AREA]
        r2 = circ[circuit.C_RESISTIVITY] * prm[j, layout.P_L2] / circ[circuit.C_AREA]
        p1 = r1 * i1 * i1 - emf[j, 0] * i1
        p2 = r2 * i2 * i2 - emf[j, 1] * i2
        st[S_POWER][j, 0] = p1
        st[S_POWER][j, 1] = p2
        a1 = math.sqrt(max(p1, 0.0) / r1)
        a2 = math.sqrt(max(p2, 0.0) / r2)
    refresh = cfg[CFG_HAS_CIRCUIT] or cfg[CFG_OBS_PHASE]
    st[S_T][j] += cfg[CFG_DT]
    st[S_STEPS][j] += 1
    worst = cfg[CFG_COST_CAP] * cfg[CFG_DT_SCALE]
    if finite:  # the integrated state; a diverged row keeps its pre-step state (and reports it)
        xs[j, layout.RC], xs[j, layout.ETA], xs[j, layout.THETA1], xs[j, layout.THETA2] = q0, q1, q2, q3
        xs[j, layout.DRC], xs[j, layout.DETA], xs[j, layout.DTHETA1], xs[j, layout.DTHETA2] = v0, v1, v2, v3
        if cfg[CFG_TRACKING]:
            xms[j, layout.THETAM1], xms[j, layout.THETAM2] = m0, m1
            xms[j, layout.DTHETAM1], xms[j, layout.DTHETAM2] = m2, m3
    # one call site each for the observation and the refresh (each inlined copy costs compile time)
    encode_row(
        st[S_OBS], j, xs[j, layout.RC], xs[j, layout.ETA], xs[j, layout.THETA1], xs[j, layout.THETA2],
        xs[j, layout.DRC], xs[j, layout.DETA], xs[j, layout.DTHETA1], xs[j, layout.DTHETA2],
        xms[j, layout.THETAM1], xms[j, layout.THETAM2], xms[j, layout.DTHETAM1], xms[j, layout.DTHETAM2],
        cfg[CFG_TRACKING], cfg[CFG_LOW], cfg[CFG_HIGH],
    )  # fmt: skip
    if refresh:
        _refresh_row(cfg, st, j)
    if not finite:  # diverged
        store_diverged(cfg, st, j, terms, worst)
        return
    ca, cr, ci = cost_terms(
        q2, q3, v2, v3, m0, m1, m2, m3, cfg[CFG_TRACKING], a1, a2,
        cfg[CFG_ANGLE_ERROR_SCALE], cfg[CFG_RATE_ERROR_SCALE_RAD_S], cfg[CFG_CURRENT_COST_WEIGHT],
    )  # fmt: skip
    store_outcome(cfg, st, j, terms, ca, cr, ci, status(q0, q2, q3, v2, v3, kernel.param_row(st[S_PRM], j)), worst)


@nb.njit(cache=True, nogil=True, inline="always")
def store_inactive(st, j, terms):
    """Row ``j`` was not stepped (masked): reward, its terms, termination and truncation all zero / False."""
    st[S_REWARD][j] = 0.0
    st[S_TERMINATED][j] = False
    st[S_TRUNCATED][j] = False
    for r in range(len(REWARD_TERMS)):
        terms[j, r] = 0.0


@nb.njit(cache=True, nogil=True, inline="always")
def store_diverged(cfg, st, j, terms, worst):
    """Row ``j``'s integration gave a non-finite state: status "diverged", the worst reward plus the terminal lump,
    all in ``terms[j, 3]`` (the pre-step state stays).  Shared by the planar and the out-of-plane rows."""
    reward = -worst - worst * (cfg[CFG_MAX_STEPS] - st[S_STEPS][j])
    terms[j, 0] = 0.0
    terms[j, 1] = 0.0
    terms[j, 2] = 0.0
    terms[j, 3] = reward
    st[S_STATUS][j] = STATUS_DIVERGED
    st[S_REWARD][j] = reward
    st[S_TERMINATED][j] = True
    st[S_TRUNCATED][j] = False


@nb.njit(cache=True, nogil=True, inline="always")
def store_outcome(cfg, st, j, terms, ca, cr, ci, code, worst):
    """Row ``j``'s status ``code``, reward (the capped cost of the terms ``ca``, ``cr``, ``ci`` times dt / DT_REF,
    minus the terminal lump ``worst`` per step not lived when it terminates), reward terms, termination and
    truncation.  Shared by the planar and the out-of-plane rows."""
    cost = ca + cr + ci
    st[S_STATUS][j] = code
    reward = -min(cost, cfg[CFG_COST_CAP]) * cfg[CFG_DT_SCALE]
    ka, kr, ki = _capped_terms(ca, cr, ci, cost, cfg[CFG_COST_CAP])
    terms[j, 0] = -ka * cfg[CFG_DT_SCALE]
    terms[j, 1] = -kr * cfg[CFG_DT_SCALE]
    terms[j, 2] = -ki * cfg[CFG_DT_SCALE]
    term = code != STATUS_OK
    lump = 0.0
    if term:
        lump = worst * (cfg[CFG_MAX_STEPS] - st[S_STEPS][j])
        reward -= lump
    terms[j, 3] = -lump
    st[S_REWARD][j] = reward
    st[S_TERMINATED][j] = term
    st[S_TRUNCATED][j] = (not term) and st[S_STEPS][j] >= cfg[CFG_MAX_STEPS]


def _as_float64(actions):  # pragma: no cover (replaced in compiled code by the overload below)
    """``actions`` as float64: itself if it is, else a float64 copy (exact for float32)."""
    return np.asarray(actions, dtype=np.float64)


@overload(_as_float64)
def _as_float64_overload(actions):
    """Compile-time choice: float64 actions pass through (no copy), others are converted, so that the heavy
    row functions are compiled for float64 actions only (float32 ones, e.g. from SB3, compiled them again)."""
    if actions.dtype == nb_types.float64:
        return lambda actions: actions
    return lambda actions: actions.astype(np.float64)


@nb.njit(cache=True, nogil=True)
def _transition_serial(cfg, st, actions, active):
    """One control interval of every active row: :func:`_transition_block` for every block of rows in turn.

    ``cfg``: :class:`TransitionConfig`; ``st``: :class:`TransitionState` (advanced and written in
    place); ``actions`` (N, 2) normalised and finite; ``active`` (N,) bool.
    """
    w = np.empty(kernel.BLOCK_ROWS * kernel.LANES)
    a = _as_float64(actions)
    for b0 in range(0, st[S_X].shape[0], kernel.LANES):
        _transition_block(b0, w, cfg, st, a, active)


@nb.njit(cache=True, nogil=True, parallel=True)
def _transition_parallel(cfg, st, actions, active):
    """:func:`_transition_serial` with the blocks of rows shared out over the threads (arguments as there)."""
    a = _as_float64(actions)
    for blk in nb.prange((st[S_X].shape[0] + kernel.LANES - 1) // kernel.LANES):
        w = np.empty(kernel.BLOCK_ROWS * kernel.LANES)  # each block its own work array
        _transition_block(blk * kernel.LANES, w, cfg, st, a, active)


def _check_rows(cfg: TransitionConfig, st: TransitionState) -> None:
    """A field phase or circuit needs the state's realistic-model rows (make_transition_state gives them); the
    planar transition needs planar rows (an out_of_plane state goes through edt_gym.transition3d)."""
    if st.x.ndim != 2 or st.x.shape[1] != layout.N_STATE:
        raise ValueError(
            f"the planar transition needs plant rows of {layout.N_STATE}, got x of shape {st.x.shape} "
            "(an out_of_plane=True state of 12 goes through edt_gym.transition3d.transition_batch_3d)"
        )
    if (cfg.has_circuit or cfg.obs_phase) and not (
        st.emf.shape[0] == st.bounds.shape[0] == st.command.shape[0] == st.power.shape[0] == st.x.shape[0]
    ):
        raise ValueError(
            "this transition (a circuit or a varying field) needs the TransitionState rows emf, bounds, "
            "command and power of every row: build it with make_transition_state and refresh_row"
        )


def transition_batch(cfg: TransitionConfig, st: TransitionState, actions: np.ndarray, active: np.ndarray) -> None:
    """One control interval of every active row, the blocks of rows in turn (compiled; see :func:`_transition_block`).

    ``cfg``: :class:`TransitionConfig`; ``st``: :class:`TransitionState` (advanced and written in
    place); ``actions`` (N, 2) normalised and finite; ``active`` (N,) bool.  The bundles reach the
    compiled code as plain tuples, read there by the field indices CFG_* and S_* (numba's dispatcher
    types a plain tuple in C but a NamedTuple in Python, which doubled the cost of a single step).
    """
    _check_rows(cfg, st)
    if st.x.shape[0] < kernel.LANES:  # no full SIMD block: the row loop (same bits, less to compile)
        (_transition_rows_track if cfg.tracking else _transition_rows_stabilize)(tuple(cfg), tuple(st), actions, active)
    else:
        _transition_serial(tuple(cfg), tuple(st), actions, active)


def transition_batch_parallel(
    cfg: TransitionConfig, st: TransitionState, actions: np.ndarray, active: np.ndarray
) -> None:
    """:func:`transition_batch` with the blocks of rows shared out over numba's threads."""
    _check_rows(cfg, st)
    _transition_parallel(tuple(cfg), tuple(st), actions, active)


# ------------------------------------------------------------ initial states
PAPER_PERIGEE = 6_600_000.0  # m
PAPER_DETA = 1.28994e-3  # rad/s, the paper's printed initial anomaly rate


def paper_initial_state(tracking: bool) -> tuple[np.ndarray, np.ndarray]:
    """The paper's initial conditions (docs/model.md, "The paper's scenarios"): plant (8,) and reference (4,)."""
    theta1 = 0.9 * math.pi if tracking else math.pi
    x = np.array([PAPER_PERIGEE, 0.0, theta1, 0.2, 0.0, PAPER_DETA, 0.0, 0.0])
    xm = np.array([math.pi + 0.1, 0.0, 0.0, 0.0]) if tracking else np.zeros(4)
    return x, xm


EARTH_RADIUS = 6_378_137.0  # m
MIN_PERIGEE = EARTH_RADIUS + 100_000.0  # m: 100 km altitude, the edge of space (tethers up to 2 x 500 km hang below C)


@dataclass(frozen=True)
class RandomRanges:
    """Ranges of the ``initial_state="random"`` draws (uniform; angles rad, rates rad/s).

    The orbit of C is Keplerian with perigee ``perigee_radius`` (m), an
    eccentricity in ``eccentricity`` and a true anomaly in ``true_anomaly``.
    Plant: theta1 = pi + U(+-theta1), theta2 = U(+-theta2), dtheta_k = U(+-rate).
    Reference ("track"): thetaM1 = pi + U(+-reference_theta1), thetaM2 = U(+-reference_theta2), at rest.
    Out of the plane (``out_of_plane=True`` only, drawn after every planar draw): phi_k = U(+-roll),
    dphi_k = U(+-roll_rate).

    Allowed ranges (numbers may be Python or numpy scalars; else ``TypeError``/``ValueError``
    naming the field and its range):

    - ``perigee_radius`` in [MIN_PERIGEE, ESCAPE_RADIUS) = [6478.137 km, 16500 km): above 100 km
      altitude and inside the modelled region ("escape" ends an episode beyond ESCAPE_RADIUS).
    - ``eccentricity`` = (low, high) with 0 <= low <= high and an apogee
      perigee_radius (1 + high) / (1 - high) below ESCAPE_RADIUS (e < 0.4286 at the paper's perigee).
    - ``true_anomaly`` = (low, high) with -2 pi <= low <= high <= 2 pi.
    - ``theta1``, ``reference_theta1`` in [0, pi/2): a start beyond the local horizontal is tumbling.
    - ``theta2``, ``reference_theta2`` in [0, pi]: the relative angle covers every direction at pi.
    - ``rate`` in [0, TUMBLE_RATE] = [0, 10 n] = [0, 8.42e-3] rad/s: a tether spinning faster is tumbling.
    - ``roll`` in [0, ROLL_TUMBLE_ANGLE) = [0, pi/3) rad (default 0.05 rad), ``roll_rate`` in [0, TUMBLE_RATE]
      (default 1e-4 rad/s): the out-of-plane start (docs/model.md E4); unused by the planar model.
    """

    perigee_radius: float = PAPER_PERIGEE
    eccentricity: tuple[float, float] = (0.15, 0.25)
    true_anomaly: tuple[float, float] = (-math.pi, math.pi)
    theta1: float = 0.3
    theta2: float = 0.3
    rate: float = 1.0e-4
    reference_theta1: float = 0.15
    reference_theta2: float = 0.1
    roll: float = 0.05
    roll_rate: float = 1.0e-4

    def __post_init__(self) -> None:
        name = "RandomRanges"
        set_ = object.__setattr__
        set_(self, "perigee_radius", real(f"{name}.perigee_radius", self.perigee_radius, ge=MIN_PERIGEE,
                                          lt=ESCAPE_RADIUS, unit="m"))  # fmt: skip
        for field_ in ("theta1", "reference_theta1"):
            set_(self, field_, real(f"{name}.{field_}", getattr(self, field_), ge=0.0, lt=TUMBLE_ANGLE, unit="rad",
                                    why="pi/2 is the tumbling bound"))  # fmt: skip
        for field_ in ("theta2", "reference_theta2"):
            set_(self, field_, real(f"{name}.{field_}", getattr(self, field_), ge=0.0, le=math.pi, unit="rad"))
        set_(self, "rate", real(f"{name}.rate", self.rate, ge=0.0, le=TUMBLE_RATE, unit="rad/s",
                                why="10 n, the tumbling rate"))  # fmt: skip
        set_(self, "roll", real(f"{name}.roll", self.roll, ge=0.0, lt=ROLL_TUMBLE_ANGLE, unit="rad",
                                why="pi/3 is the roll's tumbling bound"))  # fmt: skip
        set_(self, "roll_rate", real(f"{name}.roll_rate", self.roll_rate, ge=0.0, le=TUMBLE_RATE, unit="rad/s",
                                     why="10 n, the tumbling rate"))  # fmt: skip
        e_max = (ESCAPE_RADIUS - self.perigee_radius) / (ESCAPE_RADIUS + self.perigee_radius)
        limits = {"eccentricity": (0.0, e_max, "the apogee must stay below the escape radius"),
                  "true_anomaly": (-2.0 * math.pi, 2.0 * math.pi, "")}  # fmt: skip
        for field_, (lo_ok, hi_ok, why) in limits.items():
            pair = getattr(self, field_)
            if isinstance(pair, (str, bytes)) or not hasattr(pair, "__len__") or len(pair) != 2:
                raise TypeError(f"{name}.{field_} must be a (low, high) pair of numbers, got {pair!r}")
            hi_kw = {"lt": hi_ok} if field_ == "eccentricity" else {"le": hi_ok}
            lo = real(f"{name}.{field_}[0]", pair[0], ge=lo_ok, why=why, **hi_kw)
            hi = real(f"{name}.{field_}[1]", pair[1], ge=lo_ok, why=why, **hi_kw)
            if lo > hi:
                raise ValueError(f"{name}.{field_} must be a (low, high) pair with low <= high, got {pair!r}")
            set_(self, field_, (lo, hi))


def draw_episode(
    rng: np.random.Generator,
    nominal_params,
    param_spread: dict[str, float],
    initial_state: str,
    ranges: RandomRanges,
    tracking: bool,
):
    """The random part of a reset, in its fixed draw order: plant parameters, then the initial state.

    Returns ``(params, x (8,), xm (4,))``.  ``param_spread`` maps EDTParams
    fields to relative half-widths (field = nominal * (1 + U(+-w)), in field order).
    """
    params = nominal_params
    if param_spread:
        changes = {k: getattr(nominal_params, k) * (1.0 + rng.uniform(-w, w)) for k, w in param_spread.items()}
        params = nominal_params.replace(**changes)
    if initial_state == "paper":
        x, xm = paper_initial_state(tracking)
    else:
        x, xm = sample_initial_state(rng, ranges, tracking, params.mu)
    return params, x, xm


def draw_field(rng: np.random.Generator, field: Field, random_pole_phase: bool) -> Field:
    """The episode's field: ``field``, or with ``random_pole_phase`` its pole_phase ~ U(-pi, pi) from ``rng``.

    Drawn after :func:`draw_episode`'s draws, so that the other draws do not change.
    """
    if not random_pole_phase:
        return field
    return field.replace(pole_phase=float(rng.uniform(-math.pi, math.pi)))


def add_observation_noise(obs: np.ndarray, rng: np.random.Generator, sigma: float, low, high) -> None:
    """Add N(0, sigma^2) noise (one draw per entry, float32) to ``obs`` in place and clip it to the bounds."""
    obs += rng.normal(0.0, sigma, size=obs.shape).astype(np.float32)
    np.clip(obs, low, high, out=obs)


def sample_initial_state(
    rng: np.random.Generator, ranges: RandomRanges, tracking: bool, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Draw a plant state (8,) and a reference state (4,) from ``ranges`` with ``rng``.

    The draw order is fixed (eccentricity, anomaly, theta1, theta2, two rates,
    then two reference angles), so a seed fixes the state.
    """
    e = rng.uniform(*ranges.eccentricity)
    eta = rng.uniform(*ranges.true_anomaly)
    orbit = orbit_state(ranges.perigee_radius, e, eta, mu)
    th1 = math.pi + rng.uniform(-ranges.theta1, ranges.theta1)
    th2 = rng.uniform(-ranges.theta2, ranges.theta2)
    d1, d2 = rng.uniform(-ranges.rate, ranges.rate, size=2)
    x = np.array([orbit.radius, eta, th1, th2, orbit.radial_rate, orbit.anomaly_rate, d1, d2])
    xm = np.zeros(4)
    if tracking:
        xm[0] = math.pi + rng.uniform(-ranges.reference_theta1, ranges.reference_theta1)
        xm[1] = rng.uniform(-ranges.reference_theta2, ranges.reference_theta2)
    return x, xm
