"""An independent derivation of the equations of motion with sympy (test-only).

Lagrange's equations are formed directly in the generalised coordinates
q = (Rc, eta, theta1, theta2) of docs/model.md -- not in the inertial-angle
coordinates the kernel uses -- from T = sum_k m_k |dP_k/dt|^2 / 2 and
V = -sum_k mu m_k / |P_k|; the lumped Lorentz forces of paper Eq. 3 are
integrated by adaptive quadrature instead of the closed form.  Run as a
script it prints M(q), the velocity terms and the gravity forces.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp
from scipy.integrate import quad

from edt_gym.physics.params import EDTParams

q = sp.symbols("R_c eta theta1 theta2", real=True)
dq = sp.symbols("dR_c deta dtheta1 dtheta2", real=True)
m0, m1, m2, l1, l2, mu = sp.symbols("m0 m1 m2 l1 l2 mu", positive=True)


def _positions():
    rc, eta, th1, th2 = q
    mt = m0 + m1 + m2
    phi1 = eta + th1
    phi2 = eta + th1 + th2
    e1 = sp.Matrix([sp.cos(phi1), sp.sin(phi1)])
    e2 = sp.Matrix([sp.cos(phi2), sp.sin(phi2)])
    c = rc * sp.Matrix([sp.cos(eta), sp.sin(eta)])
    rho0 = -((m1 + m2) * l1 * e1 + m2 * l2 * e2) / mt
    p0 = c + rho0
    p1 = p0 + l1 * e1
    p2 = p1 + l2 * e2
    return [p0, p1, p2]


@functools.lru_cache(maxsize=1)
def lagrangian_terms():
    """Symbolic mass matrix M(q), velocity terms C(q, dq), gravity forces Qg(q) and Jacobians dP_k/dq."""
    pos = _positions()
    masses = [m0, m1, m2]
    jac = [p.jacobian(sp.Matrix(q)) for p in pos]
    vel = [j * sp.Matrix(dq) for j in jac]
    t_kin = sum(m * (v.T * v)[0] for m, v in zip(masses, vel, strict=False)) / 2
    v_pot = -sum(mu * m / sp.sqrt((p.T * p)[0]) for m, p in zip(masses, pos, strict=False))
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
        sp.lambdify(args, mass, "numpy"),
        sp.lambdify(args, coriolis, "numpy"),
        sp.lambdify(args, grav, "numpy"),
        sp.lambdify(args, [*jac, *pos], "numpy"),
    )


def _half_tether_force(p: np.ndarray, e: np.ndarray, sa: float, sb: float, mu_m: float) -> np.ndarray:
    """mu_m n integral ds / |p + s e|^3 by adaptive quadrature (force per ampere, N/A)."""
    val, _ = quad(lambda s: np.linalg.norm(p + s * e) ** -3, sa, sb, epsabs=0.0, epsrel=1e-13, limit=200)
    return mu_m * val * np.array([e[1], -e[0]])


def _terms(x: np.ndarray, params: EDTParams):
    """Mass matrix, velocity terms, gravity forces and Lorentz forces per ampere (4, 2) at state x."""
    fm, fc, fg, fj = _compiled()
    args = (*x[:4], *x[4:], params.m0, params.m1, params.m2, params.l1, params.l2, params.mu)
    mass = np.array(fm(*args), dtype=float)
    cor = np.array(fc(*args), dtype=float).ravel()
    grav = np.array(fg(*args), dtype=float).ravel()
    out = fj(*args)
    jac = [np.array(j, dtype=float) for j in out[:3]]
    pos = [np.array(p, dtype=float).ravel() for p in out[3:]]
    phi1 = x[1] + x[2]
    phi2 = phi1 + x[3]
    e1 = np.array([np.cos(phi1), np.sin(phi1)])
    e2 = np.array([np.cos(phi2), np.sin(phi2)])
    mum = params.mu_m
    # tether 1 (upper end satellite 0): first half at 0, second half at 1; tether 2 likewise from 1
    f0 = _half_tether_force(pos[0], e1, 0.0, params.l1 / 2, mum)
    f11 = _half_tether_force(pos[0], e1, params.l1 / 2, params.l1, mum)
    f21 = _half_tether_force(pos[1], e2, 0.0, params.l2 / 2, mum)
    f2 = _half_tether_force(pos[1], e2, params.l2 / 2, params.l2, mum)
    q1 = jac[0].T @ f0 + jac[1].T @ f11
    q2 = jac[1].T @ f21 + jac[2].T @ f2
    return mass, cor, grav, np.column_stack([q1, q2])


def symbolic_affine(x: np.ndarray, params: EDTParams) -> tuple[np.ndarray, np.ndarray]:
    """f (4,) and g (4, 2) of d^2 q/dt^2 = f + g u from the independent derivation."""
    mass, cor, grav, lorentz = _terms(x, params)
    return np.linalg.solve(mass, grav - cor), np.linalg.solve(mass, lorentz)


def symbolic_reference_affine(xm: np.ndarray, a_m: float, params: EDTParams) -> tuple[np.ndarray, np.ndarray]:
    """fM (2,), gM (2, 2): the theta rows of Lagrange's equations with the orbit prescribed circular.

    With Rc = a_m, dRc = 0, deta = n and ddRc = ddeta = 0 the theta rows read
    M[2:, 2:] ddtheta = Q[2:] - C[2:].
    """
    n = np.sqrt(params.mu / a_m**3)
    x = np.array([a_m, 0.3, xm[0], xm[1], 0.0, n, xm[2], xm[3]])
    mass, cor, grav, lorentz = _terms(x, params)
    blk = mass[2:, 2:]
    return np.linalg.solve(blk, grav[2:] - cor[2:]), np.linalg.solve(blk, lorentz[2:])


if __name__ == "__main__":
    mass, coriolis, grav, _, _ = lagrangian_terms()
    sp.pprint(sp.simplify(mass))
    print(coriolis)
    print(grav)
