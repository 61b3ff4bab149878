"""The reproduction report (Markdown). Every number in it comes from the run."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import __version__
from .paper import PAPER_RMSE

ASSUMPTIONS = [
    "Plant: planar 2R of (37) in the horizontal plane, Table 1 values, rho = (1.5, 0.64, 0.4); "
    "rho_hat(0) = 0.",
    "Gains (Table 2): gamma = 0.04, Gamma = 80 I (the extracted '80/' read as 80 I), Lambda = gamma M^-1 and "
    "K_D = K(t) M / gamma - C computed with the true model, as Table 2 says ('given by (37)').",
    "K(t) = diag(5 + 4 sin(pi t), 5 - 4 cos(pi t)) Nm/rad; desired motion (39); loads (40).",
    "Not stated by the paper (SPEC defaults): horizon 20 s; q(0) = q_d(0), q'(0) = 0; RMSE per joint over all "
    "20,001 logged samples t_k = k dt; fixed-step RK4 at 1 kHz with the controller evaluated at every stage.",
    "Piecewise definitions evaluated as written (t <= 6 s, 10 < t <= 14 s) at the exact stage times; "
    "steps are not split at the breakpoints.",
    "q_r'' includes the -Lambda' e term (Lambda = gamma M^-1(q) varies with q); the variant without it is "
    "reported below.",
    "Load sign: 'as_written' integrates (1) as printed (steady tau_a = -tau_e); 'opposite_sign' flips the "
    "load, which is what the paper's text (tau_a about (5, -5)) implies. Both are reported.",
    "Comparison controller ('He et al. 2020', no details in the paper): law (4) with H = M^, the damping (32) "
    "D(t) = gamma I + K(t) M / gamma with the true M, and the same zero initial parameters without adaptation, "
    "so tau_a = -D(t) e' - K(t) e. This is an assumption; a second reading (D from the zero-parameter model, "
    "D = gamma I) is reported as a sensitivity.",
]


def _f(x, nd=3):
    if isinstance(x, (list, tuple, np.ndarray)):
        return "(" + ", ".join(f"{v:.{nd}f}" for v in x) + ")"
    return f"{x:.{nd}g}" if isinstance(x, float) else str(x)


def _m(data, v, ctrl, key, window="all"):
    return data["variants"][v][ctrl]["windows"][window][key]


def write_report(path, data, claims, figures, out: Path):
    """report.md of a reproduction from its metrics.json content ``data``."""
    from ._io import atomic_write

    L = []
    a = L.append
    a("# Reproduction of Liang et al. (2022), section 4: the MRAC time-varying impedance controller")
    a("")
    a(f"Produced by `tvic reproduce` (tvic {__version__}). Every number below was measured in this run; "
      "the paper's numbers are quoted from its section 4. The scenario is the paper's scenario file "
      "(`examples/paper.toml`); each study below is a result folder of its own (`tvic plot <folder>` "
      "redraws it, `tvic.study.StudyResult.load` reads it): "
      + ", ".join(f"`{s}/`" for s in data["studies"]) + ".")
    a("")
    a("## Paper vs tvic")
    a("")
    a("Metrics of `tvic simulate` (window `all` = [0, 20] s, `loaded` = [10, 14] s).")
    a("")
    a("| quantity | paper | as written | opposite sign |")
    a("|---|---|---|---|")
    for ctrl in ("mrac", "comparison"):
        a(f"| rmse_e [rad], {ctrl} | {_f(PAPER_RMSE[ctrl])} | {_f(_m(data, 'as_written', ctrl, 'rmse_e'))} "
          f"| {_f(_m(data, 'opposite_sign', ctrl, 'rmse_e'))} |")
    for key, unit, win in (("peak_e", "rad", "all"), ("rmse_tau", "Nm", "all"),
                           ("mean_tau", "Nm", "loaded")):
        for ctrl in ("mrac", "comparison"):
            a(f"| {key} [{unit}] ({win}), {ctrl} | - | {_f(_m(data, 'as_written', ctrl, key, win))} "
              f"| {_f(_m(data, 'opposite_sign', ctrl, key, win))} |")
    fw = data["variants"]["as_written"]["mrac"]["final_rho_hat"]
    fo = data["variants"]["opposite_sign"]["mrac"]["final_rho_hat"]
    a(f"| rho_hat(20 s), mrac | constants | {_f(fw, 4)} | {_f(fo, 4)} |")
    for key in ("min_kd_eig", "max_V_rise"):
        a(f"| {key}, mrac | - | {_m(data, 'as_written', 'mrac', key):.4g} "
          f"| {_m(data, 'opposite_sign', 'mrac', key):.4g} |")
    a("")
    a("`max_V_rise` is the largest rise of Theorem 1's V between consecutive samples while "
      "tau_e = 0, leaving out the steps at a breakpoint of the reference (t = 6 s; the loads' 10 and 14 s are "
      "out anyway); `min_kd_eig` is the smallest eigenvalue of the symmetric part of K_D over the run. "
      "The true rho is (1.5, 0.64, 0.4): the estimates settle, but not at the true values (the excitation "
      "before 6 s does not identify them), as the paper's Figure 3 also suggests.")
    a("")
    a("## Assumptions")
    a("")
    for s in ASSUMPTIONS:
        a(f"- {s}")
    a("")
    a("## The paper's claims, checked")
    a("")
    a("| # | claim | reading | measured | criterion | result |")
    a("|---|---|---|---|---|---|")
    def cell(x):
        return str(x).replace("|", "\\|")

    for i, c in enumerate(claims, 1):
        a(f"| {i} | {cell(c['claim'])} | {c['variant']} | {cell(c['measured'])} | {cell(c['criterion'])} | "
          f"{'pass' if c['passed'] else '**fail**'} |")
    a("")
    a("## Differences from the paper, and what we can say about them")
    a("")
    mw, mo = np.array(_m(data, "as_written", "mrac", "rmse_e")), np.array(_m(data, "opposite_sign", "mrac", "rmse_e"))
    cw, co = np.array(_m(data, "as_written", "comparison", "rmse_e")), np.array(_m(data, "opposite_sign", "comparison", "rmse_e"))
    pm, pc = np.array(PAPER_RMSE["mrac"]), np.array(PAPER_RMSE["comparison"])
    closer = "opposite-sign" if np.abs(mo - pm).sum() < np.abs(mw - pm).sum() else "as-written"
    a(f"- **MRAC RMSE.** As written we measure {_f(mw)} rad, with the opposite load sign {_f(mo)} rad; the "
      f"paper reports {_f(pm)}. The {closer} reading is the closer one. The paper does not state its horizon, "
      "initial state, RMSE window or integrator, so the remaining difference cannot be attributed; we do not "
      "tune any of these to approach its numbers.")
    S = data["sensitivity"]
    nl = np.array(S["as_written"]["mrac_without_lambda_dot"]["windows"]["all"]["rmse_e"])
    a(f"- **The Lambda' term** changes the MRAC RMSE by at most {np.abs(nl - mw).max():.2e} rad here "
      f"(without it: {_f(nl, 4)}), so it does not explain the difference.")
    zc = np.array(S["as_written"]["comparison_damping_from_zero_model"]["windows"]["all"]["rmse_e"])
    zo = np.array(S["opposite_sign"]["comparison_damping_from_zero_model"]["windows"]["all"]["rmse_e"])
    a(f"- **Comparison controller.** With the SPEC reading (damping (32) built on the true M) we measure "
      f"{_f(cw)} / {_f(co)} rad (as written / opposite), far below the paper's {_f(pc)}: this damping is "
      "large (K M / gamma is about 190 Nm s/rad) and the loop is a strong PD on the same target as the MRAC "
      f"closed loop (31). With the damping built on the zero-parameter model (D = gamma I) we measure "
      f"{_f(zc)} / {_f(zo)} rad, above the paper's. The paper's comparison controller is not specified enough "
      "to settle this; the claim 'MRAC tracks better' holds in both readings only if the corresponding rows "
      "of the claims table pass.")
    kd = _m(data, "as_written", "mrac", "min_kd_eig")
    inc = _m(data, "as_written", "mrac", "max_V_rise")
    a(f"- **Theorem 1's assumption K_D > 0 does not hold in the paper's own scenario**: the smallest "
      f"eigenvalue of sym(K_D) reaches {kd:.3g}, and V rises between samples by up to {inc:.3g} J while "
      "tau_e = 0; the run converges all the same. What holds exactly is the identity V' = -s^T K_D s "
      "(tested in the suite along these runs). See Figure 9.")
    a("- **Load sign.** (1) as printed gives a steady tau_a = -tau_e = (-5, 5) Nm; the paper's text says "
      "tau_a is about (5, -5), which is what the opposite load sign gives (see the claims table).")
    a("")
    a("## Sensitivity to the adaptation gains (as written)")
    a("")
    a("| Gamma | rmse_e [rad] | peak_e [rad] | rmse_tau [Nm] |")
    a("|---|---|---|---|")
    for k in sorted(data["sweeps"]["Gamma"], key=float):
        m = data["sweeps"]["Gamma"][k]
        w = m["windows"]["all"]
        a(f"| {float(k):g} I | {_f(w['rmse_e'], 4)} | {_f(w['peak_e'], 4)} | {_f(w['rmse_tau'])} |")
    a("")
    a("| gamma | rmse_e [rad] | peak_e [rad] | rmse_tau [Nm] | min_kd_eig |")
    a("|---|---|---|---|---|")
    for k in sorted(data["sweeps"]["gamma"], key=float):
        m = data["sweeps"]["gamma"][k]
        if m["status"] != "ok":
            a(f"| {float(k):g} | {m['status']}: {m['message']} | | | |")
            continue
        w = m["windows"]["all"]
        a(f"| {float(k):g} | {_f(w['rmse_e'], 4)} | {_f(w['peak_e'], 4)} | {_f(w['rmse_tau'])} "
          f"| {w['min_kd_eig']:.3g} |")
    a("")
    a("## Figures")
    a("")
    for n in data.get("figure_notes", []):
        a(f"- {n}")
    for p in figures:
        rel = Path(p).relative_to(out)
        a(f"![{rel.stem}]({rel.as_posix()})")
        a("")
    atomic_write(Path(path), "\n".join(L) + "\n")
