"""Reproduction of the paper's section 4: runs, metrics, claim checks, figures, report.

Everything the report states is measured here, in this run; nothing is hard-coded except the
paper's own numbers (:data:`tvic.paper.PAPER_RMSE`), which are printed beside ours.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics as M
from .controllers import comparison_controller
from .paper import LOAD_WINDOW, PAPER_RMSE, paper_scenario

VARIANTS = {"as_written": 1.0, "opposite_sign": -1.0}
GAMMA_SWEEP = (10.0, 20.0, 40.0, 80.0, 160.0, 320.0)  # Gamma = g I
SMALL_GAMMA_SWEEP = (0.002, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32)  # gamma


def _metrics(res, mrac: bool) -> dict:
    m = M.summary(res, load_window=LOAD_WINDOW)
    if not mrac:
        for k in ("max_lyapunov_increase", "max_lyapunov_increase_time", "min_kd_eigenvalue"):
            m.pop(k, None)
    return m


@dataclass
class ReproduceSummary:
    out: Path
    metrics: dict
    claims: list
    figures: list = field(default_factory=list)

    def table(self):
        """A rich table of the paper's RMSE beside ours (the CLI prints it)."""
        from rich.table import Table

        t = Table(title="Position RMSE \\[rad], paper vs tvic")
        for c in ("controller", "paper", "tvic as written", "tvic opposite sign"):
            t.add_column(c)
        for ctrl in ("mrac", "comparison"):
            row = [ctrl, "(%.3f, %.3f)" % PAPER_RMSE[ctrl]]
            for v in VARIANTS:
                r = self.metrics["variants"][v][ctrl]["rmse_position"]
                row.append("(%.3f, %.3f)" % tuple(r))
            t.add_row(*row)
        passed = sum(c["passed"] for c in self.claims)
        t.caption = f"claims of section 4 checked: {passed}/{len(self.claims)} pass (see report.md)"
        return t


#: number of simulations in :func:`run_study` (for progress reporting)
N_RUNS = 2 * len(VARIANTS) + len(GAMMA_SWEEP) + len(SMALL_GAMMA_SWEEP) + 2 * len(VARIANTS)


def run_study(progress=None):
    """All runs of the reproduction. Returns ``(results, metrics, studies)``.

    ``progress(label)`` is called after each of the :data:`N_RUNS` simulations.
    """
    tick = progress or (lambda label: None)
    results, variants = {}, {}
    for v, sign in VARIANTS.items():
        sc = paper_scenario(sign)
        rm = sc.run(sc.mrac())
        tick(f"{v}: mrac")
        rc = sc.run(sc.comparison())
        tick(f"{v}: comparison")
        results[v] = {"mrac": rm, "comparison": rc}
        variants[v] = {"mrac": _metrics(rm, True), "comparison": _metrics(rc, False)}
    sc = paper_scenario(1.0)
    studies = {"Gamma": {}, "gamma": {}, "sensitivity": {}}
    for g in GAMMA_SWEEP:
        r = sc.run(sc.mrac(Gamma=g))
        tick(f"Gamma = {g:g} I")
        studies["Gamma"][str(g)] = _metrics(r, True)
    for g in SMALL_GAMMA_SWEEP:
        r = sc.run(sc.mrac(gamma=g))
        tick(f"gamma = {g:g}")
        studies["gamma"][str(g)] = _metrics(r, True)
    # readings of the unstated details, reported openly (not used to tune anything)
    for v, sign in VARIANTS.items():
        s2 = paper_scenario(sign)
        r = s2.run(s2.mrac(include_lambda_dot=False))
        tick(f"{v}: mrac without Lambda'")
        studies["sensitivity"][f"mrac_without_lambda_dot/{v}"] = _metrics(r, True)
        r = s2.run(comparison_controller(s2.plant, 0.04, damping_rho=np.zeros(3)))
        tick(f"{v}: comparison, zero-model damping")
        studies["sensitivity"][f"comparison_damping_from_zero_model/{v}"] = _metrics(r, False)
    return results, {"variants": variants}, studies


def _claims(results, metrics, studies) -> list:
    """Each qualitative claim of section 4, measured."""
    claims = []

    def add(claim, measured, criterion, passed, variant="as_written"):
        claims.append({"claim": claim, "variant": variant, "measured": measured,
                       "criterion": criterion, "passed": bool(passed)})

    for v in VARIANTS:
        r = results[v]["mrac"]
        s = r.signals
        t = s["t"]
        add("The closed loop stays bounded (uniform stability) with rho_hat(0) = 0",
            f"status {r.status}, max |e| = {np.abs(s['e']).max():.3f} rad",
            "run completes, errors finite", r.ok and np.all(np.isfinite(s["e"])), v)
        e = np.abs(s["e"])
        k65, k10, k145, k20 = (int(round(x / r.meta["dt"])) for x in (6.5, 10.0, 14.5, 20.0))
        # slowest closed-loop rate predicted on s = 0: eigenvalues of Lambda = gamma M^-1
        lam = np.linalg.eigvals(r.meta["gamma"] * np.linalg.inv(
            paper_scenario().plant.mass_matrix(s["q_d"][-1]))).real.min()
        rate = np.log(e[k65] / e[k10]) / 3.5
        add("Errors converge once the task becomes regulation (t > 6 s), and after the loads",
            f"|e| at 6.5 / 10 s = {np.round(e[k65], 3).tolist()} / {np.round(e[k10], 3).tolist()} rad; "
            f"at 14.5 / 20 s = {np.round(e[k145], 3).tolist()} / {np.round(e[k20], 3).tolist()} rad; "
            f"measured decay rate {np.round(rate, 4).tolist()} 1/s vs slowest rate of Lambda = gamma M^-1 "
            f"{lam:.4f} 1/s (time constant {1 / lam:.0f} s)",
            "|e| decreases on both intervals, every joint", np.all(e[k10] < e[k65]) and np.all(e[k20] < e[k145]), v)
        rho = s["rho_hat"]
        w = (t >= 9.0) & (t <= 10.0)
        drift = np.abs(rho[w].max(0) - rho[w].min(0)).max()
        add("The parameter estimates settle to constants",
            f"max change of rho_hat over [9, 10] s = {drift:.2e}; final {np.round(rho[-1], 4).tolist()}",
            "change below 1e-3 (|rho| ~ 0.3)", drift < 1e-3, v)
        tau0 = np.abs(s["tau_a"][w]).max()
        add("The actuation torques converge to zero before the loads",
            f"max |tau_a| over [9, 10] s = {tau0:.2e} Nm", "below 0.05 Nm", tau0 < 0.05, v)
        mt = np.array(metrics["variants"][v]["mrac"]["mean_tau_load"])
        te = s["tau_e"][M.window_mask(t, LOAD_WINDOW, left_open=True)][0]
        add("During the loads the mean actuation balances them (tau_a = -tau_e by (1))",
            f"mean tau_a on (10, 14] s = {np.round(mt, 3).tolist()} Nm, tau_e = {te.tolist()} Nm",
            "|mean tau_a + tau_e| < 0.1 Nm per joint", np.all(np.abs(mt + te) < 0.1), v)
        add("The paper's text: mean tau_a = (5, -5) Nm during the loads",
            f"mean tau_a = {np.round(mt, 3).tolist()} Nm",
            "within 0.1 Nm of (5, -5)", np.all(np.abs(mt - np.array([5.0, -5.0])) < 0.1), v)
        lw = M.window_mask(t, (11.0, 14.0), left_open=True)
        e_std = s["e"][lw].std(0)
        tau_std = s["tau_a"][lw].std(0)
        add("Under constant loads the deviations vary with K(t), and tau_a fluctuates",
            f"std of e on (11, 14] s = {np.round(e_std, 4).tolist()} rad; std of tau_a = "
            f"{np.round(tau_std, 4).tolist()} Nm", "std of e > 0.01 rad on some joint and std of tau_a > 0",
            np.any(e_std > 0.01) and np.all(tau_std > 0), v)
        mr = metrics["variants"][v]
        add("The MRAC controller tracks better than the comparison controller (RMSE)",
            f"MRAC {np.round(mr['mrac']['rmse_position'], 3).tolist()} vs comparison "
            f"{np.round(mr['comparison']['rmse_position'], 3).tolist()} rad",
            "MRAC RMSE smaller on both joints",
            np.all(np.array(mr["mrac"]["rmse_position"]) < np.array(mr["comparison"]["rmse_position"])), v)
        add("The MRAC controller has the smaller peak error",
            f"MRAC {np.round(mr['mrac']['peak_error'], 3).tolist()} vs comparison "
            f"{np.round(mr['comparison']['peak_error'], 3).tolist()} rad",
            "MRAC peak smaller on both joints",
            np.all(np.array(mr["mrac"]["peak_error"]) < np.array(mr["comparison"]["peak_error"])), v)
        for ctrl in ("mrac", "comparison"):
            ours = np.array(mr[ctrl]["rmse_position"])
            paper = np.array(PAPER_RMSE[ctrl])
            add(f"Position RMSE of the {ctrl} controller equals the paper's {tuple(paper.tolist())} rad",
                f"{np.round(ours, 3).tolist()} rad (relative difference "
                f"{np.round((ours - paper) / paper * 100, 1).tolist()} %)",
                "within 10 % per joint", np.all(np.abs(ours - paper) <= 0.1 * paper), v)
    G = studies["Gamma"]
    keys = sorted(G, key=float)
    rp = [np.mean(G[k]["rmse_position"]) for k in keys]
    pk = [np.max(G[k]["peak_error"]) for k in keys]
    rt = [np.mean(G[k]["rmse_torque"]) for k in keys]
    def trend(v, sign):
        d = np.sign(np.diff(v))
        return f"{int(np.sum(d == sign))} of {len(d)} steps go that way"

    add("Larger Gamma: larger position RMSE",
        "Gamma " + ", ".join(keys) + f": mean RMSE {np.round(rp, 4).tolist()} rad ({trend(rp, 1)})",
        "increasing over the sweep", np.all(np.diff(rp) > 0))
    add("Larger Gamma: larger peak error",
        f"max peak {np.round(pk, 4).tolist()} rad ({trend(pk, 1)})", "increasing over the sweep",
        np.all(np.diff(pk) > 0))
    add("Larger Gamma: smaller torque RMSE",
        f"mean torque RMSE {np.round(rt, 3).tolist()} Nm ({trend(rt, -1)})", "decreasing over the sweep",
        np.all(np.diff(rt) < 0))
    g = studies["gamma"]
    gk = sorted(g, key=float)
    gr = [np.mean(g[k]["rmse_position"]) if g[k]["status"] == "ok" else np.inf for k in gk]
    best = gk[int(np.argmin(gr))]
    div = [k for k in gk if g[k]["status"] != "ok"]
    add("gamma too small or too large degrades performance",
        "gamma " + ", ".join(gk) + f": mean RMSE {np.round(gr, 4).tolist()} rad (best at {best})"
        + (f"; diverged at 1 kHz for gamma = {', '.join(div)} (K_D / M ~ K / gamma exceeds the "
           "fixed-step RK4 stability limit: a numerical, sampling-rate limit)" if div else ""),
        "the RMSE at both ends exceeds the best value (a diverged run counts as degraded)",
        gr[0] > min(gr) and gr[-1] > min(gr) and best not in (gk[0], gk[-1]))
    return claims


def _figures(results, out: Path) -> list:
    from . import plotting as P

    spans = [LOAD_WINDOW]
    paths = []
    for v in VARIANTS:
        rm = {"MRAC": results[v]["mrac"]}
        rc = {"comparison": results[v]["comparison"]}
        d = out / v
        names = ["$\\rho_1$", "$\\rho_2$", "$\\rho_3$"]
        figs = {
            "fig1_positions": P.fig_positions(rm, "Fig. 1: joint positions and desired (MRAC)", spans),
            "fig2_errors": P.fig_signal(rm, "e", "e [rad]", "Fig. 2: joint errors (MRAC)", spans),
            "fig3_estimates": P.fig_signal(rm, "rho_hat", "rho [kg m^2]",
                                           "Fig. 3: parameter estimates (MRAC)", spans,
                                           columns_label=names),
            "fig4_torques": P.fig_signal(rm, "tau_a", "tau [Nm]", "Fig. 4: actuation torques (MRAC)", spans),
            "fig5_torques_zoom": P.fig_signal(rm, "tau_a", "tau [Nm]",
                                              "Fig. 5: actuation torques under load, 10-14 s (MRAC)",
                                              spans, xlim=(9.8, 14.2)),
            "fig6_positions_comparison": P.fig_positions(rc, "Fig. 6: joint positions (comparison)", spans),
            "fig7_errors_comparison": P.fig_signal(rc, "e", "e [rad]", "Fig. 7: joint errors (comparison)", spans),
            "fig8_torques_comparison": P.fig_signal(rc, "tau_a", "tau [Nm]",
                                                    "Fig. 8: actuation torques (comparison)", spans),
            "fig9_lyapunov": P.fig_lyapunov(rm, "V(t) of Theorem 1 and the K_D margin (MRAC)", spans),
        }
        for name, f in figs.items():
            paths.append(P.save(f, d / f"{name}.png"))
    return paths


def reproduce_paper(out="results/paper", progress=None) -> ReproduceSummary:
    """Run the reproduction and write ``report.md``, ``metrics.json`` and the figures."""
    from .report import write_report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results, metrics, studies = run_study(progress)
    claims = _claims(results, metrics, studies)
    figures = _figures(results, out)
    data = dict(metrics)
    data["studies"] = studies
    data["claims"] = claims
    data["paper"] = {"rmse_position": {k: list(v) for k, v in PAPER_RMSE.items()}}
    (out / "metrics.json").write_text(json.dumps(data, indent=2))
    write_report(out / "report.md", metrics, studies, claims, figures, out)
    return ReproduceSummary(out, metrics, claims, figures)
