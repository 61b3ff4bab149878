r"""Rigorous enclosures of the inertia matrix ``M(q)`` and its derivatives over boxes of
configurations.

Why this is possible without interval arithmetic inside the dynamics: for a serial (or
tree) chain of **revolute** joints, every entry of ``M(q)`` is a trigonometric polynomial of
degree at most 2 in each joint angle,

.. math::

    M_{ij}(q) = \sum_{k \in \{0..4\}^n} a_{ij,k} \prod_{l=1}^n \phi_{k_l}(q_l), \qquad
    \phi_0 = 1,\ \phi_{2m-1} = \cos(m\,\cdot),\ \phi_{2m} = \sin(m\,\cdot)\ (m = 1, 2).

Proof (docs/certificates.md, section 10): ``M_ij = sum_b m_b v_{b,i}^T v_{b,j} +
w_{b,i}^T I_b w_{b,j}`` over the bodies, with ``v_{b,i}``, ``w_{b,i}`` the linear (centre
of mass) and angular velocity of body b per unit rate of joint i. Expressed in the frame of
joint i (after its rotation) for the linear part and in body b's frame for the angular part,
each of them is a sum of products of rotation matrices in which every joint angle appears
at most once, hence has degree <= 1 in each angle; a product of two has degree <= 2. (The
kinetic energy is invariant under a common rotation, so the choice of frame is free.)

A trigonometric polynomial of degree ``d`` is recovered **exactly** from its values at
``2 d + 1`` equispaced angles (the discrete Fourier transform does not alias), so
``(2 d + 1)^n`` evaluations of the model's public ``mass_matrix`` give every coefficient
(``5^7 = 78 125`` for a 7-joint arm, about 0.5 s). Over a box ``[lo, hi]`` each product
``prod_l phi_{k_l}(q_l)`` has an exact interval (one variable per factor), and the sum of
the terms encloses ``M_ij`` (the dependency between terms only widens it; the width shrinks
linearly with the box). The derivatives ``dM/dq_l`` are the same series differentiated
term by term (``cos m x -> -m sin m x``, ``sin m x -> m cos m x``).

Floating point and the degree claim: the coefficients are computed in floating point; the
enclosure is widened by (i) the sum of the coefficients dropped as negligible, (ii) ``16 T
eps`` times the sum of the absolute coefficients (``T`` terms), and (iii) ten times the
largest difference between the series and the model (and between the differentiated series
and ``C(q, e_l) + C(q, e_l)^T``, Christoffel-consistent ``M' = C + C^T``) found at 64
seeded random configurations. A difference above ``1e-8`` of the matrix's size means the
model is not what the theorem covers: :class:`EnclosureError` is raised and the checks fall
back to samples.

Which models: :func:`trig_degrees` is a registry (model type -> per-joint degree, or None).
Registered: :class:`~tvic.models.Planar2R` (M depends on ``cos q2`` only: degrees (0, 1)) and
:class:`~tvic.models.pinocchio_model.PinocchioModel` with revolute joints only (degree 2 per
joint; a prismatic joint enters polynomially and is not covered). Everything is read through
the public model methods (``mass_matrix``, ``coriolis``), whatever backs them.
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError

__all__ = ["EnclosureError", "MassEnclosure", "BoxBounds", "mass_enclosure", "trig_degrees",
           "register_trig_degrees", "cos_interval", "sin_interval"]

EPS = np.finfo(float).eps
TWO_PI = 2.0 * np.pi


class EnclosureError(ValidationError):
    """The model's inertia matrix is not a trigonometric polynomial of the registered degree
    (or no degree is registered for the model type)."""

    def __init__(self, message: str):
        ValueError.__init__(self, message)
        self.name, self.expected, self.got = "model", message, None

    def __str__(self):
        return self.expected


_DEGREES: dict = {}


def register_trig_degrees(model_type, fn) -> None:
    """Register ``fn(model) -> tuple of int or None``: the degree of ``M(q)`` in each joint
    angle for models of ``model_type`` (None: not a trigonometric polynomial)."""
    if not isinstance(model_type, type) or not callable(fn):
        raise ValidationError("model_type", "a class and a callable", (model_type, fn))
    _DEGREES[model_type] = fn


def trig_degrees(model):
    """Per-joint degree of ``M(q)`` for ``model`` (tuple of int), or None when no theorem
    covers it (then no rigorous box bound is available)."""
    for tp in type(model).__mro__:
        fn = _DEGREES.get(tp)
        if fn is not None:
            return fn(model)
    return None


def _planar2r_degrees(model):
    return (0, 1)


def _pinocchio_degrees(model):
    pm = model.pinocchio_model
    kinds = [pm.joints[i].shortname() for i in range(1, pm.njoints)]
    if all(k.startswith("JointModelR") for k in kinds):
        return (2,) * model.n_dof
    return None


def _register_defaults():
    from ..models.planar2r import Planar2R

    register_trig_degrees(Planar2R, _planar2r_degrees)
    try:
        from ..models.pinocchio_model import PinocchioModel
    except ImportError:  # pragma: no cover - the module imports pinocchio lazily
        return
    register_trig_degrees(PinocchioModel, _pinocchio_degrees)


_register_defaults()


# ---------------------------------------------------------------------------- intervals
def cos_interval(a, b):
    """Exact range ``[min, max]`` of ``cos`` over ``[a, b]`` (arrays, elementwise)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ca, cb = np.cos(a), np.cos(b)
    lo, hi = np.minimum(ca, cb), np.maximum(ca, cb)
    # a maximum of cos (2 pi k) inside [a, b]?  a minimum (pi + 2 pi k)?
    kmax = np.ceil(a / TWO_PI)
    has_max = kmax * TWO_PI <= b
    kmin = np.ceil((a - np.pi) / TWO_PI)
    has_min = kmin * TWO_PI + np.pi <= b
    full = (b - a) >= TWO_PI
    hi = np.where(has_max | full, 1.0, hi)
    lo = np.where(has_min | full, -1.0, lo)
    # rounding of cos itself (a few ulp): widen slightly, clip to [-1, 1]
    return np.maximum(lo - 4 * EPS, -1.0), np.minimum(hi + 4 * EPS, 1.0)


def sin_interval(a, b):
    """Exact range of ``sin`` over ``[a, b]`` (``sin x = cos(x - pi/2)``)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    lo, hi = cos_interval(a - np.pi / 2, b - np.pi / 2)
    # the shift by pi/2 rounds; widen by the size of that rounding
    w = 4 * EPS * (np.abs(a) + np.abs(b) + 1.0)
    return np.maximum(lo - w, -1.0), np.minimum(hi + w, 1.0)


def _basis_intervals(lo, hi, d):
    """Intervals of phi_k(q_l) over [lo_l, hi_l], shape (n, 2 d + 1) each."""
    n = lo.size
    K = 2 * d + 1
    L = np.ones((n, K)); H = np.ones((n, K))
    for m in range(1, d + 1):
        cl, ch = cos_interval(m * lo, m * hi)
        sl, sh = sin_interval(m * lo, m * hi)
        L[:, 2 * m - 1], H[:, 2 * m - 1] = cl, ch
        L[:, 2 * m], H[:, 2 * m] = sl, sh
    return L, H


def _basis_values(q, d):
    n = q.size
    out = np.ones((n, 2 * d + 1))
    for m in range(1, d + 1):
        out[:, 2 * m - 1] = np.cos(m * q)
        out[:, 2 * m] = np.sin(m * q)
    return out


def _interval_products(idx, L, H):
    """Interval of ``prod_l phi_{idx[t, l]}(q_l)`` for every term t (exact: one variable per
    factor)."""
    T, n = idx.shape
    plo = np.ones(T); phi = np.ones(T)
    cols = np.arange(n)
    for l in cols:
        a, b = L[l, idx[:, l]], H[l, idx[:, l]]
        c1, c2, c3, c4 = plo * a, plo * b, phi * a, phi * b
        plo = np.minimum(np.minimum(c1, c2), np.minimum(c3, c4))
        phi = np.maximum(np.maximum(c1, c2), np.maximum(c3, c4))
    return plo, phi


@dataclass(frozen=True)
class BoxBounds:
    """Entrywise enclosure of ``M`` and ``dM/dq_l`` over a box of configurations.

    Attributes
    ----------
    M_lo, M_hi : ndarray (n, n)
        ``M_lo <= M(q) <= M_hi`` for every q in the box [kg m^2].
    dM_lo, dM_hi : ndarray (n, n, n)
        ``dM_lo[l] <= dM/dq_l (q) <= dM_hi[l]`` [kg m^2/rad].
    """

    M_lo: np.ndarray
    M_hi: np.ndarray
    dM_lo: np.ndarray
    dM_hi: np.ndarray

    def radius_about(self, M_c, dM_c):
        """Entrywise radii ``R_M``, ``R_dM`` with ``|M(q) - M_c| <= R_M`` over the box."""
        RM = np.maximum(self.M_hi - M_c, M_c - self.M_lo)
        RdM = np.maximum(self.dM_hi - dM_c, dM_c - self.dM_lo)
        return np.maximum(RM, 0.0), np.maximum(RdM, 0.0)


class MassEnclosure:
    """The exact trigonometric expansion of ``M(q; rho)`` of a model (see module docstring).

    Parameters
    ----------
    model : ManipulatorModel
        A model with a registered degree (:func:`trig_degrees`).
    rho : array (p,), optional
        Parameters (default the model's own).

    Attributes
    ----------
    degree : int
        Largest per-joint degree.
    n_terms : int
        Terms kept in the series.
    residual : float
        Largest difference series - model found in the self-check [kg m^2].
    """

    def __init__(self, model, rho=None):
        degs = trig_degrees(model)
        if degs is None:
            raise EnclosureError(f"no trigonometric degree is known for {type(model).__name__} "
                                 "(only revolute chains are covered): the box bounds need it")
        n = model.n_dof
        self.n = n
        self.rho = model.parameters() if rho is None else np.array(rho, dtype=float)
        degs = tuple(int(x) for x in degs)
        d = max(degs) if degs else 0
        self.degree = d
        K = 2 * d + 1
        # grid: 2 d_l + 1 angles per joint (a single angle for degree 0)
        axes = [TWO_PI * np.arange(2 * dl + 1) / (2 * dl + 1) for dl in degs]
        shape = tuple(a.size for a in axes)
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
        F = np.empty((grid.shape[0], n, n))
        for k in range(grid.shape[0]):
            F[k] = model.mass_matrix(grid[k], self.rho)
        F = F.reshape(shape + (n * n,))
        # real DFT along each joint axis -> coefficients on the basis phi_0..phi_{2 d_l}
        for l, dl in enumerate(degs):
            N = 2 * dl + 1
            th = axes[l]
            T = np.empty((N, N))
            T[0] = 1.0 / N
            for m in range(1, dl + 1):
                T[2 * m - 1] = 2.0 / N * np.cos(m * th)
                T[2 * m] = 2.0 / N * np.sin(m * th)
            F = np.moveaxis(np.tensordot(T, np.moveaxis(F, l, 0), axes=(1, 0)), 0, l)
        # embed in the common basis 0..2d per joint
        A = np.zeros((K,) * n + (n * n,))
        A[tuple(slice(0, s) for s in shape)] = F
        coefs = [A]
        for l in range(n):  # d/dq_l of the series
            D = np.zeros_like(A)
            for m in range(1, d + 1):
                src_c = [slice(None)] * n; src_c[l] = 2 * m - 1
                src_s = [slice(None)] * n; src_s[l] = 2 * m
                D[tuple(src_s)] = -m * A[tuple(src_c)]
                D[tuple(src_c)] = m * A[tuple(src_s)]
            coefs.append(D)
        C = np.concatenate([c.reshape(-1, n * n) for c in coefs], axis=1)  # (K^n, n^2 (n+1))
        scale = float(np.max(np.abs(C))) if C.size else 0.0
        keep = np.max(np.abs(C), axis=1) > 1e-14 * scale
        self.dropped = np.sum(np.abs(C[~keep]), axis=0)
        C = C[keep]
        idx = np.stack(np.unravel_index(np.flatnonzero(keep), (K,) * n), -1) if n else \
            np.zeros((1, 0), np.int64)
        self.idx = idx.astype(np.int64)
        self.coef = C
        self.n_terms = int(C.shape[0])
        self.abs_sum = np.sum(np.abs(C), axis=0)
        self.Cp = np.maximum(C, 0.0)
        self.Cm = np.minimum(C, 0.0)
        self.residual = 0.0
        self.residual = self._self_check(model)
        self.slack = (self.dropped + 16 * max(self.n_terms, 1) * EPS * self.abs_sum
                      + 10.0 * self.residual)

    # -- series evaluation at points (self-check and tests)
    def series_at(self, q):
        """``(M(q), dM/dq (n, n, n))`` from the series at one configuration q."""
        q = np.asarray(q, float)
        B = _basis_values(q, self.degree)
        prod = np.ones(self.n_terms)
        for l in range(self.n):
            prod = prod * B[l, self.idx[:, l]]
        v = prod @ self.coef
        n = self.n
        return v[:n * n].reshape(n, n), v[n * n:].reshape(n, n, n)

    def _self_check(self, model):
        rng = np.random.default_rng(12345)
        n = self.n
        worst = 0.0
        size = 1.0
        for _ in range(64):
            q = rng.uniform(-np.pi, np.pi, n)
            Ms, dMs = self.series_at(q)
            M = model.mass_matrix(q, self.rho)
            size = max(size, float(np.max(np.abs(M))))
            worst = max(worst, float(np.max(np.abs(Ms - M))))
            for l in range(n):
                e = np.zeros(n); e[l] = 1.0
                Cl = model.coriolis(q, e, self.rho)
                worst = max(worst, float(np.max(np.abs(dMs[l] - (Cl + Cl.T)))))
        if worst > 1e-8 * size:
            raise EnclosureError(
                f"{getattr(model, 'name', type(model).__name__)}: M(q) differs from its "
                f"trigonometric expansion of degree {self.degree} by {worst:.3g} kg m^2 at a "
                "random configuration; the model is not covered by the box bounds")
        return worst

    def box(self, lo, hi) -> BoxBounds:
        """Enclosure of ``M`` and ``dM/dq`` over the box ``lo <= q <= hi`` [rad]."""
        lo = np.asarray(lo, float); hi = np.asarray(hi, float)
        L, H = _basis_intervals(lo, hi, self.degree)
        plo, phi = _interval_products(self.idx, L, H)
        vlo = plo @ self.Cp + phi @ self.Cm - self.slack
        vhi = phi @ self.Cp + plo @ self.Cm + self.slack
        n = self.n
        Mlo, Mhi = vlo[:n * n].reshape(n, n), vhi[:n * n].reshape(n, n)
        dlo, dhi = vlo[n * n:].reshape(n, n, n), vhi[n * n:].reshape(n, n, n)
        # mean-value form, intersected: M(q) in M(c) + sum_l [dM/dq_l](box) (q_l - c_l)
        c = 0.5 * (lo + hi)
        r = 0.5 * (hi - lo)
        Mc, _ = self.series_at(c)
        sl = self.slack[:n * n].reshape(n, n) * 2.0
        dmax = np.maximum(np.abs(dlo), np.abs(dhi))
        w = np.tensordot(r, dmax, axes=(0, 0))
        w = w * (1 + 4 * n * EPS)
        Mlo = np.maximum(Mlo, Mc - w - sl)
        Mhi = np.minimum(Mhi, Mc + w + sl)
        return BoxBounds(Mlo, Mhi, dlo, dhi)


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def mass_enclosure(model, rho=None) -> MassEnclosure:
    """:class:`MassEnclosure` of ``model`` at ``rho`` (cached per model and parameters)."""
    rho = model.parameters() if rho is None else np.asarray(rho, float)
    key = rho.tobytes()
    try:
        per = _CACHE.setdefault(model, {})
    except TypeError:  # not weak-referenceable: no cache
        return MassEnclosure(model, rho)
    if key not in per:
        per[key] = MassEnclosure(model, rho)
    return per[key]
