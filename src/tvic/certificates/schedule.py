r"""State-independent stability conditions (3) of Lemma 1 (Kronander-Billard) for a
time-varying impedance schedule ``H e'' + D(t) e' + K(t) e = tau_e`` (2).

For a constant SPD ``H``, symmetric ``K(t)``, ``D(t)`` and some ``alpha > 0``:

.. math::

    \text{(3a)}\ K + \alpha D - \alpha^2 H \succ 0, \qquad
    \text{(3b)}\ -D + \alpha H \prec 0, \qquad
    \text{(3c)}\ \dot K + \alpha \dot D - 2\alpha K \prec 0, \quad \|\dot K\| \le \Omega .

With Remark 1's :math:`V = \tfrac12 z^T H z + \tfrac12 e^T\beta e`, :math:`z = \dot e + \alpha e`,
:math:`\beta = K + \alpha D - \alpha^2 H`, one finds along (2) with :math:`\tau_e = 0`

.. math::

    \dot V = \dot e^T(\alpha H - D)\dot e + \tfrac12 e^T(\dot K + \alpha\dot D - 2\alpha K) e ,

so (3a) makes V positive definite and (3b), (3c) make its derivative negative definite.
A jump of the schedule at a breakpoint changes V by :math:`\tfrac12 e^T \Delta\beta e`; it
is harmless exactly when :math:`\Delta K + \alpha \Delta D \preceq 0` (checked with (3c)).

Margins are :math:`\lambda_{\min}` of the symmetric part of ``K + alpha D - alpha^2 H``,
``D - alpha H`` and ``2 alpha K - K' - alpha D'`` respectively (> 0 holds), certified over
the whole interval by :func:`tvic.certificates._bnb.certified_min`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ._base import ConditionSet, ConditionResult, jsonable, status_from, sym_eig_extremes
from ._bnb import EPS, _initial_grid, certified_min
from ._signals import MatrixSchedule, pieces_of

__all__ = [
    "ScheduleCertificate", "AlphaInterval", "MinimalDamping", "RateRepair",
    "check_schedule", "alpha_interval", "simple_damping", "minimal_damping", "repair_rate",
    "CONDITION_NAMES",
]

CONDITION_NAMES = {
    "3a": "(3a) K + alpha D - alpha^2 H > 0",
    "3b": "(3b) -D + alpha H < 0",
    "3c": "(3c) K' + alpha D' - 2 alpha K < 0",
    "sym": "K(t), D(t) symmetric (Lemma 1)",
    "omega": "Omega = sup ||K'(t)||_2 bounded",
}
UNITS = {"3a": "Nm/rad", "3b": "Nm s/rad", "3c": "Nm/(rad s)", "sym": "Nm/rad", "omega": "Nm/(rad s)"}


# ---------------------------------------------------------------------------- helpers
def _sym(A):
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def _lam_min(A):
    """(lambda_min(sym A), max |eigenvalue|) for a stack (m, n, n)."""
    lo, hi = sym_eig_extremes(A)
    return lo, np.maximum(np.abs(lo), np.abs(hi))


def _perron(B):
    """Bound of ``||sym X||_2`` for any X with ``|X| <= B`` entrywise: ``lambda_max(sym B)``
    (B nonnegative, stack)."""
    return sym_eig_extremes(B)[1]


def _span(t_span):
    if t_span is None:
        raise ValidationError("t_span", "a finite interval (t0, t1) with t0 < t1 [s]", None)
    try:
        t0, t1 = t_span
    except (TypeError, ValueError):
        raise ValidationError("t_span", "a pair (t0, t1)", t_span) from None
    t0 = V.scalar("t_span[0]", t0)
    t1 = V.scalar("t_span[1]", t1)
    if not t1 > t0:
        raise ValidationError("t_span", "t0 < t1", (t0, t1))
    return t0, t1


class _Problem:
    """Validated (H, K, D) and the pieces of the time span where both are smooth."""

    def __init__(self, H, K, D, t_span, *, require_D=True):
        self.H = V.spd("H", H)
        n = self.H.shape[0]
        self.n = n
        self.K = MatrixSchedule("K", K, n)
        self.D = MatrixSchedule("D", np.zeros((n, n)) if D is None else D, n)
        self.t0, self.t1 = _span(t_span)
        self.pieces = []
        for a, b in pieces_of(self.t0, self.t1, self.K.breaks, self.D.breaks):
            m = 0.5 * (a + b)
            self.pieces.append((a, b, (self.K.segment(m), self.D.segment(m))))
        self.spans = [(a, b) for a, b, _ in self.pieces]
        self.segK = np.array([c[0] for _, _, c in self.pieces], dtype=np.int64)
        self.segD = np.array([c[1] for _, _, c in self.pieces], dtype=np.int64)

    @property
    def bounded(self):
        return self.K.bounded and self.D.bounded

    def interior_breaks(self):
        b = np.unique(np.concatenate([self.K.breaks, self.D.breaks, np.zeros(0)]))
        return b[(b > self.t0) & (b < self.t1)]


def _condition_fns(p: _Problem, key: str, alpha: float):
    """``(evaluate, lipschitz)`` for condition ``key`` at ``alpha`` (see certified_min)."""
    H, K, D = p.H, p.K, p.D
    a = float(alpha)
    sK, sD = p.segK, p.segD
    if key == "3a":
        def ev(pid, t):
            return _lam_min(K.eval(sK[pid], t, 0) + a * D.eval(sD[pid], t, 0) - a * a * H)

        def lip(pid, ta, tb):
            return _perron(K.bound(sK[pid], ta, tb, 1) + a * D.bound(sD[pid], ta, tb, 1))
    elif key == "3b":
        def ev(pid, t):
            return _lam_min(D.eval(sD[pid], t, 0) - a * H)

        def lip(pid, ta, tb):
            return _perron(D.bound(sD[pid], ta, tb, 1))
    elif key == "3c":
        def ev(pid, t):
            sk, sd = sK[pid], sD[pid]
            return _lam_min(2 * a * K.eval(sk, t, 0) - K.eval(sk, t, 1) - a * D.eval(sd, t, 1))

        def lip(pid, ta, tb):
            sk, sd = sK[pid], sD[pid]
            return _perron(2 * a * K.bound(sk, ta, tb, 1) + K.bound(sk, ta, tb, 2)
                           + a * D.bound(sd, ta, tb, 2))
    else:  # pragma: no cover - internal
        raise KeyError(key)
    return ev, (lip if p.bounded else None)


def _jumps(p: _Problem, alpha: float):
    """Breakpoints inside the span where ``Delta K + alpha Delta D`` has a positive eigenvalue."""
    b = p.interior_breaks()
    if b.size == 0:
        return []
    jump = _sym(p.K.jump(b) + alpha * p.D.jump(b))
    lam = np.linalg.eigvalsh(jump)[:, -1]
    Kb = p.K.eval(p.K.segments(b), b, 0); Db = p.D.eval(p.D.segments(b), b, 0)
    scale = np.max(np.abs(Kb), axis=(1, 2)) + alpha * np.max(np.abs(Db), axis=(1, 2)) + 1.0
    bad = lam > 64 * EPS * scale
    return [{"time": float(t), "lambda_max": float(v)} for t, v in zip(b[bad], lam[bad])]


def _condition(p: _Problem, key: str, alpha: float, *, n_samples, rtol, max_evals) -> ConditionResult:
    ev, lip = _condition_fns(p, key, alpha)
    r = certified_min(p.spans, ev, lip, n_init=n_samples, rtol=rtol, max_evals=max_evals,
                      dim=p.n)
    status = status_from(r.lower, r.best, r.bounded, r.complete)
    if not r.bounded:
        which = [s.name for s in (p.K, p.D) if not s.bounded]
        note = (f"sampled only ({r.evals} samples): {', '.join(which)} gives no derivative "
                "bound, so nothing is certified between samples")
    elif status == "pass":
        note = f"certified on [{p.t0:g}, {p.t1:g}] s: inf >= {r.lower:.6g} ({r.evals} evaluations)"
    elif status == "fail":
        note = f"violated at t = {r.t_best:.6g} s (margin {r.best:.6g})"
    else:
        note = (f"undecided: the infimum lies in [{r.lower:.4g}, {r.best:.4g}]"
                + ("" if r.complete else f"; evaluation budget ({max_evals}) exhausted"))
    certified = status == "fail" or (r.bounded and status == "pass")
    res = ConditionResult(key, CONDITION_NAMES[key], status, r.best, r.lower, r.t_best,
                          certified, UNITS[key], note, r.t, r.f)
    return res


def _with_jumps(res: ConditionResult, jumps) -> ConditionResult:
    if not jumps:
        return res
    worst = max(jumps, key=lambda j: j["lambda_max"])
    note = (f"upward jump of K + alpha D at t = {worst['time']:g} s (largest eigenvalue "
            f"{worst['lambda_max']:.6g} Nm/rad): K' + alpha D' has an impulse there, V jumps up")
    if res.status == "fail" and res.margin < 0:
        note = res.note + "; " + note
    return ConditionResult(res.key, res.name, "fail", -np.inf, -np.inf, worst["time"], True,
                           res.units, note, res.t, res.values, {"jumps": jumps})


def _symmetry(p: _Problem, n_samples: int) -> ConditionResult:
    """Lemma 1 assumes symmetric K and D (their skew parts add cross terms to V')."""
    def structurally_symmetric(S):
        if not S.bounded:
            return None
        n = S.n
        idx = np.arange(n * n).reshape(n, n)
        return (np.array_equal(S.sig.poly[:, idx], S.sig.poly[:, idx.T])
                and np.array_equal(S.sig.sins[:, idx], S.sig.sins[:, idx.T]))
    ok = [structurally_symmetric(S) for S in (p.K, p.D)]
    if all(o is True for o in ok):
        return ConditionResult("sym", CONDITION_NAMES["sym"], "pass", 0.0, 0.0, np.nan, True,
                               UNITS["sym"], "exactly symmetric (identical coefficients)")
    worst, tw = 0.0, np.nan
    t, pid, _ = _initial_grid(p.spans, n_samples)
    for S, seg in ((p.K, p.segK), (p.D, p.segD)):
        X = S.eval(seg[pid], t, 0)
        skew = np.linalg.norm(0.5 * (X - np.swapaxes(X, 1, 2)), 2, axis=(1, 2))
        rel = skew / (np.linalg.norm(X, 2, axis=(1, 2)) + 1.0)
        i = int(np.argmax(rel))
        if skew[i] > worst and rel[i] > 1e-12:
            worst, tw = float(skew[i]), float(t[i])
    if worst == 0.0:
        return ConditionResult("sym", CONDITION_NAMES["sym"], "pass", 0.0, 0.0, np.nan, False,
                               UNITS["sym"], "symmetric at every sample")
    return ConditionResult("sym", CONDITION_NAMES["sym"], "fail", -worst, -worst, tw, True,
                           UNITS["sym"],
                           f"skew part of norm {worst:.4g} at t = {tw:.6g} s: conditions (3) on "
                           "the symmetric parts do not imply V' < 0 (cross terms e^T skew e')")


def _omega(p: _Problem, *, n_samples, rtol, max_evals) -> ConditionResult:
    K = p.K

    def ev(pid, t):
        nrm = np.linalg.norm(K.eval(p.segK[pid], t, 1), 2, axis=(1, 2))
        return -nrm, nrm

    def lip(pid, ta, tb):
        return np.linalg.norm(K.bound(p.segK[pid], ta, tb, 2), 2, axis=(1, 2))

    r = certified_min(p.spans, ev, lip if K.bounded else None, n_init=n_samples, rtol=rtol,
                      max_evals=max_evals, decide_sign=False, dim=p.n)
    if K.bounded:
        note = f"Omega in [{-r.best:.6g}, {-r.lower:.6g}] (sampled max, certified bound)"
        status = "pass"
    else:
        note = f"sampled max {-r.best:.6g}; K gives no derivative bound"
        status = "unknown"
    return ConditionResult("omega", CONDITION_NAMES["omega"], status, -r.best, -r.lower,
                           r.t_best, K.bounded, UNITS["omega"], note, r.t, -r.f)


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class ScheduleCertificate(ConditionSet):
    """Verdict on conditions (3) for one ``alpha`` over ``t_span``.

    Attributes
    ----------
    alpha : float
        The alpha of (3) [1/s].
    t_span : tuple of float
        The interval [s] the verdict covers.
    conditions : tuple of ConditionResult
        ``(3a), (3b), (3c)``, then symmetry of K and D, then Omega.
    alpha_interval : AlphaInterval or None
        Set when ``alpha`` was chosen automatically.
    notes : tuple of str
    """

    alpha: float
    t_span: tuple
    conditions: tuple
    alpha_interval: "AlphaInterval | None" = None
    notes: tuple = ()

    @property
    def Omega(self) -> float:
        """Sampled ``sup ||K'(t)||_2`` [Nm/(rad s)] (NaN if not computed)."""
        try:
            return float(self.condition("omega").margin)
        except KeyError:
            return float("nan")

    @property
    def Omega_bound(self) -> float:
        """Certified upper bound on ``sup ||K'(t)||_2`` (NaN if not computed)."""
        try:
            return float(self.condition("omega").lower_bound)
        except KeyError:
            return float("nan")

    @property
    def certified(self) -> bool:
        return all(c.certified for c in self.conditions)

    def series(self):
        """``[(name, t, margin)]`` of the time-dependent conditions (for plots)."""
        return [(c.name, c.t, c.values) for c in self.conditions
                if c.key not in ("sym", "omega") and c.t.size > 1]

    def to_dict(self) -> dict:
        return jsonable({
            "kind": "schedule", "alpha": self.alpha, "t_span": list(self.t_span),
            "passed": self.passed, "certified": self.certified,
            "conditions": [c.to_dict() for c in self.conditions],
            "alpha_interval": None if self.alpha_interval is None else self.alpha_interval.to_dict(),
            "notes": list(self.notes),
        })


def check_schedule(H, K, D, alpha=None, t_span=None, *, n_samples: int = 400,
                   rtol: float = 1e-6, max_evals: int = 200_000) -> ScheduleCertificate:
    r"""Certify Lemma 1's conditions (3) for ``H``, ``K(t)``, ``D(t)`` over ``t_span``.

    Parameters
    ----------
    H : array_like, shape (n, n)
        Constant target inertia [kg m^2], symmetric positive definite.
    K, D : Profile or array_like, shape (n, n)
        Stiffness [Nm/rad] and damping [Nm s/rad] schedules. tvic Profiles (and constant
        arrays) give rigorous derivative bounds; any other object with
        ``evaluate(t) -> (value, first, second derivative)`` is checked at samples only and
        the result says so (``certified=False``).
    alpha : float, optional
        The alpha of (3) [1/s]. None: the middle of the certified inner part of
        :func:`alpha_interval` (or of its outer estimate if nothing could be certified; the
        certificate then fails and says why).
    t_span : (float, float)
        The interval [s]; the verdict covers every t in it, not only samples.
    n_samples : int
        Initial uniform samples over the span (breakpoints are always included, with both
        one-sided limits).
    rtol : float
        Relative accuracy of the reported worst margins.
    max_evals : int
        Evaluation budget per condition.

    Returns
    -------
    ScheduleCertificate
        One :class:`ConditionResult` per inequality: worst margin (smallest eigenvalue of
        the symmetric part), its time, a certified lower bound for the whole interval and
        pass/fail/unknown; plus symmetry of K, D and ``Omega = sup ||K'(t)||_2``.

    Raises
    ------
    ValidationError
        Non-SPD or non-finite ``H``, shapes that disagree, a bad ``t_span`` or ``alpha``.
    """
    p = _Problem(H, K, D, t_span)
    n_samples = V.positive_int("n_samples", n_samples, minimum=2)
    max_evals = V.positive_int("max_evals", max_evals, minimum=n_samples)
    rtol = V.scalar("rtol", rtol, positive=True)
    notes = []
    interval = None
    if alpha is None:
        interval = _alpha_interval(p, n_samples=n_samples, rtol=rtol, max_evals=max_evals)
        alpha = interval.choice()
        notes.append(f"alpha chosen automatically: {alpha:.6g} 1/s ({interval.describe()})")
    else:
        alpha = V.scalar("alpha", alpha, positive=True)
    conds = [_condition(p, k, alpha, n_samples=n_samples, rtol=rtol, max_evals=max_evals)
             for k in ("3a", "3b", "3c")]
    conds[2] = _with_jumps(conds[2], _jumps(p, alpha))
    conds.append(_symmetry(p, n_samples))
    conds.append(_omega(p, n_samples=n_samples, rtol=rtol, max_evals=max_evals))
    return ScheduleCertificate(float(alpha), (p.t0, p.t1), tuple(conds), interval, tuple(notes))


# ---------------------------------------------------------------------------- alpha set
@dataclass(frozen=True)
class AlphaInterval:
    r"""The set of alpha for which (3) holds on the whole span.

    For fixed t every condition's set of feasible alpha is an interval
    (:math:`\lambda_{\min}` of ``K + alpha D - alpha^2 H`` is concave in alpha because H is
    positive definite; the other two matrices are affine in alpha), so the set over all t is
    an interval too: never a union. Its end points are estimated from per-sample exact
    intervals (each sample is exact evidence, so ``(lo, hi)`` contains the true set up to
    the refinement near the binding times), and an inner interval ``inner`` is certified by
    running :func:`check_schedule` at both of its ends (by convexity it then holds in
    between).

    Attributes
    ----------
    lo, hi : float
        Estimated open end points [1/s]; every alpha outside ``(lo, hi)`` fails at a sample.
    inner : tuple of float or None
        ``[a1, a2]`` certified to satisfy (3) on the whole span (None: nothing certified).
    empty : bool
        No alpha works (exhibited at samples).
    binding_lo, binding_hi : tuple
        ``(condition key, time [s])`` that sets each end.
    note : str
    """

    lo: float
    hi: float
    inner: tuple | None
    empty: bool
    binding_lo: tuple
    binding_hi: tuple
    note: str = ""

    @property
    def certified(self) -> bool:
        return self.inner is not None

    def contains(self, alpha: float):
        """True (certified), False (a sample violates (3)) or None (undecided)."""
        a = float(alpha)
        if self.empty or not (self.lo < a < self.hi):
            return False
        if self.inner is not None and self.inner[0] <= a <= self.inner[1]:
            return True
        return None

    def choice(self) -> float:
        if self.inner is not None:
            return 0.5 * (self.inner[0] + self.inner[1])
        if np.isfinite(self.lo) and np.isfinite(self.hi) and self.hi > 0:
            return max(0.5 * (max(self.lo, 0.0) + self.hi), 1e-12)
        return max(self.lo, 1e-12) if np.isfinite(self.lo) and self.lo > 0 else 1.0

    def describe(self) -> str:
        if self.empty:
            return f"no alpha satisfies (3): {self.note}"
        s = f"(3) needs alpha in ({self.lo:.6g}, {self.hi:.6g})"
        if self.inner is not None:
            s += f"; certified on [{self.inner[0]:.6g}, {self.inner[1]:.6g}]"
        else:
            s += "; no sub-interval could be certified"
        return s

    def to_dict(self) -> dict:
        return jsonable({"lo": self.lo, "hi": self.hi, "inner": self.inner, "empty": self.empty,
                         "certified": self.certified, "binding_lo": self.binding_lo,
                         "binding_hi": self.binding_hi, "note": self.note})


def _concave_interval(f, cap, m, iters=80):
    """For concave ``f(alpha) -> (m,)`` on ``[0, cap]``: per-sample ``(lo, hi, fmax)`` with
    ``{f > 0} = (lo, hi)`` (lo = 0 / hi = cap when positive at the ends)."""
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    a = np.zeros(m); b = np.full(m, float(cap))
    for _ in range(iters):  # golden section: concave means unimodal
        x1 = b - g * (b - a); x2 = a + g * (b - a)
        left = f(x1) < f(x2)
        a = np.where(left, x1, a); b = np.where(left, b, x2)
    amax = 0.5 * (a + b)
    f0, fc, fm = f(np.zeros(m)), f(np.full(m, float(cap))), f(amax)
    fmax = np.maximum(fm, np.maximum(f0, fc))
    amax = np.where(f0 >= fmax, 0.0, np.where(fc >= fmax, cap, amax))

    def bisect(lo, hi, increasing):
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            pos = f(mid) > 0
            if increasing:
                hi = np.where(pos, mid, hi); lo = np.where(pos, lo, mid)
            else:
                lo = np.where(pos, mid, lo); hi = np.where(pos, hi, mid)
        return lo, hi

    _, lo_cross = bisect(np.zeros(m), amax.copy(), True)
    hi_cross, _ = bisect(amax.copy(), np.full(m, cap), False)
    lo = np.where(f0 > 0, 0.0, lo_cross)
    hi = np.where(fc > 0, cap, hi_cross)
    return lo, hi, fmax


def _alpha_sets(p: _Problem, sk, sd, t, cap):
    """Per-sample feasible alpha intervals of (3a), (3c) (and the (3b) bound) at times t
    (segment indices sk, sd per time)."""
    Ks = _sym(p.K.eval(sk, t, 0)); Kd = _sym(p.K.eval(sk, t, 1))
    Ds = _sym(p.D.eval(sd, t, 0)); Dd = _sym(p.D.eval(sd, t, 1))
    Li = np.linalg.inv(np.linalg.cholesky(p.H))
    hb = np.linalg.eigvalsh(Li @ Ds @ Li.T)[:, 0]
    m = t.size
    out = {"3b": (np.zeros(m), hb, hb)}
    if cap <= 0:
        return out
    fa = lambda a: np.linalg.eigvalsh(Ks + a[:, None, None] * Ds - (a * a)[:, None, None] * p.H)[:, 0]
    fc = lambda a: np.linalg.eigvalsh(a[:, None, None] * (2 * Ks - Dd) - Kd)[:, 0]
    out["3a"] = _concave_interval(fa, cap, m)
    out["3c"] = _concave_interval(fc, cap, m)
    return out


def _alpha_interval(p: _Problem, *, n_samples, rtol, max_evals, certify=True) -> AlphaInterval:
    t, pid, sizes = _initial_grid(p.spans, 4 * n_samples)
    spacing = np.array([(b - a) / max(m - 1, 1) for (a, b), m in zip(p.spans, sizes)])
    # (3b) caps alpha: alpha < min_t lambda_min(H^-1/2 sym(D) H^-1/2)
    Li = np.linalg.inv(np.linalg.cholesky(p.H))
    hb = np.linalg.eigvalsh(Li @ _sym(p.D.eval(p.segD[pid], t, 0)) @ Li.T)[:, 0]
    i = int(np.argmin(hb))
    cap, cap_at = float(hb[i]), float(t[i])
    if cap <= 0:
        return AlphaInterval(0.0, max(cap, 0.0), None, True, ("3b", cap_at), ("3b", cap_at),
                             f"(3b) needs D > alpha H > 0, but lambda_min(H^-1/2 D H^-1/2) = "
                             f"{cap:.6g} at t = {cap_at:.6g} s")
    st = {"lo": 0.0, "hi": cap, "blo": ("none", np.nan), "bhi": ("3b", cap_at),
          "blo_p": -1, "bhi_p": -1, "empty": ""}

    def scan(tt, pp):
        sets = _alpha_sets(p, p.segK[pp], p.segD[pp], tt, cap)
        for key in ("3a", "3c"):
            l, h, fmax = sets[key]
            bad = fmax <= 0
            if np.any(bad) and not st["empty"]:
                j = int(np.argmax(bad))
                st["empty"] = (f"{CONDITION_NAMES[key]} fails for every alpha in (0, {cap:.6g}] "
                               f"at t = {tt[j]:.6g} s")
            i = int(np.argmax(l))
            if l[i] > st["lo"]:
                st["lo"], st["blo"], st["blo_p"] = float(l[i]), (key, float(tt[i])), int(pp[i])
            i = int(np.argmin(h))
            if h[i] < st["hi"]:
                st["hi"], st["bhi"], st["bhi_p"] = float(h[i]), (key, float(tt[i])), int(pp[i])
        hb = sets["3b"][1]
        i = int(np.argmin(hb))
        if hb[i] < st["hi"]:
            st["hi"], st["bhi"], st["bhi_p"] = float(hb[i]), ("3b", float(tt[i])), int(pp[i])

    scan(t, pid)
    # refine around the binding times (the sampled sup / inf may sit between samples)
    width = spacing.copy()
    for _ in range(6):
        for bkey, pkey in (("blo", "blo_p"), ("bhi", "bhi_p")):
            k = st[pkey]
            if k < 0:
                continue
            a, b = p.spans[k]
            tb = st[bkey][1]
            tt = np.linspace(max(a, tb - 2 * width[k]), min(b, tb + 2 * width[k]), 41)
            scan(tt, np.full(tt.size, k))
        width = width / 10.0
    # jumps: Delta K + alpha Delta D <= 0 (an affine condition in alpha)
    bt = p.interior_breaks()
    if bt.size:
        dK = _sym(p.K.jump(bt))
        dD = _sym(p.D.jump(bt))
        sl = 64 * EPS * (np.max(np.abs(p.K.eval(p.K.segments(bt), bt, 0)), axis=(1, 2)) + 1.0)
        fj = lambda a: np.linalg.eigvalsh(-dK - a[:, None, None] * dD)[:, 0] + sl
        l, h, fmax = _concave_interval(fj, cap, bt.size)
        bad = fmax <= 0
        if np.any(bad) and not st["empty"]:
            st["empty"] = f"upward jump of K + alpha D at t = {bt[np.argmax(bad)]:g} s for every alpha"
        i = int(np.argmax(l))
        if l[i] > st["lo"]:
            st["lo"], st["blo"] = float(l[i]), ("3c", float(bt[i]))
        hcap = fj(np.full(bt.size, cap)) <= 0
        if np.any(hcap):
            i = int(np.argmin(np.where(hcap, h, np.inf)))
            if h[i] < st["hi"]:
                st["hi"], st["bhi"] = float(h[i]), ("3c", float(bt[i]))
    lo, hi, blo, bhi = st["lo"], st["hi"], st["blo"], st["bhi"]
    if st["empty"] or not lo < hi:
        note = st["empty"] or (f"the lower end {lo:.6g} ({blo[0]} at t = {blo[1]:.6g} s) is not "
                               f"below the upper end {hi:.6g} ({bhi[0]} at t = {bhi[1]:.6g} s)")
        return AlphaInterval(lo, hi, None, True, blo, bhi, note)
    if not certify:
        return AlphaInterval(lo, hi, None, False, blo, bhi, "not certified (certify=False)")
    w = hi - lo
    ends = []
    for side in (0, 1):
        found = None
        for d in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.05, 0.25):
            a = lo + d * w if side == 0 else hi - d * w
            conds = [_condition(p, k, a, n_samples=n_samples, rtol=rtol, max_evals=max_evals)
                     for k in ("3a", "3b", "3c")]
            if all(c.passed for c in conds) and not _jumps(p, a):
                found = a
                break
        ends.append(found)
    if ends[0] is None or ends[1] is None or ends[0] > ends[1]:
        return AlphaInterval(lo, hi, None, False, blo, bhi,
                             "the end points could not be certified (margins too small or no "
                             "derivative bounds)")
    return AlphaInterval(lo, hi, (float(ends[0]), float(ends[1])), False, blo, bhi,
                         "inner interval certified at both ends (convexity in alpha)")


def alpha_interval(H, K, D, t_span, *, n_samples: int = 400, rtol: float = 1e-6,
                   max_evals: int = 200_000, certify: bool = True) -> AlphaInterval:
    """The set of alpha > 0 for which conditions (3) hold on the whole ``t_span``.

    It is always one interval (see :class:`AlphaInterval` for the proof and the meaning of
    ``lo``, ``hi`` and ``inner``). Arguments as in :func:`check_schedule`;
    ``certify=False`` skips the certification of the inner interval.
    """
    p = _Problem(H, K, D, t_span)
    n_samples = V.positive_int("n_samples", n_samples, minimum=2)
    max_evals = V.positive_int("max_evals", max_evals, minimum=n_samples)
    rtol = V.scalar("rtol", rtol, positive=True)
    return _alpha_interval(p, n_samples=n_samples, rtol=rtol, max_evals=max_evals,
                           certify=bool(certify))


# ---------------------------------------------------------------------------- synthesis
def simple_damping(H, alpha, eps):
    r"""The simple damping (5): ``D = alpha H + eps I`` (a constant Profile).

    With it (3a) reads ``K + alpha eps I > 0`` and (3b) ``-eps I < 0`` (both hold for
    ``K > 0``), and (3c) reduces to ``K' - 2 alpha K < 0``, which does *not* depend on H or
    eps: (5) alone does not make a fast-varying K(t) stable; alpha must exceed
    ``sup_t lambda_max(K^-1/2 K' K^-1/2) / 2`` (check with :func:`check_schedule`).

    Parameters
    ----------
    H : array_like, shape (n, n)
        Target inertia, SPD [kg m^2].
    alpha : float
        > 0 [1/s].
    eps : float
        > 0 [Nm s/rad].
    """
    from ..profiles import Constant

    H = V.spd("H", H)
    alpha = V.scalar("alpha", alpha, positive=True)
    eps = V.scalar("eps", eps, positive=True)
    return Constant(alpha * H + eps * np.eye(H.shape[0]))


@dataclass(frozen=True, eq=False)
class MinimalDamping:
    """Result of :func:`minimal_damping`.

    Attributes
    ----------
    damping : Profile
        ``D(t) = alpha H + phi(t) S``, piecewise linear in t (joined at K's breakpoints).
    times, phi : ndarray
        The nodes of ``phi`` [s] and its values [Nm s/rad per unit of S].
    S : ndarray
        The shape matrix (I or H).
    eps, rate_margin : float
        The value and rate margins built in.
    certificate : ScheduleCertificate
        Independent check of (3) for the returned schedule.
    """

    damping: object
    times: np.ndarray
    phi: np.ndarray
    S: np.ndarray
    eps: float
    rate_margin: float
    certificate: ScheduleCertificate


def _gen_eig_fn(S):
    Li = np.linalg.inv(np.linalg.cholesky(S))
    nrm_inv = float(np.linalg.eigvalsh(S)[0]) ** -1  # ||S^-1||_2

    def lam(X):
        return np.linalg.eigvalsh(Li @ _sym(X) @ Li.T)
    return lam, nrm_inv


def minimal_damping(H, K, alpha, t_span, *, shape: str = "identity", eps: float | None = None,
                    rate_margin: float | None = None, n_grid: int = 2000,
                    check: bool = True) -> MinimalDamping:
    r"""The smallest damping of the form ``D(t) = alpha H + phi(t) S`` satisfying (3).

    Definition. Within the family ``D = alpha H + phi(t) S`` (``S = I``, the family of (5),
    or ``S = H``), with :math:`\ell(t) = \max(0, -\lambda_{\min}(S^{-1/2} K S^{-1/2})/\alpha)`
    and :math:`r(t) = \lambda_{\min}(S^{-1/2}(2\alpha K - \dot K)S^{-1/2})/\alpha`, the
    conditions read (3a)+(3b): ``phi > l(t)`` and (3c): ``phi' < r(t)``. Every feasible phi
    satisfies

    .. math::

        \varphi(t) \ \ge\ \varphi^*(t) = \sup_{s \in [t, t_1]}
        \Big[\ell(s) - \int_t^s r(u)\,du\Big]

    (integrate ``phi' <= r`` from t to s), and :math:`\varphi^*` itself satisfies both
    constraints (non-strictly), so :math:`\varphi^*` is the pointwise smallest damping of
    the family: it is ``alpha H`` (plus the margin) wherever the rate condition holds with
    constant damping, and larger *before* stretches where K rises faster than
    ``2 alpha K``, so that the damping can fall (``alpha D' < 0``) through them. An upward
    jump ``Delta K`` of K at a breakpoint requires ``phi`` to drop by
    :math:`\lambda_{\max}(S^{-1/2}\Delta K S^{-1/2})/\alpha` there.

    Construction. Backward recursion on a grid with rigorous interval bounds of ``l``
    (upper) and ``r`` (lower), value margin ``eps`` and rate margin ``rate_margin``; the
    result is piecewise linear, ``>= phi*`` and converges to ``phi* + eps + O(grid)``. It is
    then checked independently with :func:`check_schedule` (``certificate``).

    Parameters
    ----------
    H, K, alpha, t_span
        As in :func:`check_schedule` (K: Profile or constant, symmetric).
    shape : {"identity", "H"}
        The matrix S.
    eps : float, optional
        Value margin (> 0) [Nm s/rad]; default ``1e-3 alpha lambda_min(H)``.
    rate_margin : float, optional
        Rate margin (> 0) on ``phi'``; default equal to ``eps`` per second.
    n_grid : int
        Grid intervals over the span.
    check : bool
        Run the independent :func:`check_schedule` (default True).
    """
    from ..profiles import Piecewise, PiecewiseLinear

    p = _Problem(H, K, None, t_span)
    alpha = V.scalar("alpha", alpha, positive=True)
    if shape not in ("identity", "H"):
        raise ValidationError("shape", "'identity' or 'H'", shape)
    if not p.K.bounded:
        raise ValidationError("K", "a tvic Profile or constant (derivative bounds needed)", K)
    n_grid = V.positive_int("n_grid", n_grid, minimum=2)
    S = np.eye(p.n) if shape == "identity" else p.H
    eps = 1e-3 * alpha * float(np.linalg.eigvalsh(p.H)[0]) if eps is None else \
        V.scalar("eps", eps, positive=True)
    eta = eps if rate_margin is None else V.scalar("rate_margin", rate_margin, positive=True)
    gen, s_inv = _gen_eig_fn(S)
    total = p.t1 - p.t0
    nodes_per_piece = []
    for a, b, (sk, _) in p.pieces:
        m = max(2, int(np.ceil(n_grid * (b - a) / total)) + 1)
        t = np.linspace(a, b, m)
        ta, tb = t[:-1], t[1:]
        h = tb - ta
        Kv = p.K.eval(sk, t, 0); Kd = p.K.eval(sk, t, 1)
        la = -gen(Kv)[:, 0] / alpha
        rr = gen(2 * alpha * Kv - Kd)[:, 0] / alpha
        bK1 = p.K.bound(sk, ta, tb, 1); bK2 = p.K.bound(sk, ta, tb, 2)
        Ll = _perron(bK1) * s_inv / alpha
        Lr = _perron(2 * alpha * bK1 + bK2) * s_inv / alpha
        l_hi = np.maximum(0.0, 0.5 * (la[:-1] + la[1:] + Ll * h))
        l_hi = np.maximum(l_hi, np.maximum(np.maximum(la[:-1], la[1:]), 0.0))
        r_lo = np.minimum(0.5 * (rr[:-1] + rr[1:] - Lr * h), np.minimum(rr[:-1], rr[1:]))
        nodes_per_piece.append((t, h, l_hi, r_lo, sk))
    # backward recursion across pieces
    phis = [None] * len(nodes_per_piece)
    nxt = None  # phi at the start of the following piece (right limit at the breakpoint)
    for ip in range(len(nodes_per_piece) - 1, -1, -1):
        t, h, l_hi, r_lo, sk = nodes_per_piece[ip]
        m = t.size
        node_l = np.empty(m)
        node_l[0] = l_hi[0]; node_l[-1] = l_hi[-1]
        node_l[1:-1] = np.maximum(l_hi[:-1], l_hi[1:])
        phi = np.empty(m)
        if nxt is None:
            phi[-1] = node_l[-1] + eps
        else:
            b = t[-1]
            sk_r = p.pieces[ip + 1][2][0]
            dK = p.K.eval(sk_r, [b], 0)[0] - p.K.eval(sk, [b], 0)[0]
            jump = float(gen(dK)[0, -1]) / alpha
            need = nxt + jump + (1e-9 * (abs(jump) + eps) if jump != 0.0 else 0.0)
            phi[-1] = max(node_l[-1] + eps, need)
        for k in range(m - 2, -1, -1):
            phi[k] = max(node_l[k] + eps, phi[k + 1] - (r_lo[k] - eta) * h[k])
        phis[ip] = phi
        nxt = phi[0]
    profs, ends = [], []
    for (t, *_), phi in zip(nodes_per_piece, phis):
        vals = alpha * p.H[None] + phi[:, None, None] * S[None]
        profs.append(PiecewiseLinear(t, vals))
        ends.append(t[-1])
    D = profs[0] if len(profs) == 1 else Piecewise(tuple(ends[:-1]), tuple(profs))
    times = np.concatenate([t for (t, *_) in nodes_per_piece])
    phi_all = np.concatenate(phis)
    cert = check_schedule(p.H, K, D, alpha, (p.t0, p.t1)) if check else None
    return MinimalDamping(D, times, phi_all, S, float(eps), float(eta), cert)


@dataclass(frozen=True, eq=False)
class RateRepair:
    """Result of :func:`repair_rate`.

    Attributes
    ----------
    stiffness : Profile
        The repaired ``K~(t)`` (diagonal, piecewise linear), ``K~ <= K`` at the nodes.
    times : ndarray, shape (m,)
        Nodes [s].
    values, requested : ndarray, shape (m, n)
        Repaired and requested diagonals at the nodes [Nm/rad].
    max_reduction : ndarray, shape (n,)
        ``max (K - K~)`` per joint over the nodes [Nm/rad].
    changed : bool
        False when K already satisfied the rate condition (then ``K~ = K`` at the nodes).
    rate : ConditionResult
        Certified check of (3c) for ``K~`` (with the given D).
    """

    stiffness: object
    times: np.ndarray
    values: np.ndarray
    requested: np.ndarray
    max_reduction: np.ndarray
    changed: bool
    rate: ConditionResult


def _offdiag_zero(S: MatrixSchedule) -> bool:
    n = S.n
    mask = ~np.eye(n, dtype=bool).reshape(-1)
    return not (np.any(S.sig.poly[:, mask] != 0) or np.any(S.sig.sins[:, mask, :, 0] != 0))


def repair_rate(K, alpha, t_span, *, D=None, margin: float | None = None,
                n_grid: int = 4000) -> RateRepair:
    r"""The nearest rate-limited stiffness satisfying (3c), for diagonal K(t).

    For diagonal ``K = diag(k_i)`` (and a damping whose derivative is diagonal; none means
    ``D' = 0``, e.g. the simple damping (5)), (3c) with a margin ``eta`` reads, per joint,

    .. math::  \dot{\tilde k}_i \ \le\ 2\alpha \tilde k_i - \alpha \dot d_i - \eta .

    Definition of "nearest": among all schedules satisfying this and never stiffer than
    requested (``k~ <= k``: raising stiffness is what injects energy), the repaired ``k~`` is
    the pointwise greatest, i.e. the closest to ``k`` at every instant at once (hence also
    in sup, L1 and L2 norms within that class). It starts at ``k(t0)``, follows ``k``
    wherever k's own rate is admissible, rises at the largest admissible rate while it lags
    behind, and rejoins ``k`` when it catches up. (Proof: if a feasible ``g <= k`` exceeded
    ``k~`` somewhere, on the last stretch before with ``g > k~`` the lag keeps ``k~`` at the
    maximal rate, so ``(g - k~)' <= 2 alpha (g - k~)`` from 0, hence ``g <= k~``
    by Gronwall.)

    Construction: piecewise linear on a grid, each slope limited with rigorous interval
    bounds (``d_i'`` from above), so that (3c) holds between the nodes; ``rate`` is an
    independent certified check.

    Parameters
    ----------
    K : Profile or array, shape (n, n)
        Requested stiffness; off-diagonal entries must be identically zero.
    alpha : float
        The alpha of (3) [1/s].
    t_span : (float, float)
    D : Profile or array, shape (n, n), optional
        Damping (its derivative must be diagonal); default constant.
    margin : float, optional
        ``eta`` > 0 [Nm/(rad s)]; default ``1e-6 (1 + 2 alpha max k)``.
    n_grid : int
        Grid intervals (``2 alpha h < 1`` is enforced by refining).
    """
    from ..profiles import Diagonal, PiecewiseLinear

    p = _Problem(np.eye(_n_of(K)), K, D, t_span)
    alpha = V.scalar("alpha", alpha, positive=True)
    if not p.K.bounded or not p.D.bounded:
        raise ValidationError("K", "tvic Profiles or constants (derivative bounds needed)", K)
    if not _offdiag_zero(p.K):
        raise ValidationError("K", "a diagonal stiffness (off-diagonal entries identically zero)",
                              "non-zero off-diagonal coefficients")
    if D is not None and not _offdiag_zero_deriv(p.D):
        raise ValidationError("D", "a damping with diagonal derivative", "non-constant off-diagonal entries")
    n_grid = V.positive_int("n_grid", n_grid, minimum=2)
    total = p.t1 - p.t0
    n_grid = max(n_grid, int(np.ceil(4 * alpha * total)) + 1)
    nodes = []
    for a, b, (sk, sd) in p.pieces:
        m = max(2, int(np.ceil(n_grid * (b - a) / total)) + 1)
        nodes.append((np.linspace(a, b, m), sk, sd))
    diag = lambda X: np.diagonal(X, axis1=1, axis2=2)
    kmax = max(float(np.max(np.abs(diag(p.K.eval(sk, t, 0))))) for t, sk, _ in nodes)
    eta = 1e-6 * (1.0 + 2 * alpha * kmax) if margin is None else V.scalar("margin", margin, positive=True)
    times, vals, req = [], [], []
    cur = None
    for ip, (t, sk, sd) in enumerate(nodes):
        kt = diag(p.K.eval(sk, t, 0))
        ta, tb = t[:-1], t[1:]
        h = tb - ta
        dd_a = diag(p.D.eval(sd, ta, 1)); dd_b = diag(p.D.eval(sd, tb, 1))
        Ld = diag(p.D.bound(sd, ta, tb, 2))
        d_hi = np.maximum(0.5 * (dd_a + dd_b + Ld * h[:, None]), np.maximum(dd_a, dd_b))
        if cur is None:
            cur = kt[0].copy()
            times.append(t[:1]); vals.append(cur[None].copy()); req.append(kt[:1])
        out = np.empty((t.size - 1, p.n))
        for k in range(t.size - 1):
            c = alpha * d_hi[k] + eta
            B = 2 * alpha * cur - c
            smax = np.where(B >= 0, B, B / (1.0 - 2 * alpha * h[k]))
            s_target = (kt[k + 1] - cur) / h[k]
            cur = cur + h[k] * np.minimum(s_target, smax)
            out[k] = cur
        times.append(t[1:]); vals.append(out); req.append(kt[1:])
    times = np.concatenate(times); values = np.concatenate(vals); requested = np.concatenate(req)
    # nodes repeated at breakpoints (end of one piece, start of the next) are dropped
    keep = np.concatenate(([True], np.diff(times) > 0))
    times, values, requested = times[keep], values[keep], requested[keep]
    prof = Diagonal(PiecewiseLinear(times, values))
    red = np.max(requested - values, axis=0)
    changed = bool(np.any(red > 1e-12 * (1 + np.abs(requested).max())))
    q = _Problem(np.eye(p.n), prof, D, (p.t0, p.t1))
    rate = _condition(q, "3c", alpha, n_samples=400, rtol=1e-6, max_evals=400_000)
    return RateRepair(prof, times, values, requested, red, changed, rate)


def _n_of(K):
    from ..profiles import Profile

    if isinstance(K, Profile):
        if len(K.shape) != 2:
            raise ValidationError("K", "a matrix profile (n, n)", K.shape)
        return K.shape[0]
    a = V.array("K", K)
    if a.ndim != 2:
        raise ValidationError("K", "a square matrix", f"shape {a.shape}")
    return a.shape[0]


def _offdiag_zero_deriv(S: MatrixSchedule) -> bool:
    n = S.n
    mask = ~np.eye(n, dtype=bool).reshape(-1)
    poly = S.sig.poly[:, mask, 1:] if S.sig.poly.shape[2] > 1 else np.zeros(1)
    return not (np.any(poly != 0) or np.any(S.sig.sins[:, mask, :, 0] != 0))
