r"""Analysis of a gain sweep: maps over two varied keys and the paper's gain claims.

:func:`gain_grid` arranges the ledger's runs of a grid sweep on its first two axes
(``x`` and ``y``, e.g. gamma and Gamma), one cell per design point (the mean over Monte
Carlo draws when there are some, NaN where a draw diverged), with

- ``rmse_e`` the mean over joints of the position RMSE [rad], ``peak_e`` the max over joints
  of the peak error [rad], ``rmse_tau`` the mean over joints of the torque RMSE [Nm],
  ``peak_tau`` the max over joints of max |tau_a| [Nm] (window ``"all"`` unless told);
- ``diverged``: the cells where a run diverged or failed (the sampling-rate limit of the
  fixed-step loop when K_D / M ~ K / gamma grows);
- ``theorem1``: whether Theorem 1's assumption ``K_D = K M / gamma - C > 0`` holds along the
  desired trajectory over the horizon (:func:`tvic.certificates.check_mrac_controller`) for
  the cell's gains, for MRAC sweeps.

:func:`paper_claims` checks the paper's statements on that grid, each with what was
measured, the criterion and the verdict (nothing hard-coded: the numbers come from the
ledger):

1. larger Gamma: larger position RMSE (Spearman rank correlation of rmse_e with Gamma > 0
   in every gamma column with at least 3 finished runs);
2. larger Gamma: larger peak error (the same for peak_e);
3. larger Gamma: smaller torque RMSE (correlation < 0);
4. gamma too small or too large degrades performance (in every Gamma row the RMSE is
   smallest strictly inside the gamma range and larger at both ends; a diverged run counts
   as degraded).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GainGrid", "gain_grid", "paper_claims", "spearman"]


@dataclass
class GainGrid:
    """Metrics of a sweep on two axes; arrays have shape ``(len(y), len(x))``."""

    x_key: str
    y_key: str
    x: np.ndarray
    y: np.ndarray
    rmse_e: np.ndarray
    peak_e: np.ndarray
    rmse_tau: np.ndarray
    peak_tau: np.ndarray
    diverged: np.ndarray
    missing: np.ndarray
    theorem1: np.ndarray
    kd_margin: np.ndarray
    window: str = "all"
    controller: str = ""
    point_of: dict = field(default_factory=dict)   # (iy, ix) -> design point
    draws: dict = field(default_factory=dict)      # (iy, ix) -> list of ledger rows


def _reduce(rows, window):
    """Cell values over the draws of one design point: NaN if any is not ok."""
    if any(r["status"] != "ok" for r in rows):
        return np.nan, np.nan, np.nan, np.nan, True
    m = [r["metrics"][window] for r in rows]
    f = lambda k, red: float(np.mean([red(np.asarray(x[k], dtype=float)) for x in m]))  # noqa: E731
    return f("rmse_e", np.mean), f("peak_e", np.max), f("rmse_tau", np.mean), \
        f("peak_tau", np.max), False


def gain_grid(spec, rows, *, window: str = "all", controller: str | None = None,
              theorem1: bool = True, cache: dict | None = None) -> GainGrid:
    """The :class:`GainGrid` of ``rows`` (:meth:`Ledger.rows`) on the first two axes of the
    grid sweep ``spec``; ``theorem1`` checks Theorem 1 per cell (MRAC)."""
    from ..errors import ValidationError

    if spec.design != "grid" or len(spec.axes) < 2:
        raise ValidationError("spec", "a grid sweep with at least two varied keys", spec.design)
    (xk, xs), (yk, ys) = spec.axes[0], spec.axes[1]
    controller = controller or spec.controllers[0]
    by_key = {r["key"]: r for r in rows}
    cells = {}
    for r in spec.runs:
        if r.controller != controller:
            continue
        ix = int(np.flatnonzero(xs == r.params[xk])[0])
        iy = int(np.flatnonzero(ys == r.params[yk])[0])
        cells.setdefault((iy, ix), {"point": r.point, "runs": [], "spec": r})
        cells[(iy, ix)]["runs"].append(by_key.get(r.key))
    shape = (len(ys), len(xs))
    out = {k: np.full(shape, np.nan) for k in ("rmse_e", "peak_e", "rmse_tau", "peak_tau",
                                               "kd_margin")}
    div, miss, th = np.zeros(shape, bool), np.zeros(shape, bool), np.ones(shape, bool)
    certs = {} if cache is None else cache
    for (iy, ix), c in cells.items():
        got = [x for x in c["runs"] if x is not None]
        if len(got) < len(c["runs"]):
            miss[iy, ix] = True
        if got:
            a, b, cc, d, bad = _reduce(got, window)
            out["rmse_e"][iy, ix], out["peak_e"][iy, ix] = a, b
            out["rmse_tau"][iy, ix], out["peak_tau"][iy, ix] = cc, d
            div[iy, ix] = bad
        if theorem1:
            ok, margin = theorem1_check(c["spec"], spec.base_dir, certs)
            th[iy, ix] = ok
            out["kd_margin"][iy, ix] = margin
    return GainGrid(xk, yk, np.asarray(xs, float), np.asarray(ys, float), out["rmse_e"],
                    out["peak_e"], out["rmse_tau"], out["peak_tau"], div, miss, th,
                    out["kd_margin"], window, controller,
                    {k: v["point"] for k, v in cells.items()},
                    {k: [x for x in v["runs"] if x is not None] for k, v in cells.items()})


def theorem1_check(run, base_dir, cache=None):
    """``(passed, worst K_D margin)`` of Theorem 1's assumption for the run's MRAC gains along
    the desired trajectory over its horizon (True, NaN for other controllers)."""
    from ..certificates import check_mrac_controller
    from ..controllers import MRAC
    from .batch import build

    sc = build(run, base_dir)
    ctrl = sc.controllers[run.controller]
    if not isinstance(ctrl, MRAC) or ctrl.gain_rho is None:
        return True, float("nan")
    # K_D, Lambda and continuity do not depend on Gamma: one certificate per gamma (and gain
    # model, task, horizon); Gamma's own row (SPD) is checked per cell
    key = (float(ctrl.gamma), np.asarray(ctrl.gain_rho).tobytes(),
           repr(sc.resolved.get("stiffness")), repr(sc.resolved.get("trajectory")),
           float(sc.sim["horizon"]))
    if cache is not None and key in cache:
        others, margin = cache[key]
    else:
        cert = check_mrac_controller(ctrl, sc.task, t_span=(0.0, float(sc.sim["horizon"])))
        others = all(c.passed for c in cert.conditions if c.key != "Gamma")
        margin = float(cert.condition("kd").margin)
        if cache is not None:
            cache[key] = (others, margin)
    G = np.atleast_2d(np.asarray(ctrl.Gamma, dtype=float))
    spd = bool(np.allclose(G, G.T) and np.linalg.eigvalsh(0.5 * (G + G.T)).min() > 0)
    return bool(others and spd), margin


def spearman(x, y) -> float:
    """Spearman rank correlation of two 1-D samples (NaN pairs dropped; NaN if < 3 left)."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return float("nan")
    return float(spearmanr(x[ok], y[ok]).statistic)


def _nearest(values, target):
    return int(np.argmin(np.abs(np.log(values) - np.log(target))))


def paper_claims(g: GainGrid, *, gamma_paper: float = 0.04, Gamma_paper: float = 80.0) -> list:
    """The paper's gain claims checked on ``g`` (x = gamma, y = Gamma): dicts ``claim``,
    ``measured``, ``criterion``, ``passed``."""
    out = []
    ig = _nearest(g.x, gamma_paper)
    iG = _nearest(g.y, Gamma_paper)

    def trend(metric, sign, name, unit):
        rhos = [spearman(g.y, metric[:, ix]) for ix in range(len(g.x))]
        valid = [r for r in rhos if np.isfinite(r)]
        good = [r for r in valid if r * sign > 0]
        col = metric[:, ig]
        fin = np.isfinite(col)
        steps = np.diff(col[fin])
        mono = int(np.sum(steps * sign > 0))
        measured = (f"Spearman rho of {name} with Gamma has the expected sign in {len(good)} of "
                    f"{len(valid)} gamma columns (range {min(valid):.3f} .. {max(valid):.3f}); at "
                    f"gamma = {g.x[ig]:.4g}: rho = {rhos[ig]:.3f}, {name} {col[fin][0]:.4g} -> "
                    f"{col[fin][-1]:.4g} {unit} over Gamma {g.y[fin][0]:.4g} -> "
                    f"{g.y[fin][-1]:.4g}, {mono} of {len(steps)} steps go that way"
                    if valid else "no gamma column with 3 finished runs")
        crit = ("rank correlation " + (">" if sign > 0 else "<") + " 0 in every gamma column "
                "with >= 3 finished runs")
        return measured, crit, bool(valid) and len(good) == len(valid)

    for claim, metric, sign, name, unit in (
            ("Larger Gamma: larger position RMSE", g.rmse_e, 1, "rmse_e", "rad"),
            ("Larger Gamma: larger peak error", g.peak_e, 1, "peak_e", "rad"),
            ("Larger Gamma: smaller torque RMSE", g.rmse_tau, -1, "rmse_tau", "Nm")):
        m, c, p = trend(metric, sign, name, unit)
        out.append({"claim": claim, "measured": m, "criterion": c, "passed": p})
    rows_ok, details = 0, []
    for iy in range(len(g.y)):
        r = np.where(np.isfinite(g.rmse_e[iy]), g.rmse_e[iy], np.inf)
        if not np.isfinite(r).any():
            continue
        b = int(np.argmin(r))
        ok = 0 < b < len(r) - 1 and r[0] > r[b] and r[-1] > r[b]
        rows_ok += ok
        if iy == iG:
            details.append(f"at Gamma = {g.y[iy]:.4g}: best gamma {g.x[b]:.4g} (rmse_e "
                           f"{r[b]:.4g} rad), at gamma = {g.x[0]:.4g}: "
                           f"{'diverged' if not np.isfinite(r[0]) else f'{r[0]:.4g} rad'}, at "
                           f"gamma = {g.x[-1]:.4g}: "
                           f"{'diverged' if not np.isfinite(r[-1]) else f'{r[-1]:.4g} rad'}")
    n_rows = int(np.sum(np.isfinite(g.rmse_e).any(axis=1)))
    ndiv = int(g.diverged.sum())
    dcols = g.x[g.diverged.any(axis=0)]
    div_text = (f"; {ndiv} of {g.diverged.size} cells diverged (gamma from {dcols.min():.4g} to "
                f"{dcols.max():.4g})") if ndiv else "; no cell diverged"
    out.append({"claim": "gamma too small or too large degrades performance",
                "measured": f"interior optimum in {rows_ok} of {n_rows} Gamma rows; "
                            + "; ".join(details) + div_text,
                "criterion": "in every Gamma row the RMSE is smallest strictly inside the gamma "
                             "range and larger at both ends (diverged = degraded)",
                "passed": n_rows > 0 and rows_ok == n_rows})
    return out
