"""Stacks of the Theorem 2 gain matrices through the one implementation of (27) and (32)
(:func:`tvic.controllers.laws.theorem2_kd`, :func:`tvic.controllers.laws.theorem2_damping`),
looped in compiled code over many samples."""
from __future__ import annotations

import numba as nb
import numpy as np

from ..controllers.laws import theorem2_damping, theorem2_kd

_njit = nb.njit(cache=True, error_model="numpy")


@_njit
def _kd_loop(gamma, K, M, C, out):
    for k in range(K.shape[0]):
        theorem2_kd(gamma, K[k], M[k], C[k], out[k])


@_njit
def _damping_loop(gamma, K, M, out):
    for k in range(K.shape[0]):
        theorem2_damping(gamma, K[k], M[k], out[k])


def _stack(x, m, n):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=np.float64), (m, n, n)))


def kd_stack(gamma, K, M, C) -> np.ndarray:
    """``K_D = K M / gamma - C`` (27) for stacks broadcast to a common (m, n, n)."""
    shape = np.broadcast_shapes(np.shape(K), np.shape(M), np.shape(C))
    n = shape[-1]
    m = int(np.prod(shape[:-2])) if len(shape) > 2 else 1
    out = np.empty((m, n, n))
    _kd_loop(float(gamma), _stack(np.broadcast_to(K, shape).reshape(-1, n, n), m, n),
             _stack(np.broadcast_to(M, shape).reshape(-1, n, n), m, n),
             _stack(np.broadcast_to(C, shape).reshape(-1, n, n), m, n), out)
    return out.reshape(shape)


def damping_stack(gamma, K, M) -> np.ndarray:
    """``D = gamma I + K M / gamma`` (32) for stacks broadcast to a common (m, n, n)."""
    shape = np.broadcast_shapes(np.shape(K), np.shape(M))
    n = shape[-1]
    m = int(np.prod(shape[:-2])) if len(shape) > 2 else 1
    out = np.empty((m, n, n))
    _damping_loop(float(gamma), _stack(np.broadcast_to(K, shape).reshape(-1, n, n), m, n),
                  _stack(np.broadcast_to(M, shape).reshape(-1, n, n), m, n), out)
    return out.reshape(shape)
