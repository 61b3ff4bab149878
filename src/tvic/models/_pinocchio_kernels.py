"""Small compiled helpers around the Pinocchio calls of :mod:`tvic.models.pinocchio_model`.

On small vectors a numpy ufunc call costs about a microsecond here, so the few
arithmetic steps between Pinocchio calls are done in one compiled call each.
"""
from __future__ import annotations

from .._nb import kernel


@kernel
def polarisation_args(v, w, half_sum, half_diff):
    """``half_sum = (v + w) / 2``, ``half_diff = (v - w) / 2`` (the velocity arguments of the
    two-call Slotine-Li regressor)."""
    for i in range(v.shape[0]):
        half_sum[i] = 0.5 * (v[i] + w[i])
        half_diff[i] = 0.5 * (v[i] - w[i])


@kernel
def subtract_inplace(A, B):
    """``A -= B`` for 2-D arrays of the same shape."""
    m, n = A.shape
    for i in range(m):
        for j in range(n):
            A[i, j] -= B[i, j]
