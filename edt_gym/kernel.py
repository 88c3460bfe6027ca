"""Compiled kernel: the one copy of the equations of motion (numba, SI units).

Every consumer -- :class:`edt_gym.dynamics.EDTModel`, the environment, the
vector environment, the controllers and the continuous-time simulator -- ends
up in the functions of this module.  They are plain ``numba.njit`` functions
on float64 scalars and arrays in fixed SI units (m, rad, s, A); conversion and
validation happen at the edges (``dynamics.py``, ``env.py``).

Model (``../shared/MODEL.md``; paper Eqs. 1-4).  The kinetic energy separates
because C is the centre of mass.  In the coordinates
``p = (Rc, eta, phi1, phi2)`` with the inertial tether angles
``phi1 = eta + theta1``, ``phi2 = eta + theta1 + theta2`` it is

    T = M (dRc^2 + Rc^2 deta^2) / 2
        + (A11 w1^2 + 2 A12 cos(theta2) w1 w2 + A22 w2^2) / 2,

    A11 = m0 (m1 + m2) l1^2 / M,  A22 = m2 (m0 + m1) l2^2 / M,
    A12 = m0 m2 l1 l2 / M,        w_k = dphi_k,

so Lagrange's equations in ``p`` have a block-diagonal mass matrix
(``docs/derivation.md`` has every step):

    M ddRc - M Rc deta^2                 = Q_R
    M Rc^2 ddeta + 2 M Rc dRc deta       = Q_eta
    A11 a1 + A12 c a2 - A12 sin(th2) w2^2 = Q_phi1     (a_k = ddphi_k, c = cos th2)
    A12 c a1 + A22 a2 + A12 sin(th2) w1^2 = Q_phi2

with ``Q_j = sum_k F_k . dP_k/dp_j`` over the exact point-mass gravity
``-mu m_k P_k / |P_k|^3`` and the lumped Lorentz forces of paper Eq. 3.  The
map p -> q = (Rc, eta, theta1, theta2) is linear and constant, so
``ddtheta1 = a1 - ddeta`` and ``ddtheta2 = a2 - a1``.  Gravity and the
velocity terms give ``f``; the Lorentz forces per ampere give the columns of
``g`` (MODEL.md: d^2 q/dt^2 = f(x) + g(x) u).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# The first 8 entries of the packed parameter vector are EDTParams.as_array(): m0, m1, m2, l1, l2, mu, mu_m, R_E.

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


@nb.njit(**_JIT)
def _half_tether_from_radii(b, c2, sa, sb, ra, rb):
    """J of :func:`half_tether_integral` given b = p.e, c2 = |p x e|^2 and the end radii ra, rb (m)."""
    ua = sa + b
    ub = sb + b
    if ua * ub >= 0.0:
        return (ub - ua) * (ub + ua) / (ra * rb * (ub * ra + ua * rb))
    return (ub * ra - ua * rb) / (c2 * ra * rb)


@nb.njit(**_JIT)
def half_tether_integral(px: float, py: float, ex: float, ey: float, sa: float, sb: float) -> float:
    """J = integral_{sa}^{sb} ds / |p + s e|^3, in 1/m^2 (MODEL.md, "Lorentz force").

    ``p`` (m) is the position of the tether's upper end relative to Earth's
    centre, ``e`` the tether's unit vector and ``sa < sb`` (m) the arc-length
    limits of the half tether.  With b = p.e, c2 = |p x e|^2, u_i = s_i + b and
    r_i = sqrt(u_i^2 + c2):

    * u_a, u_b of one sign (the usual case, the nearest point to Earth's centre
      is outside the segment, always so for a near-radial tether where
      c2 -> 0): MODEL.md's form (u_b - u_a)(u_b + u_a) / (r_a r_b (u_b r_a + u_a r_b)),
      whose denominator has no cancellation;
    * otherwise (the segment passes its nearest point, a near-horizontal tether):
      the algebraically equal (u_b r_a - u_a r_b) / (c2 r_a r_b), where both
      terms of the numerator are non-negative and c2 is of order |p|^2.

    c2 is taken as the squared cross product, which is free of the cancellation
    of |p|^2 - b^2.
    """
    b = px * ex + py * ey
    cr = px * ey - py * ex
    c2 = cr * cr
    ra = math.sqrt((sa + b) * (sa + b) + c2)
    rb = math.sqrt((sb + b) * (sb + b) + c2)
    return _half_tether_from_radii(b, c2, sa, sb, ra, rb)


N_PACKED = 21  # length of the packed parameter vector (8 physical values + derived constants)


def pack_params(base: np.ndarray) -> np.ndarray:
    """Packed parameter vector of the kernel from (m0, m1, m2, l1, l2, mu, mu_m, earth_radius).

    Appends the constants the equations use at every stage, so that the hot
    path has no divisions by parameters: 1/M, the mass ratios of the
    positions rho_k, the inertia coefficients A11, A22, A12/cos(theta2), mu m_k
    and the half-tether lengths.
    """
    m0, m1, m2, l1, l2, mu, mum, re = (float(v) for v in base)
    mt = m0 + m1 + m2
    return np.array(
        [
            m0, m1, m2, l1, l2, mu, mum, re,
            1.0 / mt,
            (m1 + m2) / mt,
            m0 / mt,
            m2 / mt,
            (m0 + m1) / mt,
            m0 * (m1 + m2) * l1 * l1 / mt,
            m2 * (m0 + m1) * l2 * l2 / mt,
            m0 * m2 * l1 * l2 / mt,
            mu * m0,
            mu * m1,
            mu * m2,
            0.5 * l1,
            0.5 * l2,
        ]
    )  # fmt: skip


@nb.njit(**_JIT)
def _core(rc, th1, th2, deta, dth1, dth2, prm):
    """Generalised-force part of the equations in p = (Rc, eta, phi1, phi2).

    Inputs in m, rad, rad/s; ``prm`` the packed parameters (:func:`pack_params`).
    Gravity and the aligned dipole are axisymmetric, so every projection is
    evaluated in the local frame at C (x radial, y along-track), where eta
    drops out.  Returns 12 floats in three groups of four -- drift (gravity +
    velocity terms), Lorentz per ampere in tether 1, Lorentz per ampere in
    tether 2 -- each group being ``(Q_R / M, Q_eta / M, a1, a2)``: the radial
    and tangential generalised forces divided by the total mass (m/s^2 and
    m^2/s^2) and the internal angular accelerations ddphi1, ddphi2 (rad/s^2)
    solved from the tether equations (block-diagonal mass matrix, see the
    module docstring).
    """
    l1 = prm[3]
    l2 = prm[4]
    mum = prm[6]
    inv_mt = prm[8]
    r01 = prm[9]  # (m1 + m2) / M
    r0m = prm[10]  # m0 / M
    r2m = prm[11]  # m2 / M
    r3m = prm[12]  # (m0 + m1) / M
    a11 = prm[13]
    a22 = prm[14]
    a12c = prm[15]
    h1 = prm[19]
    h2 = prm[20]

    # tether unit vectors in the local frame: e_k = (cos, sin) of theta1, theta1 + theta2
    c1 = math.cos(th1)
    s1 = math.sin(th1)
    cth2 = math.cos(th2)
    sth2 = math.sin(th2)
    c2 = c1 * cth2 - s1 * sth2
    s2 = s1 * cth2 + c1 * sth2

    # positions relative to Earth's centre (MODEL.md), radii and midpoint radii of the tethers
    p0x = rc - (r01 * l1 * c1 + r2m * l2 * c2)
    p0y = -(r01 * l1 * s1 + r2m * l2 * s2)
    p1x = p0x + l1 * c1
    p1y = p0y + l1 * s1
    p2x = p1x + l2 * c2
    p2y = p1y + l2 * s2
    d0 = p0x * p0x + p0y * p0y
    d1 = p1x * p1x + p1y * p1y
    d2 = p2x * p2x + p2y * p2y
    rr0 = math.sqrt(d0)
    r1 = math.sqrt(d1)
    r2 = math.sqrt(d2)

    # point-mass gravity forces, N
    k0 = -prm[16] / (d0 * rr0)
    k1 = -prm[17] / (d1 * r1)
    k2 = -prm[18] / (d2 * r2)
    g0x = k0 * p0x
    g0y = k0 * p0y
    g1x = k1 * p1x
    g1y = k1 * p1y
    g2x = k2 * p2x
    g2y = k2 * p2y

    # lumped Lorentz forces per ampere (paper Eq. 3): F = mu_m n J, n = e x z; J in closed form
    b1 = p0x * c1 + p0y * s1
    q1c = p0x * s1 - p0y * c1
    cc1 = q1c * q1c
    rm1 = math.sqrt((h1 + b1) * (h1 + b1) + cc1)
    j0 = mum * _half_tether_from_radii(b1, cc1, 0.0, h1, rr0, rm1)
    j11 = mum * _half_tether_from_radii(b1, cc1, h1, l1, rm1, r1)
    b2 = p1x * c2 + p1y * s2
    q2c = p1x * s2 - p1y * c2
    cc2 = q2c * q2c
    rm2 = math.sqrt((h2 + b2) * (h2 + b2) + cc2)
    j21 = mum * _half_tether_from_radii(b2, cc2, 0.0, h2, r1, rm2)
    j2 = mum * _half_tether_from_radii(b2, cc2, h2, l2, rm2, r2)
    n1x = s1
    n1y = -c1
    n2x = s2
    n2y = -c2

    # Lagrange coefficients; projections of force sums on dP/dphi_k:
    #   dP_k/dphi1 = c_k1 l1 e1perp, c_01 = -(m1+m2)/M, c_11 = c_21 = m0/M
    #   dP_k/dphi2 = c_k2 l2 e2perp, c_02 = c_12 = -m2/M, c_22 = (m0+m1)/M
    a12 = a12c * cth2
    inv_det = 1.0 / (a11 * a22 - a12 * a12)
    w1 = deta + dth1
    w2 = w1 + dth2
    b12 = a12c * sth2
    # e1perp . n2 and e2perp . n1 (e_perp . n_k = -cos of the angle between the tethers; e_k perp . n_k = -1)
    e1n2 = -s1 * n2x + c1 * n2y
    e2n1 = -s2 * n1x + c2 * n1y

    # --- drift: gravity plus velocity terms
    sx = g0x + g1x + g2x
    sy = g0y + g1y + g2y
    qr = sx * inv_mt
    qe = rc * sy * inv_mt
    fx = -r01 * g0x + r0m * (g1x + g2x)
    fy = -r01 * g0y + r0m * (g1y + g2y)
    q1 = l1 * (-s1 * fx + c1 * fy) + b12 * w2 * w2
    fx = -r2m * (g0x + g1x) + r3m * g2x
    fy = -r2m * (g0y + g1y) + r3m * g2y
    q2 = l2 * (-s2 * fx + c2 * fy) - b12 * w1 * w1
    fa1 = (a22 * q1 - a12 * q2) * inv_det
    fa2 = (a11 * q2 - a12 * q1) * inv_det

    # --- tether 1 per ampere: j0 n1 at satellite 0, j11 n1 at satellite 1
    jt = j0 + j11
    ur1 = jt * n1x * inv_mt
    ue1 = rc * jt * n1y * inv_mt
    q1 = -l1 * (-r01 * j0 + r0m * j11)
    q2 = l2 * (-r2m * jt) * e2n1
    ua11 = (a22 * q1 - a12 * q2) * inv_det
    ua12 = (a11 * q2 - a12 * q1) * inv_det

    # --- tether 2 per ampere: j21 n2 at satellite 1, j2 n2 at satellite 2
    jt = j21 + j2
    ur2 = jt * n2x * inv_mt
    ue2 = rc * jt * n2y * inv_mt
    q1 = l1 * (r0m * jt) * e1n2
    q2 = -l2 * (-r2m * j21 + r3m * j2)
    ua21 = (a22 * q1 - a12 * q2) * inv_det
    ua22 = (a11 * q2 - a12 * q1) * inv_det

    return (qr, qe, fa1, fa2, ur1, ue1, ua11, ua12, ur2, ue2, ua21, ua22)


@nb.njit(**_JIT)
def plant_affine(rc, eta, th1, th2, drc, deta, dth1, dth2, prm):
    """Affine form of the plant, paper Eq. 4: d^2 q/dt^2 = f + g u.

    (``eta`` is accepted for the state's fixed layout; by axisymmetry f and g do not depend on it.)

    State in m, rad, m/s, rad/s; returns 12 floats
    ``(f0, f1, f2, f3, g00, g01, g10, g11, g20, g21, g30, g31)`` with f in
    (m/s^2, rad/s^2, rad/s^2, rad/s^2) and g the same per ampere, ``g[i, k]``
    the effect of the current in tether k+1 on coordinate i.
    """
    qr, qe, fa1, fa2, ur1, ue1, ua11, ua12, ur2, ue2, ua21, ua22 = _core(rc, th1, th2, deta, dth1, dth2, prm)
    inv_rc = 1.0 / rc
    inv_r2 = inv_rc * inv_rc
    f0 = rc * deta * deta + qr
    f1 = qe * inv_r2 - 2.0 * drc * deta * inv_rc
    g10 = ue1 * inv_r2
    g11 = ue2 * inv_r2
    return (
        f0,
        f1,
        fa1 - f1,
        fa2 - fa1,
        ur1,
        ur2,
        g10,
        g11,
        ua11 - g10,
        ua21 - g11,
        ua12 - ua11,
        ua22 - ua21,
    )


@nb.njit(**_JIT)
def reference_affine(thm1, thm2, dthm1, dthm2, t, a_m, prm):
    """Circular-orbit reference model (MODEL.md): d^2 thetaM = fM + gM uM.

    The same tether system with the orbit prescribed: Rc = a_m (m),
    eta = n t, n = sqrt(mu / a_m^3), dRc = 0, deta = n, ddRc = ddeta = 0.
    Returns ``(fM0, fM1, gM00, gM01, gM10, gM11)`` in rad/s^2 and rad/s^2/A.
    (Gravity and the aligned dipole are axisymmetric, so the result does not
    depend on t or eta; t is kept for the paper's fM(xM, t) form.)
    """
    n = math.sqrt(prm[5] / (a_m * a_m * a_m))
    _qr, _qe, fa1, fa2, _ur1, _ue1, ua11, ua12, _ur2, _ue2, ua21, ua22 = _core(a_m, thm1, thm2, n, dthm1, dthm2, prm)
    return (fa1, fa2 - fa1, ua11, ua21, ua12 - ua11, ua22 - ua21)


@nb.njit(**_JIT)
def _accel(q0, q1, q2, q3, v0, v1, v2, v3, i1, i2, prm):
    """Generalised accelerations f + g u (4 floats) for coordinates q, rates v and currents (A)."""
    f0, f1, f2, f3, g00, g01, g10, g11, g20, g21, g30, g31 = plant_affine(q0, q1, q2, q3, v0, v1, v2, v3, prm)
    return (f0 + g00 * i1 + g01 * i2, f1 + g10 * i1 + g11 * i2, f2 + g20 * i1 + g21 * i2, f3 + g30 * i1 + g31 * i2)


@nb.njit(**_JIT)
def rk4_scalars(q0, q1, q2, q3, v0, v1, v2, v3, i1, i2, prm, h, nsub):
    """``nsub`` classical RK4 steps of ``h`` s of the plant from state (q, v); returns the new 8 values.

    The currents (A) are held constant over the interval (zero-order hold).  Written on
    scalars (q: coordinates, v: rates) so that the stages stay in registers instead of
    going through small temporary arrays.
    ``prm`` is the packed parameter vector or the same values as a tuple (:func:`param_row`).
    """
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(nsub):
        a10, a11, a12, a13 = _accel(q0, q1, q2, q3, v0, v1, v2, v3, i1, i2, prm)
        qa0, qa1, qa2, qa3 = q0 + hh * v0, q1 + hh * v1, q2 + hh * v2, q3 + hh * v3
        va0, va1, va2, va3 = v0 + hh * a10, v1 + hh * a11, v2 + hh * a12, v3 + hh * a13
        a20, a21, a22, a23 = _accel(qa0, qa1, qa2, qa3, va0, va1, va2, va3, i1, i2, prm)
        qb0, qb1, qb2, qb3 = q0 + hh * va0, q1 + hh * va1, q2 + hh * va2, q3 + hh * va3
        vb0, vb1, vb2, vb3 = v0 + hh * a20, v1 + hh * a21, v2 + hh * a22, v3 + hh * a23
        a30, a31, a32, a33 = _accel(qb0, qb1, qb2, qb3, vb0, vb1, vb2, vb3, i1, i2, prm)
        qc0, qc1, qc2, qc3 = q0 + h * vb0, q1 + h * vb1, q2 + h * vb2, q3 + h * vb3
        vc0, vc1, vc2, vc3 = v0 + h * a30, v1 + h * a31, v2 + h * a32, v3 + h * a33
        a40, a41, a42, a43 = _accel(qc0, qc1, qc2, qc3, vc0, vc1, vc2, vc3, i1, i2, prm)
        q0 += h6 * (v0 + 2.0 * va0 + 2.0 * vb0 + vc0)
        q1 += h6 * (v1 + 2.0 * va1 + 2.0 * vb1 + vc1)
        q2 += h6 * (v2 + 2.0 * va2 + 2.0 * vb2 + vc2)
        q3 += h6 * (v3 + 2.0 * va3 + 2.0 * vb3 + vc3)
        v0 += h6 * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 += h6 * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        v2 += h6 * (a12 + 2.0 * a22 + 2.0 * a32 + a42)
        v3 += h6 * (a13 + 2.0 * a23 + 2.0 * a33 + a43)
    return q0, q1, q2, q3, v0, v1, v2, v3


@nb.njit(**_JIT)
def rk4_plant(x, i1, i2, prm, h, nsub):
    """Advance the plant state ``x`` (8,) in place by ``nsub`` RK4 steps of ``h`` s, currents (A) held."""
    x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7] = rk4_scalars(
        x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], i1, i2, prm, h, nsub
    )


@nb.njit(**_JIT)
def rk4_reference_scalars(m0, m1, m2, m3, t0, a_m, i1, i2, prm, h, nsub):
    """``nsub`` RK4 steps of ``h`` s of the reference model from (thetaM, dthetaM) at time ``t0`` (s)."""
    hh = 0.5 * h
    h6 = h / 6.0
    t = t0
    for _ in range(nsub):
        f0, f1, g00, g01, g10, g11 = reference_affine(m0, m1, m2, m3, t, a_m, prm)
        a10, a11 = f0 + g00 * i1 + g01 * i2, f1 + g10 * i1 + g11 * i2
        pa0, pa1, ra0, ra1 = m0 + hh * m2, m1 + hh * m3, m2 + hh * a10, m3 + hh * a11
        f0, f1, g00, g01, g10, g11 = reference_affine(pa0, pa1, ra0, ra1, t + hh, a_m, prm)
        a20, a21 = f0 + g00 * i1 + g01 * i2, f1 + g10 * i1 + g11 * i2
        pb0, pb1, rb0, rb1 = m0 + hh * ra0, m1 + hh * ra1, m2 + hh * a20, m3 + hh * a21
        f0, f1, g00, g01, g10, g11 = reference_affine(pb0, pb1, rb0, rb1, t + hh, a_m, prm)
        a30, a31 = f0 + g00 * i1 + g01 * i2, f1 + g10 * i1 + g11 * i2
        pc0, pc1, rc0, rc1 = m0 + h * rb0, m1 + h * rb1, m2 + h * a30, m3 + h * a31
        f0, f1, g00, g01, g10, g11 = reference_affine(pc0, pc1, rc0, rc1, t + h, a_m, prm)
        a40, a41 = f0 + g00 * i1 + g01 * i2, f1 + g10 * i1 + g11 * i2
        m0 += h6 * (m2 + 2.0 * ra0 + 2.0 * rb0 + rc0)
        m1 += h6 * (m3 + 2.0 * ra1 + 2.0 * rb1 + rc1)
        m2 += h6 * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        m3 += h6 * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        t += h
    return m0, m1, m2, m3


@nb.njit(**_JIT)
def rk4_reference(xm, t0, a_m, i1, i2, prm, h, nsub):
    """Advance the reference state ``xm`` (4,) in place from time ``t0`` (s) by ``nsub`` RK4 steps of ``h`` s."""
    xm[0], xm[1], xm[2], xm[3] = rk4_reference_scalars(xm[0], xm[1], xm[2], xm[3], t0, a_m, i1, i2, prm, h, nsub)


@nb.njit(**_JIT)
def param_row(prms, i):
    """Row ``i`` of a (N, N_PACKED) parameter array as a tuple (no array view is created)."""
    return (
        prms[i, 0], prms[i, 1], prms[i, 2], prms[i, 3], prms[i, 4], prms[i, 5], prms[i, 6], prms[i, 7],
        prms[i, 8], prms[i, 9], prms[i, 10], prms[i, 11], prms[i, 12], prms[i, 13], prms[i, 14],
        prms[i, 15], prms[i, 16], prms[i, 17], prms[i, 18], prms[i, 19], prms[i, 20],
    )  # fmt: skip


@nb.njit(**_JIT)
def affine_batch(xs, prm, f_out, g_out):
    """Batched affine form: ``xs`` (N, 8) -> ``f_out`` (N, 4), ``g_out`` (N, 4, 2)."""
    for i in range(xs.shape[0]):
        r = plant_affine(xs[i, 0], xs[i, 1], xs[i, 2], xs[i, 3], xs[i, 4], xs[i, 5], xs[i, 6], xs[i, 7], prm)
        for j in range(4):
            f_out[i, j] = r[j]
        for j in range(4):
            g_out[i, j, 0] = r[4 + 2 * j]
            g_out[i, j, 1] = r[5 + 2 * j]


@nb.njit(**_JIT)
def reference_affine_batch(xms, ts, a_m, prm, f_out, g_out):
    """Batched reference model: ``xms`` (N, 4), ``ts`` (N,) -> ``f_out`` (N, 2), ``g_out`` (N, 2, 2)."""
    for i in range(xms.shape[0]):
        r = reference_affine(xms[i, 0], xms[i, 1], xms[i, 2], xms[i, 3], ts[i], a_m, prm)
        f_out[i, 0] = r[0]
        f_out[i, 1] = r[1]
        g_out[i, 0, 0] = r[2]
        g_out[i, 0, 1] = r[3]
        g_out[i, 1, 0] = r[4]
        g_out[i, 1, 1] = r[5]


@nb.njit(**_JIT)
def rk4_plant_batch(xs, us, prm, h, nsub):
    """Advance every row of ``xs`` (N, 8) in place, currents ``us`` (N, 2) A held."""
    for i in range(xs.shape[0]):
        rk4_plant(xs[i], us[i, 0], us[i, 1], prm, h, nsub)
