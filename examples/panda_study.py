"""Panda study: adaptive time-varying impedance control with a rough model and a payload.

Franka Emika Panda (7 DOF, fingers locked), gravity on, joint-space task (sinusoids around
the "ready" posture), time-varying stiffness K(t) per joint. Every controller gets its
Theorem 2 gains (27) from a nominal model with every mass and inertia 30 % high, and none
knows about the 2 kg payload the arm picks up at the tool frame halfway through the run.

Controllers (same gains, same plant, same initial state):

- ``mrac``: the MRAC law (10), (11), adapting the 70 inertial parameters from the nominal
  ones;
- ``mrac-base``: the same law adapting the identifiable base parameters (43 for the Panda
  with gravity), the plant written in the same coordinates (identical dynamics);
- ``fixed``: the same law with adaptation off, rho_hat frozen at the nominal parameters
  (a non-adaptive impedance controller with the same gains: tau = Y rho_nom - K_D s);
- ``model-based``: law (4) with the nominal model, H = M_nom and D(t) from (32) with the
  nominal M (the model-based time-varying impedance controller, same K(t) and D(t)).

Defaults: gamma = 1, Gamma = 20 I, horizon 8 s, pick-up at 4 s, RK4 at 1 kHz with the
controller at every stage. (With gamma = 2, Gamma = 5 I the adaptation loop becomes too
stiff for the 1 ms step right after the pick-up, and the run diverges at t = 4.19 s.)

Run::

    python examples/panda_study.py --out results/panda

It writes figures (errors, torques, parameter estimates, Lyapunov function), an RMSE
table (``rmse.md``, ``rmse.csv``), ``summary.json`` and each run's signals into ``--out``.
Needs the example-robot-data models (``pip install tvic[robots]``).
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from tvic.controllers import MRAC, ImpedanceTask, ModelBased
from tvic.metrics import rmse, window_mask
from tvic.models.base_params import BaseParameterModel, base_parameters
from tvic.models.mismatch import nominal_model, payload_parameters, payload_schedule
from tvic.models.robots import load_robot
from tvic.profiles import Diagonal, Sinusoid
from tvic.simulation import simulate

Q_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


def build(args):
    panda = load_robot("panda")
    nominal = nominal_model(panda, args.model_error)
    n = panda.n_dof
    traj = Sinusoid(Q_READY, np.array([0.3, 0.25, 0.3, 0.3, 0.4, 0.3, 0.4]),
                    2 * np.pi * args.frequency, 0.4 * np.arange(n))
    K0 = np.array([400.0, 400.0, 300.0, 300.0, 100.0, 80.0, 30.0])   # [Nm/rad]
    K = Diagonal(Sinusoid(K0, 0.3 * K0, 2 * np.pi * 0.2, 0.7 * np.arange(n)))
    task = ImpedanceTask(traj, K)
    return panda, nominal, task


def run(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    panda, nominal, task = build(args)
    t_pick = args.t_pick
    sched = payload_schedule(panda, args.payload, t_pick, com=[0.0, 0.0, args.payload_offset])
    rho_nom = nominal.parameters()
    q0, dq0 = task.reference(0.0).qd, task.reference(0.0).dqd
    t0 = time.perf_counter()
    base = base_parameters(panda)
    pb = BaseParameterModel(panda, base)
    E = base.projection
    sched_b = payload_schedule(pb, args.payload, t_pick, com=[0.0, 0.0, args.payload_offset])
    setups = {
        "mrac": (panda, MRAC(panda, args.gamma, args.Gamma, gain_rho=rho_nom, name="mrac"),
                 rho_nom, sched),
        "mrac-base": (pb, MRAC(pb, args.gamma, args.Gamma, gain_rho=E @ rho_nom, name="mrac-base"),
                      E @ rho_nom, sched_b),
        "fixed": (panda, MRAC(panda, args.gamma, args.Gamma, gain_rho=rho_nom, adapt=False,
                              name="fixed"), rho_nom, sched),
        "model-based": (panda, ModelBased(panda, rho_nom, H=None, damping_gamma=args.gamma,
                                          name="model-based"), None, sched),
    }
    results, walls = {}, {}
    for name in args.controllers:
        plant, ctrl, rho0, pp = setups[name]
        w0 = time.perf_counter()
        res = simulate(plant, ctrl, task, horizon=args.horizon, dt=args.dt, q0=q0, dq0=dq0,
                       rho0=rho0, plant_params=pp)
        walls[name] = time.perf_counter() - w0
        if not res.ok:
            print(f"{name}: {res.message}", file=sys.stderr)
        results[name] = res
        res.save(out / "runs" / name)
    report(out, panda, base, results, walls, args, time.perf_counter() - t0)
    figures(out, panda, base, results, args)
    return results


def _windows(args):
    return {"all": (0.0, args.horizon), "before pick-up": (0.0, args.t_pick),
            "after pick-up": (args.t_pick, args.horizon),
            "settled (last 25 %)": (args.t_pick + 0.5 * (args.horizon - args.t_pick), args.horizon)}


def report(out, panda, base, results, walls, args, total):
    rows = []
    for name, r in results.items():
        for wname, w in _windows(args).items():
            m = window_mask(r.t, w, left_open=wname.startswith("after"))
            rows.append({"controller": name, "window": wname, "t0": w[0], "t1": w[1],
                         "status": r.status,
                         "rmse_e_rad": rmse(r.signals["e"], m).tolist(),
                         "rmse_tau_Nm": rmse(r.signals["tau_a"], m).tolist()})
    with open(out / "rmse.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["controller", "window", "t0 [s]", "t1 [s]", "quantity"]
                    + [f"joint{i + 1}" for i in range(panda.n_dof)] + ["norm"])
        for row in rows:
            for q in ("rmse_e_rad", "rmse_tau_Nm"):
                wr.writerow([row["controller"], row["window"], row["t0"], row["t1"], q]
                            + [f"{x:.6g}" for x in row[q]] + [f"{np.linalg.norm(row[q]):.6g}"])
    lines = [
        "# Panda study: RMSE per joint",
        "",
        f"Gravity on; nominal model {100 * args.model_error:+.0f} % on every mass and inertia; "
        f"{args.payload:g} kg payload picked up at t = {args.t_pick:g} s (unknown to every "
        f"controller); gamma = {args.gamma:g}, Gamma = {args.Gamma:g} I; horizon "
        f"{args.horizon:g} s, dt = {args.dt:g} s, RK4 with the controller at every stage.",
        f"Parameters: {panda.n_params} full, {base.n_base} base.",
        "",
    ]
    for q, unit in (("rmse_e_rad", "position error [mrad]"), ("rmse_tau_Nm", "torque [Nm]")):
        scale = 1e3 if q == "rmse_e_rad" else 1.0
        lines += [f"## RMSE of the {unit}", "",
                  "| controller | window | " + " | ".join(f"j{i + 1}" for i in range(panda.n_dof))
                  + " | norm |",
                  "|---|---|" + "---|" * (panda.n_dof + 1)]
        for row in rows:
            v = scale * np.asarray(row[q])
            lines.append(f"| {row['controller']} | {row['window']} | "
                         + " | ".join(f"{x:.3g}" for x in v) + f" | {np.linalg.norm(v):.3g} |")
        lines.append("")
    lines += ["## Runs", ""] + [f"- {n}: {results[n].status}, {walls[n]:.1f} s wall time"
                                for n in results] + [f"- total {total:.1f} s", ""]
    (out / "rmse.md").write_text("\n".join(lines))
    (out / "summary.json").write_text(json.dumps({
        "n_params_full": panda.n_params, "n_params_base": base.n_base, "rows": rows,
        "wall_time_s": walls, "options": vars(args)}, indent=1))


def figures(out, panda, base, results, args):
    from tvic import plotting as P

    spans = [(args.t_pick, args.horizon)]
    fig = P.fig_signal(results, "e", "e [rad]", "Joint position errors (grey: payload held)", spans)
    P.save(fig, out / "errors.png")
    fig = P.fig_signal(results, "tau_a", r"$\tau$ [Nm]", "Actuation torques", spans)
    P.save(fig, out / "torques.png")
    P.save(P.fig_lyapunov(results, spans=spans), out / "lyapunov.png")
    # parameter estimates: relative error of the identifiable combinations E rho_hat
    # against the true (time-varying) base parameters, and the hand's mass estimate
    plt = P.pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    fig.suptitle("Parameter estimates")
    E = base.projection
    d = payload_parameters(panda, args.payload, com=[0.0, 0.0, args.payload_offset])
    for name, r in results.items():
        rh = r.signals["rho_hat"]
        if rh.size == 0:
            continue
        t = r.t
        held = (t > args.t_pick)[:, None]
        true_full = panda.parameters()[None, :] + held * d[None, :]
        true_b = true_full @ E.T
        est_b = rh @ E.T if rh.shape[1] == panda.n_params else rh
        rel = np.linalg.norm(est_b - true_b, axis=1) / np.linalg.norm(true_b, axis=1)
        a1.plot(t, rel, lw=1.0, label=name)
        if rh.shape[1] == panda.n_params:
            a2.plot(t, rh[:, 60], lw=1.0, label=f"{name}: $\\hat m_7$")
    t = next(iter(results.values())).t
    a2.plot(t, panda.parameters()[60] + (t > args.t_pick) * args.payload, "k--", lw=1.0,
            label="true $m_7$ (hand + payload)")
    a1.set_ylabel(r"$\|E(\hat\rho - \rho)\| / \|E\rho\|$")
    a2.set_ylabel("[kg]")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        P.shade(a, [(args.t_pick, args.horizon)])
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    P.save(fig, out / "estimates.png")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/panda_study", help="output directory")
    ap.add_argument("--horizon", type=float, default=8.0, help="[s]")
    ap.add_argument("--t-pick", dest="t_pick", type=float, default=None,
                    help="payload pick-up time [s] (default: half the horizon)")
    ap.add_argument("--dt", type=float, default=1e-3, help="[s]")
    ap.add_argument("--payload", type=float, default=2.0, help="[kg]")
    ap.add_argument("--payload-offset", dest="payload_offset", type=float, default=0.05,
                    help="payload centre of mass along the tool z axis [m]")
    ap.add_argument("--model-error", dest="model_error", type=float, default=0.3,
                    help="relative error of the nominal masses and inertias")
    ap.add_argument("--gamma", type=float, default=1.0, help="Theorem 2 gamma [kg m^2/s]")
    ap.add_argument("--Gamma", type=float, default=20.0,
                    help="adaptation weight (Gamma I); much smaller values make the adaptation "
                         "loop too stiff for RK4 at 1 kHz after the pick-up")
    ap.add_argument("--frequency", type=float, default=0.25, help="task frequency [Hz]")
    ap.add_argument("--controllers", nargs="+", default=["mrac", "mrac-base", "fixed", "model-based"],
                    choices=["mrac", "mrac-base", "fixed", "model-based"])
    args = ap.parse_args(argv)
    if args.t_pick is None:
        args.t_pick = 0.5 * args.horizon
    results = run(args)
    print((Path(args.out) / "rmse.md").read_text())
    return 0 if all(r.ok for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
