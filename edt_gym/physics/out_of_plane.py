"""The out-of-plane (3-D) libration model, docs/model.md E4: one copy of its equations (numba, SI units).

Generalised coordinates q = [Rc, eta, theta1, theta2, phi1, phi2] (m, rad), state x = [q, dq/dt] (12,;
layout.STATE3D_NAMES).  The centre of mass C moves in the fixed orbit plane; tether k's unit vector in the
local frame at C (x radial, y along-track, z = h the orbit normal) is

    e_k = (cos phi_k cos a_k, cos phi_k sin a_k, sin phi_k),   a1 = theta1,  a2 = theta1 + theta2,

the satellites sit at P_k = Rc (cos eta, sin eta, 0) + R_z(eta) rho_k with docs/model.md's rho_k (the
centre-of-mass condition), and d^2 q/dt^2 = f(x, t) + g(x, t) u follows from Lagrange's equations of
T = sum m_k |dP_k/dt|^2 / 2, V = -sum mu m_k / |P_k| with the generalised forces of exact point-mass gravity
and of the lumped Lorentz forces of the full 3-D dipole field of E1.

Derivation (docs/derivation.md, section 6).  With sum m_k rho_k = 0 the kinetic energy separates,

    T = M (dRc^2 + Rc^2 deta^2) / 2 + (A11 |dE1|^2 + 2 A12 dE1.dE2 + A22 |dE2|^2) / 2,

E_k = R_z(eta) e_k the inertial tether vectors, A11, A22, A12 the planar model's inertia coefficients
(kernel.py).  E_k depends only on the inertial in-plane angle psi_k = eta + a_k and on phi_k, so in
p = (Rc, eta, psi1, phi1, psi2, phi2) the mass matrix is block diagonal: the orbit rows are the planar
ones, and for a coordinate s of tether j

    sum_i A_ji dE_j/ds . (J_i ds_i'' + c_i) = Q_s,    J_i = [dE_i/dpsi_i, dE_i/dphi_i],
    c_i = -cos(phi_i) w_i^2 u_i - 2 sin(phi_i) w_i dphi_i v_i - dphi_i^2 E_i

(w_i = dpsi_i, u_i = (cos, sin, 0) of psi_i, v_i = (-sin, cos, 0) of psi_i): a 4 x 4 symmetric system,
solved by its 2 x 2 blocks (psi, phi) with the Schur complement of the psi block.  At phi = 0 the coupling
block vanishes exactly and the psi block is the planar model's, so the planar rows come out as the
planar kernel's.  The map p -> q is linear and constant: ddtheta1 = ddpsi1 - ddeta, ddtheta2 = ddpsi2 -
ddpsi1.  The normal component of the total external force does not enter (C stays in the plane: the
constraint force on each mass is m_k / M of it, which moves no tether).

Lorentz force: I_k e_k x B(r, t) per unit length with B = (mu_m / |r|^3) (3 (m.r^) r^ - m), m = -N(t), each
half tether's integral (Gauss-Legendre, :data:`N_GAUSS` nodes per half: 1e-16 relative for 25 km halves
at r > 6400 km) lumped at the satellite at that end, as paper Eq. 3.  Everything is evaluated in the local
frame at C; the field's geometry (ex, ey, h = ex x ey, the pole) comes from the packed parameters' field
entries (:func:`edt_gym.physics.field.pack_field`).  E2/E3 (:func:`circuit_row_3d`): the EMF of each tether
by 8-point Gauss-Legendre of ((v - v_pl) x B) . e along it with the 3-D positions and velocities, and the
power and plasma bounds of :mod:`edt_gym.physics.circuit` on it.

Trigonometry by :func:`edt_gym.physics.kernel.sincos` (branch-free, within about 1 ulp of libm; the planar kernel's),
so that a later SIMD block of these equations can vectorize; the scalar functions here are written per state.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from edt_gym.physics import layout
from edt_gym.physics.circuit import (
    C_COROTATION,
    feasible_currents,
)
from edt_gym.physics.kernel import sincos

__all__ = [
    "N_GAUSS",
    "affine3d",
    "affine3d_batch",
    "circuit_batch_3d",
    "circuit_row_3d",
    "kinematics3d",
    "kinematics3d_batch",
    "lorentz3d",
    "lorentz3d_batch",
    "rk4_rows_3d",
]

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
_INLINE = {**_JIT, "inline": "always"}

#: Gauss-Legendre nodes per half tether of the Lorentz integrals (tests/physics/test_out_of_plane.py checks
#: the rule against adaptive quadrature: 1e-15 relative; the error bound ~ (l / 4 r)^(2 N_GAUSS) ~ 1e-18).
N_GAUSS = 3
_GL_X, _GL_W = np.polynomial.legendre.leggauss(N_GAUSS)
_EMF_X, _EMF_W = np.polynomial.legendre.leggauss(8)  # the EMF over a whole tether, as circuit.tether_emf


@nb.njit(**_INLINE)
def _moment_local(eta, t, prm):
    """Earth's dipole direction m = -N(t) (unit) in the local frame at C (x radial at ``eta``, y along-track, z = h).

    ``t`` in s; the pole N(t) = (sin b cos a, sin b sin a, cos b), a = pole_phase + omega_E t, and the orbit's
    axes ex, ey, h = ex x ey from the packed parameters' field entries.  Also returns Z (the Earth's axis) in
    the local frame, for the plasma's co-rotation.
    """
    sa, ca = sincos(prm[layout.P_POLE_PHASE] + prm[layout.P_OMEGA_E] * t)
    sb = prm[layout.P_SIN_TILT]
    nx = sb * ca
    ny = sb * sa
    nz = prm[layout.P_COS_TILT]
    exx, exy, exz = prm[layout.P_EX_X], prm[layout.P_EX_Y], prm[layout.P_EX_Z]
    eyx, eyy, eyz = prm[layout.P_EY_X], prm[layout.P_EY_Y], prm[layout.P_EY_Z]
    hx = exy * eyz - exz * eyy
    hy = exz * eyx - exx * eyz
    hz = exx * eyy - exy * eyx
    mex = -(nx * exx + ny * exy + nz * exz)
    mey = -(nx * eyx + ny * eyy + nz * eyz)
    mh = -(nx * hx + ny * hy + nz * hz)
    se, ce = sincos(eta)
    return ce * mex + se * mey, ce * mey - se * mex, mh, ce * exz + se * eyz, ce * eyz - se * exz, hz


@nb.njit(**_INLINE)
def _field_integral(px, py, pz, ex, ey, ez, sa, sb, mx, my, mz, mum):
    """integral_{sa}^{sb} B(p + s e) ds (T m) of the dipole of moment direction m (unit) and strength mu_m (T m^3).

    Gauss-Legendre with N_GAUSS nodes; p (m) and e (unit) in the local frame, sa < sb (m).
    """
    half = 0.5 * (sb - sa)
    mid = 0.5 * (sa + sb)
    ax = 0.0
    ay = 0.0
    az = 0.0
    a3 = 0.0
    for q in range(N_GAUSS):
        s = mid + half * _GL_X[q]
        rx = px + s * ex
        ry = py + s * ey
        rz = pz + s * ez
        r2 = rx * rx + ry * ry + rz * rz
        ir2 = 1.0 / r2
        ir3w = _GL_W[q] * ir2 / math.sqrt(r2)
        k = 3.0 * (mx * rx + my * ry + mz * rz) * ir3w * ir2
        ax += k * rx
        ay += k * ry
        az += k * rz
        a3 += ir3w
    scale = mum * half
    return scale * (ax - a3 * mx), scale * (ay - a3 * my), scale * (az - a3 * mz)


@nb.njit(**_INLINE)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(**_INLINE)
def _geometry3d(rc, th1, th2, ph1, ph2, prm):
    """Tether vectors, their partial derivatives and the satellites' positions in the local frame at C.

    Returns (e1, e2, E1psi, E1phi, E2psi, E2phi, p0, p1, p2) as 27 floats (3-vectors; positions in m from
    Earth's centre) and sin, cos of a1, a2 (4 floats), with e_k = (cos phi_k cos a_k, cos phi_k sin a_k,
    sin phi_k), a1 = th1, a2 = th1 + th2.
    """
    l1 = prm[layout.P_L1]
    l2 = prm[layout.P_L2]
    r01 = prm[layout.P_R01]
    r2m = prm[layout.P_R2M]
    s1, c1 = sincos(th1)
    sth2, cth2 = sincos(th2)
    c2 = c1 * cth2 - s1 * sth2  # cos, sin of a2 = theta1 + theta2 (as the planar kernel)
    s2 = s1 * cth2 + c1 * sth2
    sp1, cp1 = sincos(ph1)
    sp2, cp2 = sincos(ph2)
    e1x, e1y, e1z = cp1 * c1, cp1 * s1, sp1
    e2x, e2y, e2z = cp2 * c2, cp2 * s2, sp2
    # dE/dpsi = cos(phi) (-sin a, cos a, 0), dE/dphi = (-sin(phi) cos a, -sin(phi) sin a, cos(phi))
    u1x, u1y = -cp1 * s1, cp1 * c1
    v1x, v1y, v1z = -sp1 * c1, -sp1 * s1, cp1
    u2x, u2y = -cp2 * s2, cp2 * c2
    v2x, v2y, v2z = -sp2 * c2, -sp2 * s2, cp2
    p0x = rc - (r01 * l1 * e1x + r2m * l2 * e2x)
    p0y = -(r01 * l1 * e1y + r2m * l2 * e2y)
    p0z = -(r01 * l1 * e1z + r2m * l2 * e2z)
    p1x = p0x + l1 * e1x
    p1y = p0y + l1 * e1y
    p1z = p0z + l1 * e1z
    p2x = p1x + l2 * e2x
    p2y = p1y + l2 * e2y
    p2z = p1z + l2 * e2z
    return (
        e1x, e1y, e1z, e2x, e2y, e2z,
        u1x, u1y, 0.0, v1x, v1y, v1z, u2x, u2y, 0.0, v2x, v2y, v2z,
        p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z,
        s1, c1, s2, c2,
    )  # fmt: skip


@nb.njit(**_INLINE)
def lorentz3d(rc, eta, th1, th2, ph1, ph2, t, prm):
    """Lumped Lorentz forces per ampere (N/A) in the local frame at C: F0, F11 (tether 1), F21, F2 (tether 2).

    Each e_k x integral B ds over the half tether (docs/model.md E4), 12 floats (x, y, z of each), at time t (s).
    """
    geo = _geometry3d(rc, th1, th2, ph1, ph2, prm)
    e1x, e1y, e1z, e2x, e2y, e2z = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5]
    p0x, p0y, p0z, p1x, p1y, p1z = geo[18], geo[19], geo[20], geo[21], geo[22], geo[23]
    mx, my, mz, _zx, _zy, _zz = _moment_local(eta, t, prm)
    mum = prm[layout.P_MU_M]
    h1 = prm[layout.P_HALF_L1]
    h2 = prm[layout.P_HALF_L2]
    b0x, b0y, b0z = _field_integral(p0x, p0y, p0z, e1x, e1y, e1z, 0.0, h1, mx, my, mz, mum)
    b11x, b11y, b11z = _field_integral(p0x, p0y, p0z, e1x, e1y, e1z, h1, prm[layout.P_L1], mx, my, mz, mum)
    b21x, b21y, b21z = _field_integral(p1x, p1y, p1z, e2x, e2y, e2z, 0.0, h2, mx, my, mz, mum)
    b2x, b2y, b2z = _field_integral(p1x, p1y, p1z, e2x, e2y, e2z, h2, prm[layout.P_L2], mx, my, mz, mum)
    f0x, f0y, f0z = _cross(e1x, e1y, e1z, b0x, b0y, b0z)
    f11x, f11y, f11z = _cross(e1x, e1y, e1z, b11x, b11y, b11z)
    f21x, f21y, f21z = _cross(e2x, e2y, e2z, b21x, b21y, b21z)
    f2x, f2y, f2z = _cross(e2x, e2y, e2z, b2x, b2y, b2z)
    return f0x, f0y, f0z, f11x, f11y, f11z, f21x, f21y, f21z, f2x, f2y, f2z


@nb.njit(**_INLINE)
def _solve(bp1, bp2, bf1, bf2, p11, p12, p22, r12, r21, inv_det, z11, z12, z21, z22, s11, s12, s21, s22, inv_s):
    """(ddpsi1, ddpsi2, ddphi1, ddphi2) of the tether block [[P, R], [R^T, Q]] s'' = (b_psi, b_phi) by its blocks.

    x0 = P^-1 b_psi, y = S^-1 (b_phi - R^T x0), x = x0 - Z y with Z = P^-1 R, S = Q - R^T Z, R = [[0, r12], [r21, 0]].
    """
    x01 = (p22 * bp1 - p12 * bp2) * inv_det
    x02 = (p11 * bp2 - p12 * bp1) * inv_det
    rh1 = bf1 - r21 * x02
    rh2 = bf2 - r12 * x01
    y1 = (s22 * rh1 - s12 * rh2) * inv_s
    y2 = (s11 * rh2 - s21 * rh1) * inv_s
    return x01 - (z11 * y1 + z12 * y2), x02 - (z21 * y1 + z22 * y2), y1, y2


@nb.njit(**_INLINE)
def affine3d(rc, eta, th1, th2, ph1, ph2, drc, deta, dth1, dth2, dph1, dph2, t, prm):
    """Affine form of the 3-D model (docs/model.md E4): d^2 q/dt^2 = f(x, t) + g(x, t) u.

    State entries in m, rad, m/s, rad/s, ``t`` in s, ``prm`` the packed parameters (layout.PARAM_NAMES).
    Returns 18 floats: f0..f5 (m/s^2, rad/s^2 x 5), then g row by row, g00, g01, g10, ..., g51 (the same per A;
    g[i, k] the effect of the current in tether k + 1 on coordinate i).
    """
    l1 = prm[layout.P_L1]
    l2 = prm[layout.P_L2]
    inv_mt = prm[layout.P_INV_MT]
    r01 = prm[layout.P_R01]
    r0m = prm[layout.P_R0M]
    r2m = prm[layout.P_R2M]
    r3m = prm[layout.P_R3M]
    a11 = prm[layout.P_A11]
    a22 = prm[layout.P_A22]
    a12c = prm[layout.P_A12C]
    (
        e1x, e1y, e1z, e2x, e2y, e2z,
        u1x, u1y, _u1z, v1x, v1y, v1z, u2x, u2y, _u2z, v2x, v2y, v2z,
        p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z, s1, c1, s2, c2,
    ) = _geometry3d(rc, th1, th2, ph1, ph2, prm)  # fmt: skip

    # point-mass gravity, N
    d0 = p0x * p0x + p0y * p0y + p0z * p0z
    d1 = p1x * p1x + p1y * p1y + p1z * p1z
    d2 = p2x * p2x + p2y * p2y + p2z * p2z
    k0 = -prm[layout.P_MU_M0] / (d0 * math.sqrt(d0))
    k1 = -prm[layout.P_MU_M1] / (d1 * math.sqrt(d1))
    k2 = -prm[layout.P_MU_M2] / (d2 * math.sqrt(d2))
    g0x, g0y, g0z = k0 * p0x, k0 * p0y, k0 * p0z
    g1x, g1y, g1z = k1 * p1x, k1 * p1y, k1 * p1z
    g2x, g2y, g2z = k2 * p2x, k2 * p2y, k2 * p2z

    # mass matrix of (psi1, psi2 | phi1, phi2): blocks P (psi), R (psi rows, phi columns), Q (phi)
    cp1 = v1z  # cos(phi1)
    cp2 = v2z
    p11 = a11 * cp1 * cp1
    p22 = a22 * cp2 * cp2
    p12 = a12c * (u1x * u2x + u1y * u2y)
    q11 = a11
    q22 = a22
    q12 = a12c * (v1x * v2x + v1y * v2y + v1z * v2z)
    r12 = a12c * (u1x * v2x + u1y * v2y)  # psi1 row, phi2 column (dE/dphi_k . dE/dpsi_k = 0 on the diagonal)
    r21 = a12c * (u2x * v1x + u2y * v1y)  # psi2 row, phi1 column
    inv_det = 1.0 / (p11 * p22 - p12 * p12)
    # Z = P^-1 R (R = [[0, r12], [r21, 0]]) and the Schur complement S = Q - R^T Z
    z11 = -p12 * r21 * inv_det
    z12 = p22 * r12 * inv_det
    z21 = p11 * r21 * inv_det
    z22 = -p12 * r12 * inv_det
    s11 = q11 - r21 * z21
    s12 = q12 - r21 * z22
    s21 = q12 - r12 * z11
    s22 = q22 - r12 * z12
    inv_s = 1.0 / (s11 * s22 - s12 * s21)

    # velocity terms c_i = E_i'' - J_i s_i'' (inertial acceleration of the unit vectors at zero ddpsi, ddphi)
    w1 = deta + dth1
    w2 = w1 + dth2
    sp1 = e1z
    sp2 = e2z
    # c = -cos(phi) w^2 U - 2 sin(phi) w dphi W - dphi^2 e, U = (cos a, sin a, 0), W = (-sin a, cos a, 0):
    # cos(phi) U = (e_x, e_y, 0)
    k1 = 2.0 * sp1 * w1 * dph1
    k2 = 2.0 * sp2 * w2 * dph2
    q1 = w1 * w1 + dph1 * dph1
    q2 = w2 * w2 + dph2 * dph2
    c1x = -q1 * e1x + k1 * s1
    c1y = -q1 * e1y - k1 * c1
    c1z = -dph1 * dph1 * e1z
    c2x = -q2 * e2x + k2 * s2
    c2y = -q2 * e2y - k2 * c2
    c2z = -dph2 * dph2 * e2z
    # the inertia-weighted ones: tether 1's rows see A11 c1 + A12 c2, tether 2's A12 c1 + A22 c2
    h1x, h1y, h1z = a11 * c1x + a12c * c2x, a11 * c1y + a12c * c2y, a11 * c1z + a12c * c2z
    h2x, h2y, h2z = a12c * c1x + a22 * c2x, a12c * c1y + a22 * c2y, a12c * c1z + a22 * c2z

    # --- drift: generalised forces of gravity minus the velocity terms
    sx = g0x + g1x + g2x
    sy = g0y + g1y + g2y
    gx = -r01 * g0x + r0m * (g1x + g2x)
    gy = -r01 * g0y + r0m * (g1y + g2y)
    gz = -r01 * g0z + r0m * (g1z + g2z)
    bp1 = l1 * (u1x * gx + u1y * gy) - (u1x * h1x + u1y * h1y)
    bf1 = l1 * (v1x * gx + v1y * gy + v1z * gz) - (v1x * h1x + v1y * h1y + v1z * h1z)
    gx = -r2m * (g0x + g1x) + r3m * g2x
    gy = -r2m * (g0y + g1y) + r3m * g2y
    gz = -r2m * (g0z + g1z) + r3m * g2z
    bp2 = l2 * (u2x * gx + u2y * gy) - (u2x * h2x + u2y * h2y)
    bf2 = l2 * (v2x * gx + v2y * gy + v2z * gz) - (v2x * h2x + v2y * h2y + v2z * h2z)
    fp1, fp2, ff1, ff2 = _solve(bp1, bp2, bf1, bf2, p11, p12, p22, r12, r21, inv_det, z11, z12, z21, z22,
                                s11, s12, s21, s22, inv_s)  # fmt: skip
    inv_rc = 1.0 / rc
    inv_r2 = inv_rc * inv_rc
    f0 = rc * deta * deta + sx * inv_mt
    f1 = rc * sy * inv_mt * inv_r2 - 2.0 * drc * deta * inv_rc

    # --- Lorentz forces per ampere
    f0x, f0y, f0z, f11x, f11y, f11z, f21x, f21y, f21z, f2x, f2y, f2z = lorentz3d(rc, eta, th1, th2, ph1, ph2, t, prm)
    # tether 1: F0 at satellite 0, F11 at satellite 1
    ur1 = (f0x + f11x) * inv_mt
    ue1 = rc * (f0y + f11y) * inv_mt * inv_r2
    gx, gy, gz = -r01 * f0x + r0m * f11x, -r01 * f0y + r0m * f11y, -r01 * f0z + r0m * f11z
    bp1 = l1 * (u1x * gx + u1y * gy)
    bf1 = l1 * (v1x * gx + v1y * gy + v1z * gz)
    gx, gy, gz = -r2m * (f0x + f11x), -r2m * (f0y + f11y), -r2m * (f0z + f11z)
    bp2 = l2 * (u2x * gx + u2y * gy)
    bf2 = l2 * (v2x * gx + v2y * gy + v2z * gz)
    ap11, ap21, af11, af21 = _solve(bp1, bp2, bf1, bf2, p11, p12, p22, r12, r21, inv_det, z11, z12, z21, z22,
                                    s11, s12, s21, s22, inv_s)  # fmt: skip
    # tether 2: F21 at satellite 1, F2 at satellite 2
    ur2 = (f21x + f2x) * inv_mt
    ue2 = rc * (f21y + f2y) * inv_mt * inv_r2
    gx, gy, gz = r0m * (f21x + f2x), r0m * (f21y + f2y), r0m * (f21z + f2z)
    bp1 = l1 * (u1x * gx + u1y * gy)
    bf1 = l1 * (v1x * gx + v1y * gy + v1z * gz)
    gx, gy, gz = -r2m * f21x + r3m * f2x, -r2m * f21y + r3m * f2y, -r2m * f21z + r3m * f2z
    bp2 = l2 * (u2x * gx + u2y * gy)
    bf2 = l2 * (v2x * gx + v2y * gy + v2z * gz)
    ap12, ap22, af12, af22 = _solve(bp1, bp2, bf1, bf2, p11, p12, p22, r12, r21, inv_det, z11, z12, z21, z22,
                                    s11, s12, s21, s22, inv_s)  # fmt: skip
    return (
        f0, f1, fp1 - f1, fp2 - fp1, ff1, ff2,
        ur1, ur2,
        ue1, ue2,
        ap11 - ue1, ap12 - ue2,
        ap21 - ap11, ap22 - ap12,
        af11, af12,
        af21, af22,
    )  # fmt: skip


@nb.njit(**_JIT)
def affine3d_batch(xs, ts, prm, f_out, g_out):
    """Batched :func:`affine3d`: ``xs`` (N, 12), times ``ts`` (N,) s, ``prm`` (N_PACKED,) -> f (N, 6), g (N, 6, 2)."""
    for i in range(xs.shape[0]):
        r = affine3d(
            xs[i, 0], xs[i, 1], xs[i, 2], xs[i, 3], xs[i, 4], xs[i, 5],
            xs[i, 6], xs[i, 7], xs[i, 8], xs[i, 9], xs[i, 10], xs[i, 11], ts[i], prm,
        )  # fmt: skip
        for j in range(6):
            f_out[i, j] = r[j]
            g_out[i, j, 0] = r[6 + 2 * j]
            g_out[i, j, 1] = r[7 + 2 * j]


@nb.njit(**_INLINE)
def _derivative(y, i1, i2, t, prm, dy):
    """dx/dt of the 3-D plant at state ``y`` (12,), currents (A), time ``t`` (s) into ``dy`` (12,)."""
    r = affine3d(y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9], y[10], y[11], t, prm)
    for j in range(6):
        dy[j] = y[6 + j]
        dy[6 + j] = r[j] + r[6 + 2 * j] * i1 + r[7 + 2 * j] * i2


@nb.njit(**_JIT)
def _rk4_rows_3d(xs, us, ts, h, nsub, prms):
    n = xs.shape[0]
    x = np.empty(layout.N_STATE3D)  # work arrays: allocated once per call, not per step
    y = np.empty(layout.N_STATE3D)
    k = np.empty(layout.N_STATE3D)
    acc = np.empty(layout.N_STATE3D)
    one = prms.shape[0] == 1
    for i in range(n):
        prm = prms[0] if one else prms[i]
        i1 = us[i, 0]
        i2 = us[i, 1]
        for j in range(layout.N_STATE3D):
            x[j] = xs[i, j]
        t = ts[i]
        for _ in range(nsub):
            _derivative(x, i1, i2, t, prm, k)
            for j in range(layout.N_STATE3D):
                acc[j] = k[j]
                y[j] = x[j] + 0.5 * h * k[j]
            _derivative(y, i1, i2, t + 0.5 * h, prm, k)
            for j in range(layout.N_STATE3D):
                acc[j] += 2.0 * k[j]
                y[j] = x[j] + 0.5 * h * k[j]
            _derivative(y, i1, i2, t + 0.5 * h, prm, k)
            for j in range(layout.N_STATE3D):
                acc[j] += 2.0 * k[j]
                y[j] = x[j] + h * k[j]
            _derivative(y, i1, i2, t + h, prm, k)
            for j in range(layout.N_STATE3D):
                x[j] += (h / 6.0) * (acc[j] + k[j])
            t += h
        for j in range(layout.N_STATE3D):
            xs[i, j] = x[j]


def rk4_rows_3d(xs: np.ndarray, us: np.ndarray, ts: np.ndarray, h: float, nsub: int, prms: np.ndarray) -> None:
    """Advance every row of ``xs`` (N, 12) in place by ``nsub`` classical RK4 steps of ``h`` s, currents held.

    ``us`` (N, 2) A, ``ts`` (N,) the rows' times (s) at the start (not modified), ``prms`` (N, N_PACKED) each
    row's packed parameters, or (1, N_PACKED) for all.  Each row's arithmetic is independent of the others.

    Raises:
        ValueError: wrong shapes or dtypes (``xs`` must be a C-contiguous float64 array: it is advanced in place).
    """
    if not (isinstance(xs, np.ndarray) and xs.dtype == np.float64 and xs.ndim == 2 and xs.shape[1] == 12):
        raise ValueError(f"xs must be a float64 array of shape (N, 12) (advanced in place), got {np.shape(xs)}")
    n = xs.shape[0]
    us = np.ascontiguousarray(us, dtype=np.float64)
    ts = np.ascontiguousarray(np.broadcast_to(np.asarray(ts, dtype=np.float64), (n,)))
    prms = np.ascontiguousarray(prms, dtype=np.float64)
    if us.shape != (n, 2):
        raise ValueError(f"us must have shape ({n}, 2), got {us.shape}")
    if prms.ndim != 2 or prms.shape[1] != layout.N_PACKED or prms.shape[0] not in (1, n):
        raise ValueError(f"prms must have shape ({n}, {layout.N_PACKED}) or (1, {layout.N_PACKED}), got {prms.shape}")
    if not (isinstance(nsub, (int, np.integer)) and nsub >= 0):
        raise ValueError(f"nsub must be a non-negative int, got {nsub!r}")
    _rk4_rows_3d(xs, us, ts, float(h), int(nsub), prms)


# ------------------------------------------------------------------ kinematics, EMF and bounds (E2, E3)
@nb.njit(**_INLINE)
def kinematics3d(rc, eta, th1, th2, ph1, ph2, drc, deta, dth1, dth2, dph1, dph2, prm):
    """Positions (m, from Earth's centre) and inertial velocities (m/s) of the satellites, local frame at C.

    Returns 24 floats: p0, p1, p2 (x, y, z each), v0, v1, v2, then e1, e2 (the tether unit vectors).
    The velocities are the inertial ones expressed on the local axes (x radial, y along-track, z = h).
    """
    geo = _geometry3d(rc, th1, th2, ph1, ph2, prm)
    l1 = prm[layout.P_L1]
    l2 = prm[layout.P_L2]
    r01 = prm[layout.P_R01]
    r2m = prm[layout.P_R2M]
    w1 = deta + dth1
    w2 = w1 + dth2
    # dE_k/dt = dE/dpsi w_k + dE/dphi dphi_k
    d1x = geo[6] * w1 + geo[9] * dph1
    d1y = geo[7] * w1 + geo[10] * dph1
    d1z = geo[11] * dph1
    d2x = geo[12] * w2 + geo[15] * dph2
    d2y = geo[13] * w2 + geo[16] * dph2
    d2z = geo[17] * dph2
    v0x = drc - (r01 * l1 * d1x + r2m * l2 * d2x)
    v0y = rc * deta - (r01 * l1 * d1y + r2m * l2 * d2y)
    v0z = -(r01 * l1 * d1z + r2m * l2 * d2z)
    v1x, v1y, v1z = v0x + l1 * d1x, v0y + l1 * d1y, v0z + l1 * d1z
    v2x, v2y, v2z = v1x + l2 * d2x, v1y + l2 * d2y, v1z + l2 * d2z
    return (
        geo[18], geo[19], geo[20], geo[21], geo[22], geo[23], geo[24], geo[25], geo[26],
        v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z,
        geo[0], geo[1], geo[2], geo[3], geo[4], geo[5],
    )  # fmt: skip


@nb.njit(**_INLINE)
def _emf(ax, ay, az, vax, vay, vaz, vbx, vby, vbz, ex, ey, ez, length, mx, my, mz, zx, zy, zz, om, mum):
    """EMF (V) of a straight tether from a along e (unit) for ``length`` m, end velocities v_a, v_b (m/s).

    integral ((v - v_pl) x B) . e ds by 8-point Gauss-Legendre, v linear along the tether, v_pl = om Z x r
    (Z the Earth's axis and m the dipole direction, both in the local frame).  Positive drives current along e.
    """
    acc = 0.0
    for q in range(_EMF_X.shape[0]):
        frac = 0.5 * (1.0 + _EMF_X[q])
        s = length * frac
        rx = ax + s * ex
        ry = ay + s * ey
        rz = az + s * ez
        r2 = rx * rx + ry * ry + rz * rz
        ir2 = 1.0 / r2
        ir3 = ir2 / math.sqrt(r2)
        k = 3.0 * (mx * rx + my * ry + mz * rz) * ir3 * ir2
        bx = mum * (k * rx - ir3 * mx)
        by = mum * (k * ry - ir3 * my)
        bz = mum * (k * rz - ir3 * mz)
        plx, ply, plz = _cross(zx, zy, zz, rx, ry, rz)
        wx = vax + frac * (vbx - vax) - om * plx
        wy = vay + frac * (vby - vay) - om * ply
        wz = vaz + frac * (vbz - vaz) - om * plz
        cx, cy, cz = _cross(wx, wy, wz, bx, by, bz)
        acc += _EMF_W[q] * (cx * ex + cy * ey + cz * ez)
    return 0.5 * length * acc


@nb.njit(**_INLINE)
def circuit_row_3d(x, t, prm, circ, alt, log_ne, imax):
    """EMFs (V) and feasible currents (A) of both tethers for the 3-D state ``x`` (12,) at time ``t`` (s).

    Returns (emf1, emf2, lo1, hi1, lo2, hi2): docs/model.md E2/E3 as :func:`edt_gym.physics.circuit.circuit_row`,
    on the 3-D positions and velocities of the tether points.
    """
    k = kinematics3d(x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], prm)
    mx, my, mz, zx, zy, zz = _moment_local(x[1], t, prm)
    om = prm[layout.P_OMEGA_E] if circ[C_COROTATION] != 0.0 else 0.0
    mum = prm[layout.P_MU_M]
    l1 = prm[layout.P_L1]
    l2 = prm[layout.P_L2]
    emf1 = _emf(k[0], k[1], k[2], k[9], k[10], k[11], k[12], k[13], k[14], k[18], k[19], k[20], l1,
                mx, my, mz, zx, zy, zz, om, mum)  # fmt: skip
    emf2 = _emf(k[3], k[4], k[5], k[12], k[13], k[14], k[15], k[16], k[17], k[21], k[22], k[23], l2,
                mx, my, mz, zx, zy, zz, om, mum)  # fmt: skip
    r1 = 0.5 * math.sqrt((k[0] + k[3]) ** 2 + (k[1] + k[4]) ** 2 + (k[2] + k[5]) ** 2)
    r2 = 0.5 * math.sqrt((k[3] + k[6]) ** 2 + (k[4] + k[7]) ** 2 + (k[5] + k[8]) ** 2)
    return feasible_currents(emf1, emf2, r1, r2, l1, l2, prm[layout.P_EARTH_RADIUS], circ, alt, log_ne, imax)


@nb.njit(**_JIT)
def circuit_batch_3d(xs, ts, prm, circ, alt, log_ne, max_current, emf, lo, hi):
    """:func:`circuit_row_3d` for states ``xs`` (N, 12) at times ``ts`` (N,) into ``emf``, ``lo``, ``hi`` (N, 2)."""
    for i in range(xs.shape[0]):
        emf[i, 0], emf[i, 1], lo[i, 0], hi[i, 0], lo[i, 1], hi[i, 1] = circuit_row_3d(
            xs[i], ts[i], prm, circ, alt, log_ne, max_current
        )


@nb.njit(**_JIT)
def kinematics3d_batch(xs, prm, out):
    """:func:`kinematics3d` for states ``xs`` (N, 12) into ``out`` (N, 24) (local frame at each row's C)."""
    for i in range(xs.shape[0]):
        r = kinematics3d(
            xs[i, 0], xs[i, 1], xs[i, 2], xs[i, 3], xs[i, 4], xs[i, 5],
            xs[i, 6], xs[i, 7], xs[i, 8], xs[i, 9], xs[i, 10], xs[i, 11], prm,
        )  # fmt: skip
        for j in range(24):
            out[i, j] = r[j]


@nb.njit(**_JIT)
def lorentz3d_batch(xs, ts, prm, out):
    """:func:`lorentz3d` per ampere for states ``xs`` (N, 12) at ``ts`` (N,) into ``out`` (N, 12), local frame."""
    for i in range(xs.shape[0]):
        r = lorentz3d(xs[i, 0], xs[i, 1], xs[i, 2], xs[i, 3], xs[i, 4], xs[i, 5], ts[i], prm)
        for j in range(12):
            out[i, j] = r[j]
