"""Portable results (issue 17): the controllers' 2x2 decoupling solve gives the same bits on every CPU.

``np.linalg.solve`` goes through OpenBLAS, whose kernels (and last bits) differ per CPU: the recorded defaults
(tests/data/golden_defaults.npz, made where OpenBLAS runs its SkylakeX kernels) failed on AVX2-only CPUs.
:func:`baselines.policy.solve_decoupling` now solves in closed form with the SkylakeX ``dgesv``'s roundings.
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest

from baselines.policy import _fma, cond_2x2, lu_solve_2x2, pinv_solve_2x2, solve_decoupling

ROOT = pathlib.Path(__file__).parents[1]


def _openblas_core() -> str | None:
    """The kernel family OpenBLAS picked in this process ("SkylakeX", "Haswell", ...), or None if not OpenBLAS."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({ln.split()[-1] for ln in f if "openblas" in ln.lower() and ln.rstrip().endswith(".so")})
    except OSError:
        return None
    for path in paths:
        lib = ctypes.CDLL(path)
        for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


SKYLAKEX = _openblas_core() == "SkylakeX"  # np.linalg.solve then is the arithmetic the closed form reproduces


def _lapack_solve_decoupling(b: np.ndarray, rhs: np.ndarray, cond_limit: float) -> tuple[np.ndarray, int]:
    """The former LAPACK path of solve_decoupling (np.linalg.cond / solve / pinv), the reference."""
    cond = np.linalg.cond(b)
    ok = np.isfinite(cond) & (cond <= cond_limit)
    u = np.empty_like(rhs)
    u[ok] = np.linalg.solve(b[ok], rhs[ok][..., None])[..., 0]
    bad = ~ok
    u[bad] = np.einsum("nij,nj->ni", np.linalg.pinv(b[bad], rcond=1.0 / cond_limit), rhs[bad])
    return u, int(bad.sum())


def _fma_exact(x: float, y: float, z: float) -> float:
    return float(Fraction(x) * Fraction(y) + Fraction(z))  # int / int: correctly rounded


def _lu_reference(m: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    """The SkylakeX dgesv arithmetic in Python floats, with an exactly rounded fma from fractions."""
    (a, b), (c, d) = m.tolist()
    r0, r1 = r.tolist()
    if abs(c) > abs(a):
        a, b, c, d, r0, r1 = c, d, a, b, r1, r0
    lo = c * (1.0 / a)
    u11 = d - lo * b
    x1 = _fma_exact(-r0, lo, r1) / u11
    return _fma_exact(-x1, b, r0) / a, x1


def _well_conditioned(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    b = rng.standard_normal((n, 2, 2)) * np.exp(rng.uniform(-30.0, 30.0, (n, 1, 1)))
    keep = np.linalg.cond(b) < 100.0
    return b[keep], rng.standard_normal((int(keep.sum()), 2)) * np.exp(rng.uniform(-30.0, 30.0, (int(keep.sum()), 1)))


def test_fma_rounds_once():
    assert _fma(1.0 + 2.0**-52, 1.0 - 2.0**-52, -1.0) == -(2.0**-104)  # unfused: 0.0
    xs = np.random.default_rng(0).standard_normal((2000, 3)) * np.exp(
        np.random.default_rng(1).uniform(-9, 9, (2000, 3))
    )
    assert all(_fma(x, y, z) == _fma_exact(x, y, z) for x, y, z in xs)


def test_lu_is_the_skylakex_arithmetic_on_every_cpu():
    """Bit for bit a Python rendering of the roundings (numba must neither fuse nor reorder anything else)."""
    rng = np.random.default_rng(2)
    b, rhs = _well_conditioned(rng, 3000)
    b[::7, 1, 0] = b[::7, 0, 0]  # ties of the pivot search keep row 0
    b[1::7, 1, 0] = -b[1::7, 0, 0]
    got = lu_solve_2x2(b, rhs)
    want = np.array([_lu_reference(m, r) for m, r in zip(b, rhs, strict=True)])
    np.testing.assert_array_equal(got, want)


def test_lu_equals_lapack_solve():
    """To rounding on every CPU; bit for bit where OpenBLAS runs its SkylakeX kernels (as the golden file's)."""
    rng = np.random.default_rng(3)
    b, rhs = _well_conditioned(rng, 200_000)
    b[:1000, 1, 0] = b[:1000, 0, 0]
    got = lu_solve_2x2(b, rhs)
    want = np.linalg.solve(b, rhs[..., None])[..., 0]
    if SKYLAKEX:
        np.testing.assert_array_equal(got, want)
    scale = np.abs(want).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - want) <= 1e-13 * scale)


def test_lu_flags_a_zero_pivot():
    u = lu_solve_2x2(
        np.array([[[0.0, 1.0], [0.0, 2.0]], [[1.0, 2.0], [2.0, 4.0]], [[2.0, 0.0], [0.0, 1.0]]]), np.ones((3, 2))
    )
    assert np.isnan(u[:2]).all() and u[2].tolist() == [0.5, 1.0]


def test_cond_equals_numpy_cond():
    rng = np.random.default_rng(4)
    b = rng.standard_normal((100_000, 2, 2)) * np.exp(rng.uniform(-300.0, 300.0, (100_000, 1, 1)))
    want = np.linalg.cond(b)
    got = cond_2x2(b)
    well = want < 1e3  # np.linalg.cond's own error is about eps * cond
    assert well.sum() > 90_000
    np.testing.assert_allclose(got[well], want[well], rtol=1e-12)
    rank1 = np.array(
        [[[1.0, 2.0], [2.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]], [[0.0, 3.0], [0.0, -1.0]], [[1e-300, 0], [0, 0]]]
    )
    assert np.isinf(cond_2x2(rank1)).all()  # an exact determinant: np.linalg.cond has 4.8e16 for the first
    assert np.all(np.linalg.cond(rank1) > 1e16)
    assert np.isnan(cond_2x2(np.array([[[np.nan, 0.0], [0.0, 1.0]], [[np.inf, 0.0], [0.0, 1.0]]]))).all()


def _hard_rows(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rank-1 matrices, some perturbed into ill conditioning, some zero, over many scales."""
    b = rng.standard_normal((n, 2))[:, :, None] * rng.standard_normal((n, 2))[:, None, :]
    eps = np.exp(rng.uniform(np.log(1e-14), np.log(1e-1), n)) * (rng.uniform(size=n) < 0.7)
    b += eps[:, None, None] * rng.standard_normal((n, 2, 2))
    b *= np.exp(rng.uniform(-30.0, 30.0, (n, 1, 1)))
    b[: n // 100] = 0.0
    return b, rng.standard_normal((n, 2))


@pytest.mark.parametrize("cond_limit", [1e3, 1e6, 1e10])
def test_fallback_rows_and_count_as_the_lapack_path(cond_limit):
    rng = np.random.default_rng(5)
    b, rhs = _hard_rows(rng, 50_000)
    got, n_got = solve_decoupling(b, rhs, cond_limit)
    want, n_want = _lapack_solve_decoupling(b, rhs, cond_limit)
    assert n_got == n_want and 0 < n_got < len(b)
    s = np.linalg.svd(b, compute_uv=False)
    bad = ~(np.linalg.cond(b) <= cond_limit)
    solved = ~bad
    if SKYLAKEX:
        np.testing.assert_array_equal(got[solved], want[solved])
    scale = np.linalg.norm(rhs, axis=1) / np.where(s[:, 0] > 0.0, s[:, 0], np.inf)  # |pinv(b) rhs| <= this
    err = np.linalg.norm(got - want, axis=1)
    assert np.all(err[bad] <= 1e-13 * scale[bad])
    assert np.all(got[bad & (s[:, 0] == 0.0)] == 0.0)
    tol = 1e-15 * np.where(solved, np.linalg.cond(b), 0.0) * np.linalg.norm(want, axis=1)
    assert np.all(err[solved] <= 10 * tol[solved])


def test_pinv_solve_equals_numpy_pinv():
    rng = np.random.default_rng(6)
    b, rhs = _hard_rows(rng, 20_000)
    for rcond in (1e-6, 1e-3, 0.5):
        want = np.einsum("nij,nj->ni", np.linalg.pinv(b, rcond=rcond), rhs)
        got = pinv_solve_2x2(b, rhs, rcond)
        s = np.linalg.svd(b, compute_uv=False)
        rank1 = s[:, 1] <= rcond * s[:, 0]  # the truncated rows (the kept ones are full inverses: eps * cond)
        scale = np.linalg.norm(rhs, axis=1) / np.where(s[:, 0] > 0.0, s[:, 0], np.inf)
        assert np.all(np.linalg.norm(got - want, axis=1)[rank1] <= 1e-13 * scale[rank1])


def test_nonfinite_matrices_raise_and_nonfinite_rhs_propagates():
    for bad in (np.nan, np.inf, -np.inf):
        b = np.array([np.eye(2), [[1.0, bad], [0.0, 1.0]]])
        with pytest.raises(np.linalg.LinAlgError, match=r"b must be finite.*b\[1\]"):
            solve_decoupling(b, np.ones((2, 2)), 1e6)
    b = np.array([[[2.0, 0.0], [0.0, 4.0]]] * 2)
    with np.errstate(invalid="ignore"):
        u, n_bad = solve_decoupling(b, np.array([[np.nan, 1.0], [np.inf, 1.0]]), 1e6)
        want, _ = _lapack_solve_decoupling(b, np.array([[np.nan, 1.0], [np.inf, 1.0]]), 1e6)
    np.testing.assert_array_equal(u, want)
    assert n_bad == 0
    with pytest.raises(ValueError, match="rhs must have shape"):
        solve_decoupling(b, np.ones((3, 2)), 1e6)
    with pytest.raises(ValueError, match="b must have shape"):
        solve_decoupling(b[:, 0], np.ones((2, 2)), 1e6)


_GOLDEN_SIMS = """
import sys
import numpy as np
sys.path.insert(0, "tests")
import make_golden
golden = np.load(make_golden.GOLDEN)
sims = make_golden._simulations()
bad = [k for k, v in sims.items() if not np.array_equal(v, golden["sim_" + k])]
print("differ:", bad)
sys.exit(1 if bad else 0)
"""


@pytest.mark.parametrize("core", ["Haswell", "Prescott"])
def test_golden_simulations_bit_for_bit_with_other_openblas_kernels(core):
    """The paper's closed-loop simulations (golden sim_*) with OpenBLAS's AVX2 (Haswell) and plain SSE3
    (Prescott) kernels: np.linalg.solve gave other last bits there (issue 17)."""
    env = {**os.environ, "OPENBLAS_CORETYPE": core, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-c", _GOLDEN_SIMS], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_singular_to_working_precision_takes_the_fallback_even_under_a_huge_cond_limit():
    """cond about 2e17 (finite) passes cond_limit = 1e300, but the LU's second pivot rounds to 0: the former
    path raised LinAlgError("Singular matrix") from np.linalg.solve; now the row is a counted fallback."""
    b = np.array([[[3.0, 1.0], [1.0, 1.0 / 3.0]], [[2.0, 0.0], [0.0, 1.0]]])
    rhs = np.array([[1.0, 2.0], [2.0, 3.0]])
    u, n_bad = solve_decoupling(b, rhs, 1e300)
    assert n_bad == 1 and np.isfinite(u).all()
    np.testing.assert_allclose(u[0], np.linalg.pinv(b[0], rcond=1e-10) @ rhs[0], rtol=1e-14)
    assert u[1].tolist() == [1.0, 3.0]
