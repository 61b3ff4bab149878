r"""Assumptions of the MRAC controller (Theorems 1 and 2), checked before or after a run.

Theorem 1 (``V = 1/2 (s^T M s + rho~^T Gamma rho~)``, ``V' = -s^T K_D s``) needs ``K_D``
continuous and positive definite, ``Gamma`` symmetric positive definite and ``-Lambda``
Hurwitz. With the Theorem 2 gains (27),

.. math::

    \Lambda = \gamma M_g(q)^{-1}, \qquad K_D(t, q, \dot q) = K(t) M_g(q)/\gamma - C_g(q, \dot q),

``Lambda`` is SPD whenever the gain model's ``M_g`` is, but ``K_D`` is *not* always
positive definite: its symmetric part :math:`(K M + M K)/(2\gamma) - (C + C^T)/2` is
indefinite when K(t) is anisotropic and M is not diagonal, and ``C`` grows with the
velocity. Nothing here assumes it; :func:`check_mrac` measures it

- along the desired trajectory (``q = q_d(t)``, ``q' = q_d'(t)``, before the robot moves),
- along a logged run (a :class:`~tvic.simulation.SimulationResult`), or
- over a box of configurations and velocities: ``K_D`` is affine in ``q'`` (``C`` is linear
  in ``q'``), so ``lambda_min(sym K_D)`` is concave in ``q'`` and its minimum over a velocity
  box is at a vertex (exact); the time dependence is certified with the derivative bound of
  K(t) (Weyl); the configurations are sampled on a grid (the model interface gives no bound
  on ``dM/dq``, so between grid points nothing is certified, and the result says so).

:func:`check_theorem2_loop` checks Lemma 1's conditions (3) for the closed loop (31)-(32)
the paper derives, where ``H = M(q)`` and ``D = gamma I + K M / gamma`` depend on q, and the
exact rate condition for that loop (time-varying H, non-symmetric D; see its docstring).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ..models.base import ManipulatorModel
from ._base import ConditionSet, ConditionResult, jsonable, status_from, sym_eig_extremes
from ._bnb import certified_min
from ._kernels import damping_stack, kd_stack
from ._signals import MatrixSchedule, eval_segment, pieces_of

__all__ = ["StabilityWarning", "ConfigurationBox", "MracCertificate", "check_mrac",
           "check_mrac_controller", "warn_theorem1", "check_theorem2_loop", "check_varying_loop"]


from ..errors import StabilityWarning  # noqa: E402  (re-exported)


def _sym(A):
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def _lam(A):
    lo, hi = sym_eig_extremes(A)
    return lo, np.maximum(np.abs(lo), np.abs(hi))


@dataclass(frozen=True)
class ConfigurationBox:
    """A box of configurations and velocities ``q_lo <= q <= q_hi``, ``dq_lo <= dq <= dq_hi``.

    Parameters
    ----------
    q_lo, q_hi : array_like, shape (n,)
        Joint position bounds [rad]; equal bounds fix a joint.
    dq_lo, dq_hi : array_like, shape (n,)
        Joint velocity bounds [rad/s] (only the vertices are needed, see module docstring).
    n_q : int
        Grid points per joint with ``q_lo < q_hi``.
    """

    q_lo: np.ndarray
    q_hi: np.ndarray
    dq_lo: np.ndarray
    dq_hi: np.ndarray
    n_q: int = 9

    def __post_init__(self):
        ql = V.array("q_lo", self.q_lo, (None,))
        n = ql.size
        qh = V.array("q_hi", self.q_hi, (n,))
        dl = V.array("dq_lo", self.dq_lo, (n,))
        dh = V.array("dq_hi", self.dq_hi, (n,))
        if np.any(qh < ql):
            raise ValidationError("q_hi", "q_hi >= q_lo", qh)
        if np.any(dh < dl):
            raise ValidationError("dq_hi", "dq_hi >= dq_lo", dh)
        if n > 12:
            raise ValidationError("q_lo", "at most 12 joints (2^n velocity vertices)", n)
        for k, v in (("q_lo", ql), ("q_hi", qh), ("dq_lo", dl), ("dq_hi", dh)):
            object.__setattr__(self, k, v)
        object.__setattr__(self, "n_q", V.positive_int("n_q", self.n_q, minimum=1))

    @property
    def n_dof(self) -> int:
        return self.q_lo.size

    @classmethod
    def around(cls, task, t_span, *, q_margin=0.1, dq_margin=0.5, dq_scale=1.0,
               n_q: int = 9, n_samples: int = 4001) -> "ConfigurationBox":
        """The box spanned by the desired motion plus margins: ``q`` within ``q_margin`` of
        the range of ``q_d(t)``, ``|q'| <= dq_scale max |q_d'| + dq_margin`` (symmetric).

        The range of ``q_d`` is taken from ``n_samples`` samples over ``t_span`` (the box is
        a stated assumption of the certificates; it need not contain ``q_d`` exactly).

        Parameters
        ----------
        task : ImpedanceTask
        t_span : (float, float)
            [s]
        q_margin : float or array (n,)
            [rad], >= 0.
        dq_margin : float or array (n,)
            [rad/s], >= 0.
        dq_scale : float
            Factor on the largest desired speed (>= 0).
        """
        from ..controllers import ImpedanceTask
        from .schedule import _span

        if not isinstance(task, ImpedanceTask):
            raise ValidationError("task", "an ImpedanceTask", task)
        t0, t1 = _span(t_span)
        n = task.n_dof
        qm = np.broadcast_to(V.array("q_margin", np.atleast_1d(q_margin), (None,)), (n,)) \
            if np.ndim(q_margin) == 0 else V.array("q_margin", q_margin, (n,))
        dm = np.broadcast_to(V.array("dq_margin", np.atleast_1d(dq_margin), (None,)), (n,)) \
            if np.ndim(dq_margin) == 0 else V.array("dq_margin", dq_margin, (n,))
        if np.any(qm < 0) or np.any(dm < 0):
            raise ValidationError("q_margin", "margins >= 0", (q_margin, dq_margin))
        dq_scale = V.scalar("dq_scale", dq_scale, nonneg=True)
        t = np.linspace(t0, t1, V.positive_int("n_samples", n_samples, minimum=2))
        sig = task.trajectory.signal
        segs = np.searchsorted(sig.breaks, t, side="left")
        q = np.stack([eval_segment(sig, s_, [tt], 0)[0] for s_, tt in zip(segs, t)]) \
            if t.size < 50 else np.concatenate([eval_segment(sig, s_, t[segs == s_], 0)
                                               for s_ in np.unique(segs)])
        dq = np.concatenate([eval_segment(sig, s_, t[segs == s_], 1) for s_ in np.unique(segs)])
        vmax = dq_scale * np.max(np.abs(dq), axis=0) + dm
        return cls(np.min(q, axis=0) - qm, np.max(q, axis=0) + qm, -vmax, vmax, n_q)

    def configurations(self) -> np.ndarray:
        """Grid of configurations, shape (N_q, n)."""
        axes = [np.linspace(a, b, self.n_q) if b > a else np.array([a])
                for a, b in zip(self.q_lo, self.q_hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.n_dof)

    def velocity_vertices(self) -> np.ndarray:
        """Vertices of the velocity box (duplicates removed), shape (N_v, n)."""
        axes = [np.unique([a, b]) for a, b in zip(self.dq_lo, self.dq_hi)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.n_dof)


@dataclass(frozen=True, eq=False)
class MracCertificate(ConditionSet):
    """Verdict on Theorem 1's assumptions under the Theorem 2 gains.

    Attributes
    ----------
    conditions : tuple of ConditionResult
        ``kd`` (K_D > 0), ``lambda`` (Lambda SPD), ``Gamma`` (Gamma SPD), ``continuity``.
    mode : str
        "desired", "logged" or "box".
    gamma : float
    notes : tuple of str
    """

    conditions: tuple
    mode: str
    gamma: float
    t_span: tuple
    notes: tuple = ()

    def series(self):
        c = self.condition("kd")
        return [(c.name, c.t, c.values)]

    def to_dict(self) -> dict:
        return jsonable({"kind": "mrac", "mode": self.mode, "gamma": self.gamma,
                         "t_span": list(self.t_span), "passed": self.passed,
                         "conditions": [c.to_dict() for c in self.conditions],
                         "notes": list(self.notes)})


# ---------------------------------------------------------------------------- sampling
def _negative_runs(t, f):
    """Maximal runs of samples with f <= 0, as [(start, end)] [s]."""
    neg = f <= 0
    if not np.any(neg):
        return []
    d = np.diff(neg.astype(np.int8))
    starts = list(np.flatnonzero(d == 1) + 1)
    ends = list(np.flatnonzero(d == -1))
    if neg[0]:
        starts = [0] + starts
    if neg[-1]:
        ends = ends + [neg.size - 1]
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


class _Desired:
    """Samples of the desired trajectory and K(t) on the pieces where both are smooth."""

    def __init__(self, task, t_span, n_samples):
        from .schedule import _span

        self.t0, self.t1 = _span(t_span)
        self.traj = task.trajectory.signal
        self.K = MatrixSchedule("stiffness", task.stiffness, task.n_dof)
        spans = pieces_of(self.t0, self.t1, self.traj.breaks, self.K.breaks)
        self.spans = spans
        mids = np.array([0.5 * (a + b) for a, b in spans])
        self.seg_q = np.searchsorted(self.traj.breaks, mids, side="left")
        self.seg_K = self.K.segments(mids)
        from ._bnb import _initial_grid

        self.t, self.pid, _ = _initial_grid(spans, n_samples)

    def at(self, pid, t, orders=(0, 1)):
        out = [eval_segment(self.traj, self.seg_q[pid], t, o) for o in orders]
        return out

    def K_at(self, pid, t, order=0):
        return self.K.eval(self.seg_K[pid], t, order)


def _mass_coriolis(model, rho, q, dq):
    n = model.n_dof
    m = q.shape[0]
    M = np.empty((m, n, n)); C = np.empty((m, n, n))
    for k in range(m):
        qk = np.ascontiguousarray(q[k]); dqk = np.ascontiguousarray(dq[k])
        M[k] = model.mass_matrix(qk, rho)
        C[k] = model.coriolis(qk, dqk, rho)
    return M, C


def _refine_min(fun, a, b, f_best, t_best):
    """Local bounded refinement of a sampled minimum (golden section via scipy)."""
    from scipy.optimize import minimize_scalar

    if not b > a:
        return f_best, t_best
    r = minimize_scalar(lambda x: float(fun(np.array([x]))[0]), bounds=(a, b), method="bounded",
                        options={"xatol": 1e-9 * max(1.0, abs(b))})
    if r.fun < f_best:
        return float(r.fun), float(r.x)
    return f_best, t_best


def _gamma_row(Gamma, p) -> ConditionResult:
    asym = float(np.max(np.abs(Gamma - Gamma.T))) if Gamma.size else 0.0
    lam = float(np.linalg.eigvalsh(_sym(Gamma))[0])
    name = "Gamma symmetric positive definite (Theorem 1)"
    if asym > 1e-9 * max(1.0, float(np.max(np.abs(Gamma)))):
        return ConditionResult("Gamma", name, "fail", lam, lam, np.nan, True, "model units",
                               f"Gamma is not symmetric (max |G - G^T| = {asym:.3g})")
    st = "pass" if lam > 0 else "fail"
    return ConditionResult("Gamma", name, st, lam, lam, np.nan, True, "model units",
                           f"lambda_min(Gamma) = {lam:.6g}")


def _validate_common(model, gamma, Gamma, gain_rho):
    if not isinstance(model, ManipulatorModel):
        raise ValidationError("model", "a ManipulatorModel", model)
    gamma = V.scalar("gamma", gamma, positive=True)
    p = model.n_params
    if np.ndim(Gamma) == 0:
        Gamma = V.scalar("Gamma", Gamma) * np.eye(p)
    Gamma = V.array("Gamma", Gamma, (p, p))
    if isinstance(gain_rho, str):
        if gain_rho != "estimate":
            raise ValidationError("gain_rho", "None, an array of parameters or 'estimate'", gain_rho)
        rho = "estimate"
    else:
        rho = model.parameters() if gain_rho is None else V.array("gain_rho", gain_rho, (p,))
    return gamma, Gamma, rho


def check_mrac(model, task, gamma, Gamma, gain_rho=None, *, along="desired", t_span=None,
               n_samples: int | None = None, rtol: float = 1e-6, max_evals: int = 400_000,
               mass_floor: float = 1e-2) -> MracCertificate:
    r"""Check Theorem 1's assumptions for the Theorem 2 gains (27).

    Parameters
    ----------
    model : ManipulatorModel
        The model used in the gains (its structure; parameters from ``gain_rho``).
    task : ImpedanceTask, or Profile/array (n, n)
        Desired trajectory and stiffness K(t); a bare stiffness is enough for a box or a
        logged run.
    gamma : float
        Theorem 2 coefficient (> 0).
    Gamma : float or array (p, p)
        Adaptation weight (a float means ``Gamma I``). Its positive definiteness is one of
        the rows (not an input error).
    gain_rho : None, array (p,) or "estimate"
        Parameters of ``M_g``, ``C_g``: None = the model's own (the paper's simulation),
        an array = a nominal guess, "estimate" = the logged ``rho_hat`` with the controller's
        mass floor (logged runs only).
    along : "desired", SimulationResult, ConfigurationBox, or dict with ``t, q, dq, K``
        Where to evaluate ``K_D`` (see module docstring).
    t_span : (float, float)
        Time interval [s] (required for "desired" and a box; a run uses its own samples).
    n_samples : int, optional
        "desired": samples over the span (default one per ms, at least 2001); box: initial
        time samples of the branch and bound (default 400).
    rtol, max_evals
        Accuracy and budget of the box's branch and bound.
    mass_floor : float
        Floor of ``M(rho_hat)`` for ``gain_rho="estimate"`` (as in :class:`~tvic.controllers.MRAC`).

    Returns
    -------
    MracCertificate
        Rows: ``K_D > 0`` (worst margin, time, configuration and velocity there, the runs of
        time where it is indefinite), ``Lambda`` SPD, ``Gamma`` SPD, continuity of ``K_D``
        and of the reference.
    """
    from ..controllers import ImpedanceTask
    from ..profiles import Profile

    gamma, Gamma, rho = _validate_common(model, gamma, Gamma, gain_rho)
    n = model.n_dof
    if isinstance(task, ImpedanceTask):
        if task.n_dof != n:
            raise ValidationError("task", f"{n} joints (the model's)", task.n_dof)
        stiffness = task.stiffness
    else:
        stiffness = task
        task = None
    if not isinstance(stiffness, Profile):
        stiffness = V.array("task", stiffness, (n, n))
    mass_floor = V.scalar("mass_floor", mass_floor, positive=True)
    if isinstance(along, str):
        if along != "desired":
            raise ValidationError("along", "'desired', a SimulationResult, a ConfigurationBox or a dict", along)
        if task is None:
            raise ValidationError("task", "an ImpedanceTask (a trajectory is needed along='desired')", stiffness)
        if isinstance(rho, str):
            raise ValidationError("gain_rho", "parameters (the estimate is only known in a logged run)", rho)
        return _check_desired(model, task, gamma, Gamma, rho, t_span, n_samples)
    if isinstance(along, ConfigurationBox):
        if along.n_dof != n:
            raise ValidationError("along", f"a box of {n} joints", along.n_dof)
        if isinstance(rho, str):
            raise ValidationError("gain_rho", "parameters (the estimate is only known in a logged run)", rho)
        ns = 400 if n_samples is None else V.positive_int("n_samples", n_samples, minimum=2)
        return _check_box(model, stiffness, gamma, Gamma, rho, along, t_span, ns, rtol, max_evals)
    return _check_logged(model, stiffness, gamma, Gamma, rho, along, mass_floor, task)


def _kd_note(t, f, where_desc):
    runs = _negative_runs(t, f)
    frac = float(np.mean(f <= 0)) if f.size else 0.0
    note = where_desc
    if runs:
        shown = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in runs[:6])
        more = f" and {len(runs) - 6} more" if len(runs) > 6 else ""
        note += f"; indefinite on {100 * frac:.1f}% of the samples: {shown}{more} s"
    return note, runs, frac


def _continuity_row(task, K: MatrixSchedule, t0, t1, logged=False) -> ConditionResult:
    name = "K_D continuous: K(t) and the reference without jumps (Theorem 1)"
    problems = []
    worst, tw = 0.0, np.nan
    bk = K.breaks[(K.breaks > t0) & (K.breaks < t1)]
    if bk.size:
        jk = np.linalg.norm(K.jump(bk), 2, axis=(1, 2))
        for b, j in zip(bk, jk):
            if j > 1e-12 * (1 + np.max(np.abs(K.eval(K.segments([b]), [b], 0)))):
                problems.append(f"K jumps by {j:.4g} Nm/rad at t = {b:g} s")
                if j > worst:
                    worst, tw = float(j), float(b)
    if task is not None and not logged:
        sig = task.trajectory.signal
        bq = sig.breaks[(sig.breaks > t0) & (sig.breaks < t1)]
        for b in bq:
            j = int(np.searchsorted(sig.breaks, b, side="left"))
            for order, what, unit in ((0, "q_d", "rad"), (1, "q_d'", "rad/s")):
                dv = eval_segment(sig, j + 1, [b], order)[0] - eval_segment(sig, j, [b], order)[0]
                mag = float(np.max(np.abs(dv)))
                if mag > 1e-12 * (1 + float(np.max(np.abs(eval_segment(sig, j, [b], order))))):
                    problems.append(f"{what} jumps by {mag:.4g} {unit} at t = {b:g} s (s and V jump)")
                    if mag > worst:
                        worst, tw = mag, float(b)
    if not problems:
        return ConditionResult("continuity", name, "pass", 0.0, 0.0, np.nan, True, "",
                               "no jumps in the span" + (" (a run's state is continuous)" if logged else ""))
    return ConditionResult("continuity", name, "fail", -worst, -worst, tw, True, "",
                           "; ".join(problems))


def _lambda_row(lam_min_M, lam_max_M, gamma, t, where_desc, certified=False) -> ConditionResult:
    name = "Lambda = gamma M^-1 symmetric positive definite (-Lambda Hurwitz)"
    if np.any(lam_min_M <= 0):
        i = int(np.argmin(lam_min_M))
        return ConditionResult("lambda", name, "fail", float(lam_min_M[i]), float(lam_min_M[i]),
                               float(t[i]) if t is not None else np.nan, True, "1/s",
                               f"M_g is not positive definite (lambda_min {lam_min_M[i]:.4g})")
    margin = gamma / lam_max_M
    i = int(np.argmin(margin))
    return ConditionResult("lambda", name, "pass", float(margin[i]), float(margin[i]),
                           float(t[i]) if t is not None else np.nan, certified, "1/s",
                           f"lambda_min(Lambda) = gamma / lambda_max(M_g) >= {margin[i]:.6g} ({where_desc})")


def _check_desired(model, task, gamma, Gamma, rho, t_span, n_samples):
    from .schedule import _span

    t0, t1 = _span(t_span)
    if n_samples is None:
        n_samples = max(2001, int(np.ceil((t1 - t0) / 1e-3)) + 1)
    n_samples = V.positive_int("n_samples", n_samples, minimum=2)
    des = _Desired(task, (t0, t1), n_samples)

    def margins(pid, t):
        q, dq = des.at(pid, t)
        M, C = _mass_coriolis(model, rho, q, dq)
        K = des.K_at(pid, t)
        f, _ = _lam(kd_stack(gamma, K, M, C))
        return f, q, dq, M

    f, q, dq, M = margins(des.pid, des.t)
    i = int(np.argmin(f))
    best, tb = float(f[i]), float(des.t[i])
    k = des.pid[i]
    a, b = des.spans[k]
    sel = np.flatnonzero(des.pid == k)
    j = int(np.searchsorted(des.t[sel], tb))
    lo = des.t[sel][max(j - 1, 0)]; hi = des.t[sel][min(j + 1, sel.size - 1)]
    best, tb = _refine_min(lambda x: margins(np.full(x.size, k), x)[0], lo, hi, best, tb)
    qb, dqb = (v[0] for v in des.at(np.array([k]), np.array([tb])))
    h = (t1 - t0) / max(n_samples - 1, 1)
    step = float(np.max(np.abs(np.diff(f)))) if f.size > 1 else 0.0
    note, runs, frac = _kd_note(des.t, f, f"sampled every {h:.3g} s along q_d(t) (+ local "
                                f"refinement); not certified between samples (no bound on dM/dq); "
                                f"largest change between samples {step:.3g}")
    st = "fail" if best <= 0 else "pass"
    kd = ConditionResult("kd", "K_D = K(t) M/gamma - C > 0 (Theorem 1)", st, best, -np.inf, tb,
                         st == "fail", "kg m^2/s", note, des.t, f,
                         {"q": qb.tolist(), "dq": dqb.tolist(),
                          "negative_intervals": runs, "negative_fraction": frac})
    w = np.linalg.eigvalsh(M)
    lam = _lambda_row(w[:, 0], w[:, -1], gamma, des.t, "along q_d(t)")
    cont = _continuity_row(task, des.K, t0, t1)
    return MracCertificate((kd, lam, _gamma_row(Gamma, model.n_params), cont), "desired", gamma,
                           (t0, t1), ("K_D evaluated at q = q_d(t), q' = q_d'(t) (the configuration "
                                      "the robot would have with perfect tracking)",))


def _check_logged(model, stiffness, gamma, Gamma, rho, along, mass_floor, task):
    from ..simulation.result import SimulationResult

    if isinstance(along, SimulationResult):
        sig = along.signals
    elif isinstance(along, dict):
        sig = along
    else:
        raise ValidationError("along", "'desired', a SimulationResult, a ConfigurationBox or a dict", along)
    n = model.n_dof
    t = V.array("along['t']", sig.get("t"), (None,))
    m = t.size
    q = V.array("along['q']", sig.get("q"), (m, n))
    dq = V.array("along['dq']", sig.get("dq"), (m, n))
    if "K" in sig:
        K = V.array("along['K']", sig["K"], (m, n, n))
    else:
        Ks = MatrixSchedule("task", stiffness, n)
        K = Ks.eval(Ks.segments(t), t, 0)
    if m < 1:
        raise ValidationError("along", "at least one sample", m)
    if isinstance(rho, str):
        from ..controllers import laws

        rh = V.array("along['rho_hat']", sig.get("rho_hat"), (m, model.n_params))
        M = np.empty((m, n, n)); C = np.empty((m, n, n))
        for k in range(m):
            Mk = np.ascontiguousarray(model.mass_matrix(q[k], rh[k]))
            laws.shift_to_floor(Mk, mass_floor, np.empty_like(Mk))
            M[k] = Mk
            C[k] = model.coriolis(q[k], dq[k], rh[k])
        desc = "the logged estimate rho_hat (with the mass floor)"
    else:
        M, C = _mass_coriolis(model, rho, q, dq)
        desc = "the given gain parameters"
    f, _ = _lam(kd_stack(gamma, K, M, C))
    i = int(np.argmin(f))
    note, runs, frac = _kd_note(t, f, f"at the {m} logged samples (q, q' of the run), gains from {desc}")
    kd = ConditionResult("kd", "K_D = K(t) M/gamma - C > 0 (Theorem 1)",
                         "fail" if f[i] <= 0 else "pass", float(f[i]), -np.inf, float(t[i]),
                         bool(f[i] <= 0), "kg m^2/s", note, t, f,
                         {"q": q[i].tolist(), "dq": dq[i].tolist(), "negative_intervals": runs,
                          "negative_fraction": frac})
    w = np.linalg.eigvalsh(M)
    lam = _lambda_row(w[:, 0], w[:, -1], gamma, t, "logged samples")
    Ks = MatrixSchedule("task", stiffness, n)
    cont = _continuity_row(None, Ks, float(t[0]), float(t[-1]), logged=True)
    return MracCertificate((kd, lam, _gamma_row(Gamma, model.n_params), cont), "logged", gamma,
                           (float(t[0]), float(t[-1])))


def _check_box(model, stiffness, gamma, Gamma, rho, box, t_span, n_samples, rtol, max_evals):
    from .schedule import _span, _perron

    t0, t1 = _span(t_span)
    n = model.n_dof
    K = MatrixSchedule("task", stiffness, n)
    Q = box.configurations(); W = box.velocity_vertices()
    nq, nv = Q.shape[0], W.shape[0]
    Mq = np.stack([model.mass_matrix(np.ascontiguousarray(qk), rho) for qk in Q])
    Cqv = np.stack([[model.coriolis(np.ascontiguousarray(qk), np.ascontiguousarray(wk), rho)
                     for wk in W] for qk in Q])  # (nq, nv, n, n)
    absM = np.abs(Mq)
    spans = pieces_of(t0, t1, K.breaks)
    segs = K.segments(np.array([0.5 * (a + b) for a, b in spans]))

    def all_margins(pid, t):
        Kt = K.eval(segs[pid], t, 0)  # (m, n, n)
        A = kd_stack(gamma, Kt[:, None, None], Mq[None, :, None], Cqv[None])
        f, s = _lam(A)  # (m, nq, nv)
        return f, s

    def ev(pid, t):
        f, s = all_margins(pid, t)
        return f.reshape(t.size, -1).min(axis=1), s.reshape(t.size, -1).max(axis=1)

    lip = None
    if K.bounded:
        def lip(pid, ta, tb):
            B = K.bound(segs[pid], ta, tb, 1)  # (m, n, n)
            BM = np.matmul(B[:, None], absM[None]) / gamma
            return _perron(BM.reshape(-1, n, n)).reshape(ta.size, nq).max(axis=1)

    r = certified_min(spans, ev, lip, n_init=n_samples, rtol=rtol, max_evals=max_evals, dim=n)
    kb = next(k for k, (a, b) in enumerate(spans) if a <= r.t_best <= b)
    f, _ = all_margins(np.array([kb]), np.array([r.t_best]))
    iq, iv = np.unravel_index(int(np.argmin(f[0])), f[0].shape)
    status = status_from(r.lower, r.best, r.bounded, r.complete)
    desc = (f"box: {nq} configurations (grid, NOT certified between them: no bound on dM/dq), "
            f"{nv} velocity vertices (exact: K_D affine in q'), time "
            + ("certified by the derivative bound of K(t)" if r.bounded else "sampled (K gives no bound)"))
    if status == "pass":
        desc += f"; inf over t >= {r.lower:.6g} on the grid"
    from ._bnb import _initial_grid

    tu, pu, _ = _initial_grid(spans, n_samples)  # uniform grid: where and how often
    note, runs, frac = _kd_note(tu, ev(pu, tu)[0], desc)
    kd = ConditionResult("kd", "K_D = K(t) M/gamma - C > 0 (Theorem 1)", status, r.best, r.lower,
                         r.t_best, status == "fail", "kg m^2/s", note, r.t, r.f,
                         {"q": Q[iq].tolist(), "dq": W[iv].tolist(), "negative_intervals": runs,
                          "negative_fraction": frac, "n_configurations": int(nq),
                          "n_velocity_vertices": int(nv)})
    w = np.linalg.eigvalsh(Mq)
    lam = _lambda_row(w[:, 0], w[:, -1], gamma, None, "box configuration grid")
    cont = _continuity_row(None, K, t0, t1, logged=True)
    return MracCertificate((kd, lam, _gamma_row(Gamma, model.n_params), cont), "box", gamma, (t0, t1))


def check_mrac_controller(controller, task, **kw) -> MracCertificate:
    """:func:`check_mrac` with gamma, Gamma and the gain parameters of an
    :class:`~tvic.controllers.MRAC` controller (estimate-based gains need a logged run)."""
    from ..controllers import MRAC

    if not isinstance(controller, MRAC):
        raise ValidationError("controller", "an MRAC controller", controller)
    rho = "estimate" if controller.gain_rho is None else controller.gain_rho
    kw.setdefault("mass_floor", controller.mass_floor)
    return check_mrac(controller.model, task, controller.gamma, controller.Gamma, rho, **kw)


def warn_theorem1(model, task, gamma, Gamma, gain_rho=None, *, t_span, along="desired",
                  stacklevel: int = 2, **kw) -> MracCertificate:
    """Pre-run check: warn (:class:`StabilityWarning`) when the paper's gain selection (27)
    violates Theorem 1 for this K(t) and robot; returns the :class:`MracCertificate`.

    Arguments as in :func:`check_mrac` (``along="desired"`` by default: before the robot moves).
    """
    cert = check_mrac(model, task, gamma, Gamma, gain_rho, along=along, t_span=t_span, **kw)
    bad = [c for c in cert.conditions if not c.passed]
    if bad:
        parts = []
        for c in bad:
            if c.key == "kd":
                frac = c.where.get("negative_fraction", 0.0)
                parts.append(f"K_D = K(t) M/gamma - C is not positive definite: worst "
                             f"lambda_min(sym K_D) = {c.margin:.4g} at t = {c.worst_time:.4g} s "
                             f"(indefinite on {100 * frac:.1f}% of the samples); V of Theorem 1 "
                             "can rise there")
            else:
                parts.append(f"{c.name}: {c.note}")
        warnings.warn("Theorem 1's assumptions fail for this schedule and robot ("
                      f"{cert.mode}, t in [{cert.t_span[0]:g}, {cert.t_span[1]:g}] s): "
                      + "; ".join(parts), StabilityWarning, stacklevel=stacklevel)
    return cert


# ---------------------------------------------------------------------------- (3) for (31)
def _loop_matrices(K, Kd, D, Dd, H, Hd, alpha):
    """Margin matrices of ``H e'' + D e' + K e = 0`` with H = H(t) and any K, D (stacks):
    (3a), (3b), (3c) with H frozen, and minus the matrix of V' (see :func:`check_varying_loop`)."""
    Ks, Kds, Ds, Dds = _sym(K), _sym(Kd), _sym(D), _sym(Dd)
    Ka = 0.5 * (K - np.swapaxes(K, -1, -2))
    Da = 0.5 * (D - np.swapaxes(D, -1, -2))
    a3 = Ks + alpha * Ds - alpha ** 2 * H
    b3 = Ds - alpha * H
    c3 = 2 * alpha * Ks - Kds - alpha * Dds
    top = -(Kds + alpha * Dds - 2 * alpha * Ks) / 2
    N = Ka - alpha * Da + alpha * Hd
    bot = -(alpha * H - Ds + Hd / 2)
    Q = np.concatenate([np.concatenate([top, -N / 2], -1),
                        np.concatenate([-np.swapaxes(N, -1, -2) / 2, bot], -1)], -2)
    return a3, b3, c3, Q


def check_varying_loop(model, task, alpha=None, *, H=None, H_rho=None, damping_gamma=None,
                       damping_rho=None, along="desired", t_span=None, n_samples=None):
    r"""Conditions (3) and the exact decrease of Remark 1's V for a target impedance whose
    inertia and damping depend on the configuration.

    Loop (with ``rho~ = 0``, ``tau_e = 0``): ``H e'' + D e' + K(t) e = 0`` where

    - ``H = M(q; H_rho)`` (``H=None``; Remark 5 and Theorem 2) or a constant SPD matrix;
    - ``D = gamma I + K(t) M(q; damping_rho) / gamma`` (32) when ``damping_gamma`` is set,
      otherwise the task's damping profile D(t).

    Rows:

    1. (3a*), (3b*), (3c*): conditions (3) with H frozen at each instant,
       ``D' = (K' M + K M') / gamma`` for (32), ``M' = C + C^T``.
    2. "rate": the exact requirement for
       ``V = 1/2 z^T H z + 1/2 e^T beta e`` (``z = e' + alpha e``,
       ``beta = sym(K + alpha D - alpha^2 H)``) to decrease. Differentiating along the loop, with
       symmetric and skew parts ``X_s``, ``X_a``,

       .. math::

           \dot V = \dot e^T(\alpha H - D_s + \tfrac12\dot H)\dot e
                    + e^T(K_a - \alpha D_a + \alpha\dot H)\dot e
                    + \tfrac12 e^T(\dot K_s + \alpha\dot D_s - 2\alpha K_s) e ,

       a quadratic form in ``(e, e')`` whose matrix must be negative definite. It reduces to
       (3b), (3c) when H is constant and K, D symmetric. The matrix mixes units (rows of e
       and e'); its sign is what matters.
    3. "sym": D symmetric (Lemma 1 assumes it).

    The configuration is sampled along the desired trajectory (``along="desired"``; ``q' =
    q_d'``) or a logged run (a SimulationResult); nothing is certified between samples (the
    model interface gives no bound on ``dM/dq``).

    Parameters
    ----------
    model : ManipulatorModel
    task : ImpedanceTask
    alpha : float, optional
        None: the alpha (on a log grid 1e-3..1e3 1/s) at which all rows hold at the largest
        share of the samples.
    H : array (n, n), optional
        Constant SPD target inertia; None means ``M(q; H_rho)``.
    H_rho, damping_rho : array (p,), optional
        Parameters of the inertia matrices (default the model's own).
    damping_gamma : float, optional
        Use the damping (32) with this gamma.
    along, t_span, n_samples
        As in :func:`check_mrac`.

    Returns
    -------
    ScheduleCertificate
    """
    from ..controllers import ImpedanceTask
    from ..simulation.result import SimulationResult
    from .schedule import ScheduleCertificate, _span

    if not isinstance(model, ManipulatorModel):
        raise ValidationError("model", "a ManipulatorModel", model)
    if not isinstance(task, ImpedanceTask):
        raise ValidationError("task", "an ImpedanceTask", task)
    n, p = model.n_dof, model.n_params
    H_rho = model.parameters() if H_rho is None else V.array("H_rho", H_rho, (p,))
    damping_rho = model.parameters() if damping_rho is None else V.array("damping_rho", damping_rho, (p,))
    if H is not None:
        H = V.spd("H", H, n)
    if damping_gamma is not None:
        damping_gamma = V.scalar("damping_gamma", damping_gamma, positive=True)
    elif task.damping is None:
        raise ValidationError("task.damping", "a damping profile D(t) (or damping_gamma)", None)
    if isinstance(along, SimulationResult):
        t = V.array("along.t", along.signals.get("t"), (None,))
        q = V.array("along.q", along.signals.get("q"), (t.size, n))
        dq = V.array("along.dq", along.signals.get("dq"), (t.size, n))
        Ks = MatrixSchedule("stiffness", task.stiffness, n)
        sk = Ks.segments(t)
        K, Kd = Ks.eval(sk, t, 0), Ks.eval(sk, t, 1)
        where = f"the {t.size} samples of the run"
        t0, t1 = float(t[0]), float(t[-1])
        if task.damping is not None:
            Dp = MatrixSchedule("damping", task.damping, n)
            sd = Dp.segments(t)
            Dprof, Ddprof = Dp.eval(sd, t, 0), Dp.eval(sd, t, 1)
    elif isinstance(along, str) and along == "desired":
        t0, t1 = _span(t_span)
        ns = max(2001, int(np.ceil((t1 - t0) / 1e-3)) + 1) if n_samples is None else \
            V.positive_int("n_samples", n_samples, minimum=2)
        des = _Desired(task, (t0, t1), ns)
        t = des.t
        q, dq = des.at(des.pid, t)
        K = des.K_at(des.pid, t, 0); Kd = des.K_at(des.pid, t, 1)
        where = f"{t.size} samples along q_d(t)"
        if task.damping is not None:
            Dp = MatrixSchedule("damping", task.damping, n)
            sd = Dp.segments(t)
            Dprof, Ddprof = Dp.eval(sd, t, 0), Dp.eval(sd, t, 1)
    else:
        raise ValidationError("along", "'desired' or a SimulationResult", along)
    MH, CH = _mass_coriolis(model, H_rho, q, dq)
    if H is None:
        Hm, Hd = MH, CH + np.swapaxes(CH, -1, -2)
        h_desc = "H = M(q)"
    else:
        Hm, Hd = np.broadcast_to(H, MH.shape), np.zeros_like(MH)
        h_desc = "H constant"
    if damping_gamma is not None:
        Md, Cd = (MH, CH) if np.array_equal(damping_rho, H_rho) else _mass_coriolis(model, damping_rho, q, dq)
        Mdd = Cd + np.swapaxes(Cd, -1, -2)
        g = damping_gamma
        D = damping_stack(g, K, Md)
        # D' = (K' M + K M')/gamma, through (32): (gamma I + K' M/gamma) + (gamma I + K M'/gamma) - 2 gamma I
        Dd = damping_stack(g, Kd, Md) + damping_stack(g, K, Mdd) - 2 * g * np.eye(n)
        d_desc = "D = gamma I + K M/gamma"
    else:
        D, Dd = Dprof, Ddprof
        d_desc = "D(t) from the task"
    if not np.all(np.linalg.eigvalsh(_sym(Hm))[:, 0] > 0):
        i = int(np.argmin(np.linalg.eigvalsh(_sym(Hm))[:, 0]))
        row = ConditionResult("H", "H symmetric positive definite (Lemma 1)", "fail",
                              float(np.linalg.eigvalsh(_sym(Hm[i]))[0]), -np.inf, float(t[i]), True,
                              "kg m^2", f"{h_desc} with the given parameters is not positive "
                              "definite: the target impedance (2) is not defined")
        return ScheduleCertificate(float("nan") if alpha is None else float(alpha), (t0, t1), (row,))
    notes = [f"{h_desc}, {d_desc}, evaluated at {where}; not certified between samples (the "
             "model gives no bound on dM/dq); rho~ = 0, tau_e = 0 (the ideal loop of Lemma 1)"]
    if alpha is None:
        grid = np.geomspace(1e-3, 1e3, 121)
        sub = slice(None, None, max(1, t.size // 2000))
        args = (K[sub], Kd[sub], D[sub], Dd[sub], Hm[sub], Hd[sub])
        best, alpha = (-1.0, -np.inf), 1.0
        for a in grid:
            lam = [np.linalg.eigvalsh(X) for X in _loop_matrices(*args, a)]
            ok = np.all([w[:, 0] > 0 for w in lam], axis=0)
            rel = min(float(np.min(w[:, 0] / (np.max(np.abs(w), axis=1) + 1e-300))) for w in lam)
            score = (float(np.mean(ok)), rel)
            if score > best:
                best, alpha = score, float(a)
        notes.append(f"alpha = {alpha:.4g} 1/s: all four conditions hold at {100 * best[0]:.1f}% "
                     "of the samples, the most on a grid of 121 values in [1e-3, 1e3] 1/s "
                     "(ties broken by the smallest relative margin)")
    else:
        alpha = V.scalar("alpha", alpha, positive=True)
    vals = [np.linalg.eigvalsh(X)[:, 0] for X in _loop_matrices(K, Kd, D, Dd, Hm, Hd, alpha)]
    hs = "M(q)" if H is None else "H"
    keys = [("3a*", f"(3a) with H = {hs}: K + alpha D - alpha^2 H > 0", "Nm/rad"),
            ("3b*", f"(3b) with H = {hs}: -D + alpha H < 0", "Nm s/rad"),
            ("3c*", f"(3c) with H = {hs}: K' + alpha D' - 2 alpha K < 0", "Nm/(rad s)"),
            ("rate", "V' < 0: exact rate condition (time-varying H, skew D)", "mixed")]
    conds = []
    for (key, name, unit), f in zip(keys, vals):
        i = int(np.argmin(f))
        note, runs, frac = _kd_note(t, f, f"sampled ({where})")
        conds.append(ConditionResult(key, name, "fail" if f[i] <= 0 else "pass", float(f[i]),
                                     -np.inf, float(t[i]), bool(f[i] <= 0), unit, note, t, f,
                                     {"negative_intervals": runs, "negative_fraction": frac}))
    skew = np.linalg.norm(0.5 * (D - np.swapaxes(D, 1, 2)), 2, axis=(1, 2))
    i = int(np.argmax(skew))
    sym_ok = skew[i] <= 1e-12 * (1 + np.linalg.norm(D[i], 2))
    conds.append(ConditionResult("sym", f"{d_desc} symmetric (Lemma 1)",
                                 "pass" if sym_ok else "fail", -float(skew[i]), -float(skew[i]),
                                 float(t[i]), not sym_ok, "Nm s/rad",
                                 "symmetric at every sample" if sym_ok else
                                 f"skew part up to {skew[i]:.4g} (t = {t[i]:.4g} s)"
                                 + (": K M is not symmetric for anisotropic K and non-diagonal M"
                                    if damping_gamma is not None else "")))
    return ScheduleCertificate(float(alpha), (t0, t1), tuple(conds), None, tuple(notes))


def check_theorem2_loop(model, task, gamma, alpha=None, *, along="desired", t_span=None,
                        rho=None, n_samples: int | None = None):
    r"""Conditions (3) for the paper's MRAC closed loop (31)-(32), which depend on q.

    The loop is ``M(q) e'' + D e' + K(t) e = Y rho~`` with ``D = gamma I + K(t) M(q)/gamma``;
    the end of Theorem 2's proof applies Lemma 1 to it with ``H = M(q)``, which is neither
    constant nor, with D, symmetric. This is :func:`check_varying_loop` with ``H = M(q; rho)``
    and the damping (32) (rows 3a*, 3b*, 3c*, the exact rate condition, D symmetric), with
    ``rho~ = 0``. ``rho``: the model's parameters (default its own, the true ones).
    """
    gamma = V.scalar("gamma", gamma, positive=True)
    if rho is not None and not isinstance(model, ManipulatorModel):
        raise ValidationError("model", "a ManipulatorModel", model)
    return check_varying_loop(model, task, alpha, H=None, H_rho=rho, damping_gamma=gamma,
                              damping_rho=rho, along=along, t_span=t_span, n_samples=n_samples)
