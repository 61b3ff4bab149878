"""Compiled kernels of the planar 2R (see :mod:`tvic.models.planar2r` for the equations)."""
import numpy as np

from .._nb import inline_kernel


# --- the compiled-model interface (tvic.models.base.ModelFns): (data, work, ...) ----------
# The 2R has no constant data beyond rho (``d`` is an empty array). Its work record caches the
# trigonometric functions of the last q it saw, ``w = (q1 key, q2 key, cos q1, sin q2,
# cos q2, cos(q1 + q2), q2 key of the gravity terms)``: every call at the same configuration (the plant and the controller at one
# RK4 stage) then shares one evaluation. The cache is exact (it compares q bit for bit) and
# lives in the per-run workspace, never in the model.

@inline_kernel
def _trig(w, q):
    """sin q2 and cos q2 of ``q`` in ``w[3], w[4]`` (key ``w[1]``)."""
    if not w[1] == q[1]:
        w[1] = q[1]
        w[3] = np.sin(q[1])
        w[4] = np.cos(q[1])


@inline_kernel
def _trig_g(w, q):
    """cos q1 and cos(q1 + q2) in ``w[2], w[5]`` (key ``w[0]``, ``w[6]``): gravity only."""
    if not (w[0] == q[0] and w[6] == q[1]):
        w[0] = q[0]
        w[6] = q[1]
        w[2] = np.cos(q[0])
        w[5] = np.cos(q[0] + q[1])


def cm_mass(d, w, q, rho, out):
    _trig(w, q)
    c2 = w[4]
    out[0, 0] = rho[0] + 2.0 * rho[2] * c2
    out[0, 1] = rho[1] + rho[2] * c2
    out[1, 0] = out[0, 1]
    out[1, 1] = rho[1]


def cm_coriolis(d, w, q, dq, rho, out):
    _trig(w, q)
    h = rho[2] * w[3]
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


def cm_gravity(d, w, q, rho, out):
    if rho.shape[0] >= 5:
        _trig_g(w, q)
        out[0] = rho[3] * w[2] + rho[4] * w[5]
        out[1] = rho[4] * w[5]
    else:
        out[0] = 0.0
        out[1] = 0.0


def cm_bias(d, w, q, dq, rho, h):
    """h = C(q, dq) dq + N(q) in closed form."""
    _trig(w, q)
    hh = rho[2] * w[3]
    h[0] = -hh * (2.0 * dq[0] * dq[1] + dq[1] * dq[1])
    h[1] = hh * dq[0] * dq[0]
    if rho.shape[0] >= 5:
        _trig_g(w, q)
        h[0] += rho[3] * w[2] + rho[4] * w[5]
        h[1] += rho[4] * w[5]


def cm_regressor(d, wk, q, v, w, a, out):
    """Slotine-Li regressor (38) (plus the gravity columns), ``v = q'``, ``w = q_r'``,
    ``a = q_r''``; ``wk`` is the work record."""
    _trig(wk, q)
    s2 = wk[3]
    c2 = wk[4]
    out[0, 0] = a[0]
    out[0, 1] = a[1]
    out[0, 2] = (2.0 * a[0] + a[1]) * c2 - (v[1] * w[0] + v[0] * w[1] + v[1] * w[1]) * s2
    out[1, 0] = 0.0
    out[1, 1] = a[0] + a[1]
    out[1, 2] = a[0] * c2 + v[0] * w[0] * s2
    if out.shape[1] >= 5:
        _trig_g(wk, q)
        out[0, 3] = wk[2]
        out[0, 4] = wk[5]
        out[1, 3] = 0.0
        out[1, 4] = wk[5]
