r"""The sweep report: ``report.md``, ``analysis.json`` and figures, from the ledger.

Written by ``tvic sweep`` when every run is in the ledger (or with ``--report`` at any
time, on what is there): the heatmaps of position RMSE, peak error and torque RMSE over the
first two varied keys (log axes for log-spaced keys), diverged cells in grey, cells where
Theorem 1's assumption fails hatched; the paper's gain claims when those keys are an MRAC
controller's ``gamma`` and ``Gamma``; the Pareto fronts; the recommended gains under the
``[tuning]`` torque limit and margin, their robustness over the Monte Carlo draws and their
certificate.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..metrics import jsonable
from .analysis import gain_grid, paper_claims
from .tuning import pareto_front, recommend, robustness, summarise_points

__all__ = ["write_report"]


def _is_gain_pair(spec) -> bool:
    if spec.design != "grid" or len(spec.axes) < 2:
        return False
    return spec.axes[0][0].endswith(".gamma") and spec.axes[1][0].endswith(".Gamma")


def _heatmaps(g, folder: Path) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    paths = []
    for name, arr, unit in (("rmse_e", g.rmse_e, "rad"), ("peak_e", g.peak_e, "rad"),
                            ("rmse_tau", g.rmse_tau, "Nm")):
        fig, ax = plt.subplots(figsize=(6.4, 5.0))
        fin = np.isfinite(arr) & (arr > 0)
        norm = LogNorm(vmin=np.nanmin(arr[fin]), vmax=np.nanmax(arr[fin])) if fin.any() else None
        ax.set_facecolor("0.6")  # diverged / missing cells show the background
        mesh = ax.pcolormesh(g.x, g.y, np.where(fin, arr, np.nan), norm=norm, shading="nearest",
                             cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=f"{name} [{unit}]")
        bad = ~g.theorem1
        if bad.any():
            ax.contourf(g.x, g.y, bad.astype(float), levels=[0.5, 1.5], colors="none",
                        hatches=["//"])
        xs, ys = np.meshgrid(g.x, g.y)
        if g.diverged.any():
            ax.scatter(xs[g.diverged], ys[g.diverged], marker="x", color="red", s=8,
                       label="diverged")
            ax.legend(loc="upper right", fontsize=7)
        for axis, vals in (("x", g.x), ("y", g.y)):
            if len(vals) > 2 and np.all(vals > 0) and np.allclose(np.diff(np.log(vals)),
                                                                 np.diff(np.log(vals))[0]):
                (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
        ax.set_xlabel(g.x_key)
        ax.set_ylabel(g.y_key)
        ax.set_title(f"{name} ({g.controller}, window {g.window}); grey: diverged, "
                     "hatched: Theorem 1 fails", fontsize=8)
        p = folder / "figures" / f"heatmap_{name}.png"
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(p)
    return paths


def _pareto_fig(points, front, second, unit, folder: Path, rec=None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [p for p in points if p.ok]
    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    ax.scatter([p.rmse_e for p in ok], [getattr(p, second) for p in ok], s=6, color="0.6",
               label="design points")
    ax.plot([p.rmse_e for p in front], [getattr(p, second) for p in front], "o-", ms=3,
            color="C3", label="Pareto front")
    if rec is not None and rec.point is not None:
        ax.scatter([rec.point.rmse_e], [getattr(rec.point, second)], marker="*", s=120,
                   color="C2", label="recommended", zorder=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("position RMSE rmse_e [rad] (mean over joints)")
    ax.set_ylabel(f"{second} [{unit}]")
    ax.legend(fontsize=7)
    p = folder / "figures" / f"pareto_{second}.png"
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return p


def write_report(spec, led, folder, *, run_info: dict | None = None) -> Path:
    """Write ``report.md``, ``analysis.json`` and ``figures/`` into ``folder``; returns the
    report's path."""
    folder = Path(folder)
    rows = led.rows()
    st = led.status()
    lines = [f"# Sweep `{spec.name}`", "", spec.description or "", "",
             f"- base scenario: `{spec.base_path}`",
             f"- design: {spec.design}, varied keys: "
             + ", ".join(f"`{k}` ({len(v)} values)" for k, v in spec.axes),
             f"- Monte Carlo draws per point: {spec.draws or 'none'}",
             f"- runs: {st['planned']} planned, {st['finished']} in the ledger "
             f"({', '.join(f'{k}: {v}' for k, v in sorted(st['by_status'].items()))}), "
             f"{st['missing']} missing; run time {st['run_seconds']:.1f} s (sum over runs)"]
    if run_info:
        lines.append(f"- this invocation: {run_info.get('written', 0)} runs in "
                     f"{run_info.get('seconds', 0):.1f} s wall time")
    analysis = {"status": st, "claims": [], "recommendation": None}
    figs = []
    certs: dict = {}   # Theorem 1 certificates, shared by the maps and the recommendation
    if spec.design == "grid" and len(spec.axes) >= 2:
        g = gain_grid(spec, rows, cache=certs)
        figs += _heatmaps(g, folder)
        lines += ["", "## Maps", "",
                  f"{int(g.diverged.sum())} of {g.diverged.size} cells diverged or failed; "
                  f"Theorem 1's assumption (K_D > 0 along the desired trajectory) fails in "
                  f"{int((~g.theorem1).sum())} cells.", ""]
        lines += [f"![{p.stem}](figures/{p.name})" for p in figs]
        analysis["grid"] = {"x_key": g.x_key, "y_key": g.y_key, "x": g.x, "y": g.y,
                            "rmse_e": g.rmse_e, "peak_e": g.peak_e, "rmse_tau": g.rmse_tau,
                            "diverged": g.diverged.tolist(), "theorem1": g.theorem1.tolist()}
        if _is_gain_pair(spec):
            claims = paper_claims(g)
            analysis["claims"] = claims
            lines += ["", "## The paper's gain claims", "", "| claim | verdict | measured | "
                      "criterion |", "|---|---|---|---|"]
            lines += [f"| {c['claim']} | {'PASS' if c['passed'] else 'FAIL'} | {c['measured']} |"
                      f" {c['criterion']} |" for c in claims]
    points = summarise_points(spec, rows)
    fr_t = pareto_front(points, "rmse_tau")
    fr_p = pareto_front(points, "peak_tau")
    rec = None
    tu = spec.tuning
    if "torque_limit" in tu and any(p.ok for p in points):
        from .analysis import theorem1_check

        rec = recommend(spec, points, torque_limit=tu["torque_limit"],
                        margin=tu.get("margin", 0.0),
                        certify=lambda p: theorem1_check(p.spec_run, spec.base_dir, certs))
    if any(p.ok for p in points):
        figs.append(_pareto_fig(points, fr_t, "rmse_tau", "Nm", folder, rec))
        figs.append(_pareto_fig(points, fr_p, "peak_tau", "Nm", folder, rec))
    lines += ["", "## Tuning aid", "",
              f"Pareto front of position RMSE against torque RMSE: {len(fr_t)} points; against "
              f"peak torque: {len(fr_p)} points.", "",
              "![pareto rmse_tau](figures/pareto_rmse_tau.png)",
              "![pareto peak_tau](figures/pareto_peak_tau.png)", "",
              "| " + " | ".join(spec.keys) + " | rmse_e [rad] | rmse_tau [Nm] | peak_tau [Nm] |",
              "|" + "---|" * (len(spec.keys) + 3)]
    lines += ["| " + " | ".join(f"{p.params[k]:.4g}" if isinstance(p.params[k], float) else
                                str(p.params[k]) for k in spec.keys)
              + f" | {p.rmse_e:.4g} | {p.rmse_tau:.4g} | {p.peak_tau:.4g} |" for p in fr_t[:30]]
    if rec is not None:
        lines += ["", f"### Recommended gains (torque limit {rec.torque_limit:g} Nm, margin "
                      f"{rec.margin:g})", ""]
        if rec.point is None:
            lines.append(rec.note)
        else:
            p = rec.point
            lines += [f"- {', '.join(f'`{k}` = {v:.6g}' if isinstance(v, float) else f'`{k}` = {v}' for k, v in p.params.items())}",
                      f"- rmse_e {p.rmse_e:.5g} rad, rmse_tau {p.rmse_tau:.5g} Nm, peak_tau "
                      f"{p.peak_tau:.5g} Nm (cap {(1 - rec.margin) * rec.torque_limit:.4g} Nm; "
                      f"{rec.candidates} points under it)",
                      f"- stability certificate (Theorem 1, K_D > 0 along the desired "
                      f"trajectory): {'PASS' if rec.certified else 'FAIL'} (worst K_D margin "
                      f"{rec.certificate.get('kd_margin', float('nan')):.4g} kg m^2/s)"
                      + (f"; {rec.note}" if rec.note else "")]
            rob = robustness(p, torque_limit=rec.torque_limit, rmse_target=tu.get("rmse_target"))
            if spec.draws:
                lines.append(f"- robustness over {rob['runs']} Monte Carlo draws: "
                             f"{rob['met']} meet the target ({100 * rob['share']:.1f} %: "
                             f"finished, max |tau_a| <= {rec.torque_limit:g} Nm"
                             + (f", rmse_e <= {tu['rmse_target']:g} rad" if "rmse_target" in tu
                                else "")
                             + f"); worst rmse_e {rob['worst_rmse_e']:.4g} rad, worst peak "
                             f"torque {rob['worst_peak_tau']:.4g} Nm, {rob['failed']} diverged")
            analysis["recommendation"] = {"params": p.params, "rmse_e": p.rmse_e,
                                          "rmse_tau": p.rmse_tau, "peak_tau": p.peak_tau,
                                          "certified": rec.certified, **rec.certificate,
                                          "robustness": rob, "note": rec.note}
    analysis["pareto_rmse_tau"] = [{"params": p.params, "rmse_e": p.rmse_e,
                                    "rmse_tau": p.rmse_tau} for p in fr_t]
    analysis["pareto_peak_tau"] = [{"params": p.params, "rmse_e": p.rmse_e,
                                    "peak_tau": p.peak_tau} for p in fr_p]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "analysis.json").write_text(json.dumps(jsonable(_np(analysis)), indent=1))
    out = folder / "report.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def _np(x):
    if isinstance(x, dict):
        return {k: _np(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_np(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.bool_):
        return bool(x)
    return x
