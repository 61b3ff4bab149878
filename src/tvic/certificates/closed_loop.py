r"""Certificates for the MRAC closed loop as it is, over a box of configurations and
velocities (docs/certificates.md, section 10, has the proofs).

With the Theorem 2 gains (27) and exact parameters (``rho~ = 0``, ``tau_e = 0``) the MRAC
loop is, with ``s = e' + gamma M^{-1} e``,

- ``M s' + (K M / gamma) s = 0`` when ``q_r''`` includes the ``Lambda' e`` term (the
  controller's default, ``include_lambda_dot = True``; "exact" below), and
- ``M e'' + D e' + K e = 0`` with ``D = gamma I + K M / gamma`` (the paper's (31)-(32))
  when it is dropped (``include_lambda_dot = False``).

Neither D nor ``K M`` is symmetric for per-joint stiffness, so Lemma 1 does not apply. In
the variable ``p = M s = M e' + gamma e`` both loops are a first-order filter driven by the
motion of the arm,

.. math::

    \dot p = -\frac{K(t)}{\gamma}\,p + \dot M M^{-1} p - c\,\gamma\,\dot M M^{-1} e, \qquad
    \dot e = M^{-1} p - \gamma M^{-1} e ,

``c = 0`` (exact) or ``c = 1`` ((31)). With :math:`V = \tfrac12 |p|^2 + \tfrac{\mu}{2}|e|^2`
(``mu > 0``), :math:`\dot V = -(e, p)^T Q (e, p)` with
``Q = [[mu gamma M^-1, -N/2], [-N^T/2, K/gamma - sym(M' M^-1)]]``,
``N = M^{-1}(mu I - c gamma M')``, and by the Schur complement ``Q > 0`` iff

.. math::

    S = \frac{K(t)}{\gamma} - X(q, \dot q) \succ 0, \qquad
    X = (1 - \tfrac c2)\,\mathrm{sym}(\dot M M^{-1}) + \frac{\mu}{4\gamma} M^{-1}
        + \frac{c\,\gamma}{4\mu}\,\dot M M^{-1} \dot M

(margin ``lambda_min(S)`` [1/s]). ``K'`` does not appear: the loop is stable for every rate
of the stiffness as long as ``S > 0``; only the level of ``K`` against the motion of the
arm matters. ``M' = sum_l q'_l dM/dq_l`` is linear in the velocity and ``X`` is matrix-convex
in ``M'``, so ``lambda_min(S)`` is concave in ``q'`` and its minimum over a velocity box is
at a vertex (exact).

Theorem 1's own assumption is the second condition: ``sym K_D = sym(K M)/gamma - M'/2 > 0``
(affine in ``q'``: vertices again). It is what covers adaptation (``rho~ != 0``): the only
quadratic function of ``p`` whose derivative cancels the adaptation's cross term is
Theorem 1's ``1/2 s^T M s``.

Both are checked over ``t in [t0, t1]`` and the box ``q_lo <= q <= q_hi``,
``dq_lo <= q' <= dq_hi``:

1. a **sampled** fast pass (configurations on a grid, or corners plus seeded random points
   when the grid is too large; every velocity vertex; times on a grid plus the times where a
   diagonal stiffness is smallest), labelled sampled, never a pass by itself;
2. a **rigorous** branch and bound over boxes of (t, q): entrywise enclosures of K(t) (its
   derivative bound), of M(q) and dM/dq (:mod:`tvic.certificates.enclosure`) propagate
   through the formula by interval matrix arithmetic (products ``|A B - A_c B_c| <= R_A
   (|B_c| + R_B) + |A_c| R_B``, the inverse by a Neumann-series majorant); a box is
   certified when the Jacobi-scaled centre matrix minus the scaled radius is positive
   definite (a congruence does not change the sign), and split (time, or the joint whose
   derivative enclosure is widest) otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from ._base import ConditionResult, ConditionSet, jsonable, sym_eig_extremes
from ._kernels import kd_stack
from ._signals import MatrixSchedule, pieces_of
from .enclosure import EnclosureError, mass_enclosure
from .mrac import ConfigurationBox

__all__ = ["LoopCertificate", "check_closed_loop", "loop_matrices", "LOOP_KEYS"]

EPS = np.finfo(float).eps

LOOP_KEYS = {
    "loop": ("closed loop{variant}: S = K/gamma - X(q, q') > 0 over the box", "1/s"),
    "kd": ("Theorem 1: sym K_D = sym(K M)/gamma - M'/2 > 0 over the box", "kg m^2/s"),
}


def _sym(A):
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def _lam_min(A):
    return sym_eig_extremes(A)[0]


def _lam_max_nonneg(R):
    """``lambda_max`` of the symmetric part of nonnegative stacks: a bound of ``||E||_2`` for
    any ``|E| <= R``."""
    return sym_eig_extremes(R)[1]


# ---------------------------------------------------------------------------- formulas
def loop_matrices(K, M, dM, W, gamma, c, mu):
    """Margin matrices at points (stacks, broadcast over leading axes).

    Parameters
    ----------
    K : (..., n, n)
        Stiffness [Nm/rad].
    M : (..., n, n)
        Inertia [kg m^2].
    dM : (..., n, n, n)
        ``dM[..., l, :, :] = dM/dq_l`` [kg m^2/rad].
    W : (n_v, n)
        Velocity vertices [rad/s].
    gamma, c, mu : float
        Theorem 2's gamma [kg m^2/s], c = 0 (exact loop) or 1 ((31)), mu [kg m^2/s].

    Returns
    -------
    S : (..., n_v, n, n)
        ``K/gamma - X`` [1/s] (its smallest eigenvalue is the loop margin).
    Md : (..., n_v, n, n)
        ``M' = sum_l v_l dM/dq_l`` at each vertex.
    """
    Md = np.einsum("vl,...lij->...vij", W, dM)
    G = np.linalg.inv(M)[..., None, :, :]
    P = Md @ G
    X = (1.0 - 0.5 * c) * _sym(P) + (mu / (4.0 * gamma)) * G
    if c:
        X = X + (c * gamma / (4.0 * mu)) * _sym(P @ Md)
    return K[..., None, :, :] / gamma - X, Md


def _kd_sym(K, M, C, gamma):
    """sym K_D through the one implementation of (27)."""
    return _sym(kd_stack(gamma, K, M, C))


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class LoopCertificate(ConditionSet):
    """Verdict of :func:`check_closed_loop`.

    Attributes
    ----------
    conditions : tuple of ConditionResult
        ``loop-sampled``, ``loop``, ``kd-sampled``, ``kd`` (those requested); the sampled
        rows have ``gate=False`` (a fast first pass; a sampled violation is exhibited and
        also fails the rigorous row).
    gamma : float
    t_span : tuple
    box : ConfigurationBox
    variant : str
        "exact" (with ``Lambda' e``) or "(31)" (without).
    mu : float
        The ``mu`` of V [kg m^2/s] (loop condition).
    notes : tuple of str
    """

    conditions: tuple
    gamma: float
    t_span: tuple
    box: ConfigurationBox
    variant: str
    mu: float
    notes: tuple = ()

    def series(self):
        out = []
        for c in self.conditions:
            if c.t.size:
                out.append((c.name, c.t, c.values))
        return out

    def to_dict(self) -> dict:
        b = self.box
        return jsonable({"kind": "mrac-closed-loop", "gamma": self.gamma, "variant": self.variant,
                         "mu": self.mu, "t_span": list(self.t_span), "passed": self.passed,
                         "box": {"q_lo": b.q_lo, "q_hi": b.q_hi, "dq_lo": b.dq_lo, "dq_hi": b.dq_hi},
                         "conditions": [c.to_dict() for c in self.conditions],
                         "notes": list(self.notes)})


# ---------------------------------------------------------------------------- problem
def _neumann_radius(Z, aG, Mc, G, n):
    """Entrywise radius of ``M^-1 - M_c^-1`` for ``|M - M_c| <= R_M`` (``Z = |M_c^-1| R_M``):
    ``(I - Z)^-1 Z |M_c^-1|`` when the spectral radius of Z is below 1 (certified by the
    Collatz-Wielandt bound ``max_i (Z x)_i / x_i`` with x near the Perron vector), else
    effectively infinite."""
    w, vecs = np.linalg.eig(Z + 1e-300)
    x = np.abs(np.real(vecs[:, int(np.argmax(np.abs(w)))])) + 1e-12
    rho_up = float(np.max((Z @ x) / x)) * (1 + 1e-12)
    if not rho_up < 0.9:
        return np.full((n, n), 1e300)
    Nz = np.linalg.inv(np.eye(n) - Z)
    Nz = np.maximum(Nz, 0.0) * (1 + 1e-10) + 1e-14
    cond = float(np.linalg.norm(Mc, 2) * np.linalg.norm(G, 2))
    return Nz @ Z @ aG + 8 * n * EPS * cond * aG


class _Problem:
    def __init__(self, model, rho, K, gamma, box, t0, t1, c, mu):
        self.model, self.rho, self.K, self.gamma = model, rho, K, float(gamma)
        self.box, self.c, self.mu = box, int(c), float(mu)
        self.shift = 0.0  # certify margin > shift (K -> K - gamma shift I for the loop)
        self.n = model.n_dof
        self.t0, self.t1 = t0, t1
        self.spans = pieces_of(t0, t1, K.breaks)
        self.segs = np.array([K.segment(0.5 * (a + b)) for a, b in self.spans], dtype=np.int64)
        self.W = box.velocity_vertices()
        self.E = np.eye(self.n)
        self._qcache = {}
        try:
            self.enc = mass_enclosure(model, rho)
            self.enc_error = None
        except EnclosureError as exc:
            self.enc = None
            self.enc_error = str(exc)

    # -- model at points (public methods only)
    def dynamics(self, Q):
        n = self.n
        m = Q.shape[0]
        M = np.empty((m, n, n)); Cl = np.empty((m, n, n, n))
        for k in range(m):
            q = Q[k]
            M[k] = self.model.mass_matrix(q, self.rho)
            for l in range(n):
                Cl[k, l] = self.model.coriolis(q, self.E[l], self.rho)
        dM = Cl + np.swapaxes(Cl, -1, -2)
        return M, Cl, dM

    def margins(self, key, Kt, M, Cl, dM):
        """Margins for stacks Kt (T, n, n), M (Q, n, n), Cl, dM (Q, n, n, n) at every
        vertex: shape (T, Q, V), and the matrices' magnitudes."""
        if key == "loop":
            S, _ = loop_matrices(Kt[:, None], M[None], dM[None], self.W, self.gamma, self.c, self.mu)
        else:
            C = np.einsum("vl,qlij->qvij", self.W, Cl)
            S = _kd_sym(Kt[:, None, None], M[None, :, None], C[None], self.gamma)
        lo, hi = sym_eig_extremes(S)
        return lo, np.maximum(np.abs(lo), np.abs(hi))

    # -- enclosures over a box of (t, q)
    def _qbox(self, lo, hi):
        k = (lo.tobytes(), hi.tobytes())
        v = self._qcache.get(k)
        if v is None:
            c = 0.5 * (lo + hi)
            M, Cl, dM = self.dynamics(c[None])
            M, Cl, dM = M[0], Cl[0], dM[0]
            bb = self.enc.box(lo, hi)
            RM, RdM = bb.radius_about(M, dM)
            v = (c, M, Cl, dM, RM, RdM)
            if len(self._qcache) > 20000:
                self._qcache.clear()
            self._qcache[k] = v
        return v

    def box_eval(self, key, seg, ta, tb, lo, hi):
        """(value at the centre = min over vertices, unscaled lower bound, sign certified,
        worst vertex index, time-part share of the scaled radius)."""
        n, g = self.n, self.gamma
        tm = 0.5 * (ta + tb)
        Kc = self.K.eval(seg, [tm], 0)[0]
        B1 = self.K.bound(seg, [ta], [tb], 1)
        RK = np.abs(B1[0]) * (0.5 * (tb - ta)) if B1 is not None else np.full((n, n), np.inf)
        c, Mc, Cl, dMc, RM, RdM = self._qbox(lo, hi)
        W = self.W
        if key == "loop":
            Kc = Kc - g * self.shift * np.eye(n)
        Mdc = np.einsum("vl,lij->vij", W, dMc)
        RMd = np.einsum("vl,lij->vij", np.abs(W), RdM)
        aM = np.abs(Mc)
        if key == "kd":
            Cc = np.einsum("vl,lij->vij", W, Cl)
            A = _kd_sym(Kc[None], Mc[None], Cc, g) - self.shift * np.eye(n)
            RKM = RK @ (aM + RM) + np.abs(Kc) @ RM
            Rt = _sym(RK @ (aM + RM)) / g
            Rq = _sym(np.abs(Kc) @ RM) / g + 0.5 * RMd
            Rt = np.broadcast_to(Rt, A.shape)
            del RKM
        else:
            G = np.linalg.inv(Mc)
            aG = np.abs(G)
            Z = aG @ RM
            RG = _neumann_radius(Z, aG, Mc, G, n)
            cc, mu = self.c, self.mu
            P = Mdc @ G
            aP = np.abs(P)
            RP = RMd @ (aG + RG) + np.abs(Mdc) @ RG
            X = (1.0 - 0.5 * cc) * _sym(P) + (mu / (4 * g)) * G
            RX = (1.0 - 0.5 * cc) * _sym(RP) + (mu / (4 * g)) * RG
            if cc:
                X = X + (cc * g / (4 * mu)) * _sym(P @ Mdc)
                RX = RX + (cc * g / (4 * mu)) * _sym(RP @ (np.abs(Mdc) + RMd) + aP @ RMd)
            A = Kc[None] / g - X
            Rt = np.broadcast_to(RK / g, A.shape)
            Rq = RX
        R = Rt + Rq
        scale = np.max(np.abs(A), axis=(1, 2)) + 1.0
        slack = 16 * n * EPS * scale
        lam = _lam_min(A)
        lower_u = lam - _lam_max_nonneg(R) - slack
        d = np.einsum("vii->vi", A)
        ok = np.all(d > 0, axis=1)
        sd = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
        Ds = sd[:, :, None] * sd[:, None, :]
        low_s = _lam_min(A * Ds) - _lam_max_nonneg(R * Ds) - slack / np.min(np.where(d > 0, d, 1.0), axis=1)
        sign_ok = bool(np.all(ok & (low_s > 0) & np.isfinite(low_s)))
        if key == "loop":  # the value reported: lambda_min(S) at the centre [1/s]
            Sc, _ = loop_matrices(Kc + g * self.shift * np.eye(n), Mc, dMc, W, g, self.c, self.mu)
            lam = _lam_min(Sc)
            lower_u = np.full(lam.shape, np.nan)
        i = int(np.argmin(lam))
        tshare = float(np.max(_lam_max_nonneg((Rt * Ds)[i:i + 1]))) / max(
            float(np.max(_lam_max_nonneg((R * Ds)[i:i + 1]))), 1e-300)
        return float(lam[i]), float(np.min(lower_u)), sign_ok, i, tshare, tm, c

    def split_dim(self, key, seg, ta, tb, lo, hi, tshare):
        """'t' or the joint index to bisect."""
        w = hi - lo
        if tb > ta and (tshare > 0.5 or not np.any(w > 0)):
            return "t"
        _, _, _, dMc, _, RdM = self._qbox(lo, hi)
        sens = np.array([w[l] * (np.max(np.abs(dMc[l])) + np.max(RdM[l])) for l in range(self.n)])
        if not np.any(sens > 0):
            return "t" if tb > ta else None
        return int(np.argmax(sens))


def _bnb(pb: _Problem, key, *, n_t0, max_boxes, refine, rtol):
    """Branch and bound over (t, q) boxes. Returns a dict with best, t_best, q_best, v_best,
    lower, status, evals, complete, and leaves (for the note)."""
    lo0, hi0 = pb.box.q_lo.copy(), pb.box.q_hi.copy()
    boxes = []
    total = sum(b - a for a, b in pb.spans) or 1.0
    for pid, (a, b) in enumerate(pb.spans):
        m = max(1, int(round(n_t0 * (b - a) / total))) if b > a else 1
        edges = np.linspace(a, b, m + 1) if b > a else np.array([a, a])
        for k in range(len(edges) - 1):
            boxes.append((int(pb.segs[pid]), float(edges[k]), float(edges[k + 1]), lo0, hi0))
    best = (np.inf, np.nan, None, None)
    evals = 0
    leaves_lower = []
    complete = True
    undecided = False
    pending = boxes
    while pending:
        results = []
        for bx in pending:
            r = pb.box_eval(key, *bx)
            evals += 1
            results.append((bx, r))
            if r[0] < best[0]:
                best = (r[0], r[5], r[6], pb.W[r[3]])
        if best[0] <= 0:  # a violation is exhibited: stop
            break
        tol = rtol * max(1.0, abs(best[0]))
        new, parents = [], []
        for bx, r in results:
            value, lower, sign_ok, i, tshare, _, _ = r
            lower = lower if np.isfinite(lower) else -np.inf
            if sign_ok and not (refine and lower < best[0] - tol):
                leaves_lower.append(lower)
                continue
            dim = pb.split_dim(key, *bx, tshare)
            seg, ta, tb, lo, hi = bx
            if dim == "t" and not 0.5 * (tb - ta) > 64 * EPS * max(1.0, abs(tb)):
                dim = None
            if dim is None:  # cannot be split further
                leaves_lower.append(lower)
                undecided |= not sign_ok
                continue
            parents.append((lower, sign_ok))
            if dim == "t":
                tm = 0.5 * (ta + tb)
                new += [(seg, ta, tm, lo, hi), (seg, tm, tb, lo, hi)]
            else:
                mid = 0.5 * (lo[dim] + hi[dim])
                h1 = hi.copy(); h1[dim] = mid
                l2 = lo.copy(); l2[dim] = mid
                new += [(seg, ta, tb, lo, h1), (seg, ta, tb, l2, hi)]
        if new and evals + len(new) > max_boxes:
            complete = False
            # the boxes left unsplit keep their own bounds
            leaves_lower += [lw for lw, _ in parents]
            undecided |= not all(ok for _, ok in parents)
            break
        pending = new
    fb = best[0]
    if fb <= 0:
        status = "fail"
    elif not undecided:
        status = "pass"
    else:
        status = "unknown"
    low = min(leaves_lower) if leaves_lower else -np.inf
    return {"best": fb, "t_best": best[1], "q_best": best[2], "v_best": best[3], "lower": low,
            "status": status, "evals": evals, "complete": complete}


def _sample_configs(box: ConfigurationBox, max_configs: int, seed: int = 0):
    n = box.n_dof
    free = box.q_hi > box.q_lo
    nfree = int(np.sum(free))
    if box.n_q ** nfree <= max_configs:
        return box.configurations(), "grid"
    rng = np.random.default_rng(seed)
    corners = []
    if 2 ** nfree <= max_configs // 2:
        axes = [np.unique([a, b]) for a, b in zip(box.q_lo, box.q_hi)]
        corners = list(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n))
    center = 0.5 * (box.q_lo + box.q_hi)
    m = max(0, max_configs - len(corners) - 1)
    rand = box.q_lo + (box.q_hi - box.q_lo) * rng.random((m, n))
    Q = np.vstack([np.array(corners).reshape(-1, n), center[None], rand])
    return Q, f"{len(corners)} corners, the centre and {m} seeded random points"


def _sample_times(pb: _Problem, n_time: int):
    """(times, segment) on a grid over the pieces plus, for each diagonal entry of K, the
    grid time where it is smallest."""
    from ._bnb import _initial_grid

    t, pid, _ = _initial_grid(pb.spans, n_time)
    fine, fpid, _ = _initial_grid(pb.spans, 4001)
    Kf = np.empty((fine.size, pb.n, pb.n))
    for p in range(len(pb.spans)):
        sel = fpid == p
        Kf[sel] = pb.K.eval(pb.segs[p], fine[sel], 0)
    d = np.einsum("kii->ki", Kf)
    lam = np.linalg.eigvalsh(_sym(Kf))[:, 0]
    extra = np.unique(np.concatenate([np.argmin(d, axis=0), [int(np.argmin(lam))]]))
    t = np.concatenate([t, fine[extra]]); pid = np.concatenate([pid, fpid[extra]])
    o = np.argsort(t, kind="stable")
    return t[o], pid[o]


def check_closed_loop(model, stiffness, gamma, box, *, t_span, lambda_dot: bool = True,
                      rho=None, mu=None, conditions=("loop", "kd"), max_configs: int | None = None,
                      n_time: int | None = None, max_boxes: int = 4000, refine: bool | None = None,
                      rtol: float = 1e-3, n_t0: int = 8, rigorous=None,
                      extra_configs=None) -> LoopCertificate:
    r"""Certify the MRAC closed loop (exact parameters) and Theorem 1's assumption over a box.

    Parameters
    ----------
    model : ManipulatorModel
        The robot; ``rho`` its parameters in the gains (default its own: the gains are then
        built from the plant, the case (31) describes).
    stiffness : Profile or array (n, n)
        K(t) [Nm/rad], symmetric.
    gamma : float
        Theorem 2's gamma [kg m^2/s].
    box : ConfigurationBox
        ``q_lo <= q <= q_hi`` [rad], ``dq_lo <= q' <= dq_hi`` [rad/s] (the arm's own state, not
        the error): the certificate holds while the state stays in it.
    t_span : (float, float)
        [s].
    lambda_dot : bool
        True: the controller includes ``Lambda' e`` in ``q_r''`` (c = 0); False: the paper's
        loop (31)-(32) (c = 1).
    mu : float, optional
        The ``mu`` of V [kg m^2/s]; None picks the best of a log grid ``gamma 10^(-4..4)`` on
        the samples (V only has to exist).
    conditions : sequence of "loop", "kd"
    max_configs : int, optional
        Configurations of the sampled pass (default 2000 for n <= 3, else 64).
    n_time : int, optional
        Times of the sampled pass (default 400 for n <= 3, else 64; plus the times where a
        diagonal entry of K is smallest).
    max_boxes : int
        Budget of box evaluations of the branch and bound, per condition.
    refine : bool, optional
        Also narrow the bracket ``[lower, margin]`` to ``rtol`` (default for n <= 3); otherwise
        boxes are split only until the sign is decided.
    rtol : float
    n_t0 : int
        Initial time intervals per smooth piece.
    rigorous : sequence of str, optional
        Conditions that get the rigorous branch and bound (default all of ``conditions``);
        the others only have their sampled row.
    extra_configs : array (m, n), optional
        More configurations for the sampled pass (e.g. along ``q_d(t)``), clipped to the box.

    Returns
    -------
    LoopCertificate
        Rows "... (sampled)" (gate False) and the rigorous rows.
    """
    from ..profiles import Profile

    if not isinstance(model, ManipulatorModel):
        raise ValidationError("model", "a ManipulatorModel", model)
    n = model.n_dof
    gamma = V.scalar("gamma", gamma, positive=True)
    if not isinstance(box, ConfigurationBox):
        raise ValidationError("box", "a ConfigurationBox", box)
    if box.n_dof != n:
        raise ValidationError("box", f"a box of {n} joints", box.n_dof)
    rho = model.parameters() if rho is None else V.array("rho", rho, (model.n_params,))
    if not isinstance(stiffness, Profile):
        stiffness = V.array("stiffness", stiffness, (n, n))
    K = MatrixSchedule("stiffness", stiffness, n)
    from .schedule import _span

    t0, t1 = _span(t_span)
    conditions = tuple(conditions)
    for k in conditions:
        if k not in LOOP_KEYS:
            raise ValidationError("conditions", f"a subset of {sorted(LOOP_KEYS)}", k)
    if mu is not None:
        mu = V.scalar("mu", mu, positive=True)
    max_configs = (2000 if n <= 3 else 64) if max_configs is None else \
        V.positive_int("max_configs", max_configs)
    n_time = (400 if n <= 3 else 64) if n_time is None else V.positive_int("n_time", n_time, minimum=2)
    max_boxes = V.positive_int("max_boxes", max_boxes)
    refine = (n <= 3) if refine is None else bool(refine)
    c = 0 if lambda_dot else 1
    variant = "exact" if lambda_dot else "(31)"
    pb = _Problem(model, rho, K, gamma, box, t0, t1, c, 1.0)

    # ---- sampled pass
    Q, how = _sample_configs(box, max_configs)
    if extra_configs is not None:
        ex = V.array("extra_configs", extra_configs, (None, n))
        Q = np.vstack([Q, np.clip(ex, box.q_lo, box.q_hi)])
        how += f", plus {ex.shape[0]} given configurations"
    M, Cl, dM = pb.dynamics(Q)
    lamM = np.linalg.eigvalsh(M)[:, 0]
    if not np.all(lamM > 0):
        raise ValidationError("model", "M(q) positive definite on the box",
                              f"lambda_min(M) = {lamM.min():.3g} at q = {Q[np.argmin(lamM)]}")
    ts, tpid = _sample_times(pb, n_time)
    Kt = np.stack([K.eval(pb.segs[p], [t], 0)[0] for t, p in zip(ts, tpid)])
    notes = []
    if "loop" in conditions:
        if mu is None and c == 0:
            # mu only costs mu M^-1/(4 gamma): spend at most 1 % of the margin at mu = 0
            pb.mu = 0.0
            f0, _ = pb.margins("loop", Kt, M, Cl, dM)
            m0 = float(np.min(f0))
            mu = 0.04 * gamma * m0 * float(np.min(lamM)) if m0 > 0 else 1e-4 * gamma
            notes.append(f"mu = {mu:.4g} kg m^2/s: mu M^-1/(4 gamma) costs at most about 1 % of "
                         "the sampled margin (V only needs one mu > 0)")
        elif mu is None:
            grid = gamma * np.logspace(-4, 4, 17)
            sub_t = np.unique(np.linspace(0, Kt.shape[0] - 1, min(Kt.shape[0], 8)).astype(int))
            sub_q = np.unique(np.linspace(0, Q.shape[0] - 1, min(Q.shape[0], 32)).astype(int))
            best = (-np.inf, grid[0])
            for m_ in grid:
                pb.mu = float(m_)
                f, _ = pb.margins("loop", Kt[sub_t], M[sub_q], Cl[sub_q], dM[sub_q])
                v = float(np.min(f))
                if v > best[0]:
                    best = (v, float(m_))
            mu = best[1]
            notes.append(f"mu = {mu:.4g} kg m^2/s ({mu / gamma:.3g} gamma): the best of 17 values "
                         "gamma 10^-4 .. 10^4 on a subset of the samples (V only needs one)")
        pb.mu = float(mu)
    vn = len(pb.W)
    conds = []
    vtxt = " (exact, with Lambda' e)" if c == 0 else " ((31)-(32), no Lambda' e)"
    names = {k: LOOP_KEYS[k][0].format(variant=vtxt) for k in conditions}
    for key in conditions:
        f, sc = pb.margins(key, Kt, M, Cl, dM)  # (T, Q, V)
        flat = int(np.argmin(f))
        it, iq, iv = np.unravel_index(flat, f.shape)
        per_t = f.reshape(f.shape[0], -1).min(axis=1)
        st = "fail" if f.flat[flat] <= 0 else "pass"
        where = {"q": Q[iq].tolist(), "dq": pb.W[iv].tolist(), "configurations": how,
                 "n_configurations": int(Q.shape[0]), "n_velocity_vertices": vn,
                 "n_times": int(ts.size)}
        note = (f"sampled first pass: {Q.shape[0]} configurations ({how}), {vn} velocity "
                f"vertices, {ts.size} times; nothing between samples is covered")
        if st == "fail":
            note += (f"; violated at t = {ts[it]:.4g} s, q = {np.round(Q[iq], 4).tolist()}, "
                     f"q' = {np.round(pb.W[iv], 4).tolist()}")
        conds.append(ConditionResult(f"{key}-sampled", names[key] + " (sampled)", st,
                                     float(f.flat[flat]), -np.inf, float(ts[it]), st == "fail",
                                     LOOP_KEYS[key][1], note, ts, per_t, where, gate=False))
        # ---- rigorous pass
        if rigorous is not None and key not in rigorous:
            continue
        if pb.enc is None:
            conds.append(ConditionResult(key, names[key], "unknown" if st == "pass" else "fail",
                                         float(f.flat[flat]), -np.inf, float(ts[it]), st == "fail",
                                         LOOP_KEYS[key][1],
                                         f"not certified over the box: {pb.enc_error}", where=where))
            continue
        if not K.bounded:
            conds.append(ConditionResult(key, names[key], "unknown" if st == "pass" else "fail",
                                         float(f.flat[flat]), -np.inf, float(ts[it]), st == "fail",
                                         LOOP_KEYS[key][1], "not certified: K(t) gives no "
                                         "derivative bound", where=where))
            continue
        pb.shift = 0.0
        if st == "fail":  # a violation at a concrete (t, q, q') is already exhibited
            r = {"best": float(f.flat[flat]), "t_best": float(ts[it]), "q_best": Q[iq],
                 "v_best": pb.W[iv], "lower": -np.inf, "status": "fail", "evals": 0,
                 "complete": True}
        else:
            r = _bnb(pb, key, n_t0=n_t0, max_boxes=max_boxes, refine=refine and key == "kd",
                     rtol=rtol)
        if key == "loop":
            r["lower"] = 0.0
            if r["status"] == "pass" and refine:
                # a certified positive lower bound: the sign check of S - m I, m = frac * margin
                for frac in (0.9, 0.5, 0.1):
                    pb.shift = frac * r["best"]
                    rs = _bnb(pb, key, n_t0=n_t0, max_boxes=max_boxes, refine=False, rtol=rtol)
                    r["evals"] += rs["evals"]
                    if rs["status"] == "pass":
                        r["lower"] = pb.shift
                        break
                pb.shift = 0.0
        if key == "kd" and r["status"] == "pass" and not r["lower"] > 0:
            r["lower"] = 0.0  # the sign is certified (Jacobi-scaled), the unscaled bound is not
        if f.flat[flat] < r["best"]:  # the samples are points of the box too
            r.update(best=float(f.flat[flat]), t_best=float(ts[it]), q_best=Q[iq], v_best=pb.W[iv])
            if st == "fail":
                r["status"] = "fail"
        if r["status"] == "pass":
            lowtxt = (f"inf >= {r['lower']:.6g}" if r["lower"] > 0 else
                      "inf > 0 (sign certified by Jacobi-scaled bounds)")
            note = (f"certified over t in [{t0:g}, {t1:g}] s and the whole box "
                    f"({r['evals']} boxes; enclosures of K, M, dM/dq): {lowtxt}")
        elif r["status"] == "fail":
            note = (f"violated at t = {r['t_best']:.6g} s, q = {np.round(r['q_best'], 4).tolist()}, "
                    f"q' = {np.round(r['v_best'], 4).tolist()} (margin {r['best']:.6g})")
        else:
            note = (f"undecided after {r['evals']} boxes (budget max_boxes = {max_boxes}): no "
                    f"violation found (smallest margin {r['best']:.6g}), not certified either; "
                    "a smaller box or a larger budget may decide it")
        wh = {"q": np.asarray(r["q_best"]).tolist() if r["q_best"] is not None else None,
              "dq": np.asarray(r["v_best"]).tolist() if r["v_best"] is not None else None,
              "boxes": r["evals"]}
        conds.append(ConditionResult(key, names[key], r["status"], r["best"],
                                     r["lower"] if r["status"] == "pass" else -np.inf,
                                     r["t_best"], r["status"] in ("pass", "fail"),
                                     LOOP_KEYS[key][1], note, where=wh))
    return LoopCertificate(tuple(conds), gamma, (t0, t1), box, variant, float(pb.mu), tuple(notes))


def informational(cert):
    """A copy of a certificate whose rows do not decide the exit status (``gate=False``)."""
    return replace(cert, conditions=tuple(replace(c, gate=False) for c in cert.conditions))
