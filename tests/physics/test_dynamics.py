"""Physics of EDTModel: conservation laws, convergence, an independent integrator, the reference model."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from symbolic_eom import symbolic_reference_affine

from edt_gym.env import NOMINAL_PERIOD, EDTDoublePendulumEnv
from edt_gym.physics import kernel
from edt_gym.physics.model import REFERENCE_RADIUS, EDTModel, orbit_state, wrap_angle
from edt_gym.transition import paper_initial_state

PAPER_X0 = paper_initial_state(False)[0]


def _env_orbit(env, actions):
    """Run the environment's kernel over the given actions; return states after every step."""
    out = []
    for a in actions:
        _, _, terminated, _, info = env.step(a)
        assert not terminated
        out.append(info["state"])
    return np.array(out)


@pytest.mark.parametrize("task", ["stabilize", "track"])
def test_zero_current_conserves_energy_and_angular_momentum_at_default_dt(task):
    env = EDTDoublePendulumEnv(task=task, initial_state="random")
    model = env.model
    for seed in range(3):
        _, info = env.reset(seed=seed)
        x0 = info["state"]
        n = int(np.ceil(NOMINAL_PERIOD / env.dt))
        xs = _env_orbit(env, np.zeros((n, 2), dtype=np.float32))
        e0, h0 = model.energy(x0), model.angular_momentum(x0)
        drift_e = np.max(np.abs(model.energy(xs) - e0)) / abs(e0)
        drift_h = np.max(np.abs(model.angular_momentum(xs) - h0)) / abs(h0)
        assert drift_e < 1e-11, drift_e
        assert drift_h < 1e-11, drift_h


def test_energy_is_not_trivially_constant():
    # the conservation test must be able to fail: a current changes both
    model = EDTModel()
    x = PAPER_X0.copy()
    kernel.rk4_plant(x, 10.0, -10.0, model.packed_params, 5.0, 300)
    assert abs(model.energy(x) - model.energy(PAPER_X0)) / abs(model.energy(PAPER_X0)) > 1e-9
    assert abs(model.angular_momentum(x) - model.angular_momentum(PAPER_X0)) > 1e-9 * abs(
        model.angular_momentum(PAPER_X0)
    )


def test_lorentz_power_and_torque_match_lumped_forces():
    """Along a trajectory, dE/dt = sum F_k . V_k and dH/dt = sum (P_k x F_k)_z of the lumped forces."""
    model = EDTModel()
    prm = model.packed_params
    rng = np.random.default_rng(2)
    delta = 0.5  # s; central differences along the trajectory: truncation ~ delta^2 (2e-6 here), roundoff ~ 1e-7
    for _ in range(5):
        x = PAPER_X0 + np.array([0, 0.4, rng.uniform(-1, 1), rng.uniform(-1, 1), 100, 0, 1e-4, -2e-4])
        u = rng.uniform(-10, 10, 2)
        ahead, behind = x.copy(), x.copy()
        kernel.rk4_plant(ahead, u[0], u[1], prm, delta / 20, 20)
        kernel.rk4_plant(behind, u[0], u[1], prm, -delta / 20, 20)
        de = (model.energy(ahead) - model.energy(behind)) / (2 * delta)
        dh = (model.angular_momentum(ahead) - model.angular_momentum(behind)) / (2 * delta)
        forces = model.lorentz_forces(x, u)  # F0, F11 (tether 1), F21, F2 (tether 2)
        pos, vel = model.positions(x), model.velocities(x)
        at = [0, 1, 1, 2]  # the satellite carrying each lumped force
        power = sum(forces[i] @ vel[k] for i, k in enumerate(at))
        torque = sum(pos[k][0] * forces[i][1] - pos[k][1] * forces[i][0] for i, k in enumerate(at))
        np.testing.assert_allclose(de, power, rtol=1e-5)
        np.testing.assert_allclose(dh, torque, rtol=1e-5)


def test_velocities_are_derivatives_of_positions():
    model = EDTModel()
    x = PAPER_X0 + np.array([0, 0.2, 0.3, -0.4, 150.0, 0, 2e-4, -1e-4])
    xdot = model.rhs(x, np.zeros(2))
    eps = 1e-3
    fd = (model.positions(x + eps * xdot) - model.positions(x - eps * xdot)) / (2 * eps)
    np.testing.assert_allclose(model.velocities(x), fd, rtol=1e-7, atol=1e-6)


def test_lorentz_force_direction_and_size():
    # tether 1 hanging toward the Earth with positive current: force along-track (+y = e1 x z)
    model = EDTModel()
    forces = model.lorentz_forces(PAPER_X0, np.array([1.0, 0.0]))
    assert forces[0][1] > 0 and forces[1][1] > 0
    np.testing.assert_allclose(forces[:2, 0], 0.0, atol=1e-12)
    # roughly I B l/2 with B = mu_m / r^3 at each half's mid-point
    p = model.params
    r0 = model.positions(PAPER_X0)[0][0]  # x of the mother (eta = 0)
    approx = p.mu_m / (abs(r0) - p.l1 / 4) ** 3 * p.l1 / 2
    np.testing.assert_allclose(forces[0][1], approx, rtol=1e-3)
    np.testing.assert_array_equal(forces[2:], 0.0)


def test_rk4_is_fourth_order():
    model = EDTModel()
    prm = model.packed_params
    t_end = 7440.0

    def run(h):
        x = PAPER_X0.copy()
        kernel.rk4_plant(x, 3.0, -2.0, prm, h, round(t_end / h))
        return x

    ref = run(0.625)
    errs = [np.abs(run(h)[2:4] - ref[2:4]).max() for h in (20.0, 10.0, 5.0)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    np.testing.assert_allclose(orders, 4.0, atol=0.25)


@pytest.mark.parametrize("held", ["zero", "random"])
def test_env_trajectory_matches_dop853_over_one_orbit(held):
    env = EDTDoublePendulumEnv(initial_state="paper")
    _, info = env.reset(seed=0)
    n = int(np.ceil(NOMINAL_PERIOD / env.dt))
    rng = np.random.default_rng(11)
    actions = np.zeros((n, 2)) if held == "zero" else rng.uniform(-1, 1, (n, 2))
    xs = _env_orbit(env, actions.astype(np.float32))
    model = env.model
    x = info["state"]
    refs = []
    for a in actions.astype(np.float32).astype(np.float64):
        u = a * env.max_current
        sol = solve_ivp(
            lambda t, y, u=u: model.rhs(y, u),
            (0.0, env.dt),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=np.array([1e-6, 1e-14, 1e-14, 1e-14, 1e-9, 1e-17, 1e-17, 1e-17]),
        )
        x = sol.y[:, -1]
        refs.append(x)
    refs = np.array(refs)
    err = np.abs(wrap_angle(xs[:, 2:4] - refs[:, 2:4])).max()
    assert err < 1e-6, err
    assert np.abs(xs[:, 0] - refs[:, 0]).max() < 1e-2  # m
    # not trivially equal: the libration moved well beyond the tolerance
    assert np.ptp(refs[:, 3]) > 0.1


def test_env_reference_trajectory_matches_dop853_over_one_orbit():
    # the "track" env integrates the reference model in its own SIMD block: check it independently
    env = EDTDoublePendulumEnv(task="track", initial_state="random")
    _, info = env.reset(seed=3)
    model = env.model
    xm, t = info["reference"].copy(), 0.0
    n = int(np.ceil(NOMINAL_PERIOD / env.dt))
    worst = 0.0
    moved = []
    for _ in range(n):
        _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
        sol = solve_ivp(
            lambda tt, y: model.reference_rhs(y, tt), (t, t + env.dt), xm, method="DOP853", rtol=1e-12, atol=1e-15
        )
        xm, t = sol.y[:, -1], t + env.dt
        worst = max(worst, np.abs(wrap_angle(info["reference"][:2] - xm[:2])).max())
        moved.append(xm[1])
        assert not terminated
    assert worst < 1e-8, worst  # RK4 at h = 5 s: ~2e-9 rad
    assert np.ptp(moved) > 0.01  # the reference librates: not trivially equal


@pytest.mark.slow
def test_reference_model_equals_symbolic_theta_rows():
    model = EDTModel()
    rng = np.random.default_rng(4)
    for _ in range(6):
        xm = np.array(
            [np.pi + rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3)]
        )
        fm, gm = model.reference_affine(xm, t=rng.uniform(0, 1e4))
        fs, gs = symbolic_reference_affine(xm, REFERENCE_RADIUS, model.params)
        np.testing.assert_allclose(fm, fs, rtol=1e-9, atol=1e-12 * np.abs(fs).max())
        np.testing.assert_allclose(gm, gs, rtol=1e-9, atol=1e-12 * np.abs(gs).max())


def test_reference_period_is_the_paper_s():
    model = EDTModel()
    np.testing.assert_allclose(2 * np.pi / model.reference_rate, 7457.0, atol=1.0)
    # and the plant's initial orbit has the same period (paper: 7457 s)
    o = orbit_state(6.6e6, 0.2, 0.0, model.params.mu)
    np.testing.assert_allclose(o.anomaly_rate, 1.28994e-3, rtol=2e-4)


def test_bad_shapes_raise():
    model = EDTModel()
    with pytest.raises(ValueError, match="x must have shape"):
        model.affine(np.zeros(7))
    with pytest.raises(ValueError, match="u must have shape"):
        model.rhs(PAPER_X0, np.zeros(3))
    with pytest.raises(ValueError, match="xm must have shape"):
        model.reference_affine(np.zeros(5))
    with pytest.raises(TypeError, match="params"):
        EDTModel(params={"m0": 1.0})


def test_lorentz_forces_come_from_the_kernel_and_match_the_vector_algebra():
    # paper Eq. 3 by numpy vector algebra and quadrature (inertial frame) against the kernel's forces
    from scipy.integrate import quad

    model = EDTModel()
    p = model.params
    rng = np.random.default_rng(8)
    for _ in range(5):
        dx = [rng.uniform(0, 2e6), rng.uniform(-3, 3), rng.uniform(-1, 1), rng.uniform(-1, 1), 0, 0, 0, 0]
        x = PAPER_X0 + np.array(dx)
        u = rng.uniform(-10, 10, 2)
        p0, p1, _ = model.positions(x)
        phi1 = x[1] + x[2]
        phi2 = phi1 + x[3]
        e1 = np.array([np.cos(phi1), np.sin(phi1)])
        e2 = np.array([np.cos(phi2), np.sin(phi2)])
        n1, n2 = np.array([e1[1], -e1[0]]), np.array([e2[1], -e2[0]])

        def j(q, e, sa, sb):
            return quad(lambda s, q=q, e=e: np.linalg.norm(q + s * e) ** -3, sa, sb, epsabs=0, epsrel=1e-13)[0]

        want = np.array(
            [
                u[0] * p.mu_m * n1 * j(p0, e1, 0.0, p.l1 / 2),
                u[0] * p.mu_m * n1 * j(p0, e1, p.l1 / 2, p.l1),
                u[1] * p.mu_m * n2 * j(p1, e2, 0.0, p.l2 / 2),
                u[1] * p.mu_m * n2 * j(p1, e2, p.l2 / 2, p.l2),
            ]
        )
        got = model.lorentz_forces(x, u, t=50.0)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
