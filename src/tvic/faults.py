r"""The fault suite: one long run per fault and per adaptation law, with pass figures.

Every fault of :data:`FAULTS` is run (by default 600 s at dt = 1 ms) on a base closed loop
(the paper's 2R task of section 4, or the plant, task and first MRAC controller of a
scenario file), with three variants of the MRAC adaptation law (:data:`LAWS`):

- ``plain``: the paper's gradient law (11), the reference the others improve on;
- ``sigma``: sigma-modification (:class:`tvic.controllers.Adaptation`, ``sigma``);
- ``box``: projection onto a box around the true parameters;
- ``physical`` (models with ten parameters per body, URDF robots): the physically
  consistent projection (every body's pseudo-inertia ``J_i >= eps I``,
  ``Adaptation(projection="physical")``) with the block Gamma
  ``Adaptation.physical_gamma(model, c)``, ``c`` chosen so that ``tr Gamma`` equals the base
  controller's (the same average adaptation weight).

Pass figures (:data:`FIGURES`, each a row of the report's table):

- ``finite``: the run completes and every logged value is finite (every law, every fault);
- ``in_set`` (``box``): the estimate (the integrator's state, as logged) stays in its box,
  up to rounding (``IN_SET_TOL`` x the box width): the box law caps its update to the
  update step (``Adaptation.step``), which makes this exact (docs/robustness.md);
  (``physical``) every logged estimate's pseudo-inertias have every eigenvalue
  ``>= eps (1 - IN_SET_TOL)`` (up to rounding);
- ``drift`` (``sigma``): the drift over the last half of the run,
  ``|rho_hat(T) - rho_hat(T/2)| / |rho|``, is below 1 % (the issue's "last 300 s" of a
  600 s run);
- ``noise_rmse`` (the noise fault, every law): the position RMSE over the run is within
  2 x the noise-free run's.

The plain law's drift under each fault is reported beside (a figure, not a pass figure).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .controllers import MRAC, Adaptation
from .controllers import adaptation as AD
from .errors import ValidationError
from .simulation import PlantEffects, simulate
from .simulation.chain import Chain, Delay, GaussianNoise, PacketDrop, Quantization, Saturation
from .profiles import Sinusoid

__all__ = ["FAULTS", "LAWS", "FIGURES", "Fault", "FaultBase", "paper_base", "scenario_base",
           "run_faults", "write_report", "safe_start_study"]

#: Integrator-state excursion accepted outside the box, as a fraction of its width.
IN_SET_TOL = 1e-9
#: Largest drift over the last half of the run, as a fraction of |rho|, with sigma-mod.
DRIFT_MAX = 0.01
#: Largest ratio of the RMSE under noise to the noise-free RMSE.
NOISE_RATIO_MAX = 2.0


@dataclass(frozen=True)
class Fault:
    """One fault: a chain, control settings, plant effects or a payload change."""

    name: str
    description: str
    chain: tuple = ()
    control: str = "continuous"
    period: float | None = None
    effects: PlantEffects | None = None
    payload: float = 0.0   #: payload mass [kg] picked up at half the horizon


def _faults(n: int):
    d = np.ones(n)
    return (
        Fault("none", "no fault (the reference run)"),
        Fault("noise", "measurement noise, std 0.01 rad and 0.05 rad/s (1 kHz sampled)",
              (GaussianNoise(0.01, 0.05, seed=1),), "sampled"),
        Fault("quantisation", "14-bit encoder (2 pi / 2^14 rad), velocity by difference",
              (Quantization(2 * np.pi / 2**14, velocity="difference"),), "sampled"),
        Fault("delay1", "command delay of 1 control period (1 kHz)", (Delay(1),), "sampled"),
        Fault("delay5", "command delay of 5 control periods (1 kHz)", (Delay(5),), "sampled"),
        Fault("sampling500", "500 Hz sampling with zero-order hold", (), "sampled", 2e-3),
        Fault("drop5", "5 % dropped command packets (the last torque held)",
              (PacketDrop(0.05, seed=2),), "sampled"),
        Fault("bursts", "bursts of 8 dropped packets every 10 s",
              ("bursts",), "sampled"),
        Fault("friction", "Coulomb 0.5 Nm (v_c = 0.01 rad/s) and viscous 0.2 Nm s/rad",
              effects=PlantEffects(coulomb=0.5, viscous=0.2)),
        Fault("disturbance", "unmeasured 1 Nm sinusoid at 2 Hz on every joint (above the "
              "loop's natural frequency, see the report)",
              effects=PlantEffects(disturbance=Sinusoid(0 * d, d, 2 * np.pi * 2.0))),
        Fault("payload", "0.5 kg payload at the tool picked up at half the horizon",
              payload=0.5),
        Fault("saturation", "torque saturation at 20 Nm per joint", (Saturation(20.0),)),
    )


#: Names of the faults, in report order.
FAULTS = tuple(f.name for f in _faults(2))
#: The adaptation laws compared (``physical`` only on models with ten parameters per body).
LAWS = ("plain", "sigma", "box", "physical")
#: The pass figures.
FIGURES = ("finite", "in_set", "drift", "noise_rmse")


@dataclass(frozen=True)
class FaultBase:
    """The closed loop the faults perturb."""

    name: str
    plant: object
    task: object
    load: object
    mrac: MRAC
    dt: float = 1e-3
    sigma: float = 2e-2
    box_margin: float = 0.5   #: the box is rho (1 -/+ margin) (componentwise, |rho| used)
    rho0: object = None       #: initial estimate (None: zeros; clipped to the box by the box law)
    extra: dict = field(default_factory=dict)
    eps: float = 1e-6         #: eigenvalue floor of the physical law's pseudo-inertias

    @property
    def laws(self) -> tuple:
        """The laws of :data:`LAWS` that apply to this base's model."""
        p = self.mrac.model.n_params
        phys = p % 10 == 0 and getattr(self.mrac.model, "n_bodies", None) == p // 10
        return tuple(x for x in LAWS if x != "physical" or phys)

    def law(self, which: str, step: float | None = None) -> MRAC:
        rho = self.plant.parameters()
        kw = {f: getattr(self.mrac, f) for f in ("gamma", "Gamma", "gain_rho",
                                                  "include_lambda_dot", "force_compensation",
                                                  "mass_floor", "soft_start")}
        if which == "plain":
            ad = Adaptation()
        elif which == "sigma":
            ad = Adaptation(sigma=self.sigma)
        elif which == "box":
            w = self.box_margin * np.maximum(np.abs(rho), 1e-3)
            ad = Adaptation(projection="box", lower=rho - w, upper=rho + w,
                            step=self.dt if step is None else step)
        elif which == "physical" and which in self.laws:
            ad = Adaptation(projection="physical", eps=self.eps,
                            step=self.dt if step is None else step)
            nb = self.mrac.model.n_params // 10
            c = np.trace(self.mrac.Gamma) / (nb * np.trace(AD.physical_gram()))
            kw["Gamma"] = Adaptation.physical_gamma(nb, c)
        else:
            raise ValidationError("law", f"one of {list(self.laws)}", which)
        return MRAC(self.mrac.model, adaptation=ad, name=which, **kw)


def paper_base(Gamma: float = 0.1) -> FaultBase:
    """The paper's 2R, task and load (section 4), MRAC with the paper's gains and
    ``Gamma = Gamma I`` (0.1: the issue's drift probe)."""
    from .paper import paper_scenario

    sc = paper_scenario()
    return FaultBase("paper 2R", sc.plant, sc.task, sc.load, sc.mrac(Gamma=Gamma))


def scenario_base(sc) -> FaultBase:
    """Plant, task, load and first MRAC controller of a loaded scenario."""
    mr = [(k, c) for k, c in sc.controllers.items() if isinstance(c, MRAC)]
    if not mr:
        raise ValidationError("scenario", "a scenario with an MRAC controller", "none")
    label, c = mr[0]
    if not c.Gamma_is_diagonal:
        raise ValidationError("scenario", "an MRAC controller with a diagonal Gamma (the box "
                              "law of the suite needs one)", "a full Gamma")
    return FaultBase(sc.name, sc.plant, sc.task, sc.load, c, dt=float(sc.sim.get("dt", 1e-3)),
                     rho0=sc.rho0.get(label))


def _chain(f: Fault, horizon: float) -> Chain:
    els = []
    for e in f.chain:
        if e == "bursts":
            period = 1e-3 if f.period is None else f.period
            starts = np.arange(5.0, horizon, 10.0)
            els.append(PacketDrop(0.0, tuple((s, s + 8 * period) for s in starts),
                                  max_burst=10, seed=3))
        else:
            els.append(e)
    return Chain(tuple(els))


def run_one(base: FaultBase, fault: Fault, law: str, horizon: float, log_every: int = 10):
    """One run of ``law`` under ``fault`` over ``horizon`` seconds."""
    from .models import mismatch as mm

    pp = None
    if fault.payload > 0:
        pp = mm.payload_schedule(base.plant, fault.payload, 0.5 * horizon)
    kw = {}
    if fault.control == "sampled":
        kw = dict(control="sampled", control_period=fault.period or base.dt)
    return simulate(base.plant, base.law(law, fault.period or base.dt), base.task, base.load, horizon=horizon, dt=base.dt,
                    chain=_chain(fault, horizon), effects=fault.effects, plant_params=pp,
                    rho0=base.rho0, log_every=log_every, **kw)


def _figures(base, law, res, rmse_clean):
    s = res.signals
    rho = base.plant.parameters()
    nr = float(np.linalg.norm(rho))
    x = s["rho_hat"]
    finite = res.status == "ok" and all(np.all(np.isfinite(v)) for k, v in s.items()
                                        if k not in ("s", "kd_min_eig"))
    t = s["t"]
    i = int(np.searchsorted(t, 0.5 * t[-1] - 1e-9))
    drift = float(np.linalg.norm(x[-1] - x[i]) / nr) if len(t) > 1 else np.nan
    rmse = float(np.sqrt(np.mean(s["e"] ** 2))) if len(t) else np.nan
    out = {"status": res.status, "finite": bool(finite), "drift": drift, "rmse": rmse,
           "rho_hat_end": x[-1].tolist() if len(t) else [], "rho_hat_norm_end":
           float(np.linalg.norm(x[-1])) if len(t) else np.nan,
           "tau_max": float(np.max(np.abs(s["tau_a"]))) if len(t) else np.nan}
    vel = getattr(base.plant, "velocity_limits", None)
    try:
        vel = np.asarray(vel() if callable(vel) else vel, float) if vel is not None else None
    except Exception:  # noqa: BLE001 - a model without velocity limits
        vel = None
    if vel is not None and vel.shape == (s["dq"].shape[1],) and len(t):
        # the velocity limits as a check: the largest |dq_i| / limit_i of the run
        out["velocity_ratio"] = float(np.max(np.abs(s["dq"]) / vel))
    if law == "box":
        ad = base.law("box").adaptation
        width = ad.upper - ad.lower
        exc = np.maximum(ad.lower - x, x - ad.upper).max(axis=0) / width
        out["box_excursion"] = float(exc.max())
        out["in_set"] = bool(exc.max() <= IN_SET_TOL)
    if law == "physical":
        ad = base.law("physical").adaptation
        nb = x.shape[1] // 10
        worst = np.inf
        for k in range(x.shape[0]):
            for b in range(nb):
                J = AD.pseudo_inertia(x[k, 10 * b:10 * b + 10])
                lam = np.linalg.eigvalsh(J)[0]
                # rounding allowance: 1e-12 of the body's scale
                worst = min(worst, lam - (ad.eps * (1 - IN_SET_TOL)
                                          - 1e-12 * np.abs(J).max()))
        out["pseudo_inertia_margin"] = float(worst)
        out["in_set"] = bool(worst >= 0.0)
    # the drift and RMSE figures pass only for a run that reached its horizon (a diverged
    # run's figures cover the part before it stopped)
    if law == "sigma":
        out["drift_pass"] = bool(res.ok and drift < DRIFT_MAX)
    if rmse_clean is not None:
        out["noise_ratio"] = rmse / rmse_clean
        out["noise_rmse"] = bool(res.ok and rmse / rmse_clean <= NOISE_RATIO_MAX)
    return out


def run_faults(base: FaultBase, horizon: float = 600.0, faults=None, log_every: int = 10,
               progress=None) -> dict:
    """Run the suite; returns ``{"rows": [...], "passed": bool, ...}``.

    Each row: fault, law, the run's figures (status, drift over the last half, RMSE,
    largest applied torque, the box excursion) and its pass figures.
    """
    allf = {f.name: f for f in _faults(base.plant.n_dof)}
    names = FAULTS if faults is None else tuple(faults)
    for nm in names:
        if nm not in allf:
            raise ValidationError("faults", f"names from {list(FAULTS)}", nm)
    if "noise" in names and "none" not in names:
        names = ("none",) + names
    rows, clean = [], {}
    t0 = time.perf_counter()
    for nm in names:
        for law in base.laws:
            res = run_one(base, allf[nm], law, horizon, log_every)
            ref = clean.get(law) if nm == "noise" else None
            fig = _figures(base, law, res, ref)
            if nm == "none":
                clean[law] = fig["rmse"]
            rows.append({"fault": nm, "law": law, "description": allf[nm].description,
                         **fig, "message": res.message})
            if progress is not None:
                progress(nm, law, fig)
    checks = []
    for r in rows:
        for k in ("finite", "in_set", "drift_pass", "noise_rmse"):
            if k in r:
                checks.append(r[k])
    return {"base": base.name, "horizon": horizon, "dt": base.dt, "rows": rows,
            "passed": bool(all(checks)), "n_checks": len(checks),
            "n_passed": int(sum(checks)), "seconds": time.perf_counter() - t0,
            "rho_true": base.plant.parameters().tolist(),
            "figures": {"IN_SET_TOL": IN_SET_TOL, "DRIFT_MAX": DRIFT_MAX,
                        "NOISE_RATIO_MAX": NOISE_RATIO_MAX}}


def safe_start_study(durations=(0.0, 0.1, 0.5, 1.0), limit: float = 50.0) -> list:
    """The paper's run (section 4: 20 s, Table 2 gains, Gamma = 80 I) with the safe start
    of duration T (:class:`tvic.controllers.SoftStart`) and with or without a torque
    saturation at ``limit`` [Nm]: position RMSE, peak torque and final estimate per row
    (T = 0 without saturation is the paper's unlimited run)."""
    from .metrics import window_metrics
    from .paper import paper_scenario

    sc = paper_scenario()
    rows = []
    for T in durations:
        for lim in (None, limit):
            ch = Chain((Saturation(lim),)) if lim is not None else None
            r = sc.run(sc.mrac(soft_start=T), chain=ch)
            m = window_metrics(r)
            rows.append({"soft_start": T, "saturation": lim, "status": r.status,
                         "rmse_e": m["rmse_e"], "peak_tau": m["peak_tau"],
                         "first_tau": r.signals["tau_a"][0].tolist(),
                         "rho_hat_end": r.signals["rho_hat"][-1].tolist()})
    return rows


def _mark(v):
    return "n/a" if v is None else ("pass" if v else "**FAIL**")


def write_report(suite: dict, out) -> Path:
    """``report.md``, ``faults.json`` and ``drift.png`` into the folder ``out``."""
    from ._io import atomic_write, json_default

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    h = suite["horizon"]
    lines = [f"# Fault suite: {suite['base']}, {h:g} s at dt = {suite['dt']:g} s", "",
             f"{suite['n_passed']} of {suite['n_checks']} pass figures hold "
             f"({'all pass' if suite['passed'] else 'some FAIL'}); true rho = "
             f"{np.round(suite['rho_true'], 4).tolist()}.", "",
             "Pass figures: *finite* (the run completes, every logged value finite); *in set* "
             f"(box law: the estimate within its box up to {IN_SET_TOL:g} x its width; "
             "physical law: every body's pseudo-inertia with eigenvalues >= eps); "
             f"*drift* (sigma law: |rho_hat(T) - rho_hat(T/2)| / |rho| < {DRIFT_MAX:g}); "
             f"*noise RMSE* (noise fault: RMSE within {NOISE_RATIO_MAX:g} x the noise-free "
             "run's). The plain law's drift is the reference.", "",
             "| fault | law | status | finite | in set | drift (last half) / abs(rho) | drift pass "
             "| RMSE [rad] | noise RMSE | abs(rho_hat(T)) | max abs(tau_a) [Nm] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in suite["rows"]:
        lines.append(
            f"| {r['fault']} | {r['law']} | {r['status']} | {_mark(r['finite'])} | "
            f"{_mark(r.get('in_set'))} | {r['drift']:.3g} | {_mark(r.get('drift_pass'))} | "
            f"{r['rmse']:.4g} | {_mark(r.get('noise_rmse'))}"
            + (f" ({r['noise_ratio']:.3g}x)" if 'noise_ratio' in r else "")
            + f" | {r['rho_hat_norm_end']:.4g} | {r['tau_max']:.4g} |")
    lines += ["", "Faults:", ""]
    seen = set()
    for r in suite["rows"]:
        if r["fault"] not in seen:
            seen.add(r["fault"])
            lines.append(f"- **{r['fault']}**: {r['description']}")
    lines += ["", "![drift](drift.png)", ""]
    ss = suite.get("safe_start")
    if ss:
        lines += ["## Safe start and saturation on the paper's run", "",
                  "The paper's section 4 (20 s, Table 2 gains, Gamma = 80 I); the first row is "
                  "the paper's unlimited run.", "",
                  "| soft start T [s] | saturation [Nm] | status | RMSE e [rad] | peak abs(tau_a) [Nm] "
                  "| tau_a(0) [Nm] | rho_hat(20 s) |", "|---|---|---|---|---|---|---|"]
        for r in ss:
            lines.append(f"| {r['soft_start']:g} | {r['saturation'] or 'none'} | {r['status']} | "
                         f"{np.round(r['rmse_e'], 4).tolist()} | "
                         f"{np.round(r['peak_tau'], 1).tolist()} | "
                         f"{np.round(r['first_tau'], 1).tolist()} | "
                         f"{np.round(r['rho_hat_end'], 3).tolist()} |")
        lines.append("")
    atomic_write(out / "report.md", "\n".join(lines) + "\n")
    atomic_write(out / "faults.json", json.dumps(suite, indent=2, default=json_default))
    _plot(suite, out / "drift.png")
    return out


def _plot(suite, path):
    """``drift.png``: the drift and the RMSE of every run, log scales. A run that stopped
    before its horizon is drawn hatched and pale: its figures cover only the part it ran
    (they never pass). Returns the ``(fault, law)`` of the hatched bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = suite["rows"]
    faults = list(dict.fromkeys(r["fault"] for r in rows))
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(len(faults))
    laws = list(dict.fromkeys(r["law"] for r in rows))
    wd = 0.8 / len(laws)
    hatched = []
    for j, law in enumerate(laws):
        color = f"C{j}"
        for i, f in enumerate(faults):
            r = next((r for r in rows if r["fault"] == f and r["law"] == law), None)
            if r is None:
                continue
            stopped = r["status"] != "ok"
            style = dict(color=color, alpha=0.35, hatch="//", edgecolor="k") if stopped \
                else dict(color=color)
            xi = x[i] + (j - (len(laws) - 1) / 2) * wd
            for a, v in ((ax[0], r["drift"]), (ax[1], r["rmse"])):
                if np.isfinite(v):
                    a.bar(xi, max(v, 1e-12), wd, **style)
            if stopped:
                hatched.append((f, law))
    from matplotlib.patches import Patch

    handles = [Patch(color=f"C{j}", label=law) for j, law in enumerate(laws)]
    handles.append(Patch(facecolor="w", hatch="//", edgecolor="k",
                         label="stopped before the horizon (figures of the part run)"))
    ax[0].axhline(DRIFT_MAX, color="k", ls="--", lw=1)
    handles.append(plt.Line2D([], [], color="k", ls="--", lw=1,
                              label=f"drift pass figure ({DRIFT_MAX:g})"))
    ax[0].set_ylabel("drift over the last half / |rho|")
    ax[1].set_ylabel("position RMSE [rad]")
    for a in ax:
        a.set_yscale("log")
        a.set_xticks(x)
        a.set_xticklabels(faults, rotation=45, ha="right")
    # below the panels: inside, it covered the tallest bars
    fig.legend(handles=handles, fontsize=8, loc="lower center", ncol=len(handles))
    fig.suptitle(f"Fault suite: {suite['base']}, {suite['horizon']:g} s")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return hatched
