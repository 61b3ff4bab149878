"""Reproduction of the paper's section 4: studies over the paper's scenario file, its claims
checked on their results, figures and a report.

Everything the report states is measured here, in this run; nothing is hard-coded except the
paper's own numbers (:data:`tvic.paper.PAPER_RMSE`), which are printed beside ours.

The scenario is :data:`PAPER_TOML` (the same file as ``examples/paper.toml``; ``tvic simulate
examples/paper.toml`` runs the first study). Each study is a :class:`tvic.study.StudyResult`
saved in a folder of its own inside the reproduction (signals, metrics, figures, manifest), so
that ``tvic plot`` and ``StudyResult.load`` read it:

- ``as_written``, ``opposite_sign``: the MRAC and comparison controllers with ``load.sign``
  = +1 and -1 (the two readings of the load sign, SPEC section 4);
- ``sweep_Gamma``, ``sweep_gamma``: MRAC with Gamma = g I (:data:`GAMMA_SWEEP`) and with
  gamma (:data:`SMALL_GAMMA_SWEEP`), as written (signals logged every 10th sample), run as
  sweeps (:func:`gain_sweep_study`, :mod:`tvic.sweep`; the 30 x 30 map is
  ``tvic sweep examples/paper_gains.toml``);
- ``sensitivity_<variant>``: the unstated details read the other way (MRAC without the
  Lambda' term; the comparison controller's damping from the zero model).

Metrics are the one metric set of :mod:`tvic.metrics` (``rmse_e``, ``peak_e``, ``rmse_tau``,
``mean_tau``, ...), the names of ``tvic simulate``'s metrics.json. The claims are a registry
(:data:`CLAIMS`) of functions of the :class:`Evidence`; each returns what it measured, its
criterion and its verdict.
"""
from __future__ import annotations

import copy
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import metrics as M
from .paper import PAPER_RMSE

#: The paper's scenario (identical to examples/paper.toml).
PAPER_TOML = Path(__file__).resolve().parent / "data" / "paper.toml"
#: The two readings of the load sign: ``load.sign`` of each variant.
VARIANTS = {"as_written": 1, "opposite_sign": -1}
#: How figure titles name the variants.
VARIANT_TITLES = {"as_written": "load sign as written", "opposite_sign": "opposite load sign"}
GAMMA_SWEEP = (10.0, 20.0, 40.0, 80.0, 160.0, 320.0)  # Gamma = g I
SMALL_GAMMA_SWEEP = (0.002, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32)  # gamma
#: What the sweeps log (metrics always use every sample).
SWEEP_LOG = {"signals": ["q", "q_d", "e", "tau_a", "tau_e", "rho_hat", "V", "kd_min_eig"],
             "every": 10}


def paper_raw() -> dict:
    """The paper's scenario file, parsed (a fresh copy)."""
    return tomllib.loads(PAPER_TOML.read_text())


def _mrac_entry(raw) -> dict:
    return next(c for c in raw["controllers"] if c["type"] == "mrac")


def _comparison_entry(raw) -> dict:
    return next(c for c in raw["controllers"] if c["type"] == "comparison")


def study_specs() -> list:
    """``(folder name, variant, controllers or None, log or None)`` of every study."""
    raw = paper_raw()
    mrac, comp = _mrac_entry(raw), _comparison_entry(raw)
    specs = [(v, v, None, None) for v in VARIANTS]
    specs.append(("sweep_Gamma", "as_written",
                  [mrac | {"label": f"Gamma_{g:g}", "Gamma": g} for g in GAMMA_SWEEP], SWEEP_LOG))
    specs.append(("sweep_gamma", "as_written",
                  [mrac | {"label": f"gamma_{g:g}", "gamma": g} for g in SMALL_GAMMA_SWEEP],
                  SWEEP_LOG))
    for v in VARIANTS:
        specs.append((f"sensitivity_{v}", v,
                      [mrac | {"label": "mrac_without_lambda_dot", "include_lambda_dot": False},
                       comp | {"label": "comparison_damping_from_zero_model",
                               "damping_model": "zero"}], SWEEP_LOG))
    return specs


def paper_study_scenario(variant: str = "as_written", controllers=None, log=None,
                         what: str = ""):
    """The :class:`tvic.scenario.Scenario` of the paper's file with ``load.sign`` of
    ``variant`` (and other controllers or log settings, for the sweeps; ``what`` names the
    study in the figure titles)."""
    from .scenario import parse_scenario

    raw = paper_raw()
    raw["load"]["sign"] = VARIANTS[variant]
    raw["scenario"]["variant"] = (f"{what}, " if what else "") + VARIANT_TITLES[variant]
    if controllers is not None:
        raw["controllers"] = copy.deepcopy(controllers)
    if log is not None:
        raw["log"] = copy.deepcopy(log)
    return parse_scenario(raw, base_dir=PAPER_TOML.parent, default_name="paper")


#: Number of simulations of :func:`run_studies` (for progress reporting).
N_RUNS = 2 * len(VARIANTS) + len(GAMMA_SWEEP) + len(SMALL_GAMMA_SWEEP) + 2 * len(VARIANTS)


def run_studies(progress=None) -> dict:
    """Every study of the reproduction, ``{folder name: StudyResult}`` in the order of
    :func:`study_specs`. ``progress(label)`` is called after each of the :data:`N_RUNS`
    simulations."""
    tick = progress or (lambda label: None)
    out = {}
    for name, variant, ctrls, log in study_specs():
        what = name.split("_")[0].replace("sweep", f"{name[6:]} sweep") \
            if name.startswith(("sweep", "sensitivity")) else ""
        try:
            sc = paper_study_scenario(variant, ctrls, log, what)
            if name in GAIN_SWEEPS:
                out[name] = gain_sweep_study(sc, name, tick)
            else:
                out[name] = sc.run(progress=lambda ev, label, i, n, name=name:
                                   tick(f"{name}: {label}") if ev == "done" else None)
        except KeyboardInterrupt:
            break  # between two studies: the finished ones are kept
        if out[name].interrupted:
            break  # the study kept its finished runs; the later studies are not run
    return out


#: The gain sweeps: study folder -> (MRAC key, values, label prefix).
GAIN_SWEEPS = {"sweep_Gamma": ("Gamma", GAMMA_SWEEP, "Gamma_"),
               "sweep_gamma": ("gamma", SMALL_GAMMA_SWEEP, "gamma_")}


def gain_sweep_study(sc, name: str, tick=lambda label: None, threads: int = 2):
    """The study ``name`` of :data:`GAIN_SWEEPS` run as a sweep (:mod:`tvic.sweep`: the
    paper's MRAC controller with one gain varied, runs in ``threads`` threads, signals kept),
    returned as the :class:`tvic.study.StudyResult` of the study scenario ``sc`` (the same
    controllers, labelled ``Gamma_<g>`` / ``gamma_<g>``)."""
    from .simulation.result import SimulationResult
    from .study import study_result
    from .sweep import parse_sweep, run_batch

    key, values, prefix = GAIN_SWEEPS[name]
    raw = {"sweep": {"name": name, "base": PAPER_TOML.name, "controllers": ["mrac"]},
           "set": {"load.sign": VARIANTS["as_written"], "log": copy.deepcopy(SWEEP_LOG)},
           "vary": [{"key": f"controllers.mrac.{key}", "values": list(values)}],
           "keep": {"every": 1}}
    spec = parse_sweep(raw, base_dir=PAPER_TOML.parent)

    def label(rec):
        return f"{prefix}{rec.params[f'controllers.mrac.{key}']:g}"

    recs = run_batch(spec.runs, spec.base_dir, threads=threads,
                     on_record=lambda rec: tick(f"{name}: {label(rec)}"))
    results, walls = {}, {}
    for rec in recs:
        if rec.status == "error":
            raise ValueError(f"{name}: {label(rec)}: {rec.message}")
        res = SimulationResult(rec.signals, rec.status, rec.message, rec.meta)
        res.meta["label"] = res.meta["controller"] = label(rec)   # the study's label
        results[label(rec)] = res
        walls[label(rec)] = rec.wall
    results = {lab: results[lab] for lab in sc.controllers if lab in results}
    return study_result(sc, results, walls)


def complete(studies: dict) -> bool:
    """Every study of :func:`study_specs` ran to its end (none interrupted)."""
    return [n for n, *_ in study_specs()] == list(studies) and \
        not any(st.interrupted for st in studies.values())


# --- the claims ---------------------------------------------------------------------------

@dataclass
class Evidence:
    """What the claims are checked on.

    Attributes
    ----------
    runs : dict
        ``{variant: {controller label: SimulationResult}}`` at full resolution.
    metrics : dict
        ``{variant: {label: metrics of the study}}`` (the ``controllers`` entry of a study's
        metrics.json: ``status``, ``windows`` -> ``{window: metric set}``).
    sweeps : dict
        ``{"Gamma": {g: metrics}, "gamma": {g: metrics}}`` keyed by the swept value.
    rho_true : ndarray
        The plant's true parameters.
    mass_matrix : callable
        ``M(q)`` of the plant (the rate of Lambda = gamma M^-1).
    """

    runs: dict
    metrics: dict
    sweeps: dict
    rho_true: np.ndarray
    mass_matrix: Callable


def _m(ev, v, ctrl, key, window="all"):
    return np.array(ev.metrics[v][ctrl]["windows"][window][key], dtype=float)


def _at(r, t):
    return int(round(t / r.meta["dt"]))


def claim_bounded(ev, v):
    r = ev.runs[v]["mrac"]
    e = r.signals["e"]
    return (f"status {r.status}, max |e| = {np.abs(e).max():.3f} rad",
            "run completes, errors finite", r.ok and bool(np.all(np.isfinite(e))))


def claim_errors_converge(ev, v):
    r = ev.runs[v]["mrac"]
    e = np.abs(r.signals["e"])
    k65, k10, k145, k20 = (_at(r, x) for x in (6.5, 10.0, 14.5, 20.0))
    # slowest closed-loop rate predicted on s = 0: eigenvalues of Lambda = gamma M^-1
    lam = np.linalg.eigvals(r.meta["gamma"] * np.linalg.inv(
        ev.mass_matrix(r.signals["q_d"][-1]))).real.min()
    rate = np.log(e[k65] / e[k10]) / 3.5
    return (f"|e| at 6.5 / 10 s = {np.round(e[k65], 3).tolist()} / "
            f"{np.round(e[k10], 3).tolist()} rad; at 14.5 / 20 s = "
            f"{np.round(e[k145], 3).tolist()} / {np.round(e[k20], 3).tolist()} rad; measured "
            f"decay rate {np.round(rate, 4).tolist()} 1/s vs slowest rate of Lambda = gamma M^-1 "
            f"{lam:.4f} 1/s (time constant {1 / lam:.0f} s)",
            "|e| decreases on both intervals, every joint",
            bool(np.all(e[k10] < e[k65]) and np.all(e[k20] < e[k145])))


def claim_estimates_settle(ev, v):
    r = ev.runs[v]["mrac"]
    t, rho = r.signals["t"], r.signals["rho_hat"]
    w = (t >= 9.0) & (t <= 10.0)
    drift = np.abs(rho[w].max(0) - rho[w].min(0)).max()
    return (f"max change of rho_hat over [9, 10] s = {drift:.2e}; final "
            f"{np.round(rho[-1], 4).tolist()}", "change below 1e-3 (|rho| ~ 0.3)",
            bool(drift < 1e-3))


def claim_torques_vanish(ev, v):
    r = ev.runs[v]["mrac"]
    t = r.signals["t"]
    w = (t >= 9.0) & (t <= 10.0)
    tau0 = np.abs(r.signals["tau_a"][w]).max()
    return (f"max |tau_a| over [9, 10] s = {tau0:.2e} Nm", "below 0.05 Nm", bool(tau0 < 0.05))


def _load(ev, v):
    r = ev.runs[v]["mrac"]
    t = r.signals["t"]
    on = M.window_mask(t, (10.0, 14.0), left_open=True)
    return _m(ev, v, "mrac", "mean_tau", "loaded"), r.signals["tau_e"][on][0]


def claim_load_balanced(ev, v):
    mt, te = _load(ev, v)
    return (f"mean tau_a on [10, 14] s = {np.round(mt, 3).tolist()} Nm, tau_e = "
            f"{te.tolist()} Nm", "|mean tau_a + tau_e| < 0.1 Nm per joint",
            bool(np.all(np.abs(mt + te) < 0.1)))


def claim_paper_load_text(ev, v):
    mt, _ = _load(ev, v)
    return (f"mean tau_a = {np.round(mt, 3).tolist()} Nm", "within 0.1 Nm of (5, -5)",
            bool(np.all(np.abs(mt - np.array([5.0, -5.0])) < 0.1)))


def claim_deviations_vary(ev, v):
    r = ev.runs[v]["mrac"]
    lw = M.window_mask(r.signals["t"], (11.0, 14.0), left_open=True)
    e_std = r.signals["e"][lw].std(0)
    tau_std = r.signals["tau_a"][lw].std(0)
    return (f"std of e on (11, 14] s = {np.round(e_std, 4).tolist()} rad; std of tau_a = "
            f"{np.round(tau_std, 4).tolist()} Nm",
            "std of e > 0.01 rad on some joint and std of tau_a > 0",
            bool(np.any(e_std > 0.01) and np.all(tau_std > 0)))


def claim_mrac_better_rmse(ev, v):
    a, b = _m(ev, v, "mrac", "rmse_e"), _m(ev, v, "comparison", "rmse_e")
    return (f"MRAC {np.round(a, 3).tolist()} vs comparison {np.round(b, 3).tolist()} rad",
            "MRAC RMSE smaller on both joints", bool(np.all(a < b)))


def claim_mrac_better_peak(ev, v):
    a, b = _m(ev, v, "mrac", "peak_e"), _m(ev, v, "comparison", "peak_e")
    return (f"MRAC {np.round(a, 3).tolist()} vs comparison {np.round(b, 3).tolist()} rad",
            "MRAC peak smaller on both joints", bool(np.all(a < b)))


def _rmse_equals_paper(ctrl):
    def claim(ev, v):
        ours, paper = _m(ev, v, ctrl, "rmse_e"), np.array(PAPER_RMSE[ctrl])
        return (f"{np.round(ours, 3).tolist()} rad (relative difference "
                f"{np.round((ours - paper) / paper * 100, 1).tolist()} %)", "within 10 % per joint",
                bool(np.all(np.abs(ours - paper) <= 0.1 * paper)))
    return claim


def _sweep(ev, name, key, reduce):
    s = ev.sweeps[name]
    keys = sorted(s)
    vals = [reduce(s[k]["windows"]["all"][key]) if s[k]["status"] == "ok" else np.inf
            for k in keys]
    return keys, vals


def _trend(v, sign):
    d = np.sign(np.diff(v))
    return f"{int(np.sum(d == sign))} of {len(d)} steps go that way"


def claim_Gamma_rmse(ev):
    keys, rp = _sweep(ev, "Gamma", "rmse_e", np.mean)
    return ("Gamma " + ", ".join(f"{k:g}" for k in keys) +
            f": mean RMSE {np.round(rp, 4).tolist()} rad ({_trend(rp, 1)})",
            "increasing over the sweep", bool(np.all(np.diff(rp) > 0)))


def claim_Gamma_peak(ev):
    _, pk = _sweep(ev, "Gamma", "peak_e", np.max)
    return (f"max peak {np.round(pk, 4).tolist()} rad ({_trend(pk, 1)})",
            "increasing over the sweep", bool(np.all(np.diff(pk) > 0)))


def claim_Gamma_torque(ev):
    _, rt = _sweep(ev, "Gamma", "rmse_tau", np.mean)
    return (f"mean torque RMSE {np.round(rt, 3).tolist()} Nm ({_trend(rt, -1)})",
            "decreasing over the sweep", bool(np.all(np.diff(rt) < 0)))


def claim_gamma_optimum(ev):
    gk, gr = _sweep(ev, "gamma", "rmse_e", np.mean)
    best = gk[int(np.argmin(gr))]
    div = [f"{k:g}" for k in gk if ev.sweeps["gamma"][k]["status"] != "ok"]
    return ("gamma " + ", ".join(f"{k:g}" for k in gk) +
            f": mean RMSE {np.round(gr, 4).tolist()} rad (best at {best:g})"
            + (f"; diverged at 1 kHz for gamma = {', '.join(div)} (K_D / M ~ K / gamma exceeds "
               "the fixed-step RK4 stability limit: a numerical, sampling-rate limit)"
               if div else ""),
            "the RMSE at both ends exceeds the best value (a diverged run counts as degraded)",
            bool(gr[0] > min(gr) and gr[-1] > min(gr) and best not in (gk[0], gk[-1])))


#: ``(claim, function, per_variant)``: per-variant claims get ``(evidence, variant)``.
CLAIMS = [
    ("The closed loop stays bounded (uniform stability) with rho_hat(0) = 0", claim_bounded,
     True),
    ("Errors converge once the task becomes regulation (t > 6 s), and after the loads",
     claim_errors_converge, True),
    ("The parameter estimates settle to constants", claim_estimates_settle, True),
    ("The actuation torques converge to zero before the loads", claim_torques_vanish, True),
    ("During the loads the mean actuation balances them (tau_a = -tau_e by (1))",
     claim_load_balanced, True),
    ("The paper's text: mean tau_a = (5, -5) Nm during the loads", claim_paper_load_text, True),
    ("Under constant loads the deviations vary with K(t), and tau_a fluctuates",
     claim_deviations_vary, True),
    ("The MRAC controller tracks better than the comparison controller (RMSE)",
     claim_mrac_better_rmse, True),
    ("The MRAC controller has the smaller peak error", claim_mrac_better_peak, True),
    (f"Position RMSE of the mrac controller equals the paper's {PAPER_RMSE['mrac']} rad",
     _rmse_equals_paper("mrac"), True),
    (f"Position RMSE of the comparison controller equals the paper's "
     f"{PAPER_RMSE['comparison']} rad", _rmse_equals_paper("comparison"), True),
    ("Larger Gamma: larger position RMSE", claim_Gamma_rmse, False),
    ("Larger Gamma: larger peak error", claim_Gamma_peak, False),
    ("Larger Gamma: smaller torque RMSE", claim_Gamma_torque, False),
    ("gamma too small or too large degrades performance", claim_gamma_optimum, False),
]


def check_claims(ev: Evidence) -> list:
    """Every claim of :data:`CLAIMS` checked on ``ev``: dicts with ``claim``, ``variant``,
    ``measured``, ``criterion`` and ``passed``."""
    out = []

    def add(claim, v, result):
        measured, criterion, passed = result
        out.append({"claim": claim, "variant": v, "measured": measured,
                    "criterion": criterion, "passed": bool(passed)})

    for v in ev.runs:
        for claim, f, per_variant in CLAIMS:
            if per_variant:
                add(claim, v, f(ev, v))
    for claim, f, per_variant in CLAIMS:
        if not per_variant:
            add(claim, "as_written", f(ev))
    return out


def evidence(studies: dict) -> Evidence:
    """The :class:`Evidence` of the studies of :func:`run_studies`."""
    from .models import Planar2R

    runs = {v: dict(studies[v].results) for v in VARIANTS}
    metrics = {v: studies[v].metrics["controllers"] for v in VARIANTS}

    def by_value(study, prefix):
        return {float(k[len(prefix):]): m for k, m in study.metrics["controllers"].items()}

    sweeps = {"Gamma": by_value(studies["sweep_Gamma"], "Gamma_"),
              "gamma": by_value(studies["sweep_gamma"], "gamma_")}
    first = next(iter(runs["as_written"].values()))
    p = studies["as_written"].scenario["robot"].get("parameters", {})
    plant = Planar2R(g=float(studies["as_written"].scenario["robot"].get("gravity", 0.0)), **p)
    return Evidence(runs, metrics, sweeps, np.asarray(first.meta["rho_true"]),
                    plant.mass_matrix)


# --- files ------------------------------------------------------------------------------

@dataclass
class ReproduceSummary:
    out: Path
    metrics: dict
    claims: list
    figures: list = field(default_factory=list)
    studies: dict = field(default_factory=dict)
    status: str = "ok"

    def table(self):
        """A rich table of the paper's RMSE beside ours (the CLI prints it)."""
        from rich.table import Table

        t = Table(title="Position RMSE rmse_e \\[rad], paper vs tvic")
        for c in ("controller", "paper", "tvic as written", "tvic opposite sign"):
            t.add_column(c)
        for ctrl in ("mrac", "comparison"):
            row = [ctrl, "(%.3f, %.3f)" % PAPER_RMSE[ctrl]]
            for v in VARIANTS:
                r = self.metrics["variants"][v][ctrl]["windows"]["all"]["rmse_e"]
                row.append("(%.3f, %.3f)" % tuple(r))
            t.add_row(*row)
        passed = sum(c["passed"] for c in self.claims)
        t.caption = f"claims of section 4 checked: {passed}/{len(self.claims)} pass (see report.md)"
        return t


def _figures(studies, out: Path, notes: list) -> list:
    """The paper's figures 1-8 and V(t) per variant; a figure that fails is skipped with a
    note appended to ``notes``."""
    from . import _study_plots as SP
    from . import plotting as P

    paths = []
    for v in VARIANTS:
        st = studies[v]
        spans, ev = SP.load_spans(st), SP.events(st)
        rm = {"MRAC": st["mrac"]}
        rc = {"comparison": st["comparison"]}
        d = out / "figures" / v
        tag = VARIANT_TITLES[v]
        names = ["$\\rho_1$", "$\\rho_2$", "$\\rho_3$"]
        rho = st["mrac"].meta.get("rho_true")
        figs = {
            "fig1_positions": lambda: P.fig_positions(
                rm, f"Fig. 1 ({tag}): joint positions and desired (MRAC)", spans, ev),
            "fig2_errors": lambda: P.fig_signal(
                rm, "e", "e [rad]", f"Fig. 2 ({tag}): joint errors (MRAC)", spans, events=ev),
            "fig3_estimates": lambda: P.fig_signal(
                rm, "rho_hat", "rho [kg m^2]", f"Fig. 3 ({tag}): parameter estimates (MRAC; "
                "dashed: true value)", spans, columns_label=names, events=ev, reference=rho),
            "fig4_torques": lambda: P.fig_signal(
                rm, "tau_a", "tau [Nm]", f"Fig. 4 ({tag}): actuation torques (MRAC)", spans,
                events=ev),
            "fig5_torques_zoom": lambda: P.fig_signal(
                rm, "tau_a", "tau [Nm]", f"Fig. 5 ({tag}): actuation torques under load, "
                "10-14 s (MRAC)", spans, xlim=(9.8, 14.2)),
            "fig6_positions_comparison": lambda: P.fig_positions(
                rc, f"Fig. 6 ({tag}): joint positions (comparison)", spans, ev),
            "fig7_errors_comparison": lambda: P.fig_signal(
                rc, "e", "e [rad]", f"Fig. 7 ({tag}): joint errors (comparison)", spans,
                events=ev),
            "fig8_torques_comparison": lambda: P.fig_signal(
                rc, "tau_a", "tau [Nm]", f"Fig. 8 ({tag}): actuation torques (comparison)",
                spans, events=ev),
            "fig9_lyapunov": lambda: P.fig_lyapunov(
                rm, f"V(t) of Theorem 1 and the K_D margin (MRAC, {tag})", spans, ev,
                which={"MRAC": "V of Theorem 1"}),
        }
        for name, make in figs.items():
            try:
                paths.append(P.save(make(), d / f"{name}.png"))
            except OSError:
                raise  # the writer's business (a full disk)
            except Exception as exc:  # noqa: BLE001 - a figure never stops the others
                notes.append(f"figures/{v}/{name}.png: not drawn ({type(exc).__name__}: {exc})")
                P.pyplot().close("all")
    return paths


def _write(studies, out_dir: Path, d: Path):
    """Fill the staging folder ``d``; return (summary, manifest entries)."""
    from . import __version__
    from ._io import atomic_write, write_manifest
    from .report import write_report

    for name, st in studies.items():
        sub = d / name
        sub.mkdir()
        write_manifest(sub, st.write_files(sub, figures=name in VARIANTS))
    if not complete(studies):  # interrupted: the finished studies, no claims
        left = [n for n, *_ in study_specs() if n not in studies or studies[n].interrupted]
        data = {"format": 2, "kind": "reproduction", "status": "interrupted",
                "studies": list(studies), "not_finished": left}
        atomic_write(d / "metrics.json", json.dumps(data, indent=2) + "\n")
        atomic_write(d / "report.md", "# Reproduction of Liang et al. (2022), section 4: "
                     "interrupted\n\nThe reproduction was interrupted; the studies that ran "
                     "are kept (each a result folder: " + ", ".join(f"`{n}/`" for n in studies)
                     + "); not finished: " + ", ".join(left) + ". The claims need every study "
                     "and were not checked. Run `tvic reproduce` again for the whole of it.\n")
        return (ReproduceSummary(out_dir, data, [], [], studies, "interrupted"),
                {"tool": f"tvic {__version__}", "kind": "reproduction", "status": "interrupted"})
    ev = evidence(studies)
    claims = check_claims(ev)
    notes = []
    figures = _figures(studies, d, notes)
    data = {
        "format": 2,
        "kind": "reproduction",
        "status": "ok",  # complete (a diverged run of a sweep is a finding, in its study)
        "units": M.METRIC_UNITS,
        "studies": list(studies),
        "variants": ev.metrics,
        "sweeps": {k: {f"{g:g}": m for g, m in v.items()} for k, v in ev.sweeps.items()},
        "sensitivity": {v: studies[f"sensitivity_{v}"].metrics["controllers"] for v in VARIANTS},
        "claims": claims,
        "paper": {"rmse_e": {k: list(v) for k, v in PAPER_RMSE.items()}},
        "figure_notes": notes,
    }
    atomic_write(d / "metrics.json", json.dumps(data, indent=2) + "\n")
    write_report(d / "report.md", data, claims, figures, d)
    rel = [d / p.relative_to(d) for p in figures]
    summary = ReproduceSummary(out_dir, data, claims, [out_dir / p.relative_to(d) for p in rel],
                               studies, "ok")
    return summary, {"tool": f"tvic {__version__}", "kind": "reproduction", "status": "ok"}


def reproduce_paper(out=None, progress=None, *, overwrite: bool = False,
                    target=None, hold=None) -> ReproduceSummary:
    """Run the reproduction and write it, atomically, into ``out`` (or a prepared
    ``target``): a folder per study, ``report.md``, ``metrics.json`` (claims included),
    ``figures/<variant>/fig*.png`` and ``manifest.json``.

    An existing folder that is not empty is refused unless ``overwrite``
    (:func:`tvic.study.StudyResult.save` has the same rules). A KeyboardInterrupt (Ctrl-C,
    or SIGTERM through the CLI) stops it after the current run: the finished studies are
    written with status ``"interrupted"`` and no claims (``summary.status``). ``hold`` is a
    context manager factory around the write (the CLI holds signals back there).
    """
    import contextlib

    from . import _io

    if target is None:
        if out is None:
            raise TypeError("reproduce_paper: give out (a folder)")
        with _io.prepare(out, "out", overwrite=overwrite) as t:
            return reproduce_paper(progress=progress, target=t)
    studies = run_studies(progress)
    box = {}

    def write(d):
        box["summary"], info = _write(studies, target.folder, d)
        return info

    with (hold or contextlib.nullcontext)():
        _io.publish(target, write)
    return box["summary"]
