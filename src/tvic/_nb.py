"""numba helpers: one decorator, the function types of model kernels, and small
allocation-free linear algebra used by the compiled loops.

Everything here is compiled lazily and cached on disk (``cache=True``), so the CLI and the
test suite pay the compilation once per machine.
"""
from __future__ import annotations

import warnings

import numba as nb
import numpy as np
from numba import types
from numba.core.errors import NumbaExperimentalFeatureWarning

warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

njit = nb.njit(cache=True, error_model="numpy")

_v = types.float64[::1]
_m = types.float64[:, ::1]

#: ``mass(q, rho, out_M)``: fills ``out_M`` (n, n) with M(q; rho).
MASS_SIG = types.void(_v, _v, _m)
#: ``coriolis(q, dq, rho, out_C)``: Christoffel-consistent C(q, dq; rho).
CORIOLIS_SIG = types.void(_v, _v, _v, _m)
#: ``gravity(q, rho, out_N)``: N(q; rho).
GRAVITY_SIG = types.void(_v, _v, _v)
#: ``regressor(q, dq, w, a, out_Y)``: Y(q, dq, w, a) with Y rho = M a + C(q, dq) w + N.
REGRESSOR_SIG = types.void(_v, _v, _v, _v, _m)


def model_kernel(sig):
    """Decorator compiling a model kernel eagerly with an explicit signature, so it can be
    passed to compiled loops as a first-class function (one compiled loop for all models)."""
    return nb.njit(sig, cache=True, nogil=True)


@njit
def solve_into(A, b, x, work):
    """Solve ``A x = b`` by Gaussian elimination with partial pivoting, no allocation.

    ``work`` has shape (n, n + 1). Returns False when ``A`` is numerically singular.
    """
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = A[i, j]
        work[i, n] = b[i]
    for c in range(n):
        p = c
        best = abs(work[c, c])
        for r in range(c + 1, n):
            if abs(work[r, c]) > best:
                best = abs(work[r, c])
                p = r
        if best == 0.0 or not np.isfinite(best):
            return False
        if p != c:
            for j in range(n + 1):
                tmp = work[c, j]
                work[c, j] = work[p, j]
                work[p, j] = tmp
        piv = work[c, c]
        for r in range(c + 1, n):
            f = work[r, c] / piv
            if f != 0.0:
                for j in range(c, n + 1):
                    work[r, j] -= f * work[c, j]
    for i in range(n - 1, -1, -1):
        acc = work[i, n]
        for j in range(i + 1, n):
            acc -= work[i, j] * x[j]
        x[i] = acc / work[i, i]
    return True


@njit
def inv_into(A, out, work):
    """Inverse of a small square matrix by Gauss-Jordan with partial pivoting.

    ``work`` has shape (n, 2 n). Returns False when ``A`` is numerically singular.
    """
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = A[i, j]
            work[i, n + j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        best = abs(work[c, c])
        for r in range(c + 1, n):
            if abs(work[r, c]) > best:
                best = abs(work[r, c])
                p = r
        if best == 0.0 or not np.isfinite(best):
            return False
        if p != c:
            for j in range(2 * n):
                tmp = work[c, j]
                work[c, j] = work[p, j]
                work[p, j] = tmp
        piv = work[c, c]
        for j in range(2 * n):
            work[c, j] /= piv
        for r in range(n):
            if r != c:
                f = work[r, c]
                if f != 0.0:
                    for j in range(2 * n):
                        work[r, j] -= f * work[c, j]
    for i in range(n):
        for j in range(n):
            out[i, j] = work[i, n + j]
    return True


@njit
def matvec_into(A, x, out):
    """``out = A @ x`` for C-contiguous ``A`` (m, n)."""
    m, n = A.shape
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] = acc


@njit
def matTvec_into(A, x, out):
    """``out = A.T @ x`` for C-contiguous ``A`` (m, n)."""
    m, n = A.shape
    for j in range(n):
        out[j] = 0.0
    for i in range(m):
        xi = x[i]
        for j in range(n):
            out[j] += A[i, j] * xi


@njit
def matmul_into(A, B, out):
    """``out = A @ B`` for small C-contiguous matrices."""
    m, k = A.shape
    n = B.shape[1]
    for i in range(m):
        for j in range(n):
            acc = 0.0
            for r in range(k):
                acc += A[i, r] * B[r, j]
            out[i, j] = acc


@njit
def sym_min_eig(A):
    """Smallest eigenvalue of the symmetric part of a square matrix."""
    n = A.shape[0]
    if n == 1:
        return A[0, 0]
    if n == 2:
        a = A[0, 0]
        d = A[1, 1]
        b = 0.5 * (A[0, 1] + A[1, 0])
        return 0.5 * (a + d) - np.sqrt(0.25 * (a - d) ** 2 + b * b)
    S = 0.5 * (A + A.T)
    return np.linalg.eigvalsh(S)[0]
