r"""The tuning aid: Pareto fronts, recommended gains, their robustness and certificate.

Per design point of a sweep (the mean over its Monte Carlo draws, or its one run), with
``rmse_e`` the mean over joints of the position RMSE [rad], ``rmse_tau`` the mean over joints
of the torque RMSE [Nm] and ``peak_tau`` the max over joints and draws of max |tau_a| [Nm]:

- :func:`pareto_front`: the points no other point beats in both objectives (minimisation);
- :func:`recommend`: among the points whose every run finished (``ok``), whose peak torque
  stays below ``(1 - margin) * torque_limit`` and whose Theorem 1 certificate passes, the one
  with the smallest ``rmse_e``; if no point passes the certificate, the best without it,
  flagged;
- :func:`robustness`: over the Monte Carlo draws of a point, the share of runs that finish,
  stay below the torque limit and (given ``rmse_target``) track within it, and the worst case.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PointSummary", "summarise_points", "pareto_front", "recommend", "robustness",
           "Recommendation"]


@dataclass
class PointSummary:
    point: int
    params: dict
    ok: bool
    rmse_e: float
    rmse_tau: float
    peak_tau: float
    peak_e: float
    rows: list = field(default_factory=list)
    spec_run: object = None


def summarise_points(spec, rows, *, window: str = "all", controller: str | None = None) -> list:
    """One :class:`PointSummary` per design point of ``controller`` (default the first)."""
    controller = controller or spec.controllers[0]
    by_key = {r["key"]: r for r in rows}
    pts: dict = {}
    for r in spec.runs:
        if r.controller != controller:
            continue
        p = pts.setdefault(r.point, {"params": {k: r.params[k] for k in spec.keys},
                                     "rows": [], "missing": 0, "run": r})
        row = by_key.get(r.key)
        if row is None:
            p["missing"] += 1
        else:
            p["rows"].append(row)
    out = []
    for i, p in sorted(pts.items()):
        rs = p["rows"]
        ok = bool(rs) and not p["missing"] and all(x["status"] == "ok" for x in rs)
        if ok:
            m = [x["metrics"][window] for x in rs]
            v = lambda k, red: [red(np.asarray(x[k], dtype=float)) for x in m]  # noqa: E731
            s = PointSummary(i, p["params"], True, float(np.mean(v("rmse_e", np.mean))),
                             float(np.mean(v("rmse_tau", np.mean))),
                             float(np.max(v("peak_tau", np.max))),
                             float(np.max(v("peak_e", np.max))), rs, p["run"])
        else:
            s = PointSummary(i, p["params"], False, np.nan, np.nan, np.nan, np.nan, rs, p["run"])
        out.append(s)
    return out


def pareto_front(points: list, second: str = "rmse_tau") -> list:
    """The finished points not dominated in (``rmse_e``, ``second``), sorted by rmse_e."""
    ok = [p for p in points if p.ok]
    front = []
    for p in ok:
        a, b = p.rmse_e, getattr(p, second)
        if not any((q.rmse_e <= a and getattr(q, second) <= b) and
                   (q.rmse_e < a or getattr(q, second) < b) for q in ok):
            front.append(p)
    return sorted(front, key=lambda p: p.rmse_e)


@dataclass
class Recommendation:
    point: PointSummary | None
    torque_limit: float
    margin: float
    certified: bool
    candidates: int
    certificate: dict = field(default_factory=dict)
    note: str = ""


def recommend(spec, points: list, *, torque_limit: float, margin: float = 0.0,
              certify=None) -> Recommendation:
    """The recommended point (module docstring). ``certify(point) -> (passed, margin)``
    defaults to Theorem 1's check (:func:`tvic.sweep.analysis.theorem1_check`)."""
    from ..errors import ValidationError
    from .analysis import theorem1_check

    if not torque_limit > 0:
        raise ValidationError("torque_limit", "a number > 0 [Nm]", torque_limit)
    if not 0 <= margin < 1:
        raise ValidationError("margin", "0 <= margin < 1", margin)
    cache: dict = {}
    certify = certify or (lambda p: theorem1_check(p.spec_run, spec.base_dir, cache))
    cap = (1.0 - margin) * torque_limit
    cands = sorted([p for p in points if p.ok and p.peak_tau <= cap], key=lambda p: p.rmse_e)
    if not cands:
        return Recommendation(None, torque_limit, margin, False, 0, note=(
            f"no finished design point keeps max |tau_a| <= {cap:.4g} Nm"))
    for p in cands:
        passed, kd = certify(p)
        if passed:
            return Recommendation(p, torque_limit, margin, True, len(cands),
                                  {"theorem1": True, "kd_margin": kd})
    p = cands[0]
    passed, kd = certify(p)
    return Recommendation(p, torque_limit, margin, False, len(cands),
                          {"theorem1": False, "kd_margin": kd},
                          note="no candidate passes Theorem 1's certificate (K_D > 0 along the "
                               "desired trajectory); the best uncertified one is shown")


def robustness(point: PointSummary, *, torque_limit: float, rmse_target: float | None = None,
               window: str = "all") -> dict:
    """Share of the point's runs (its Monte Carlo draws) that meet the target, and the worst
    case: ``{"runs", "met", "share", "worst_rmse_e", "worst_peak_tau", "failed"}``."""
    met, worst_e, worst_t, failed = 0, -np.inf, -np.inf, 0
    for r in point.rows:
        if r["status"] != "ok":
            failed += 1
            continue
        m = r["metrics"][window]
        e = float(np.mean(np.asarray(m["rmse_e"], float)))
        t = float(np.max(np.asarray(m["peak_tau"], float)))
        worst_e, worst_t = max(worst_e, e), max(worst_t, t)
        if t <= torque_limit and (rmse_target is None or e <= rmse_target):
            met += 1
    n = len(point.rows)
    return {"runs": n, "met": met, "share": met / n if n else float("nan"),
            "worst_rmse_e": worst_e if np.isfinite(worst_e) else float("nan"),
            "worst_peak_tau": worst_t if np.isfinite(worst_t) else float("nan"),
            "failed": failed}
