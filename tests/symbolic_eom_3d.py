"""An independent derivation of the 3-D (out-of-plane) equations of motion with sympy (test-only; docs/model.md E4).

Lagrange's equations are formed directly in q = (Rc, eta, theta1, theta2, phi1, phi2) from the positions as
docs/model.md E4 writes them, P_k = Rc (cos eta, sin eta, 0) + R_z(eta) rho_k, with T = sum m_k |dP_k/dt|^2 / 2
and V = -sum mu m_k / |P_k|: the mass matrix is the Hessian of T in dq, the velocity terms and the gravity
forces come from differentiation -- not from the inertial-angle block form that edt_gym.physics.out_of_plane
uses.  The Lorentz forces are computed here from the field's definition (docs/model.md E1: the orbit axes from
the Field's angles, the dipole m = -N(t) in the Earth-centred frame), integrated along each half tether by
adaptive quadrature (scipy.integrate.quad), and enter by virtual work, Q = sum_k (dP_k/dq)^T F_k.  Nothing of
the package's compiled code is called.  Run as a script it prints the mass matrix.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp
from scipy.integrate import quad

from edt_gym.physics.params import EARTH_ROTATION_RATE, EDTParams, Field

q = sp.symbols("R_c eta theta1 theta2 phi1 phi2", real=True)
dq = sp.symbols("dR_c deta dtheta1 dtheta2 dphi1 dphi2", real=True)
m0, m1, m2, l1, l2, mu = sp.symbols("m0 m1 m2 l1 l2 mu", positive=True)


def _positions() -> list[sp.Matrix]:
    rc, eta, th1, th2, ph1, ph2 = q
    mt = m0 + m1 + m2
    a1 = th1
    a2 = th1 + th2
    e1 = sp.Matrix([sp.cos(ph1) * sp.cos(a1), sp.cos(ph1) * sp.sin(a1), sp.sin(ph1)])
    e2 = sp.Matrix([sp.cos(ph2) * sp.cos(a2), sp.cos(ph2) * sp.sin(a2), sp.sin(ph2)])
    rz = sp.Matrix([[sp.cos(eta), -sp.sin(eta), 0], [sp.sin(eta), sp.cos(eta), 0], [0, 0, 1]])
    c = rc * sp.Matrix([sp.cos(eta), sp.sin(eta), 0])
    rho0 = -((m1 + m2) * l1 * e1 + m2 * l2 * e2) / mt
    rho1 = rho0 + l1 * e1
    rho2 = rho1 + l2 * e2
    return [c + rz * rho0, c + rz * rho1, c + rz * rho2]


@functools.lru_cache(maxsize=1)
def lagrangian_terms():
    """Symbolic mass matrix M(q), velocity terms C(q, dq), gravity forces Qg(q), Jacobians dP_k/dq, positions."""
    pos = _positions()
    masses = [m0, m1, m2]
    jac = [p.jacobian(sp.Matrix(q)) for p in pos]
    vel = [j * sp.Matrix(dq) for j in jac]
    t_kin = sum(m * (v.T * v)[0] for m, v in zip(masses, vel, strict=True)) / 2
    v_pot = -sum(mu * m / sp.sqrt((p.T * p)[0]) for m, p in zip(masses, pos, strict=True))
    mass = sp.hessian(t_kin, dq)
    dtdq = sp.Matrix([sp.diff(t_kin, v) for v in dq])
    coriolis = dtdq.jacobian(sp.Matrix(q)) * sp.Matrix(dq) - sp.Matrix([sp.diff(t_kin, c) for c in q])
    grav = -sp.Matrix([sp.diff(v_pot, c) for c in q])
    return mass, coriolis, grav, jac, pos


@functools.lru_cache(maxsize=1)
def _compiled():
    mass, coriolis, grav, jac, pos = lagrangian_terms()
    args = (*q, *dq, m0, m1, m2, l1, l2, mu)
    return (
        sp.lambdify(args, mass, "numpy", cse=True),
        sp.lambdify(args, coriolis, "numpy", cse=True),
        sp.lambdify(args, grav, "numpy", cse=True),
        sp.lambdify(args, [*jac, *pos], "numpy", cse=True),
    )


def orbit_axes(field: Field) -> np.ndarray:
    """Rows ex, ey, h: the orbit frame's axes in the Earth-centred inertial frame (docs/model.md E1), (3, 3)."""
    i, node, w = field.inclination, field.node, field.perigee_argument
    p = np.array([math.cos(node), math.sin(node), 0.0])
    h = np.array([math.sin(i) * math.sin(node), -math.sin(i) * math.cos(node), math.cos(i)])
    qq = np.cross(h, p)
    return np.array([math.cos(w) * p + math.sin(w) * qq, math.cos(w) * qq - math.sin(w) * p, h])


def dipole_field(r: np.ndarray, t: float, field: Field, mu_m: float) -> np.ndarray:
    """B (T) at the Earth-centred inertial point r (m) at time t (s): (mu_m/|r|^3)(3 (m.r^) r^ - m), m = -N(t)."""
    a = field.pole_phase + EARTH_ROTATION_RATE * t
    n = np.array([math.sin(field.tilt) * math.cos(a), math.sin(field.tilt) * math.sin(a), math.cos(field.tilt)])
    m = -n
    rr = np.linalg.norm(r)
    rh = r / rr
    return mu_m / rr**3 * (3.0 * (m @ rh) * rh - m)


def _half_tether_force(p, e, sa, sb, t, field, mu_m):
    """e x integral B ds over s in [sa, sb] along p + s e (orbit frame, m), per ampere (N/A), by quad."""
    axes = orbit_axes(field)  # r_inertial = axes.T @ r_orbit

    def component(k: int) -> float:
        def integrand(s: float) -> float:
            r = axes.T @ (p + s * e)
            return float(axes[k] @ dipole_field(r, t, field, mu_m))

        return quad(integrand, sa, sb, epsabs=0.0, epsrel=1e-13, limit=200)[0]

    b = np.array([component(k) for k in range(3)])
    return np.cross(e, b)


def terms(x: np.ndarray, t: float, params: EDTParams, field: Field):
    """Mass matrix (6, 6), velocity terms (6,), gravity forces (6,), Lorentz forces per ampere (6, 2) at x, t."""
    fm, fc, fg, fj = _compiled()
    args = (*x[:6], *x[6:], params.m0, params.m1, params.m2, params.l1, params.l2, params.mu)
    mass = np.array(fm(*args), dtype=float)
    cor = np.array(fc(*args), dtype=float).ravel()
    grav = np.array(fg(*args), dtype=float).ravel()
    out = fj(*args)
    jac = [np.array(j, dtype=float) for j in out[:3]]
    pos = [np.array(p, dtype=float).ravel() for p in out[3:]]
    e1 = (pos[1] - pos[0]) / params.l1
    e2 = (pos[2] - pos[1]) / params.l2
    mum = params.mu_m
    f0 = _half_tether_force(pos[0], e1, 0.0, params.l1 / 2, t, field, mum)
    f11 = _half_tether_force(pos[0], e1, params.l1 / 2, params.l1, t, field, mum)
    f21 = _half_tether_force(pos[1], e2, 0.0, params.l2 / 2, t, field, mum)
    f2 = _half_tether_force(pos[1], e2, params.l2 / 2, params.l2, t, field, mum)
    q1 = jac[0].T @ f0 + jac[1].T @ f11
    q2 = jac[1].T @ f21 + jac[2].T @ f2
    return mass, cor, grav, np.column_stack([q1, q2])


def symbolic_affine_3d(x: np.ndarray, t: float, params: EDTParams, field: Field) -> tuple[np.ndarray, np.ndarray]:
    """f (6,) and g (6, 2) of d^2 q/dt^2 = f + g u for the 3-D state x (12,) at time t (s), independently."""
    mass, cor, grav, lorentz = terms(x, t, params, field)
    return np.linalg.solve(mass, grav - cor), np.linalg.solve(mass, lorentz)


if __name__ == "__main__":
    sp.pprint(sp.simplify(lagrangian_terms()[0]))
