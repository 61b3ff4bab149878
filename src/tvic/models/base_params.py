r"""Identifiable base parameters: the smallest parameter vector the dynamics depend on.

Many of the 10 inertial parameters per body never affect the joint torques (the first
body of a fixed-base arm turns about one fixed axis, so only one of its inertias matters),
and others act only in fixed linear combinations. Adapting all of them wastes effort; the
controller can adapt the base set instead.

Reduction. Stack Slotine-Li regressors at ``n_samples`` random states (seeded),
:math:`W = [Y(x_1); \dots; Y(x_K)]` of shape :math:`(K n, p)`, scale its columns to unit
norm, and take a QR decomposition with column pivoting, :math:`W S^{-1} P = Q R`. The
first :math:`r` pivoted columns (``base``, :math:`r` = numerical rank) are independent;
every other column (``dependent``) is an exact linear combination of them,

.. math::

    Y_{:,\mathrm{dep}} = Y_{:,\mathrm{base}}\,\beta \quad\text{for every state,}

with :math:`\beta` from a least-squares solve (its residual is checked). Hence

.. math::

    Y\rho = Y_b\,\rho_b,\qquad Y_b = Y_{:,\mathrm{base}},\qquad
    \rho_b = E\rho = \rho_{\mathrm{base}} + \beta\,\rho_{\mathrm{dep}} .

Mapping back (:meth:`BaseParameters.to_full`): any full vector with :math:`E\rho = \rho_b`
has the same dynamics; the canonical one sets the dependent parameters to zero (then
``to_base(to_full(rho_b)) == rho_b`` exactly), and an anchored one,
:math:`\rho = \rho_a + \mathrm{to\_full}(\rho_b - E\rho_a)`, stays close to a physical
:math:`\rho_a` (used to evaluate :math:`M` and :math:`C` at base parameters).

The structure depends on the model's kinematics and gravity, not on its parameter values.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .. import _validate as V
from ..errors import NumericalError, ValidationError
from .base import CompiledModel, ManipulatorModel

__all__ = ["BaseParameters", "base_parameters", "BaseParameterModel"]


@dataclass(frozen=True, eq=False)
class BaseParameters:
    """The base-parameter structure of a model (see module docstring).

    Attributes
    ----------
    n_full : int
        Length p of the full parameter vector.
    base : ndarray of int, shape (r,)
        Indices of the full parameters kept as base parameters.
    dependent : ndarray of int, shape (p - r,)
        Indices of the others.
    beta : ndarray, shape (r, p - r)
        ``Y[:, dependent] = Y[:, base] @ beta``.
    full_names : tuple of str
        Names of the full parameters.
    residual : float
        Largest relative residual of the dependency fit over the samples.
    n_samples, seed : int
        How the structure was found.
    """

    n_full: int
    base: np.ndarray
    dependent: np.ndarray
    beta: np.ndarray
    full_names: tuple
    residual: float
    n_samples: int
    seed: int

    @property
    def n_base(self) -> int:
        return int(self.base.size)

    @property
    def projection(self) -> np.ndarray:
        """``E``, shape (r, p): ``rho_b = E rho``."""
        E = np.zeros((self.n_base, self.n_full))
        E[np.arange(self.n_base), self.base] = 1.0
        E[:, self.dependent] = self.beta
        return E

    @property
    def names(self) -> list[str]:
        """Base parameter names: the kept parameter, with ``(+k)`` when k others are folded in."""
        return list(self._names)

    @cached_property
    def _names(self) -> tuple:
        out = []
        for k, i in enumerate(self.base):
            nz = np.flatnonzero(self.beta[k] != 0.0) if self.beta.size else []
            out.append(self.full_names[i] + (f" (+{len(nz)})" if len(nz) else ""))
        return tuple(out)

    def combination(self, k: int) -> list[tuple[str, float]]:
        """Base parameter ``k`` as ``[(full name, coefficient), ...]``."""
        pairs = [(self.full_names[self.base[k]], 1.0)]
        for j, c in zip(self.dependent, self.beta[k]):
            if c != 0.0:
                pairs.append((self.full_names[j], float(c)))
        return pairs

    def to_base(self, rho) -> np.ndarray:
        """``rho_b = rho[base] + beta @ rho[dependent]``, shape (r,)."""
        rho = V.array("rho", rho, (self.n_full,))
        return rho[self.base] + self.beta @ rho[self.dependent]

    def to_full(self, rho_b, anchor=None) -> np.ndarray:
        """A full parameter vector with the same dynamics as ``rho_b``, shape (p,).

        Without ``anchor``: the dependent parameters are zero. With ``anchor`` (shape (p,),
        e.g. a physical guess): ``anchor + to_full(rho_b - to_base(anchor))``.
        """
        rho_b = V.array("rho_b", rho_b, (self.n_base,))
        if anchor is not None:
            anchor = V.array("anchor", anchor, (self.n_full,))
            return anchor + self.to_full(rho_b - self.to_base(anchor))
        rho = np.zeros(self.n_full)
        rho[self.base] = rho_b
        return rho

    def reduce(self, Y) -> np.ndarray:
        """``Y_b = Y[:, base]`` (C-contiguous), from a full regressor of shape (n, p)."""
        return np.ascontiguousarray(Y[:, self.base])


def base_parameters(model: ManipulatorModel, *, n_samples: int | None = None, seed: int = 0,
                    rtol: float = 1e-9, scale: float = 1.0) -> BaseParameters:
    """Find the base parameters of ``model`` (QR with column pivoting over stacked regressors).

    Parameters
    ----------
    model : ManipulatorModel
        Any model (its ``regressor``); states are drawn by ``model.random_state`` when it
        has one, else q uniform in [-pi, pi] and velocities/accelerations standard normal.
    n_samples : int, optional
        Number of random states; default ``max(40, 4 p / n)``.
    seed : int
        Seed of the random states (the result is reproducible).
    rtol : float
        Rank threshold on the pivoted R diagonal, relative to its largest entry.
    scale : float
        Scale of the random velocities and accelerations.

    Raises
    ------
    NumericalError
        If the dependent columns are not exact combinations of the base ones (residual
        above ``1e3 * rtol``), which means the samples were too few or degenerate.
    """
    from scipy.linalg import qr

    if not isinstance(model, ManipulatorModel):
        raise ValidationError("model", "a ManipulatorModel", model)
    n, p = model.n_dof, model.n_params
    K = max(40, -(-4 * p // n)) if n_samples is None else V.positive_int("n_samples", n_samples)
    seed = V.positive_int("seed", seed, minimum=0)
    rtol = V.scalar("rtol", rtol, positive=True)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(K):
        if hasattr(model, "random_state"):
            q, v, w, a = model.random_state(rng, scale)
        else:
            q = rng.uniform(-np.pi, np.pi, n)
            v, w, a = (scale * rng.standard_normal(n) for _ in range(3))
        rows.append(model._regressor(q, v, w, a))
    W = np.vstack(rows)
    norms = np.linalg.norm(W, axis=0)
    big = norms.max() if norms.size else 0.0
    live = np.flatnonzero(norms > 1e-12 * max(big, 1e-300))
    Wn = W[:, live] / norms[live]
    _, R, piv = qr(Wn, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    r = int(np.sum(d > rtol * d[0])) if d.size else 0
    base = np.sort(live[piv[:r]])
    dep = np.setdiff1d(np.arange(p), base)
    if dep.size:
        beta, *_ = np.linalg.lstsq(W[:, base], W[:, dep], rcond=None)
        res = W[:, base] @ beta - W[:, dep]
        resid = float(np.max(np.abs(res)) / max(np.max(np.abs(W)), 1e-300))
        # entries that are zero up to rounding are set to zero (clean combinations)
        cscale = np.abs(beta).max() if beta.size else 0.0
        beta[np.abs(beta) < 1e-11 * max(cscale, 1.0)] = 0.0
    else:
        beta, resid = np.zeros((r, 0)), 0.0
    if resid > 1e3 * rtol:
        raise NumericalError(f"base parameters: dependent columns are not exact combinations "
                             f"(relative residual {resid:.3g}); use more samples")
    return BaseParameters(p, base.astype(np.int64), dep.astype(np.int64),
                          np.ascontiguousarray(beta), tuple(model.parameter_names), resid, K, seed)


class BaseParameterModel(ManipulatorModel):
    """A model expressed in its base parameters (same dynamics, fewer parameters).

    ``regressor`` returns ``Y_b`` (n, r); ``parameters()`` is ``E rho`` of the wrapped
    model (or the given base vector); ``mass_matrix``, ``coriolis``, ``gravity`` and
    ``forward_dynamics`` at a base vector are the wrapped model's at the anchored full
    vector (:meth:`BaseParameters.to_full` with the wrapped model's own parameters as
    anchor), which has exactly the same dynamics.

    Parameters
    ----------
    model : ManipulatorModel
        The full model (e.g. a :class:`~tvic.models.pinocchio_model.PinocchioModel`).
    base : BaseParameters, optional
        Structure (default :func:`base_parameters` with its defaults).
    rho : array, shape (r,), optional
        Base parameters of this model; default ``E @ model.parameters()``.
    name : str, optional
    """

    def __init__(self, model: ManipulatorModel, base: BaseParameters | None = None, *,
                 rho=None, name: str | None = None):
        if not isinstance(model, ManipulatorModel):
            raise ValidationError("model", "a ManipulatorModel", model)
        if base is None:
            base = base_parameters(model)
        if not isinstance(base, BaseParameters) or base.n_full != model.n_params:
            raise ValidationError("base", f"BaseParameters of a model with {model.n_params} parameters",
                                  base)
        self._full = model
        self._base = base
        self._anchor = model.parameters()
        self._params = base.to_base(self._anchor) if rho is None else V.array("rho", rho, (base.n_base,))
        self._params.setflags(write=False)
        self._idx = base.base
        self._beta = base.beta
        self._dep = base.dependent
        self._anchor_b = self._anchor[self._idx] + self._beta @ self._anchor[self._dep]
        self._full_cache = {}
        self._compiled = None
        self.name = name or f"{model.name}-base"

    def __reduce__(self):
        return (_rebuild, (self._full, self._base, np.array(self._params), self.name))

    def __repr__(self):
        return f"BaseParameterModel({self._full!r}, n_params={self.n_params})"

    @property
    def full_model(self) -> ManipulatorModel:
        return self._full

    @property
    def base(self) -> BaseParameters:
        return self._base

    @property
    def n_dof(self) -> int:
        return self._full.n_dof

    @property
    def n_params(self) -> int:
        return self._base.n_base

    def parameters(self) -> np.ndarray:
        return np.array(self._params)

    @property
    def parameter_names(self) -> list[str]:
        return self._base.names

    @property
    def joint_names(self) -> list[str]:
        return self._full.joint_names

    def with_parameters(self, rho, name: str | None = None) -> "BaseParameterModel":
        """Same structure, base parameters ``rho`` (shape (r,))."""
        return BaseParameterModel(self._full, self._base, rho=rho, name=name or self.name)

    def random_state(self, rng, scale: float = 1.0):
        if hasattr(self._full, "random_state"):
            return self._full.random_state(rng, scale)
        n = self.n_dof
        return (rng.uniform(-np.pi, np.pi, n),) + tuple(scale * rng.standard_normal(n) for _ in range(3))

    def full_parameters(self, rho_b=None) -> np.ndarray:
        """The anchored full vector with the dynamics of ``rho_b`` (default this model's)."""
        rho_b = self._params if rho_b is None else rho_b
        return self._base.to_full(rho_b, anchor=self._anchor)

    def _to_full(self, rho_b):
        # anchor + to_full(rho_b - E anchor), without re-validation; the few parameter
        # vectors of a run (true, nominal, a payload's) are cached
        key = rho_b.tobytes()
        out = self._full_cache.get(key)
        if out is None:
            d = rho_b - self._anchor_b
            out = self._anchor.copy()
            out[self._idx] += d
            out.setflags(write=False)
            if len(self._full_cache) >= 16:
                self._full_cache.pop(next(iter(self._full_cache)))
            self._full_cache[key] = out
        return out

    def _mass(self, q, rho):
        return self._full._mass(q, self._to_full(rho))

    def _coriolis(self, q, dq, rho):
        return self._full._coriolis(q, dq, self._to_full(rho))

    def _gravity(self, q, rho):
        return self._full._gravity(q, self._to_full(rho))

    def _forward_dynamics(self, q, dq, tau, rho):
        return self._full._forward_dynamics(q, dq, tau, self._to_full(rho))


    def _regressor(self, q, dq, w, a):
        return np.ascontiguousarray(self._full._regressor(q, dq, w, a)[:, self._idx])

    def compiled(self) -> CompiledModel | None:
        r"""The compiled dynamics in base parameters, or None when the full model has no
        compiled kinematic tree (only :class:`~tvic.models.pinocchio_model.PinocchioModel`
        has one).

        ``regressor`` gives :math:`Y_b` (n, r), the base columns of the full regressor.
        ``mass``, ``coriolis``, ``gravity`` and ``bias`` at a base vector :math:`\rho_b`
        evaluate the full dynamics at :math:`P\rho_b` (:math:`\rho_b` at the base indices,
        zeros elsewhere: ``to_full(rho_b)`` without anchor). That map is linear, and exact
        for the dynamics: the dynamics are linear in :math:`\rho`, and
        :math:`Y P\rho_b = Y_b\rho_b`, so :math:`M(q; P\rho_b) a + C w + N = Y_b\rho_b`
        with no dependence on the accuracy of :math:`\beta`. (Pinocchio's path,
        :meth:`_mass`, uses the anchored vector instead, because Pinocchio stores bodies as
        mass, centre of mass and inertia; the two agree up to the fit residual of
        :math:`\beta`.)
        """
        if self._compiled is None:
            tree = getattr(self._full, "tree", None)
            if tree is None:
                return None
            from . import _tree

            data = _tree.with_base(tree, self._idx)
            n = self.n_dof
            from functools import partial

            fns = _tree.tree_functions("base", data, _tree.make_work(n))
            self._compiled = CompiledModel(fns, data, partial(_tree.make_work, n))
        return self._compiled


def _rebuild(full, base, rho, name):
    return BaseParameterModel(full, base, rho=rho, name=name)
