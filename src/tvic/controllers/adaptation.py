r"""Robust modifications of the MRAC adaptation law (11), the safe start, and measures of
excitation and physical consistency.

The plain gradient law :math:`\dot{\hat\rho} = -\Gamma^{-1} Y^T s` (11) drifts under
bounded disturbances and measurement noise (Rohrs et al. 1985; Ioannou and Sun, *Robust
Adaptive Control*, 1996, ch. 8). :class:`Adaptation` collects the standard remedies, each
applied to the raw update :math:`g = -\Gamma^{-1} Y^T s` inside the compiled step, in this
order:

1. dead zone (Ioannou and Sun 8.5.4; Slotine and Li 1991, 8.5): :math:`g = 0` while
   :math:`\|s\|_2 \le s_0`, with :math:`s_0` sized from a stated noise level
   (:meth:`Adaptation.dead_zone_from_noise`);
2. sigma-modification (Ioannou and Kokotovic 1983; Ioannou and Sun 8.5.2):
   :math:`g \mathrel{-}= \sigma\,\Gamma^{-1}(\hat\rho - \rho_0)`;
3. e-modification (Narendra and Annaswamy 1987):
   :math:`g \mathrel{-}= \nu\,\|s\|_2\,\Gamma^{-1}(\hat\rho - \rho_0)`;
4. projection onto a box :math:`\{\rho: l \le \rho \le u\}` (Ioannou and Sun 8.5.3,
   (8.5.39)): a component of :math:`g` that points out of the box at a face the estimate
   has reached is set to zero; the law uses the clipped estimate
   :math:`\mathrm{clip}(\hat\rho, l, u)` in the torque and in the gains;
   or projection onto the physically consistent set
   :math:`S_\epsilon = \{\rho: J_i(\pi_i) \succeq \epsilon 1\ \forall i\}` of a URDF
   robot (every body's 4 x 4 pseudo-inertia, Wensing, Kim and Slotine 2017): the law uses
   the body-wise eigenvalue clip :math:`P(\hat\rho)` and the update is projected onto the
   tangent cone of :math:`S_\epsilon` (and, with ``step``, capped so that the integrator's
   state stays in it), in the metric of a block Gamma ``Gamma_i = c_i G``
   (:meth:`Adaptation.physical_gamma`) in which the clip is the Gamma-metric projection.

The effect of each on Theorem 1's guarantee is stated in docs/robustness.md. The options
are fields of one constants record (:class:`tvic.controllers.mrac.MRACConsts`), so the
compiled loop is the same for every combination.

:func:`project_pseudo_inertia` is the physically consistent projection of one body's ten
inertial parameters (Wensing, Kim and Slotine 2017: the 4 x 4 pseudo-inertia must be
positive definite); :func:`excitation` the persistence-of-excitation measure along the
desired trajectory.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from .._nb import inline_kernel, kernel, sym_eig4_into
from ..errors import ValidationError

__all__ = ["Adaptation", "SoftStart", "project_pseudo_inertia", "pseudo_inertia",
           "from_pseudo_inertia", "excitation", "PROJECTIONS", "pseudo_inertia_map",
           "physical_gram", "check_physical_gamma"]

#: Projection kinds (the code in the constants record).
PROJECTIONS = {"none": 0, "box": 1, "physical": 2}


@dataclass(frozen=True)
class Adaptation:
    r"""Robust options of the adaptation law (11) of :class:`tvic.controllers.MRAC`.

    Parameters
    ----------
    projection : {"none", "box", "physical"}
        ``"box"``: keep the estimate in the box ``lower <= rho_hat <= upper`` (needs a
        diagonal Gamma: the projection (8.5.39) of Ioannou and Sun is orthogonal in the
        metric Gamma, and for a box that metric must be diagonal for the clip to be that
        projection). ``"physical"`` (models with ten parameters per body, Pinocchio's order,
        e.g. :class:`~tvic.models.pinocchio_model.PinocchioModel`): keep every body's
        pseudo-inertia ``J_i(rho_hat) >= eps I`` (needs the block Gamma of
        :meth:`physical_gamma`, ``Gamma_i = c_i G``, in whose metric the eigenvalue clip is
        the projection).
    lower, upper : array, shape (p,)
        The box [model units]; ``lower < upper``. Required with ``projection="box"``.
    sigma : float
        Sigma-modification leakage sigma >= 0 [1/s times Gamma's units]: adds
        ``-sigma Gamma^-1 (rho_hat - center)`` to the update.
    e_mod : float
        E-modification gain nu >= 0 [1/rad]: adds ``-nu |s| Gamma^-1 (rho_hat - center)``.
    dead_zone : float
        Threshold s0 >= 0 on ``|s|_2`` [rad/s] below which the update is zero.
    center : array, shape (p,), optional
        The point the leakage pulls towards (a prior estimate); default zeros.
    step : float
        With the box: the engine's update step h [s] of the estimate (``dt`` under
        continuous RK4 control, the control period under sampled control; a larger value
        is safe). Each evaluation of the update is capped to
        ``(lower - rho_hat)/h <= rho_hat' <= (upper - rho_hat)/h``, which keeps the
        integrator's state in the box exactly after every forward-Euler step of length
        <= h and every RK4 step of length <= h (docs/robustness.md). 0 (default): only the
        continuous-time projection, whose discretisation may leave the box by up to one
        step of the update. With ``"physical"`` the cap is
        ``rho_hat' <- (P(rho_hat + h rho_hat') - rho_hat) / h`` (P the eigenvalue clip),
        which keeps the state in the set after the same steps (docs/robustness.md).
    eps : float
        With ``"physical"``: the floor on every eigenvalue of every body's pseudo-inertia
        [kg, kg m, kg m^2: J mixes the units of m, m c and the second moments], > 0.
    """

    projection: str = "none"
    lower: object = None
    upper: object = None
    sigma: float = 0.0
    e_mod: float = 0.0
    dead_zone: float = 0.0
    center: object = None
    step: float = 0.0
    eps: float = 1e-6

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise ValidationError("adaptation.projection", f"one of {list(PROJECTIONS)}",
                                  self.projection)
        for f in ("sigma", "e_mod", "dead_zone", "step"):
            object.__setattr__(self, f, V.scalar(f"adaptation.{f}", getattr(self, f),
                                                 nonneg=True))
        object.__setattr__(self, "eps", V.scalar("adaptation.eps", self.eps, positive=True))
        if self.projection == "box":
            if self.lower is None or self.upper is None:
                raise ValidationError("adaptation.lower/upper", "both bounds of the box",
                                      (self.lower, self.upper))
            lo = np.atleast_1d(V.array("adaptation.lower", self.lower))
            hi = np.atleast_1d(V.array("adaptation.upper", self.upper))
            if lo.shape != hi.shape or lo.ndim != 1:
                raise ValidationError("adaptation.upper", f"a vector of the shape of lower "
                                      f"{lo.shape}", hi.shape)
            if not np.all(lo < hi):
                raise ValidationError("adaptation.upper", "upper > lower in every component",
                                      hi)
            object.__setattr__(self, "lower", lo)
            object.__setattr__(self, "upper", hi)
        elif self.lower is not None or self.upper is not None:
            raise ValidationError("adaptation.projection", "'box' when lower/upper are given",
                                  self.projection)
        if self.center is not None:
            object.__setattr__(self, "center", np.atleast_1d(V.array("adaptation.center",
                                                                     self.center)))

    @property
    def active(self) -> bool:
        return (self.projection != "none" or self.sigma > 0 or self.e_mod > 0
                or self.dead_zone > 0)

    def arrays(self, p: int):
        """``(kind, lower, upper, center)`` for the constants record, checked against p."""
        kind = PROJECTIONS[self.projection]
        if kind == 1:
            for name, a in (("lower", self.lower), ("upper", self.upper)):
                if a.shape != (p,):
                    raise ValidationError(f"adaptation.{name}", f"{p} numbers (the model's "
                                          "parameter count)", a.shape)
            lo, hi = self.lower, self.upper
        else:
            lo, hi = np.full(p, -np.inf), np.full(p, np.inf)
        c = np.zeros(p) if self.center is None else self.center
        if c.shape != (p,):
            raise ValidationError("adaptation.center", f"{p} numbers", c.shape)
        return kind, np.ascontiguousarray(lo, float), np.ascontiguousarray(hi, float), \
            np.ascontiguousarray(c, float)

    def physical_arrays(self, p: int):
        """``(n_bodies, jmap, jinv, eps)`` for the constants record: the linear map
        ``pi_i -> J_i`` as ten 4 x 4 matrices ``jmap[k]`` (``J = sum_k pi_k jmap[k]``) and
        its inverse on symmetric matrices (``pi_k = <jinv[k], J>_F``); zeros and 0 bodies
        without the physical projection."""
        if self.projection != "physical":
            z = np.zeros((10, 4, 4))
            return 0, z, z.copy(), float(self.eps)
        if p % 10:
            raise ValidationError("adaptation.projection", "'physical' only for models with "
                                  "ten parameters per body", f"{p} parameters")
        A, B = pseudo_inertia_map()
        jmap = np.ascontiguousarray(A.T.reshape(10, 4, 4))
        jinv = np.ascontiguousarray(B.reshape(10, 4, 4))
        return p // 10, jmap, jinv, float(self.eps)

    @staticmethod
    def physical_gamma(model_or_bodies, c=1.0) -> np.ndarray:
        r"""The block adaptation weight ``Gamma = blockdiag(c_1 G, ..., c_N G)`` for the
        physical projection.

        ``G`` (:func:`physical_gram`) is the Gram matrix of the linear map
        ``pi_i -> J_i(pi_i)`` in the Frobenius inner product,
        ``pi^T G pi' = <J(pi), J(pi')>_F``; in this metric the nearest point of
        ``{J_i >= eps I}`` is the eigenvalue clip of ``J_i`` (Higham 1988).

        Parameters
        ----------
        model_or_bodies : ManipulatorModel or int
            A model with ten parameters per body (its ``n_params / 10`` bodies), or the
            number of bodies N.
        c : float or array, shape (N,)
            Per-body gains ``c_i > 0`` [Gamma's units per unit of G].

        Returns
        -------
        ndarray, shape (10 N, 10 N)
        """
        if isinstance(model_or_bodies, (int, np.integer)) and not isinstance(model_or_bodies,
                                                                               bool):
            nb = int(model_or_bodies)
        else:
            p = getattr(model_or_bodies, "n_params", None)
            if not isinstance(p, (int, np.integer)) or p % 10:
                raise ValidationError("model", "a model with ten parameters per body, or a "
                                      "body count", model_or_bodies)
            nb = int(p) // 10
        if nb < 1:
            raise ValidationError("model", "at least one body", nb)
        c = np.atleast_1d(V.array("c", c))
        if c.size == 1:
            c = np.full(nb, float(c[0]))
        if c.shape != (nb,) or not np.all(c > 0):
            raise ValidationError("c", f"a number or {nb} numbers, all > 0", c)
        G = physical_gram()
        Gam = np.zeros((10 * nb, 10 * nb))
        for i in range(nb):
            Gam[10 * i:10 * i + 10, 10 * i:10 * i + 10] = c[i] * G
        return Gam

    @staticmethod
    def dead_zone_from_noise(q_std, dq_std, lambda_max: float, k: float = 3.0) -> float:
        r"""Dead zone ``s0`` covering the noise's share of ``s`` with ``k`` standard deviations.

        With measurement noise ``n_q`` (std ``q_std`` [rad]) and ``n_dq`` (std ``dq_std``
        [rad/s]) per joint, ``s = de + Lambda e`` is measured with the error
        ``n_dq + Lambda n_q``, whose 2-norm is at most
        ``|n_dq|_2 + lambda_max(Lambda) |n_q|_2``; each norm is taken at ``k`` standard
        deviations per joint: ``s0 = k sqrt(n) (max dq_std + lambda_max max q_std)``.
        ``lambda_max`` is the largest eigenvalue of ``Lambda = gamma M^-1`` over the
        workspace (``gamma / lambda_min(M)``) [1/s].
        """
        q_std = np.atleast_1d(np.asarray(q_std, float))
        dq_std = np.atleast_1d(np.asarray(dq_std, float))
        n = max(q_std.size, dq_std.size)
        lam = V.scalar("lambda_max", lambda_max, nonneg=True)
        k = V.scalar("k", k, positive=True)
        if np.any(~np.isfinite(q_std)) or np.any(q_std < 0) or np.any(~np.isfinite(dq_std)) \
                or np.any(dq_std < 0):
            raise ValidationError("q_std/dq_std", "finite numbers >= 0", (q_std, dq_std))
        return float(k * np.sqrt(n) * (dq_std.max() + lam * q_std.max()))


@dataclass(frozen=True)
class SoftStart:
    r"""Safe start: the whole commanded torque is multiplied by
    ``r(t) = (1 - cos(pi t / T)) / 2`` for ``t < T`` (1 afterwards), so the first torque
    is exactly zero and the command rises continuously (with a continuous derivative) from
    zero over ``T`` [s]. ``T = 0`` switches it off."""

    duration: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "duration", V.scalar("soft_start.duration", self.duration,
                                                      nonneg=True))


@inline_kernel
def soft_start_factor(t, T):
    """``r(t)`` of :class:`SoftStart` (1 when ``T <= 0``)."""
    if T <= 0.0 or t >= T:
        return 1.0
    if t <= 0.0:
        return 0.0
    return 0.5 * (1.0 - np.cos(np.pi * t / T))


@inline_kernel
def clip_into(x, lo, hi, out):
    """``out = clip(x, lo, hi)`` componentwise."""
    for k in range(x.shape[0]):
        v = x[k]
        if v < lo[k]:
            v = lo[k]
        elif v > hi[k]:
            v = hi[k]
        out[k] = v


@inline_kernel
def robust_update(kind, lo, hi, sigma, emod, dz, center, hstep, Ginv, gdiag, x, s, rho_dot,
                  tmp):
    """Apply the options of :class:`Adaptation` to the raw update ``rho_dot`` in place
    (dead zone, sigma- and e-modification, then box projection); ``x`` is the integrator's
    estimate, ``s`` the sliding variable, ``tmp`` a (p,) scratch."""
    n = s.shape[0]
    p = x.shape[0]
    sn = 0.0
    for i in range(n):
        sn += s[i] * s[i]
    sn = np.sqrt(sn)
    if dz > 0.0 and sn <= dz:
        for k in range(p):
            rho_dot[k] = 0.0
    leak = sigma + emod * sn
    if leak > 0.0:
        if gdiag:
            for k in range(p):
                rho_dot[k] -= leak * Ginv[k, k] * (x[k] - center[k])
        else:
            for k in range(p):
                acc = 0.0
                for j in range(p):
                    acc += Ginv[k, j] * (x[j] - center[j])
                tmp[k] = acc
            for k in range(p):
                rho_dot[k] -= leak * tmp[k]
    if kind == 1:
        for k in range(p):
            if x[k] >= hi[k] and rho_dot[k] > 0.0:
                rho_dot[k] = 0.0
            elif x[k] <= lo[k] and rho_dot[k] < 0.0:
                rho_dot[k] = 0.0
            if hstep > 0.0:
                up = (hi[k] - x[k]) / hstep
                dn = (lo[k] - x[k]) / hstep
                if rho_dot[k] > up:
                    rho_dot[k] = up
                elif rho_dot[k] < dn:
                    rho_dot[k] = dn


# --- physical consistency of one body's inertial parameters ------------------------------

def pseudo_inertia(pi) -> np.ndarray:
    r"""The 4 x 4 pseudo-inertia of one body's ten parameters
    ``pi = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)`` (Pinocchio's order
    of ``Inertia.toDynamicParameters``, the inertia about the body frame's origin):

    .. math::

        J = \begin{pmatrix} \tfrac12 \mathrm{tr}(I) 1 - I & h \\ h^T & m \end{pmatrix},
        \qquad h = m c .

    The parameters are physically consistent (a mass distribution with positive density
    exists) iff ``J`` is positive semidefinite; positive definite excludes degenerate
    bodies (Wensing, Kim and Slotine 2017)."""
    pi = V.array("pi", pi, (10,))
    m, h = pi[0], pi[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = pi[4:]
    Ib = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(Ib) * np.eye(3) - Ib
    J[:3, 3] = h
    J[3, :3] = h
    J[3, 3] = m
    return J


def from_pseudo_inertia(J) -> np.ndarray:
    """The ten parameters of a 4 x 4 pseudo-inertia (the inverse of :func:`pseudo_inertia`):
    ``Sigma = J[:3, :3]``, ``I = tr(Sigma) 1 - Sigma``."""
    J = V.array("J", J, (4, 4))
    J = 0.5 * (J + J.T)
    Sig = J[:3, :3]
    Ib = np.trace(Sig) * np.eye(3) - Sig
    return np.array([J[3, 3], J[0, 3], J[1, 3], J[2, 3], Ib[0, 0], Ib[0, 1], Ib[1, 1],
                     Ib[0, 2], Ib[1, 2], Ib[2, 2]])


def project_pseudo_inertia(pi, eps: float = 1e-6) -> np.ndarray:
    r"""Projection of one body's ten parameters onto ``{pi : J(pi) >= eps I}``.

    The map ``pi -> J(pi)`` is linear and one-to-one, so the set is convex; the projection
    is taken in the Frobenius norm of ``J``: with ``J = Q diag(l) Q^T``, the nearest
    symmetric matrix with eigenvalues >= eps is ``Q diag(max(l, eps)) Q^T`` (Higham 1988),
    mapped back by :func:`from_pseudo_inertia`. The result's pseudo-inertia has every
    eigenvalue >= eps (up to rounding), so its mass is > 0 and its inertia about the centre
    of mass satisfies the triangle inequalities strictly; a consistent ``pi`` with
    ``J >= eps I`` is returned unchanged (to rounding).
    """
    eps = V.scalar("eps", eps, nonneg=True)
    J = pseudo_inertia(pi)
    lam, Q = np.linalg.eigh(J)
    Jp = (Q * np.maximum(lam, eps)) @ Q.T
    return from_pseudo_inertia(Jp)


def pseudo_inertia_map():
    r"""The linear map ``pi -> J(pi)`` of :func:`pseudo_inertia` as matrices.

    Returns
    -------
    A : ndarray, shape (16, 10)
        ``vec(J(pi)) = A pi`` (row-major ``vec``).
    B : ndarray, shape (10, 16)
        Its left inverse ``(A^T A)^{-1} A^T``: ``pi = B vec(J)`` for every symmetric ``J``
        (the map is one-to-one between R^10 and the symmetric 4 x 4 matrices, so ``B``
        inverts it there).
    """
    A = np.empty((16, 10))
    for k in range(10):
        e = np.zeros(10)
        e[k] = 1.0
        A[:, k] = pseudo_inertia(e).ravel()
    B = np.linalg.solve(A.T @ A, A.T)
    return A, B


def physical_gram() -> np.ndarray:
    r"""``G = A^T A``, shape (10, 10): the Gram matrix of ``pi -> J(pi)`` in the Frobenius
    inner product, ``pi^T G pi' = <J(pi), J(pi')>_F`` (A of :func:`pseudo_inertia_map`)."""
    A, _ = pseudo_inertia_map()
    return A.T @ A


def check_physical_gamma(Gamma, n_bodies: int, rtol: float = 1e-9) -> np.ndarray:
    """Check that ``Gamma`` is ``blockdiag(c_1 G, ..., c_N G)`` with every ``c_i > 0``
    (:meth:`Adaptation.physical_gamma`), the structure under which the body-wise eigenvalue
    clip is the Gamma-metric projection; returns the ``c_i``.

    Raises
    ------
    ValidationError
        Naming ``Gamma``, when an off-diagonal block is non-zero or a diagonal block is not
        a positive multiple of ``G`` (relative tolerance ``rtol`` in the Frobenius norm).
    """
    G = physical_gram()
    Gam = np.asarray(Gamma, float)
    p = 10 * int(n_bodies)
    if Gam.shape != (p, p):
        raise ValidationError("Gamma", f"a ({p}, {p}) block matrix", Gam.shape)
    scale = np.linalg.norm(Gam)
    off = Gam.copy()
    c = np.empty(n_bodies)
    gg = float(np.sum(G * G))
    for i in range(n_bodies):
        blk = Gam[10 * i:10 * i + 10, 10 * i:10 * i + 10]
        c[i] = float(np.sum(blk * G)) / gg
        if not (c[i] > 0) or np.linalg.norm(blk - c[i] * G) > rtol * np.linalg.norm(blk):
            raise ValidationError(
                "Gamma", "blockdiag(c_1 G, ..., c_N G), c_i > 0, G the Gram matrix of the "
                "pseudo-inertia map (Adaptation.physical_gamma), with the physical projection",
                f"body {i}'s block is not a positive multiple of G")
        off[10 * i:10 * i + 10, 10 * i:10 * i + 10] = 0.0
    if np.linalg.norm(off) > rtol * scale:
        raise ValidationError(
            "Gamma", "a block-diagonal Gamma (no coupling between bodies) with the physical "
            "projection (Adaptation.physical_gamma)", "non-zero blocks between bodies")
    return c


# --- the physical projection in the compiled step ----------------------------------------

@inline_kernel
def _body_matrix(x, off, jmap, J):
    """``J = sum_k x[off + k] jmap[k]`` (one body's pseudo-inertia)."""
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(10):
                acc += x[off + k] * jmap[k, i, j]
            J[i, j] = acc


@inline_kernel
def _body_params(J, jinv, off, out):
    """``out[off + k] = <jinv[k], J>_F`` (the inverse map)."""
    for k in range(10):
        acc = 0.0
        for i in range(4):
            for j in range(4):
                acc += jinv[k, i, j] * J[i, j]
        out[off + k] = acc


@inline_kernel
def _floor_pd(J, eps, L):
    """True when ``J - eps I`` is positive definite (a Cholesky attempt on ``L``)."""
    for i in range(4):
        for j in range(i + 1):
            acc = J[i, j] - (eps if i == j else 0.0)
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@inline_kernel
def _clip_eigs(J, eps, lam, Q, S):
    """``J <- Q diag(max(lam, eps)) Q^T`` in place (Higham 1988)."""
    sym_eig4_into(J, lam, Q, S)
    for k in range(4):
        if lam[k] < eps:
            lam[k] = eps
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += Q[i, k] * lam[k] * Q[j, k]
            J[i, j] = acc


@kernel  # a call, compiled once for every controller and model: its arguments are
# plain arrays (inlined, it had doubled the MRAC step's compilation time)
def project_bodies_into(x, nbody, jmap, jinv, eps, out, pj):
    r"""``out = P(x)``: every body's pseudo-inertia with its eigenvalues clipped at ``eps``
    (the Frobenius-nearest point of ``{J >= eps I}``, body by body); a body whose
    ``J - eps I`` is already positive definite is copied unchanged. ``pj`` (7, 4, 4) is
    scratch; ``x`` and ``out`` may not alias."""
    J, Q, S, L = pj[0], pj[1], pj[2], pj[3]
    lam = pj[6, 0]
    for k in range(x.shape[0]):
        out[k] = x[k]
    for b in range(nbody):
        off = 10 * b
        _body_matrix(x, off, jmap, J)
        if _floor_pd(J, eps, L):
            continue
        _clip_eigs(J, eps, lam, Q, S)
        _body_params(J, jinv, off, out)


@kernel  # a call, like project_bodies_into
def physical_update(nbody, jmap, jinv, eps, hstep, x, g, pj):
    r"""Project the update ``g`` (in place) for the physical set
    :math:`S_\epsilon = \{J_i \succeq \epsilon 1\}`.

    1. Tangent cone (the continuous-time projection, Ioannou and Sun 8.5.3), body by body:
       with ``V`` the eigenvectors of ``J_i(x)`` whose eigenvalues are at the floor
       (``<= eps (1 + 1e-9)``) and ``D = J_i(g_i)``, the tangent cone is
       ``{D : V^T D V >= 0}`` and its Frobenius-nearest point is
       ``D - sum_{w_k < 0} w_k u_k u_k^T`` with ``(w_k, u_k)`` the eigenpairs of
       ``V V^T D V V^T`` (the negative part of ``D`` on the active eigenspace removed).
    2. With ``hstep = h > 0``: ``g_i <- (P(x_i + h g_i) - x_i) / h`` (P the eigenvalue clip),
       skipped when ``J_i(x_i + h g_i) - eps I`` is positive definite.

    ``pj`` (7, 4, 4) is scratch.
    """
    J, Q, S, L, D, Q2 = pj[0], pj[1], pj[2], pj[3], pj[4], pj[5]
    lam0, lam1 = pj[6, 0], pj[6, 1]
    act = eps * (1.0 + 1e-9)
    for b in range(nbody):
        off = 10 * b
        _body_matrix(x, off, jmap, J)
        if not _floor_pd(J, act, L):
            _body_matrix(g, off, jmap, D)
            sym_eig4_into(J, lam0, Q, S)
            # J <- P D P with P the projector onto the active eigenspace
            for i in range(4):
                for j in range(4):
                    acc = 0.0
                    for k in range(4):
                        if lam0[k] <= act:
                            for m in range(4):
                                if lam0[m] <= act:
                                    qd = 0.0
                                    for r in range(4):
                                        for c in range(4):
                                            qd += Q[r, k] * D[r, c] * Q[c, m]
                                    acc += Q[i, k] * qd * Q[j, m]
                    J[i, j] = acc
            sym_eig4_into(J, lam1, Q2, S)
            changed = False
            for k in range(4):
                if lam1[k] < 0.0:
                    changed = True
                    for i in range(4):
                        for j in range(4):
                            D[i, j] -= lam1[k] * Q2[i, k] * Q2[j, k]
            if changed:
                _body_params(D, jinv, off, g)
        if hstep > 0.0:
            # J(x + h g) by linearity
            for i in range(4):
                for j in range(4):
                    acc = 0.0
                    for k in range(10):
                        acc += (x[off + k] + hstep * g[off + k]) * jmap[k, i, j]
                    J[i, j] = acc
            if not _floor_pd(J, eps, L):
                _clip_eigs(J, eps, lam0, Q, S)
                _body_params(J, jinv, off, g)
                for k in range(10):
                    g[off + k] = (g[off + k] - x[off + k]) / hstep


# --- persistence of excitation -----------------------------------------------------------

def excitation(model, task, horizon: float, window: float, dt: float = 1e-2):
    r"""Persistence-of-excitation measure along the desired trajectory.

    .. math::

        \mu(t) = \lambda_{\min}\Big(\int_{t - T_w}^{t} Y_d^T Y_d\, d\tau\Big),\qquad
        Y_d = Y(q_d, \dot q_d, \dot q_d, \ddot q_d),

    the smallest eigenvalue of the windowed Gram matrix of the desired regressor (rectangle
    rule on the grid ``k dt``). The estimate of the gradient law converges to the true
    parameters when ``Y_d`` is persistently exciting, ``mu(t) >= alpha > 0`` for every
    ``t`` (Slotine and Li 1987; Ioannou and Sun 4.3); ``mu`` near zero over a window means
    some parameter combination receives no information there, so the estimate stops
    moving in that direction.

    Parameters
    ----------
    model : ManipulatorModel
        The controller's model (its ``regressor``).
    task : ImpedanceTask
        The desired trajectory.
    horizon, window, dt : float
        End time, window length ``T_w`` and grid step [s] (``dt <= window <= horizon``).

    Returns
    -------
    times : ndarray, shape (m,)
        Window end times ``t >= T_w`` [s].
    mu : ndarray, shape (m,)
        ``lambda_min`` of the windowed Gram matrix [(model units of Y)^2 s].
    """
    horizon = V.scalar("horizon", horizon, positive=True)
    window = V.scalar("window", window, positive=True)
    dt = V.scalar("dt", dt, positive=True)
    if not dt <= window <= horizon:
        raise ValidationError("window", f"dt <= window <= horizon ({dt}, {horizon})", window)
    ts = np.arange(0.0, horizon + 0.5 * dt, dt)
    p = model.n_params
    G = np.empty((ts.size, p, p))
    for i, t in enumerate(ts):
        r = task.reference(float(t))
        Y = np.asarray(model.regressor(r.qd, r.dqd, r.dqd, r.ddqd))
        G[i] = Y.T @ Y * dt
    c = np.concatenate([np.zeros((1, p, p)), np.cumsum(G, axis=0)])
    w = int(round(window / dt))
    ends = np.arange(w, ts.size + 1)
    mu = np.array([np.linalg.eigvalsh(c[e] - c[e - w])[0] for e in ends])
    return ts[ends - 1], mu
