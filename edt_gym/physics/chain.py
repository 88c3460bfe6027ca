"""Massive, flexible tethers as chains of rigid links with lumped masses (docs/model.md E5; numba, SI units).

Each tether k is a chain of N_k rigid, massless, straight links; link j of tether k has length d_j = l_k / N_k and
carries lam_k d_j, half lumped at each of its ends.  The chain's masses are numbered i = 0..L (L = N1 + N2) from
the mother satellite: mass 0 is satellite 0, mass N1 satellite 1, mass L satellite 2, the others interior joints.
Link j (j = 1..L) joins mass j - 1 to mass j along the unit vector, in the local frame at the centre of mass C
(x radial, y along-track, z = h the orbit normal),

    e_j = (cos phi_j cos a_j, cos phi_j sin a_j, sin phi_j),   a_j = psi_1 + ... + psi_j.

Generalised coordinates q = [Rc, eta, psi_1..psi_L, phi_1..phi_L] (3-D, nq = 2 + 2L) or [Rc, eta, psi_1..psi_L]
(planar, nq = 2 + L); the state is x = [q, dq/dt] (2 nq,).  With N = (1, 1) q is E4's [Rc, eta, theta1, theta2,
phi1, phi2] (planar: the paper's [Rc, eta, theta1, theta2]).  C moves in the fixed orbit plane (as E4).

Equations (docs/derivation.md, section 7).  Relative to C the masses sit at rho_i = sum_j (H_ij - B_j) d_j e_j,
H_ij = 1 for i >= j (else 0), B_j = (mass beyond link j) / M, so the Jacobian of mass i in the inertial-angle
coordinates s = (Psi_j = eta + a_j, phi_j) has the columns (H_ij - B_j) d_j dE_j/ds_j (E_j = R_z(eta) e_j depends
on Psi_j and phi_j only), and the kinetic energy separates:

    T = M (dRc^2 + Rc^2 deta^2) / 2 + sum_jk A_jk dE_j.dE_k / 2,
    A_jk = sum_i m_i (H_ij - B_j)(H_ik - B_k) d_j d_k = d_j d_k (mass before link min(j,k)) (mass beyond max(j,k)) / M.

The mass matrix sum_i m_i J_i^T J_i of the chain's coordinates is therefore A_jk dE_j/ds_j . dE_k/ds_k (an
(L or 2L)-square symmetric matrix, solved by Cholesky), the velocity terms are sum_k A_jk dE_j/ds . c_k with
c_k = E_k'' at zero second derivatives, and the generalised force of forces F_i at the masses is
Q_s = d_j dE_j/ds . (sum_{i >= j} F_i - B_j sum_i F_i).  The orbit rows are the rigid models'.  The map from s to q
is linear and constant: ddpsi_1 = ddPsi_1 - ddeta, ddpsi_j = ddPsi_j - ddPsi_{j-1}.

Forces: exact point-mass gravity -mu m_i p_i / |p_i|^3 on every mass; the Lorentz force I_k e_j x B per unit
length along every link of tether k, each half link's integral lumped at the mass at that end (paper Eq. 3 link by
link).  3-D: the full dipole field of E1 by :func:`edt_gym.physics.out_of_plane._tether_forces` (Gauss-Legendre,
3 nodes per half link, within 1e-15 of adaptive quadrature); planar: the field's orbit-normal component
kappa(t) mu_m / r^3 (E1) by the planar kernel's closed form (:func:`edt_gym.physics.kernel._half_tether_from_radii`).
Everything is evaluated in the local frame at C.

Parameters: the rigid models' packed vector ``prm`` (:func:`edt_gym.physics.kernel.pack_params`: mu, mu_m, the
field; its satellite-mass entries are not used here) and the chain's own vector ``cp`` (:func:`pack_chain`: L,
N1, the lumped masses, link lengths, mass fractions and the inertia coefficients A_jk).  The compiled functions
take a flat float64 scratch array ``work`` of :func:`work_size` values (no allocation inside) and a run-time
``three_d`` flag; the chain's size is read from ``cp`` at run time.

Also: the chord angles and rates (what the paper's laws and the task see of a flexible tether), the sag, the link
tensions (Newton's second law on the masses beyond each link), the EMF of each tether summed over its links (E2)
and the current bounds (E2/E3), T + V and the angular momentum along h, a one-row RK4, and :class:`ChainModel`,
a small Python front end.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from edt_gym.physics import kernel, layout
from edt_gym.physics.circuit import C_COROTATION, DensityProfile, feasible_currents, pack_circuit
from edt_gym.physics.kernel import _half_tether_from_radii, field_factor, sincos
from edt_gym.physics.out_of_plane import _emf, _moment_local, _tether_forces
from edt_gym.physics.params import Circuit, EDTParams, Field, plant_arguments

__all__ = [
    "CP_L",
    "CP_N1",
    "ChainModel",
    "chain_accel",
    "chain_affine",
    "chain_batch_accel",
    "chain_batch_affine",
    "chain_chords",
    "chain_circuit",
    "chain_derivative",
    "chain_invariants",
    "chain_kinematics",
    "chain_lorentz_per_ampere",
    "chain_rk4",
    "chain_rk4_rows",
    "chain_sag",
    "chain_sizes",
    "chain_tensions",
    "chord_values",
    "pack_chain",
    "straight_chain_state",
    "work_size",
]

_JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
_INLINE = {**_JIT, "inline": "always"}

# ------------------------------------------------------------------ the chain's packed parameters
#: Index of L (the number of links) and of N1 (links of tether 1) in the chain's packed vector (as floats).
CP_L = 0
CP_N1 = 1
_CP_MT = 2  # M, kg: every lumped mass
_CP_INV_MT = 3  # 1 / M
_CP_HEAD = 4  # then: masses (L + 1), lengths (L), beyond fractions B (L), mu m_i (L + 1), A (L * L)


@nb.njit(**{**_JIT, "inline": "always"})
def _offsets(nl):
    """Offsets in ``cp`` of the masses, link lengths, beyond fractions, mu m_i and A for ``nl`` links."""
    om = _CP_HEAD
    od = om + nl + 1
    ob = od + nl
    og = ob + nl
    oa = og + nl + 1
    return om, od, ob, og, oa


def pack_chain(params: EDTParams) -> np.ndarray:
    """The chain's packed parameters (float64) of ``params`` (docs/model.md E5).

    Layout: [L, N1, M, 1/M, m_0..m_L (kg), d_1..d_L (m), B_1..B_L, mu m_0..mu m_L, A_11..A_LL (kg m^2, row
    major)], with the lumped masses m_i (satellites plus half of each adjacent link, interior joints a whole link),
    link lengths d_j = l_k / N_k, B_j = (sum_{i >= j} m_i) / M and A_jk = d_j d_k (sum_{i < min} m_i)
    (sum_{i >= max} m_i) / M.  With the defaults (N = (1, 1), lam = 0) the masses are the satellites' exactly.

    Raises:
        TypeError: ``params`` is not an EDTParams.
    """
    if not isinstance(params, EDTParams):
        raise TypeError(f"params must be an EDTParams, got {type(params).__name__}")
    n1, n2 = params.tether_links
    nl = n1 + n2
    lengths = [params.l1 / n1] * n1 + [params.l2 / n2] * n2
    link_mass = [params.tether_density[0] * params.l1 / n1] * n1 + [params.tether_density[1] * params.l2 / n2] * n2
    masses = [0.0] * (nl + 1)
    masses[0] = params.m0
    masses[n1] = params.m1
    masses[nl] = params.m2
    for j in range(nl):  # link j + 1 joins masses j and j + 1
        masses[j] += 0.5 * link_mass[j]
        masses[j + 1] += 0.5 * link_mass[j]
    mt = 0.0
    for m in masses:
        mt += m
    beyond = [0.0] * (nl + 2)  # beyond[i] = sum_{k >= i} m_k
    for i in range(nl, -1, -1):
        beyond[i] = beyond[i + 1] + masses[i]
    before = [0.0] * (nl + 1)  # before[i] = sum_{k < i} m_k
    for i in range(1, nl + 1):
        before[i] = before[i - 1] + masses[i - 1]
    a = np.empty((nl, nl))
    for j in range(nl):
        for k in range(nl):
            lo, hi = min(j, k), max(j, k)  # links lo + 1 and hi + 1: masses before link lo + 1, beyond link hi + 1
            a[j, k] = lengths[j] * lengths[k] * before[lo + 1] * beyond[hi + 1] / mt
    head = [float(nl), float(n1), mt, 1.0 / mt]
    return np.concatenate(
        [
            np.array(head),
            np.array(masses),
            np.array(lengths),
            np.array([beyond[j + 1] / mt for j in range(nl)]),
            np.array([params.mu * m for m in masses]),
            a.ravel(),
        ]
    ).astype(np.float64)


@nb.njit(**{**_JIT, "inline": "always"})
def chain_sizes(cp, three_d):
    """(L, N1, nq): links, links of tether 1 and generalised coordinates of the chain packed in ``cp``."""
    nl = int(cp[CP_L])
    return nl, int(cp[CP_N1]), 2 + (2 * nl if three_d else nl)


def work_size(links: int, three_d: bool) -> int:
    """Length of the scratch array the compiled functions take for a chain of ``links`` links."""
    return int(_work_len(int(links), bool(three_d)))


@nb.njit(**_INLINE)
def _work_offsets(nl, n, nq):
    """Offsets (rows) in ``work`` of E, U, V, C, H (3L each), P, FG, F1, F2, FT, ACC (3(L+1) each), the mass
    matrix (n^2), rhs and solution vectors (n each, 4), the RK4 buffers (2 nq each, 6) and the per-lane scratch
    (_N_SCRATCH: running sums and the stage's time and currents, see _S_*)."""
    oe = 0
    ou = oe + 3 * nl
    ov = ou + 3 * nl
    oc = ov + 3 * nl
    oh = oc + 3 * nl
    op = oh + 3 * nl
    ofg = op + 3 * (nl + 1)
    of1 = ofg + 3 * (nl + 1)
    of2 = of1 + 3 * (nl + 1)
    oft = of2 + 3 * (nl + 1)
    oac = oft + 3 * (nl + 1)
    om = oac + 3 * (nl + 1)
    ors = om + n * n
    ork = ors + 4 * n
    osc = ork + 6 * (2 * nq)
    return oe, ou, ov, oc, oh, op, ofg, of1, of2, oft, oac, om, ors, ork, osc


# Per-lane scratch rows (after osc): the running sin, cos and rate of the links' in-plane angle, a force sum
# (3), the running sum of the forces beyond a link (3), the field's strength and dipole direction (4), the
# Cholesky pivot's inverse, the stage's time (s), the held currents (A, 2) and the substeps' running time (s).
_S_S, _S_C, _S_W, _S_SUM, _S_G, _S_MUM, _S_M, _S_INV, _S_T, _S_I, _S_TRUN = 0, 1, 2, 3, 6, 9, 10, 13, 14, 15, 17
_N_SCRATCH = 18

#: The rigid models' packed parameters of lane ``i`` (row ``o + k``, stride ``L``) as a tuple.
_lane_prm = kernel._tuple_builder("_lane_prm", "pa, o, L, i", "pa[(o + {k}) * L + i]", {})


# ------------------------------------------------------------------ the equations, lane by lane
# Every function below works on ``L`` lanes at once in a structure-of-arrays layout: entry r of lane i of a
# region that starts at row o of array a is a[(o + r) * L + i].  Each of their loops over the links (and the
# matrix rows) holds a loop over the lanes whose body is straight-line arithmetic, so that with L and the chain's
# size compile-time constants LLVM could turn it into SIMD code (it does not: the offsets vary with the links;
# a plant's SIMD block traces them into straight-line code instead, edt_gym.physics.chain_block); with
# L = 1 the same functions are the one-row code of the public functions below (same operations, same bits: a
# lane computes what a single row computes, whatever the other lanes hold).  x: the state (2 nq rows), pa: the
# rigid models' packed parameters, ca: :func:`pack_chain`'s, wa: the scratch (:func:`work_size` rows).
@nb.njit(**_INLINE)
def _geometry_l(xa, ox, ca, oc, wa, ow, L, nl, three_d, velocity_terms):
    """Link vectors E_j, their partials U_j = dE/dPsi, V_j = dE/dphi, the velocity terms C_j = E_j'' (at zero
    second derivatives), A-weighted H_j = sum_k A_jk C_k and the masses' positions P_i (m from Earth's centre),
    all in the local frame at C, into the scratch (C and H only with ``velocity_terms``).  Planar: phi = dphi = 0
    (V unused)."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    oe, ou, ov, occ, oh, op = _work_offsets(nl, n, nq)[:6]
    osc = _work_offsets(nl, n, nq)[14]
    _om, od, ob, _og, oa = _offsets(nl)
    rs, rcs, rw = (ow + osc + _S_S) * L, (ow + osc + _S_C) * L, (ow + osc + _S_W) * L
    for i in range(L):
        wa[rw + i] = xa[(ox + nq + 1) * L + i]  # w = deta, then deta + da_j
    for j in range(nl):
        k = ow + 3 * j
        for i in range(L):
            sps, cps = sincos(xa[(ox + 2 + j) * L + i])
            if j == 0:
                s, c = sps, cps
            else:  # angle addition: a_j = a_{j-1} + psi_j (the planar kernel's form for a2 = theta1 + theta2)
                s_prev, c_prev = wa[rs + i], wa[rcs + i]
                s = s_prev * cps + c_prev * sps
                c = c_prev * cps - s_prev * sps
            wa[rs + i] = s
            wa[rcs + i] = c
            w = wa[rw + i] + xa[(ox + nq + 2 + j) * L + i]
            wa[rw + i] = w
            if three_d:
                sf, cf = sincos(xa[(ox + 2 + nl + j) * L + i])
                dph = xa[(ox + nq + 2 + nl + j) * L + i]
            else:
                sf, cf = 0.0, 1.0
                dph = 0.0
            ex, ey, ez = cf * c, cf * s, sf
            wa[(k + oe) * L + i], wa[(k + oe + 1) * L + i], wa[(k + oe + 2) * L + i] = ex, ey, ez
            wa[(k + ou) * L + i], wa[(k + ou + 1) * L + i], wa[(k + ou + 2) * L + i] = -cf * s, cf * c, 0.0
            wa[(k + ov) * L + i], wa[(k + ov + 1) * L + i], wa[(k + ov + 2) * L + i] = -sf * c, -sf * s, cf
            if not velocity_terms:
                continue
            # c = -cos(phi) w^2 (cos a, sin a, 0) - 2 sin(phi) w dphi (-sin a, cos a, 0) - dphi^2 e
            q = w * w + dph * dph
            kv = 2.0 * sf * w * dph
            wa[(k + occ) * L + i] = -q * ex + kv * s
            wa[(k + occ + 1) * L + i] = -q * ey - kv * c
            wa[(k + occ + 2) * L + i] = -dph * dph * ez
    for j in range(nl if velocity_terms else 0):
        hj = (ow + oh + 3 * j) * L
        for i in range(L):
            wa[hj + i], wa[hj + L + i], wa[hj + 2 * L + i] = 0.0, 0.0, 0.0
        for kk in range(nl):
            ck = (ow + occ + 3 * kk) * L
            ak = (oc + oa + j * nl + kk) * L
            for i in range(L):
                a = ca[ak + i]
                wa[hj + i] += a * wa[ck + i]
                wa[hj + L + i] += a * wa[ck + L + i]
                wa[hj + 2 * L + i] += a * wa[ck + 2 * L + i]
    # positions: rho_0 = -sum_j B_j d_j e_j, rho_i = rho_{i-1} + d_i e_i
    rsum = (ow + osc + _S_SUM) * L
    for i in range(L):
        wa[rsum + i], wa[rsum + L + i], wa[rsum + 2 * L + i] = 0.0, 0.0, 0.0
    for j in range(nl):
        ej = (ow + oe + 3 * j) * L
        for i in range(L):
            bd = ca[(oc + ob + j) * L + i] * ca[(oc + od + j) * L + i]
            wa[rsum + i] += bd * wa[ej + i]
            wa[rsum + L + i] += bd * wa[ej + L + i]
            wa[rsum + 2 * L + i] += bd * wa[ej + 2 * L + i]
    p0 = (ow + op) * L
    for i in range(L):
        wa[p0 + i] = xa[ox * L + i] - wa[rsum + i]
        wa[p0 + L + i] = -wa[rsum + L + i]
        wa[p0 + 2 * L + i] = -wa[rsum + 2 * L + i]
    for j in range(nl):
        ej = (ow + oe + 3 * j) * L
        pj = (ow + op + 3 * j) * L
        for i in range(L):
            d = ca[(oc + od + j) * L + i]
            wa[pj + 3 * L + i] = wa[pj + i] + d * wa[ej + i]
            wa[pj + 4 * L + i] = wa[pj + L + i] + d * wa[ej + L + i]
            wa[pj + 5 * L + i] = wa[pj + 2 * L + i] + d * wa[ej + 2 * L + i]


@nb.njit(**_INLINE)
def _forces_l(xa, ox, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d):
    """Gravity FG_i (N) and the Lorentz forces per ampere F1_i, F2_i (N/A) of tethers 1 and 2 at every mass, at
    the time in the scratch's _S_T row (s), after :func:`_geometry_l`."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    offs = _work_offsets(nl, n, nq)
    oe, op, ofg, of1, of2, osc = offs[0], offs[5], offs[6], offs[7], offs[8], offs[14]
    _om, od, _ob, og, _oa = _offsets(nl)
    for m in range(nl + 1):
        pm = (ow + op + 3 * m) * L
        gm = (ow + ofg + 3 * m) * L
        for i in range(L):
            px, py, pz = wa[pm + i], wa[pm + L + i], wa[pm + 2 * L + i]
            d2 = px * px + py * py + pz * pz
            kg = -ca[(oc + og + m) * L + i] / (d2 * math.sqrt(d2))
            wa[gm + i], wa[gm + L + i], wa[gm + 2 * L + i] = kg * px, kg * py, kg * pz
    for k in range(3 * (nl + 1)):
        for i in range(L):
            wa[(ow + of1 + k) * L + i] = 0.0
            wa[(ow + of2 + k) * L + i] = 0.0
    rmum, rm = (ow + osc + _S_MUM) * L, (ow + osc + _S_M) * L
    for i in range(L):
        prm = _lane_prm(pa, opp, L, i)
        t = wa[(ow + osc + _S_T) * L + i]
        mum = prm[layout.P_MU_M]
        if three_d:
            mx, my, mz, _zx, _zy, _zz = _moment_local(xa[(ox + 1) * L + i], t, prm)
            wa[rm + i], wa[rm + L + i], wa[rm + 2 * L + i] = mx, my, mz
        else:
            mum = mum * field_factor(t, prm)
        wa[rmum + i] = mum
    for j in range(nl):
        of = ow + (of1 if j < n1 else of2) + 3 * j
        pj = (ow + op + 3 * j) * L
        ej = (ow + oe + 3 * j) * L
        for i in range(L):
            d = ca[(oc + od + j) * L + i]
            half = 0.5 * d
            mum = wa[rmum + i]
            px, py, pz = wa[pj + i], wa[pj + L + i], wa[pj + 2 * L + i]
            ex, ey, ez = wa[ej + i], wa[ej + L + i], wa[ej + 2 * L + i]
            if three_d:
                mx, my, mz = wa[rm + i], wa[rm + L + i], wa[rm + 2 * L + i]
                fax, fay, faz, fbx, fby, fbz = _tether_forces(px, py, pz, ex, ey, ez, mx, my, mz, half, d, mum)
            else:
                # planar: F = kappa mu_m J n, n = e x z = (e_y, -e_x, 0); J in the planar kernel's closed form
                b = px * ex + py * ey
                cr = px * ey - py * ex
                c2 = cr * cr
                ra = math.sqrt(px * px + py * py)
                qx, qy = wa[pj + 3 * L + i], wa[pj + 4 * L + i]
                rb = math.sqrt(qx * qx + qy * qy)
                rm_ = math.sqrt((half + b) * (half + b) + c2)
                ja = mum * _half_tether_from_radii(b, c2, 0.0, half, ra, rm_)
                jb = mum * _half_tether_from_radii(b, c2, half, d, rm_, rb)
                fax, fay, faz = ja * ey, -ja * ex, 0.0
                fbx, fby, fbz = jb * ey, -jb * ex, 0.0
            wa[of * L + i] += fax
            wa[(of + 1) * L + i] += fay
            wa[(of + 2) * L + i] += faz
            wa[(of + 3) * L + i] += fbx
            wa[(of + 4) * L + i] += fby
            wa[(of + 5) * L + i] += fbz


@nb.njit(**_INLINE)
def _factor_mass_l(ca, oc, wa, ow, L, nl, three_d):
    """The chain block's mass matrix A_jk dE_j/ds . dE_k/ds (lower triangle) and its Cholesky factor, in place."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    offs = _work_offsets(nl, n, nq)
    ou, ov, om, osc = offs[1], offs[2], offs[11], offs[14]
    oa = _offsets(nl)[4]
    for r in range(n):
        jr = r % nl
        vr = ow + (ov if r >= nl else ou) + 3 * jr
        for col in range(r + 1):
            jc = col % nl
            vc = ow + (ov if col >= nl else ou) + 3 * jc
            mrc = (ow + om + r * n + col) * L
            arc = (oc + oa + jr * nl + jc) * L
            for i in range(L):
                dot = (
                    wa[vr * L + i] * wa[vc * L + i]
                    + wa[(vr + 1) * L + i] * wa[(vc + 1) * L + i]
                    + wa[(vr + 2) * L + i] * wa[(vc + 2) * L + i]
                )
                wa[mrc + i] = ca[arc + i] * dot
    rinv = (ow + osc + _S_INV) * L
    for j in range(n):
        mjj = (ow + om + j * n + j) * L
        for k in range(j):
            mjk = (ow + om + j * n + k) * L
            for i in range(L):
                wa[mjj + i] -= wa[mjk + i] * wa[mjk + i]
        for i in range(L):
            ljj = math.sqrt(wa[mjj + i])
            wa[mjj + i] = ljj
            wa[rinv + i] = 1.0 / ljj
        for r in range(j + 1, n):
            mrj = (ow + om + r * n + j) * L
            for k in range(j):
                mrk = (ow + om + r * n + k) * L
                mjk = (ow + om + j * n + k) * L
                for i in range(L):
                    wa[mrj + i] -= wa[mrk + i] * wa[mjk + i]
            for i in range(L):
                wa[mrj + i] = wa[mrj + i] * wa[rinv + i]


@nb.njit(**_INLINE)
def _response_l(ca, oc, wa, ow, L, nl, three_d, of, velocity):
    """Solve the chain block for the forces at row ``of`` of the scratch (3(L+1) rows), with the velocity terms if
    ``velocity``: the solution (ddPsi_1..L, ddphi_1..L) in the solution rows (ors), the forces' sum (x, y, z) in
    the _S_SUM rows."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    offs = _work_offsets(nl, n, nq)
    ou, ov, oh, om, ors, osc = offs[1], offs[2], offs[4], offs[11], offs[12], offs[14]
    _om, od, ob, _og, _oa = _offsets(nl)
    rsum, rg = (ow + osc + _S_SUM) * L, (ow + osc + _S_G) * L
    for i in range(L):
        wa[rsum + i], wa[rsum + L + i], wa[rsum + 2 * L + i] = 0.0, 0.0, 0.0
        wa[rg + i], wa[rg + L + i], wa[rg + 2 * L + i] = 0.0, 0.0, 0.0
    for m in range(nl + 1):
        fm = (ow + of + 3 * m) * L
        for i in range(L):
            wa[rsum + i] += wa[fm + i]
            wa[rsum + L + i] += wa[fm + L + i]
            wa[rsum + 2 * L + i] += wa[fm + 2 * L + i]
    for j in range(nl - 1, -1, -1):  # link j + 1: the masses beyond it are j + 1 .. L
        fj = (ow + of + 3 * j + 3) * L
        uj = (ow + ou + 3 * j) * L
        vj = (ow + ov + 3 * j) * L
        hj = (ow + oh + 3 * j) * L
        for i in range(L):
            gx = wa[rg + i] + wa[fj + i]
            gy = wa[rg + L + i] + wa[fj + L + i]
            gz = wa[rg + 2 * L + i] + wa[fj + 2 * L + i]
            wa[rg + i], wa[rg + L + i], wa[rg + 2 * L + i] = gx, gy, gz
            b = ca[(oc + ob + j) * L + i]
            d = ca[(oc + od + j) * L + i]
            qx = gx - b * wa[rsum + i]
            qy = gy - b * wa[rsum + L + i]
            qz = gz - b * wa[rsum + 2 * L + i]
            ux, uy, uz = wa[uj + i], wa[uj + L + i], wa[uj + 2 * L + i]
            r = d * (ux * qx + uy * qy + uz * qz)
            if velocity:
                r -= ux * wa[hj + i] + uy * wa[hj + L + i] + uz * wa[hj + 2 * L + i]
            wa[(ow + ors + j) * L + i] = r
            if three_d:
                vx, vy, vz = wa[vj + i], wa[vj + L + i], wa[vj + 2 * L + i]
                r = d * (vx * qx + vy * qy + vz * qz)
                if velocity:
                    r -= vx * wa[hj + i] + vy * wa[hj + L + i] + vz * wa[hj + 2 * L + i]
                wa[(ow + ors + nl + j) * L + i] = r
    # Cholesky solve: L y = r, L^T s = y
    for r in range(n):
        sr = (ow + ors + r) * L
        for k in range(r):
            mrk = (ow + om + r * n + k) * L
            sk = (ow + ors + k) * L
            for i in range(L):
                wa[sr + i] -= wa[mrk + i] * wa[sk + i]
        mrr = (ow + om + r * n + r) * L
        for i in range(L):
            wa[sr + i] = wa[sr + i] / wa[mrr + i]
    for r in range(n - 1, -1, -1):
        sr = (ow + ors + r) * L
        for k in range(r + 1, n):
            mkr = (ow + om + k * n + r) * L
            sk = (ow + ors + k) * L
            for i in range(L):
                wa[sr + i] -= wa[mkr + i] * wa[sk + i]
        mrr = (ow + om + r * n + r) * L
        for i in range(L):
            wa[sr + i] = wa[sr + i] / wa[mrr + i]


@nb.njit(**_INLINE)
def _orbit_accel(rc, drc, deta, inv_mt, orbit, sx, sy, velocity):
    """(ddRc (m/s^2), ddeta (rad/s^2)) of the centre of mass under the forces' sum (sx, sy) (N, local frame).

    ``orbit``: the full model; False: the orbit prescribed (ddRc = ddeta = 0, the circular reference model's
    form).  ``velocity``: with the orbit rows' velocity terms (f; g's columns: without).
    """
    if not orbit:
        return 0.0, 0.0
    inv_rc = 1.0 / rc
    if velocity:
        return rc * deta * deta + sx * inv_mt, rc * sy * inv_mt * (inv_rc * inv_rc) - 2.0 * drc * deta * inv_rc
    return sx * inv_mt, rc * sy * inv_mt * (inv_rc * inv_rc)


@nb.njit(**_INLINE)
def _store_l(wa, ow, L, nl, three_d, aa, oa):
    """d^2 q/dt^2 rows 2.. of region ``oa`` of ``aa`` from the solution rows (ddPsi, ddphi), the orbit rows
    (ddRc, ddeta) already in its rows 0, 1: ddpsi_1 = ddPsi_1 - ddeta, ddpsi_j = ddPsi_j - ddPsi_{j-1}."""
    n = 2 * nl if three_d else nl
    ors = _work_offsets(nl, n, 2 + n)[12]
    for j in range(nl):
        sj = (ow + ors + j) * L
        for i in range(L):
            prev = aa[(oa + 1) * L + i] if j == 0 else wa[sj - L + i]
            aa[(oa + 2 + j) * L + i] = wa[sj + i] - prev
    if three_d:
        for j in range(nl):
            for i in range(L):
                aa[(oa + 2 + nl + j) * L + i] = wa[(ow + ors + nl + j) * L + i]


@nb.njit(**_INLINE)
def _accel_l(xa, ox, ua, ou_, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d, orbit, aa, oa):
    """f + g u (nq rows) into region ``oa`` of ``aa`` with one solve, at the states of region ``ox`` of ``xa``, the
    currents (2 rows at ``ou_`` of ``ua``, A) and the time in the scratch's _S_T row (s); the scratch keeps the
    frame, the solution and (rows _S_SUM) the total force (N)."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    offs = _work_offsets(nl, n, nq)
    ofg, of1, of2, oft, osc = offs[6], offs[7], offs[8], offs[9], offs[14]
    _geometry_l(xa, ox, ca, oc, wa, ow, L, nl, three_d, True)
    _forces_l(xa, ox, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d)
    _factor_mass_l(ca, oc, wa, ow, L, nl, three_d)
    for k in range(3 * (nl + 1)):
        for i in range(L):
            i1, i2 = ua[ou_ * L + i], ua[(ou_ + 1) * L + i]
            wa[(ow + oft + k) * L + i] = wa[(ow + ofg + k) * L + i] + (
                i1 * wa[(ow + of1 + k) * L + i] + i2 * wa[(ow + of2 + k) * L + i]
            )
    _response_l(ca, oc, wa, ow, L, nl, three_d, oft, True)
    rsum = (ow + osc + _S_SUM) * L
    for i in range(L):
        ddr, dde = _orbit_accel(
            xa[ox * L + i], xa[(ox + nq) * L + i], xa[(ox + nq + 1) * L + i], ca[(oc + _CP_INV_MT) * L + i], orbit,
            wa[rsum + i], wa[rsum + L + i], True,
        )  # fmt: skip
        aa[oa * L + i] = ddr
        aa[(oa + 1) * L + i] = dde
    _store_l(wa, ow, L, nl, three_d, aa, oa)


@nb.njit(**_INLINE)
def _rk4_l(xa, ox, ua, ou_, ta, ot, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d, h, nsub):
    """``nsub`` classical RK4 steps of ``h`` s of the full chain model in every lane: the states (region ``ox`` of
    ``xa``) advanced in place from the times in row ``ot`` of ``ta`` (s), the currents (2 rows at ``ou_`` of
    ``ua``, A) held.  The substeps' running time is left in the scratch's _S_TRUN row."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    m = 2 * nq
    offs = _work_offsets(nl, n, nq)
    ork, osc = offs[13], offs[14]
    oy, okk, od_ = ow + ork, ow + ork + m, ow + ork + 2 * m
    rt, rrun = (ow + osc + _S_T) * L, (ow + osc + _S_TRUN) * L
    for i in range(L):
        wa[rrun + i] = ta[ot * L + i]
    for _ in range(nsub):
        for r in range(m):
            for i in range(L):
                wa[(okk + r) * L + i] = 0.0
                wa[(oy + r) * L + i] = xa[(ox + r) * L + i]
        for s in range(4):
            if s == 0:
                c, fr, dt = 1.0, 0.5 * h, 0.0
            elif s == 1:
                c, fr, dt = 2.0, 0.5 * h, 0.5 * h
            elif s == 2:
                c, fr, dt = 2.0, h, 0.5 * h
            else:
                c, fr, dt = 0.0, 0.0, h
            for i in range(L):
                wa[rt + i] = wa[rrun + i] + dt
            for r in range(nq):
                for i in range(L):
                    wa[(od_ + r) * L + i] = wa[(oy + nq + r) * L + i]
            _accel_l(wa, oy, ua, ou_, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d, True, wa, od_ + nq)
            if s < 3:
                for r in range(m):
                    for i in range(L):
                        dr = wa[(od_ + r) * L + i]
                        wa[(okk + r) * L + i] += c * dr
                        wa[(oy + r) * L + i] = xa[(ox + r) * L + i] + fr * dr
            else:
                h6 = h / 6.0
                for r in range(m):
                    for i in range(L):
                        xa[(ox + r) * L + i] += h6 * (wa[(okk + r) * L + i] + wa[(od_ + r) * L + i])
        for i in range(L):
            wa[rrun + i] += h


# ------------------------------------------------------------------ the one-row forms (L = 1)
@nb.njit(**_JIT)
def _geometry(x, prm, cp, three_d, work):
    """:func:`_geometry_l` of one row (``work`` in the one-row layout of :func:`_work_offsets`)."""
    _geometry_l(x, 0, cp, 0, work, 0, 1, int(cp[CP_L]), three_d, True)


@nb.njit(**_JIT)
def _links(x, cp, three_d, work):
    """:func:`_geometry_l` of one row without the velocity terms: E, U, V and the masses' positions."""
    _geometry_l(x, 0, cp, 0, work, 0, 1, int(cp[CP_L]), three_d, False)


@nb.njit(**_JIT)
def _forces(x, t, prm, cp, three_d, work):
    """Gravity FG_i (N) and the Lorentz forces per ampere F1_i, F2_i (N/A) at every mass at time ``t`` (s)."""
    nl, n1, nq = chain_sizes(cp, three_d)
    work[_work_offsets(nl, nq - 2, nq)[14] + _S_T] = t
    _forces_l(x, 0, prm, 0, cp, 0, work, 0, 1, nl, n1, three_d)


@nb.njit(**_JIT)
def _frame(x, t, prm, cp, three_d, work):
    """Geometry, forces and the factored mass matrix at state ``x``, time ``t`` (s), into ``work``."""
    _geometry(x, prm, cp, three_d, work)
    _forces(x, t, prm, cp, three_d, work)
    _factor_mass_l(cp, 0, work, 0, 1, int(cp[CP_L]), three_d)


@nb.njit(**_JIT)
def _response(cp, three_d, work, of, velocity):
    """:func:`_response_l` of one row: the solution in ``work``'s solution rows; returns the forces' sum (N)."""
    nl, _n1, nq = chain_sizes(cp, three_d)
    _response_l(cp, 0, work, 0, 1, nl, three_d, of, velocity)
    osc = _work_offsets(nl, nq - 2, nq)[14]
    return work[osc + _S_SUM], work[osc + _S_SUM + 1], work[osc + _S_SUM + 2]


@nb.njit(**_JIT)
def _store(work, x, cp, three_d, orbit, sx, sy, velocity, out):
    """out (nq,) = d^2 q/dt^2 from the solution in ``work`` and the orbit rows of the forces' sum (sx, sy)."""
    nl, _n1, nq = chain_sizes(cp, three_d)
    out[0], out[1] = _orbit_accel(x[0], x[nq], x[nq + 1], cp[_CP_INV_MT], orbit, sx, sy, velocity)
    _store_l(work, 0, 1, nl, three_d, out, 0)


@nb.njit(**_JIT)
def chain_affine(x, t, prm, cp, three_d, orbit, work, f, g):
    """Affine form d^2 q/dt^2 = f(x, t) + g(x, t) u of the chain (docs/model.md E5) at state ``x`` (2 nq,).

    ``t`` (s), ``prm`` the rigid models' packed parameters (:func:`edt_gym.physics.kernel.pack_params`), ``cp``
    :func:`pack_chain`'s, ``three_d`` the 3-D model (else planar), ``orbit`` the full model (False: the orbit
    prescribed, ddRc = ddeta = 0), ``work`` (:func:`work_size`,).  Writes ``f`` (nq,) (m/s^2, rad/s^2) and
    ``g`` (nq, 2) (per A; column k the current of tether k + 1).
    """
    nl, _n1, nq = chain_sizes(cp, three_d)
    offs = _work_offsets(nl, nq - 2, nq)
    ofg, of1, of2 = offs[6], offs[7], offs[8]
    _frame(x, t, prm, cp, three_d, work)
    sx, sy, _sz = _response(cp, three_d, work, ofg, True)
    _store(work, x, cp, three_d, orbit, sx, sy, True, f)
    sx, sy, _sz = _response(cp, three_d, work, of1, False)
    _store(work, x, cp, three_d, orbit, sx, sy, False, g[:, 0])
    sx, sy, _sz = _response(cp, three_d, work, of2, False)
    _store(work, x, cp, three_d, orbit, sx, sy, False, g[:, 1])


@nb.njit(**_JIT)
def _accel_frame(x, i1, i2, t, prm, cp, three_d, orbit, work, acc):
    """f + g u into ``acc`` (nq,) with one solve (the forces gravity + i1 F1 + i2 F2 summed at offset oft);
    ``work`` keeps the frame and the solution.  Returns the total force (x, y, z) (N)."""
    nl, n1, nq = chain_sizes(cp, three_d)
    osc = _work_offsets(nl, nq - 2, nq)[14]
    work[osc + _S_T] = t
    work[osc + _S_I] = i1
    work[osc + _S_I + 1] = i2
    _accel_l(x, 0, work, osc + _S_I, prm, 0, cp, 0, work, 0, 1, nl, n1, three_d, orbit, acc, 0)
    return work[osc + _S_SUM], work[osc + _S_SUM + 1], work[osc + _S_SUM + 2]


@nb.njit(**_JIT)
def chain_accel(x, i1, i2, t, prm, cp, three_d, orbit, work, acc):
    """d^2 q/dt^2 = f + g u (nq,) into ``acc`` at state ``x``, currents i1, i2 (A), time ``t`` (s): one solve
    (equal to :func:`chain_affine`'s f + g u up to rounding)."""
    _accel_frame(x, i1, i2, t, prm, cp, three_d, orbit, work, acc)


@nb.njit(**_JIT)
def chain_derivative(x, i1, i2, t, prm, cp, three_d, work, dx):
    """dx/dt (2 nq,) of the full chain model into ``dx`` (currents i1, i2 A, time t s)."""
    nq = chain_sizes(cp, three_d)[2]
    for r in range(nq):
        dx[r] = x[nq + r]
    _accel_frame(x, i1, i2, t, prm, cp, three_d, True, work, dx[nq:])


@nb.njit(**_JIT)
def chain_rk4(x, i1, i2, t, h, nsub, prm, cp, three_d, work):
    """Advance the chain state ``x`` (2 nq,) in place by ``nsub`` classical RK4 steps of ``h`` s from time ``t``
    (s), currents i1, i2 (A) held (:func:`_rk4_l` for one row).  Returns the final time."""
    nl, n1, nq = chain_sizes(cp, three_d)
    osc = _work_offsets(nl, nq - 2, nq)[14]
    work[osc + _S_I] = i1
    work[osc + _S_I + 1] = i2
    work[osc + _S_TRUN] = t
    _rk4_l(x, 0, work, osc + _S_I, work, osc + _S_TRUN, prm, 0, cp, 0, work, 0, 1, nl, n1, three_d, h, nsub)
    return work[osc + _S_TRUN]


# ------------------------------------------------------------------ what the chain shows: motion, chords, sag
@nb.njit(**_JIT)
def chain_kinematics(x, prm, cp, three_d, work, pos, vel):
    """Positions ``pos`` (L+1, 3) (m, from Earth's centre) and inertial velocities ``vel`` (L+1, 3) (m/s) of the
    masses, on the local axes at C (x radial, y along-track, z = h)."""
    nl, _n1, nq = chain_sizes(cp, three_d)
    n = nq - 2
    offs = _work_offsets(nl, n, nq)
    ou, ov, op = offs[1], offs[2], offs[5]
    _om, od, ob, _og, _oa = _offsets(nl)
    _links(x, cp, three_d, work)
    rc, drc, deta = x[0], x[nq], x[nq + 1]
    # dE_j/dt = U_j w_j + V_j dphi_j (w_j = deta + da_j); drho_0 = -sum_j B_j d_j dE_j
    sx = 0.0
    sy = 0.0
    sz = 0.0
    w = deta
    for j in range(nl):
        w += x[nq + 2 + j]
        dph = x[nq + 2 + nl + j] if three_d else 0.0
        bd = cp[ob + j] * cp[od + j]
        sx += bd * (work[ou + 3 * j] * w + work[ov + 3 * j] * dph)
        sy += bd * (work[ou + 3 * j + 1] * w + work[ov + 3 * j + 1] * dph)
        sz += bd * (work[ou + 3 * j + 2] * w + work[ov + 3 * j + 2] * dph)
    vx, vy, vz = drc - sx, rc * deta - sy, -sz
    w = deta
    for i in range(nl + 1):
        if i > 0:
            j = i - 1
            w += x[nq + 2 + j]
            dph = x[nq + 2 + nl + j] if three_d else 0.0
            d = cp[od + j]
            vx += d * (work[ou + 3 * j] * w + work[ov + 3 * j] * dph)
            vy += d * (work[ou + 3 * j + 1] * w + work[ov + 3 * j + 1] * dph)
            vz += d * (work[ou + 3 * j + 2] * w + work[ov + 3 * j + 2] * dph)
        vel[i, 0], vel[i, 1], vel[i, 2] = vx, vy, vz
        pos[i, 0], pos[i, 1], pos[i, 2] = work[op + 3 * i], work[op + 3 * i + 1], work[op + 3 * i + 2]


@nb.njit(**_JIT)
def chain_invariants(x, prm, cp, three_d, work, pos, vel):
    """(T + V (J), angular momentum about Earth's centre along h (kg m^2/s)) of the state ``x``.

    T = sum_i m_i |v_i|^2 / 2, V = -sum_i mu m_i / |p_i| and H = sum_i m_i (p_i x v_i).h over the lumped masses
    (``pos``, ``vel``: (L+1, 3) scratch).
    """
    nl = int(cp[CP_L])
    om, _od, _ob, og, _oa = _offsets(nl)
    chain_kinematics(x, prm, cp, three_d, work, pos, vel)
    kin = 0.0
    pot = 0.0
    h = 0.0
    for i in range(nl + 1):
        m = cp[om + i]
        kin += 0.5 * m * (vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2])
        pot -= cp[og + i] / math.sqrt(pos[i, 0] * pos[i, 0] + pos[i, 1] * pos[i, 1] + pos[i, 2] * pos[i, 2])
        h += m * (pos[i, 0] * vel[i, 1] - pos[i, 1] * vel[i, 0])
    return kin + pot, h


@nb.njit(**_INLINE)
def _chord_finish(cx, cy, cz, dcx, dcy, dcz, ux, uy, da_first):
    """(its in-plane angle less the first link's a (rad), its in-plane rate less da_first (rad/s), its elevation
    (rad), the elevation's rate (rad/s)) of a chord c (m) with rate dc (m/s), the first link's U = (ux, uy)."""
    # the chord's azimuth relative to e_first's (U_first = cos(phi) (-sin a, cos a, 0))
    un = math.sqrt(ux * ux + uy * uy)
    ca, sa = uy / un, -ux / un
    off = math.atan2(ca * cy - sa * cx, ca * cx + sa * cy)
    rho2 = cx * cx + cy * cy
    rate = (cx * dcy - cy * dcx) / rho2 - da_first
    rho = math.sqrt(rho2)
    elev = math.atan2(cz, rho)
    drho = (cx * dcx + cy * dcy) / rho
    delev = (rho * dcz - cz * drho) / (rho2 + cz * cz)
    return off, rate, elev, delev


@nb.njit(**_INLINE)
def chord_values(x, cp, three_d):
    """The chords' angles and rates (theta1, theta2, phi1, phi2, dtheta1, dtheta2, dphi1, dphi2) (rad, rad/s; planar:
    phi = dphi = 0) of the chain state ``x``, in one pass over the links with no scratch (docs/model.md E5).

    The chord of a tether is sum_j d_j e_j over its links, its rate sum_j d_j (U_j da_j + V_j dphi_j) (the link
    vectors of :func:`_geometry_l`, same operations); theta1 continues link 1's angle (no wrap), theta2 is the
    chord of tether 2 relative to that of tether 1; one link: the link's own angles exactly, so that with
    N = (1, 1) the values are the state's own bits.
    """
    nl, n1, nq = chain_sizes(cp, three_d)
    od = _offsets(nl)[1]
    c1x, c1y, c1z, d1x, d1y, d1z = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    c2x, c2y, c2z, d2x, d2y, d2z = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    u1x, u1y, u2x, u2y = 0.0, 0.0, 0.0, 0.0
    da = 0.0
    da1, da2 = 0.0, 0.0
    s_prev, c_prev = 0.0, 1.0
    for j in range(nl):
        sps, cps = sincos(x[2 + j])
        if j == 0:
            s, c = sps, cps
        else:  # as _geometry_l
            s = s_prev * cps + c_prev * sps
            c = c_prev * cps - s_prev * sps
        s_prev, c_prev = s, c
        da += x[nq + 2 + j]
        if three_d:
            sf, cf = sincos(x[2 + nl + j])
            dph = x[nq + 2 + nl + j]
        else:
            sf, cf = 0.0, 1.0
            dph = 0.0
        ex, ey, ez = cf * c, cf * s, sf
        ux, uy, uz = -cf * s, cf * c, 0.0
        vx, vy, vz = -sf * c, -sf * s, cf
        d = cp[od + j]
        # the local-frame rate of e_j: de/da da_j + de/dphi dphi_j = U_j da_j + V_j dphi_j
        if j < n1:
            if j == 0:
                da1, u1x, u1y = da, ux, uy
            c1x += d * ex
            c1y += d * ey
            c1z += d * ez
            d1x += d * (ux * da + vx * dph)
            d1y += d * (uy * da + vy * dph)
            d1z += d * (uz * da + vz * dph)
        else:
            if j == n1:
                da2, u2x, u2y = da, ux, uy
            c2x += d * ex
            c2y += d * ey
            c2z += d * ez
            d2x += d * (ux * da + vx * dph)
            d2y += d * (uy * da + vy * dph)
            d2z += d * (uz * da + vz * dph)
    if n1 == 1:
        off1, rate1 = 0.0, 0.0
        el1 = x[2 + nl] if three_d else 0.0
        del1 = x[nq + 2 + nl] if three_d else 0.0
    else:
        off1, rate1, el1, del1 = _chord_finish(c1x, c1y, c1z, d1x, d1y, d1z, u1x, u1y, da1)
    if nl - n1 == 1:
        off2, rate2 = 0.0, 0.0
        el2 = x[2 + nl + n1] if three_d else 0.0
        del2 = x[nq + 2 + nl + n1] if three_d else 0.0
    else:
        off2, rate2, el2, del2 = _chord_finish(c2x, c2y, c2z, d2x, d2y, d2z, u2x, u2y, da2)
    sum_psi = 0.0  # a_{N1+1} - a_1 = psi_2 + ... + psi_{N1+1}
    sum_dpsi = 0.0
    for j in range(1, n1 + 1):
        sum_psi += x[2 + j]
        sum_dpsi += x[nq + 2 + j]
    th1 = x[2] + off1
    th2 = sum_psi + (off2 - off1)
    dth1 = x[nq + 2] + rate1
    dth2 = sum_dpsi + (rate2 - rate1)
    return th1, th2, el1, el2, dth1, dth2, del1, del2


@nb.njit(**_JIT)
def chain_chords(x, prm, cp, three_d, work, out):
    """Chord angles and rates into ``out``: planar (theta1, theta2, dtheta1, dtheta2), 3-D (theta1, theta2, phi1,
    phi2, dtheta1, dtheta2, dphi1, dphi2) (rad, rad/s), measured as the rigid models' (:func:`chord_values`;
    ``prm`` and ``work`` are not used)."""
    th1, th2, el1, el2, dth1, dth2, del1, del2 = chord_values(x, cp, three_d)
    if three_d:
        out[0], out[1], out[2], out[3] = th1, th2, el1, el2
        out[4], out[5], out[6], out[7] = dth1, dth2, del1, del2
    else:
        out[0], out[1], out[2], out[3] = th1, th2, dth1, dth2


@nb.njit(**_JIT)
def chain_sag(x, prm, cp, three_d, work):
    """(sag1, sag2) (m): the largest distance of each tether's interior joints from its chord (0 for one link)."""
    nl, n1, nq = chain_sizes(cp, three_d)
    _links(x, cp, three_d, work)
    op = _work_offsets(nl, nq - 2, nq)[5]
    out1 = 0.0
    out2 = 0.0
    for k in range(2):
        a = 0 if k == 0 else n1
        b = n1 if k == 0 else nl
        ax, ay, az = work[op + 3 * a], work[op + 3 * a + 1], work[op + 3 * a + 2]
        cx, cy, cz = work[op + 3 * b] - ax, work[op + 3 * b + 1] - ay, work[op + 3 * b + 2] - az
        cn = math.sqrt(cx * cx + cy * cy + cz * cz)
        cx, cy, cz = cx / cn, cy / cn, cz / cn
        best = 0.0
        for i in range(a + 1, b):
            rx, ry, rz = work[op + 3 * i] - ax, work[op + 3 * i + 1] - ay, work[op + 3 * i + 2] - az
            qx, qy, qz = ry * cz - rz * cy, rz * cx - rx * cz, rx * cy - ry * cx
            dist = math.sqrt(qx * qx + qy * qy + qz * qz)
            best = max(best, dist)
        if k == 0:
            out1 = best
        else:
            out2 = best
    return out1, out2


@nb.njit(**_INLINE)
def _tensions_l(xa, ox, ua, ou_, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d, ta, ot_):
    """Link tensions (L rows, N) into region ``ot_`` of ``ta`` and the size of the non-axial residual (L rows, N)
    after them, at the states of region ``ox`` of ``xa``, the currents (2 rows at ``ou_`` of ``ua``, A) and the
    time in the scratch's _S_T row (s) (:func:`chain_tensions`)."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    offs = _work_offsets(nl, n, nq)
    oe, ou, ov, occ, oft, oac, ors, ork, osc = (offs[0], offs[1], offs[2], offs[3], offs[9], offs[10], offs[12],
                                                offs[13], offs[14])  # fmt: skip
    om, od, ob, _og, _oa = _offsets(nl)
    oacc = ow + ork  # the accelerations (nq rows), then each mass's inertial acceleration (3 (L+1) rows)
    _accel_l(xa, ox, ua, ou_, pa, opp, ca, oc, wa, ow, L, nl, n1, three_d, True, wa, oacc)
    # E_j'' = U_j ddPsi_j + V_j ddphi_j + C_j; rho_0'' = -sum B_j d_j E_j''; rho_i'' = rho_{i-1}'' + d_i E_i''
    for j in range(nl):
        for c in range(3):
            for i in range(L):
                dps = wa[(ow + ors + j) * L + i]
                dph = wa[(ow + ors + nl + j) * L + i] if three_d else 0.0
                wa[(ow + oac + 3 * j + c) * L + i] = (
                    wa[(ow + ou + 3 * j + c) * L + i] * dps + wa[(ow + ov + 3 * j + c) * L + i] * dph
                    + wa[(ow + occ + 3 * j + c) * L + i]
                )  # fmt: skip
    rg = (ow + osc + _S_G) * L  # rho_0'', then the running sums of F_i - m_i a_i
    for i in range(L):
        wa[rg + i], wa[rg + L + i], wa[rg + 2 * L + i] = 0.0, 0.0, 0.0
    for j in range(nl):
        for i in range(L):
            bd = ca[(oc + ob + j) * L + i] * ca[(oc + od + j) * L + i]
            wa[rg + i] -= bd * wa[(ow + oac + 3 * j) * L + i]
            wa[rg + L + i] -= bd * wa[(ow + oac + 3 * j + 1) * L + i]
            wa[rg + 2 * L + i] -= bd * wa[(ow + oac + 3 * j + 2) * L + i]
    oa0 = oacc + nq
    for i in range(L):
        rc, drc, deta = xa[ox * L + i], xa[(ox + nq) * L + i], xa[(ox + nq + 1) * L + i]
        ddr, dde = wa[oacc * L + i], wa[(oacc + 1) * L + i]
        acx = ddr - rc * deta * deta
        acy = rc * dde + 2.0 * drc * deta
        wa[oa0 * L + i] = acx + wa[rg + i]
        wa[(oa0 + 1) * L + i] = acy + wa[rg + L + i]
        wa[(oa0 + 2) * L + i] = wa[rg + 2 * L + i]
    for j in range(nl):
        for c in range(3):
            for i in range(L):
                d = ca[(oc + od + j) * L + i]
                wa[(oa0 + 3 * j + 3 + c) * L + i] = (
                    wa[(oa0 + 3 * j + c) * L + i] + d * wa[(ow + oac + 3 * j + c) * L + i]
                )
    rsum = (ow + osc + _S_SUM) * L
    for i in range(L):
        wa[rg + i], wa[rg + L + i], wa[rg + 2 * L + i] = 0.0, 0.0, 0.0
    for m in range(nl, 0, -1):
        j = m - 1
        for i in range(L):
            mm = ca[(oc + om + m) * L + i]
            inv_mt = ca[(oc + _CP_INV_MT) * L + i]
            sz = wa[rsum + 2 * L + i]
            gx = wa[rg + i] + (wa[(ow + oft + 3 * m) * L + i] - mm * wa[(oa0 + 3 * m) * L + i])
            gy = wa[rg + L + i] + (wa[(ow + oft + 3 * m + 1) * L + i] - mm * wa[(oa0 + 3 * m + 1) * L + i])
            gz = wa[rg + 2 * L + i] + (
                wa[(ow + oft + 3 * m + 2) * L + i] - mm * sz * inv_mt - mm * wa[(oa0 + 3 * m + 2) * L + i]
            )
            wa[rg + i], wa[rg + L + i], wa[rg + 2 * L + i] = gx, gy, gz
            ex, ey, ez = (
                wa[(ow + oe + 3 * j) * L + i],
                wa[(ow + oe + 3 * j + 1) * L + i],
                wa[(ow + oe + 3 * j + 2) * L + i],
            )
            tj = ex * gx + ey * gy + ez * gz
            ta[(ot_ + j) * L + i] = tj
            qx, qy, qz = gx - tj * ex, gy - tj * ey, gz - tj * ez
            ta[(ot_ + nl + j) * L + i] = math.sqrt(qx * qx + qy * qy + qz * qz)


@nb.njit(**_JIT)
def chain_tensions(x, i1, i2, t, prm, cp, three_d, work, tension, transverse):
    """Link tensions (L,) N into ``tension`` and the size of the non-axial residual (L,) N into ``transverse``.

    Newton's second law on the masses beyond link j (docs/model.md E5): the link pulls mass j along -e_j with
    T_j = e_j . sum_{i >= j} (F_i - m_i a_i), F_i gravity, the Lorentz forces of currents i1, i2 (A) and the
    reaction -m_i F_z / M that keeps C in the orbit plane (F_z the normal component of the total force); a_i
    the inertial accelerations of the full model.  A rigid massless link carries only an axial force, so the
    residual's component across e_j (``transverse``) is zero to rounding: a check of the equations.  T_j < 0: the
    link is in compression (slack), outside the model's validity.  (:func:`_tensions_l` for one row.)
    """
    nl, n1, nq = chain_sizes(cp, three_d)
    osc = _work_offsets(nl, nq - 2, nq)[14]
    work[osc + _S_T] = t
    work[osc + _S_I] = i1
    work[osc + _S_I + 1] = i2
    out = np.empty(2 * nl)
    _tensions_l(x, 0, work, osc + _S_I, prm, 0, cp, 0, work, 0, 1, nl, n1, three_d, out, 0)
    for j in range(nl):
        tension[j] = out[j]
        transverse[j] = out[nl + j]


@nb.njit(**_JIT)
def chain_circuit(x, t, prm, cp, three_d, circ, alt, log_ne, imax, work, pos, vel):
    """(emf1, emf2, lo1, hi1, lo2, hi2): each tether's EMF (V, summed over its links, docs/model.md E2) and its
    feasible currents (A; E2's power interval and E3's plasma bound at the radius of the tether's arc-length
    midpoint), as :func:`edt_gym.physics.out_of_plane.circuit_row_3d` for a straight tether.

    Each link's EMF is :func:`edt_gym.physics.out_of_plane._emf` (8-point Gauss-Legendre of ((v - v_pl) x B).e
    in the full 3-D field, v linear between the link's ends), also for the planar model (E2's field in full).
    ``pos``, ``vel``: (L+1, 3) scratch.
    """
    nl, n1, _nq = chain_sizes(cp, three_d)
    chain_kinematics(x, prm, cp, three_d, work, pos, vel)
    _om, od, _ob, _og, _oa = _offsets(nl)
    mx, my, mz, zx, zy, zz = _moment_local(x[1], t, prm)
    om_e = prm[layout.P_OMEGA_E] if circ[C_COROTATION] != 0.0 else 0.0
    mum = prm[layout.P_MU_M]
    emf1 = 0.0
    emf2 = 0.0
    for j in range(nl):  # (work holds E_j from chain_kinematics' geometry)
        d = cp[od + j]
        ex, ey, ez = work[3 * j], work[3 * j + 1], work[3 * j + 2]
        e = _emf(pos[j, 0], pos[j, 1], pos[j, 2], vel[j, 0], vel[j, 1], vel[j, 2], vel[j + 1, 0], vel[j + 1, 1],
                 vel[j + 1, 2], ex, ey, ez, d, mx, my, mz, zx, zy, zz, om_e, mum)  # fmt: skip
        if j < n1:
            emf1 += e
        else:
            emf2 += e
    r1 = _midpoint_radius(pos, 0, n1)
    r2 = _midpoint_radius(pos, n1, nl)
    return feasible_currents(
        emf1, emf2, r1, r2, prm[layout.P_L1], prm[layout.P_L2], prm[layout.P_EARTH_RADIUS], circ, alt, log_ne, imax
    )


@nb.njit(**_JIT)
def _midpoint_radius(pos, a, b):
    """Distance from Earth's centre (m) of the arc-length midpoint of the links between masses a and b."""
    count = b - a
    half = 0.5 * count
    k = count // 2
    frac = half - k
    i = a + k
    if frac == 0.0:
        px, py, pz = pos[i, 0], pos[i, 1], pos[i, 2]
    else:
        px = pos[i, 0] + frac * (pos[i + 1, 0] - pos[i, 0])
        py = pos[i, 1] + frac * (pos[i + 1, 1] - pos[i, 1])
        pz = pos[i, 2] + frac * (pos[i + 1, 2] - pos[i, 2])
    return math.sqrt(px * px + py * py + pz * pz)


@nb.njit(**_JIT)
def chain_lorentz_per_ampere(x, t, prm, cp, three_d, work, out):
    """The lumped Lorentz forces per ampere (N/A) at every mass into ``out`` (2, L+1, 3): tether 1's current, then
    tether 2's (each half link's integral at the mass at its end), on the local axes at C, at time ``t`` (s)."""
    nl, _n1, nq = chain_sizes(cp, three_d)
    offs = _work_offsets(nl, nq - 2, nq)
    of1, of2 = offs[7], offs[8]
    _geometry(x, prm, cp, three_d, work)
    _forces(x, t, prm, cp, three_d, work)
    for i in range(nl + 1):
        for c in range(3):
            out[0, i, c] = work[of1 + 3 * i + c]
            out[1, i, c] = work[of2 + 3 * i + c]


# ------------------------------------------------------------------ batches
@nb.njit(**_JIT)
def chain_batch_affine(xs, ts, prm, cp, three_d, orbit, f, g):
    """:func:`chain_affine` for states ``xs`` (N, 2 nq) at times ``ts`` (N,) into ``f`` (N, nq), ``g`` (N, nq, 2)."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    for i in range(xs.shape[0]):
        chain_affine(xs[i], ts[i], prm, cp, three_d, orbit, work, f[i], g[i])


@nb.njit(**_JIT)
def chain_batch_accel(xs, us, ts, prm, cp, three_d, orbit, acc):
    """:func:`chain_accel` for states ``xs`` (N, 2 nq), currents ``us`` (N, 2) A, times ``ts`` (N,) into ``acc``."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    for i in range(xs.shape[0]):
        chain_accel(xs[i], us[i, 0], us[i, 1], ts[i], prm, cp, three_d, orbit, work, acc[i])


@nb.njit(**_JIT)
def chain_rk4_rows(xs, us, ts, h, nsub, prm, cp, three_d):
    """Advance every row of ``xs`` (N, 2 nq) in place by ``nsub`` RK4 steps of ``h`` s (currents ``us`` (N, 2) A
    held, start times ``ts`` (N,) s)."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    for i in range(xs.shape[0]):
        chain_rk4(xs[i], us[i, 0], us[i, 1], ts[i], h, nsub, prm, cp, three_d, work)


@nb.njit(**_JIT)
def _work_len(nl, three_d):
    """:func:`work_size` compiled."""
    n = 2 * nl if three_d else nl
    nq = 2 + n
    return 15 * nl + 18 * (nl + 1) + n * n + 4 * n + 6 * (2 * nq) + _N_SCRATCH


@nb.njit(**_JIT)
def _batch_views(xs, us, ts, prm, cp, three_d, what, out):
    """Row-wise chords (what 0), sags (1), invariants (2), tensions (3: out (N, 2L): tensions, transverse), Lorentz
    forces per ampere (4: out (N, 6 (L+1)))."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    pos = np.empty((nl + 1, 3))
    vel = np.empty((nl + 1, 3))
    for i in range(xs.shape[0]):
        if what == 0:
            chain_chords(xs[i], prm, cp, three_d, work, out[i])
        elif what == 1:
            out[i, 0], out[i, 1] = chain_sag(xs[i], prm, cp, three_d, work)
        elif what == 2:
            out[i, 0], out[i, 1] = chain_invariants(xs[i], prm, cp, three_d, work, pos, vel)
        elif what == 3:
            chain_tensions(xs[i], us[i, 0], us[i, 1], ts[i], prm, cp, three_d, work, out[i, :nl], out[i, nl:])
        else:  # 4: the Lorentz forces per ampere, out (N, 2 (L+1) 3)
            chain_lorentz_per_ampere(xs[i], ts[i], prm, cp, three_d, work, out[i].reshape((2, nl + 1, 3)))


@nb.njit(**_JIT)
def _batch_circuit(xs, ts, prm, cp, three_d, circ, alt, log_ne, imax, out):
    """Row-wise :func:`chain_circuit` into ``out`` (N, 6)."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    pos = np.empty((nl + 1, 3))
    vel = np.empty((nl + 1, 3))
    for i in range(xs.shape[0]):
        r = chain_circuit(xs[i], ts[i], prm, cp, three_d, circ, alt, log_ne, imax, work, pos, vel)
        for k in range(6):
            out[i, k] = r[k]


@nb.njit(**_JIT)
def _batch_kinematics(xs, prm, cp, three_d, pos, vel):
    """Row-wise :func:`chain_kinematics` into ``pos``, ``vel`` (N, L+1, 3)."""
    nl = int(cp[CP_L])
    work = np.empty(_work_len(nl, three_d))
    for i in range(xs.shape[0]):
        chain_kinematics(xs[i], prm, cp, three_d, work, pos[i], vel[i])


# ------------------------------------------------------------------ Python front end
def straight_chain_state(params: EDTParams, rigid_state: np.ndarray) -> np.ndarray:
    """The chain state of straight tethers at a rigid model's state (8,) or, 3-D, (12,) (docs/model.md E5).

    Link 1 takes theta1 and the first link of tether 2 theta2 (the other relative angles 0); every link of tether
    k takes phi_k; the rates likewise (so the tethers stay straight to first order).  Shape (2 nq,).
    """
    x = np.asarray(rigid_state, dtype=np.float64)
    n1, n2 = params.tether_links
    nl = n1 + n2
    three_d = x.shape == (layout.N_STATE3D,)
    if not three_d and x.shape != (layout.N_STATE,):
        raise ValueError(f"rigid_state must have shape (8,) or (12,), got {x.shape}")
    nc = layout.N_COORD3D if three_d else layout.N_COORD
    nq = 2 + (2 * nl if three_d else nl)
    out = np.zeros(2 * nq)
    for base, src in ((0, 0), (nq, nc)):
        out[base + 0] = x[src + 0]
        out[base + 1] = x[src + 1]
        out[base + 2] = x[src + 2]
        out[base + 2 + n1] = x[src + 3]
        if three_d:
            out[base + 2 + nl : base + 2 + nl + n1] = x[src + 4]
            out[base + 2 + nl + n1 : base + 2 + 2 * nl] = x[src + 5]
    return out


class ChainModel:
    """The lumped-mass chain of docs/model.md E5 as a Python API over the compiled functions of this module.

    Args:
        params: physical parameters, with ``tether_links`` and ``tether_density`` (default: the paper's).
        field: E1's field (default ``Field()``, the paper's aligned dipole).
        circuit: E2/E3 (None: only the EMF, with the plasma co-rotating; the bounds [-I_max, I_max]).
        out_of_plane: the 3-D chain (q = [Rc, eta, psi_1..L, phi_1..L]); False: planar (q = [Rc, eta, psi_1..L]).
        profile: the electron-density table for E3 (default: the shipped one; read only if ``circuit.plasma``).

    States x (2 nq,) or (N, 2 nq), nq = 2 + L (planar) or 2 + 2L; times t (s) scalar or (N,); currents u (2,)
    or (N, 2) A.  Results have the batch shape of the input.
    """

    def __init__(
        self,
        params: EDTParams | None = None,
        field: Field | None = None,
        circuit: Circuit | None = None,
        out_of_plane: bool = False,
        *,
        profile: DensityProfile | None = None,
    ) -> None:
        params, field, circuit = plant_arguments(params, field, circuit)
        if not isinstance(out_of_plane, (bool, np.bool_)):
            raise TypeError(f"out_of_plane must be a bool, got {type(out_of_plane).__name__}")
        self.params = params
        self.field = field
        self.circuit = circuit
        self.out_of_plane = bool(out_of_plane)
        self.links = params.tether_links[0] + params.tether_links[1]
        #: Generalised coordinates (2 + L planar, 2 + 2 L 3-D) and state entries (twice as many).
        self.n_coord = 2 + (2 * self.links if self.out_of_plane else self.links)
        self.state_size = 2 * self.n_coord
        self._prm = kernel.pack_params(params.as_array(), field)
        self._cp = pack_chain(params)
        self._circ = pack_circuit(circuit, profile)

    def __repr__(self) -> str:
        return (
            f"ChainModel(params={self.params!r}, field={self.field!r}, circuit={self.circuit!r}, "
            f"out_of_plane={self.out_of_plane!r})"
        )

    @property
    def packed_params(self) -> np.ndarray:
        """The rigid models' packed parameters (a copy): mu, mu_m and the field are read from them."""
        return self._prm.copy()

    @property
    def packed_chain(self) -> np.ndarray:
        """:func:`pack_chain`'s vector (a copy)."""
        return self._cp.copy()

    @property
    def masses(self) -> np.ndarray:
        """The lumped masses m_0..m_L, kg (L + 1,)."""
        om, od = _CP_HEAD, _CP_HEAD + self.links + 1
        return self._cp[om:od].copy()

    # ------------------------------------------------------------ argument handling
    def _states(self, x: object, width: int | None = None, name: str = "x") -> tuple[np.ndarray, bool]:
        width = self.state_size if width is None else width
        arr = np.asarray(x, dtype=np.float64)
        if arr.ndim == 1 and arr.shape[0] == width:
            out, single = arr.reshape(1, width), True
        elif arr.ndim == 2 and arr.shape[1] == width:
            out, single = arr, False
        else:
            raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")
        if not np.isfinite(out).all():
            raise ValueError(f"{name} must be finite")
        return np.ascontiguousarray(out), single

    @staticmethod
    def _times(t: object, n: int) -> np.ndarray:
        ts = np.asarray(t, dtype=np.float64)
        if ts.ndim == 0:
            ts = np.full(n, float(ts))
        if ts.shape != (n,) or not np.isfinite(ts).all():
            raise ValueError(f"t must be a finite scalar or have shape ({n},), got shape {ts.shape}")
        return np.ascontiguousarray(ts)

    def _currents(self, u: object, n: int) -> np.ndarray:
        us, _ = self._states(u, 2, "u")
        if us.shape[0] not in (1, n):
            raise ValueError(f"u has {us.shape[0]} rows but x has {n}")
        return np.ascontiguousarray(np.broadcast_to(us, (n, 2)))

    # ------------------------------------------------------------ the equations
    def affine(
        self, x: np.ndarray, t: np.ndarray | float = 0.0, *, orbit: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """f (nq,) and g (nq, 2) of d^2 q/dt^2 = f + g u (batches: (N, nq), (N, nq, 2)).

        ``orbit=False``: the orbit prescribed (ddRc = ddeta = 0; the circular reference model's form).
        """
        xs, single = self._states(x)
        n = xs.shape[0]
        f = np.empty((n, self.n_coord))
        g = np.empty((n, self.n_coord, 2))
        chain_batch_affine(xs, self._times(t, n), self._prm, self._cp, self.out_of_plane, bool(orbit), f, g)
        return (f[0], g[0]) if single else (f, g)

    def rhs(self, x: np.ndarray, u: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
        """dx/dt (2 nq,) or (N, 2 nq) at currents ``u`` (A), by one solve per row (:func:`chain_accel`)."""
        xs, single = self._states(x)
        n = xs.shape[0]
        acc = np.empty((n, self.n_coord))
        chain_batch_accel(xs, self._currents(u, n), self._times(t, n), self._prm, self._cp, self.out_of_plane, True,
                          acc)  # fmt: skip
        dx = np.concatenate([xs[:, self.n_coord :], acc], axis=1)
        return dx[0] if single else dx

    def step(self, x: np.ndarray, u: np.ndarray, t: float, h: float, nsub: int) -> np.ndarray:
        """The state after ``nsub`` RK4 steps of ``h`` s from time ``t`` (s), currents ``u`` (A) held (a copy)."""
        xs, single = self._states(x)
        xs = xs.copy()
        n = xs.shape[0]
        chain_rk4_rows(xs, self._currents(u, n), self._times(t, n), float(h), int(nsub), self._prm, self._cp,
                       self.out_of_plane)  # fmt: skip
        return xs[0] if single else xs

    # ------------------------------------------------------------ what the chain shows
    def _views(self, x: np.ndarray, what: int, width: int, u: object = None, t: object = 0.0) -> np.ndarray:
        xs, single = self._states(x)
        n = xs.shape[0]
        out = np.empty((n, width))
        us = self._currents(np.zeros(2) if u is None else u, n)
        _batch_views(xs, us, self._times(t, n), self._prm, self._cp, self.out_of_plane, what, out)
        return out[0] if single else out

    def chords(self, x: np.ndarray) -> np.ndarray:
        """Chord angles and rates: planar (theta1, theta2, dtheta1, dtheta2), 3-D (theta1, theta2, phi1, phi2,
        dtheta1, dtheta2, dphi1, dphi2) (rad, rad/s)."""
        return self._views(x, 0, 8 if self.out_of_plane else 4)

    def chord_state(self, x: np.ndarray) -> np.ndarray:
        """The rigid model's state (8,) or (12,) seen by the chain: [Rc, eta, chord angles, dRc, deta, their rates]."""
        xs, single = self._states(x)
        ch = np.atleast_2d(self.chords(xs))
        k = ch.shape[1] // 2
        nq = self.n_coord
        out = np.concatenate([xs[:, :2], ch[:, :k], xs[:, nq : nq + 2], ch[:, k:]], axis=1)
        return out[0] if single else out

    def sag(self, x: np.ndarray) -> np.ndarray:
        """(sag1, sag2) (m): the largest distance of each tether's interior joints from its chord."""
        return self._views(x, 1, 2)

    def tensions(self, x: np.ndarray, u: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
        """Link tensions (L,) or (N, L), N (negative: the link is in compression, slack)."""
        out = self._views(x, 3, 2 * self.links, u, t)
        return out[..., : self.links]

    def transverse_link_forces(self, x: np.ndarray, u: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
        """The non-axial part (L,) N of each link's force from Newton's law (zero to rounding: a check)."""
        out = self._views(x, 3, 2 * self.links, u, t)
        return out[..., self.links :]

    def lorentz_per_ampere(self, x: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
        """Lumped Lorentz forces per ampere (N/A) at every mass, on the local axes at C: (2, L+1, 3) (tether 1's
        current, tether 2's) or (N, 2, L+1, 3)."""
        out = self._views(x, 4, 6 * (self.links + 1), None, t)
        return out.reshape(*out.shape[:-1], 2, self.links + 1, 3)

    def energy(self, x: np.ndarray) -> np.ndarray | float:
        """T + V (J) with exact point-mass gravity on every lumped mass; scalar or (N,)."""
        out = self._views(x, 2, 2)
        return float(out[0]) if out.ndim == 1 else out[:, 0]

    def angular_momentum(self, x: np.ndarray) -> np.ndarray | float:
        """Angular momentum about Earth's centre along h (kg m^2/s); scalar or (N,)."""
        out = self._views(x, 2, 2)
        return float(out[1]) if out.ndim == 1 else out[:, 1]

    def kinematics(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and inertial velocities (m/s) of the lumped masses on the local axes at C, (L+1, 3) each."""
        xs, single = self._states(x)
        n = xs.shape[0]
        pos = np.empty((n, self.links + 1, 3))
        vel = np.empty((n, self.links + 1, 3))
        _batch_kinematics(xs, self._prm, self._cp, self.out_of_plane, pos, vel)
        return (pos[0], vel[0]) if single else (pos, vel)

    def _circuit(self, x: np.ndarray, t: object, max_current: float) -> np.ndarray:
        xs, single = self._states(x)
        n = xs.shape[0]
        out = np.empty((n, 6))
        circ, alt, log_ne = self._circ
        _batch_circuit(xs, self._times(t, n), self._prm, self._cp, self.out_of_plane, circ, alt, log_ne,
                       float(max_current), out)  # fmt: skip
        return out[0] if single else out

    def emf(self, x: np.ndarray, t: np.ndarray | float = 0.0) -> np.ndarray:
        """EMF of each tether (V), summed over its links (docs/model.md E2): (2,) or (N, 2)."""
        return self._circuit(x, t, math.inf)[..., :2]

    def current_bounds(self, x: np.ndarray, t: np.ndarray | float, max_current: float) -> tuple[np.ndarray, np.ndarray]:
        """Feasible currents (lo, hi) (A), each (2,) or (N, 2) (E2/E3; no circuit: [-max_current, max_current])."""
        out = self._circuit(x, t, max_current)
        return out[..., 2::2], out[..., 3::2]
