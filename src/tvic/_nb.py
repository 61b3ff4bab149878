"""numba helpers: the decorators, the compilation of model kernels, and small
allocation-free linear algebra used by the compiled code.

Everything here is compiled lazily and cached on disk (``cache=True``), so the CLI and the
test suite pay the compilation once per machine.
"""
from __future__ import annotations

import warnings

import numba as nb
import numpy as np
from numba import types
from numba.core.errors import NumbaExperimentalFeatureWarning, NumbaIRAssumptionWarning

warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)
# numba's own pedantic SSA check warns about the inlined dispatch wrappers of tvic._dispatch
# while it compiles them; the compiled code is tested against references, the warning is noise
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)


def _invalidate_stale_cache() -> None:
    """Drop tvic's numba disk cache when any of tvic's source files changed since it was
    written. numba checks only the file of the function it loads, but tvic's loops embed
    the compiled code of functions from other files (the laws, the model kernels, the
    chain): a cache entry written before such a file changed would run the old code. The
    stamp is the sizes and modification times of every source file of the package."""
    import hashlib
    import os

    root = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha1()
    caches = []
    for d, dirs, files in os.walk(root):
        dirs[:] = sorted(x for x in dirs if x != "__pycache__" and not x.startswith("."))
        for f in sorted(files):
            if f.endswith(".py"):
                st = os.stat(os.path.join(d, f))
                h.update(f"{os.path.relpath(os.path.join(d, f), root)}:{st.st_size}:"
                         f"{st.st_mtime_ns};".encode())
        pc = os.path.join(d, "__pycache__")
        if os.path.isdir(pc):
            caches.append(pc)
    stamp = h.hexdigest()
    mark = os.path.join(root, "__pycache__", "tvic-numba-stamp")
    try:
        with open(mark) as fh:
            if fh.read() == stamp:
                return
    except OSError:
        pass
    try:
        for pc in caches:
            for f in os.listdir(pc):
                if f.endswith((".nbi", ".nbc")):
                    os.remove(os.path.join(pc, f))
        os.makedirs(os.path.dirname(mark), exist_ok=True)
        tmp = f"{mark}.{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(stamp)
        os.replace(tmp, mark)
    except OSError:  # a read-only installation: numba then keeps its cache elsewhere
        pass


_invalidate_stale_cache()

#: Functions that allocate (the simulation loops).
njit = nb.njit(cache=True, error_model="numpy")
#: Allocation-free kernels (laws, model functions, linear algebra, profile evaluation):
#: compiled without numba's reference-counting runtime. With it, every array argument of
#: every call costs two atomic operations; measured here, that made a 2-DOF control step
#: four times slower. They write into caller-owned buffers and are callable from Python too.
kernel = nb.njit(cache=True, error_model="numpy", _nrt=False)
#: The same, inlined into the compiled callers at numba's IR level (small helpers of the
#: hot loop): records and arrays are then not passed by value across a call, which on a
#: 2-DOF step costs more than the arithmetic.
inline_kernel = nb.njit(cache=True, error_model="numpy", _nrt=False, inline="always")
#: The same, compiled once as a function of its own and inlined by LLVM into each compiled
#: caller (``alwaysinline``). numba's IR-level inlining (:data:`inline_kernel`) types the
#: body again at every call site, which costs about a second per site for a function of a
#: few hundred lines; LLVM's inliner copies the optimised body instead. Used for the
#: functions the hot loop calls several times per step whose arguments (records of arrays)
#: cost more to pass than their arithmetic: the controllers' steps and diagnostics and the
#: signal evaluator. Measured on the paper run (``benchmarks/bench_paper2r.py``): 1,310 ns
#: per step as calls, 790 ns inlined.
llvm_inline_kernel = nb.njit(cache=True, error_model="numpy", _nrt=False, forceinline=True)

_v = types.float64[::1]
_m = types.float64[:, ::1]


def compile_model_functions(mass, coriolis, gravity, bias, regressor, data, work,
                            inline=False):
    """Compile a model's Python kernels eagerly for its ``data`` and ``work`` record types
    and return them as a :class:`tvic.models.base.ModelFns` of first-class functions.

    Signatures (``d``, ``w`` the types of ``data`` and ``work``): ``mass(d, w, q, rho, M)``,
    ``coriolis(d, w, q, dq, rho, C)``, ``gravity(d, w, q, rho, N)``,
    ``bias(d, w, q, dq, rho, h)``, ``regressor(d, w, q, dq, v, a, Y)``. Compiled with
    ``cache=True``: a later process loads them from disk. They are also registered for the
    engine's static dispatch (:mod:`tvic._dispatch`) under ``type(data)``, which must be a
    named-tuple class of the model family's own.
    """
    from ._dispatch import register_model
    from .models.base import ModelFns

    register_model(type(data), mass, coriolis, gravity, bias, regressor, inline=inline)
    td, tw = nb.typeof(data), nb.typeof(work)
    sigs = (types.void(td, tw, _v, _v, _m), types.void(td, tw, _v, _v, _v, _m),
            types.void(td, tw, _v, _v, _v), types.void(td, tw, _v, _v, _v, _v),
            types.void(td, tw, _v, _v, _v, _v, _m))
    fns = (mass, coriolis, gravity, bias, regressor)
    return ModelFns(*((nb.njit(sig, cache=True, error_model="numpy", _nrt=False)(f),)
                      for f, sig in zip(fns, sigs)))



@inline_kernel
def _pivot(work, c):
    """Partial pivoting on column ``c`` of the augmented matrix ``work`` (row swap in place).
    False when the column is numerically zero or not finite."""
    n = work.shape[0]
    p = c
    best = abs(work[c, c])
    for r in range(c + 1, n):
        if abs(work[r, c]) > best:
            best = abs(work[r, c])
            p = r
    if best == 0.0 or not np.isfinite(best):
        return False
    if p != c:
        for j in range(work.shape[1]):
            tmp = work[c, j]
            work[c, j] = work[p, j]
            work[p, j] = tmp
    return True


@inline_kernel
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
        if not _pivot(work, c):
            return False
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


@inline_kernel
def inv_into(A, out, work):
    """Inverse of a small square matrix by Gauss-Jordan with partial pivoting.

    ``work`` has shape (n, 2 n). Returns False when ``A`` is numerically singular.
    """
    n = A.shape[0]
    if n == 2:  # closed form (the paper's arm); singular or non-finite as below
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        scale = max(abs(A[0, 0]), abs(A[0, 1]), abs(A[1, 0]), abs(A[1, 1]))
        if not (np.isfinite(det) and abs(det) > 1e-300 and abs(det) > 1e-15 * scale * scale):
            return False
        r = 1.0 / det
        a00 = A[0, 0]
        out[0, 0] = A[1, 1] * r
        out[0, 1] = -A[0, 1] * r
        out[1, 0] = -A[1, 0] * r
        out[1, 1] = a00 * r
        return True
    for i in range(n):
        for j in range(n):
            work[i, j] = A[i, j]
            work[i, n + j] = 1.0 if i == j else 0.0
    for c in range(n):
        if not _pivot(work, c):
            return False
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


@inline_kernel
def cholesky_solve_into(A, b, x, L):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n, n) by Cholesky
    ``A = L L^T`` (``L`` (n, n) scratch), never forming an inverse. False when ``A`` is not
    numerically positive definite (``x`` is then not valid).

    For n = 2 (the paper's arm) the closed form ``x = adj(A) b / det(A)`` with the same
    test (``a00 > 0`` and ``det > 0`` is Cholesky's ``l00^2 > 0`` and ``l11^2 = det / a00
    > 0``) and the lower triangle only: one division where the factorisation's chain has
    two square roots and five divisions, which on the paper run was the hottest code of the
    loop. Cramer's rule is forward stable for 2 x 2 systems (Higham, *Accuracy and
    Stability of Numerical Algorithms*, 2nd ed., section 1.10.1)."""
    n = A.shape[0]
    if n == 2:
        a = A[0, 0]
        c = A[1, 0]
        d = A[1, 1]
        det = a * d - c * c
        if not (a > 0.0 and det > 0.0):
            return False
        r = 1.0 / det
        b0 = b[0]
        b1 = b[1]
        x[0] = (d * b0 - c * b1) * r
        x[1] = (a * b1 - c * b0) * r
        return True
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@inline_kernel
def matvec_into(A, x, out):
    """``out = A @ x`` for C-contiguous ``A`` (m, n)."""
    m, n = A.shape
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] = acc


@inline_kernel
def matTvec_into(A, x, out):
    """``out = A.T @ x`` for C-contiguous ``A`` (m, n)."""
    m, n = A.shape
    for j in range(n):
        out[j] = 0.0
    for i in range(m):
        xi = x[i]
        for j in range(n):
            out[j] += A[i, j] * xi


@inline_kernel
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


@inline_kernel
def jacobi_rotate(S, p_, q_, Q, with_q):
    """One Jacobi rotation of the symmetric ``S`` (n, n) in place that zeroes ``S[p_, q_]``
    (``S[p_, q_] != 0``; Golub and Van Loan 8.5); with ``with_q`` the same rotation is
    accumulated into the columns of ``Q`` (n, n)."""
    n = S.shape[0]
    apq = S[p_, q_]
    theta = (S[q_, q_] - S[p_, p_]) / (2.0 * apq)
    t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
    c = 1.0 / np.sqrt(t * t + 1.0)
    sn = t * c
    for k in range(n):
        skp = S[k, p_]
        skq = S[k, q_]
        S[k, p_] = c * skp - sn * skq
        S[k, q_] = sn * skp + c * skq
    for k in range(n):
        spk = S[p_, k]
        sqk = S[q_, k]
        S[p_, k] = c * spk - sn * sqk
        S[q_, k] = sn * spk + c * sqk
    if with_q:
        for k in range(n):
            qkp = Q[k, p_]
            qkq = Q[k, q_]
            Q[k, p_] = c * qkp - sn * qkq
            Q[k, q_] = sn * qkp + c * qkq


@inline_kernel
def sym_min_eig(A, S):
    """Smallest eigenvalue of the symmetric part of a square matrix.

    Closed form for n <= 2, cyclic Jacobi rotations on the workspace ``S`` (n, n) otherwise.
    """
    n = A.shape[0]
    if n == 1:
        return A[0, 0]
    if n == 2:
        a = A[0, 0]
        d = A[1, 1]
        b = 0.5 * (A[0, 1] + A[1, 0])
        return 0.5 * (a + d) - np.sqrt(0.25 * (a - d) ** 2 + b * b)
    for i in range(n):
        for j in range(n):
            S[i, j] = 0.5 * (A[i, j] + A[j, i])
    for sweep in range(60):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += S[i, j] * S[i, j]
        if off < 1e-30:
            break
        for p_ in range(n - 1):
            for q_ in range(p_ + 1, n):
                if abs(S[p_, q_]) < 1e-300:
                    continue
                jacobi_rotate(S, p_, q_, S, False)
    lam = S[0, 0]
    for i in range(1, n):
        if S[i, i] < lam:
            lam = S[i, i]
    return lam



@inline_kernel
def sym_eig4_into(A, lam, Q, S):
    r"""Eigen-decomposition of a symmetric 4 x 4 matrix (cyclic Jacobi, allocation-free).

    ``A = Q diag(lam) Q^T`` with ``Q`` orthogonal (its columns the eigenvectors) and
    ``lam`` in ascending order. Only the symmetric part ``(A + A^T)/2`` is used; ``S``
    (4, 4) is scratch. Each sweep applies the rotation that zeroes ``S[p, q]`` for every
    pair ``p < q`` (Golub and Van Loan, *Matrix Computations*, 8.5); the sweeps stop when
    the off-diagonal Frobenius norm is below ``1e-15`` times the matrix's (quadratic
    convergence: a handful of sweeps), at most 50.

    Parameters
    ----------
    A : ndarray, shape (4, 4)
    lam : ndarray, shape (4,)   (output)
    Q : ndarray, shape (4, 4)   (output)
    S : ndarray, shape (4, 4)   (scratch)
    """
    n = 4
    fro = 0.0
    for i in range(n):
        for j in range(n):
            v = 0.5 * (A[i, j] + A[j, i])
            S[i, j] = v
            fro += v * v
            Q[i, j] = 1.0 if i == j else 0.0
    tol = 1e-30 * fro
    for sweep in range(50):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += S[i, j] * S[i, j]
        if off <= tol or off == 0.0:
            break
        for p_ in range(n - 1):
            for q_ in range(p_ + 1, n):
                if S[p_, q_] == 0.0:
                    continue
                jacobi_rotate(S, p_, q_, Q, True)
    for i in range(n):
        lam[i] = S[i, i]
    # ascending order (insertion sort of the eigenvalues with their columns)
    for i in range(1, n):
        j = i
        while j > 0 and lam[j - 1] > lam[j]:
            tmp = lam[j - 1]
            lam[j - 1] = lam[j]
            lam[j] = tmp
            for k in range(n):
                tmp = Q[k, j - 1]
                Q[k, j - 1] = Q[k, j]
                Q[k, j] = tmp
            j -= 1
