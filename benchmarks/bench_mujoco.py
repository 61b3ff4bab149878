"""Speed of the MuJoCo plant: the paper scenario (20 s, 20,000 MuJoCo RK4 steps at 1 kHz,
control at every step with a zero-order hold), side by side over the same horizon:

1. ``tvic.mujoco.simulate_mujoco``: the compiled loop (tvic.mujoco._loop: the engine's
   compiled controller tick and MuJoCo's ``mj_step`` called from compiled code), every
   signal logged (with an ``mj_forward`` per logged step for the tip site): the headline;
2. a Python loop around ``mj_step`` with the same law written in numpy in this file (MRAC
   (10)-(11), Theorem 2 gains (27) with the Lambda' term, forward Euler of rho_hat over the
   period: what ``tick`` computes), checked against 1. (the largest joint difference is
   printed): the reference of the ratio;
3. the same Python loop with tvic's compiled controller (``ControlStepper.tick``);
4. the same Python loop with a controller returning zeros (what a Python loop pays outside
   the controller: ``mj_step`` through the bindings and the interpreter).

The load (40) is the same Python function in 1. and 2. (held over each step at mid-step).

Usage: python benchmarks/bench_mujoco.py [--horizon S] [--repeat N]
Last line: steps_per_s=<N> ratio_vs_python_controller=<R>
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def paper_load(t):
    return (5.0, -5.0) if 10.0 < t <= 14.0 else (0.0, 0.0)


def python_controller(period: float):
    """The MRAC law of the paper in numpy, sampled: ``control(t, q, dq) -> tau``."""
    r1, r2, r3 = 1.5, 0.64, 0.4
    gamma, Ginv = 0.04, 1.0 / 80.0
    rho = np.zeros(3)
    w = 2 * np.pi

    def control(t, q, dq):
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        M = np.array([[r1 + 2 * r3 * c2, r2 + r3 * c2], [r2 + r3 * c2, r2]])
        hh = r3 * s2
        C = np.array([[-hh * dq[1], -hh * (dq[0] + dq[1])], [hh * dq[0], 0.0]])
        if t <= 6.0:
            sw, cw = np.sin(w * t), np.cos(w * t)
            qd = np.array([np.pi / 4 + np.pi / 6 * sw, -np.pi / 4 + np.pi / 5 * sw])
            dqd = np.array([np.pi / 6 * w * cw, np.pi / 5 * w * cw])
            ddqd = np.array([-np.pi / 6 * w * w * sw, -np.pi / 5 * w * w * sw])
        else:
            qd, dqd, ddqd = np.array([np.pi / 4, -np.pi / 4]), np.zeros(2), np.zeros(2)
        K = np.diag([5 + 4 * np.sin(np.pi * t), 5 - 4 * np.cos(np.pi * t)])
        Minv = np.linalg.inv(M)
        e, de = q - qd, dq - dqd
        dqr = dqd - gamma * Minv @ e
        ddqr = ddqd - gamma * Minv @ de + gamma * Minv @ (C + C.T) @ Minv @ e
        s = dq - dqr
        v, a = dq, ddqr
        Y = np.array([[a[0], a[1], (2 * a[0] + a[1]) * c2
                       - (v[1] * dqr[0] + v[0] * dqr[1] + v[1] * dqr[1]) * s2],
                      [0.0, a[0] + a[1], a[0] * c2 + v[0] * dqr[0] * s2]])
        tau = Y @ rho - (K @ M / gamma - C) @ s
        rho[:] = rho - period * Ginv * (Y.T @ s)
        return tau

    return control


def loop(plant, control, horizon):
    """The closed loop on MuJoCo: ``control`` at every step, the load at mid-step."""
    import mujoco

    from tvic.paper import paper_scenario

    m = plant.mj_model
    d = mujoco.MjData(m)
    h = plant.timestep
    d.qpos[:] = paper_scenario().task.reference(0.0).qd
    n = int(round(horizon / h))
    # MuJoCo's arrays are views of MjData's buffers: taken once, valid for the whole run
    app, qpos, qvel = d.qfrc_applied, d.qpos, d.qvel
    Q = np.zeros((n + 1, 2))
    Q[0] = qpos
    t0 = time.perf_counter()
    for k in range(n):
        t = k * h
        d.time = t
        tau = control(t, qpos, qvel)
        l1, l2 = paper_load(t + 0.5 * h)
        app[0] = tau[0] + l1
        app[1] = tau[1] + l2
        mujoco.mj_step(m, d)
        Q[k + 1] = qpos
    return time.perf_counter() - t0, n, Q


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()

    from tvic.controllers import MRAC
    from tvic.models import Planar2R
    from tvic.mujoco import MujocoPlant, simulate_mujoco
    from tvic.paper import paper_scenario
    from tvic.simulation import ControlStepper

    P = Planar2R.paper()
    sc = paper_scenario()
    plant = MujocoPlant.planar2r(timestep=1e-3, integrator="rk4")
    h = plant.timestep
    print(f"MuJoCo plant: integrator {plant.integrator}, timestep {h} s, horizon {a.horizon} s")
    best_c = best_p = best_s = best_z = np.inf
    zero = np.zeros(2)
    for _ in range(a.repeat):
        st = ControlStepper(MRAC.paper(P), sc.task, h, load=sc.load)
        tc, n, Qc = loop(plant, st.tick, a.horizon)
        tp, _, Qp = loop(plant, python_controller(h), a.horizon)
        tz, _, _ = loop(plant, lambda t, q, dq: zero, a.horizon)
        best_z = min(best_z, tz)
        t0 = time.perf_counter()
        r = simulate_mujoco(plant, MRAC.paper(P), sc.task, sc.load, horizon=a.horizon)
        ts = time.perf_counter() - t0
        best_c, best_p, best_s = min(best_c, tc), min(best_p, tp), min(best_s, ts)
    diff = float(np.max(np.abs(r.q - Qp)))
    print(f"simulate_mujoco, compiled loop : {n / best_s:12,.0f} steps/s ({best_s:.3f} s), "
          f"status {r.status}, loop {r.meta['loop']}, every signal logged")
    print(f"python loop, numpy controller  : {n / best_p:12,.0f} steps/s ({best_p:.3f} s)")
    print(f"python loop, compiled tick     : {n / best_c:12,.0f} steps/s ({best_c:.3f} s)")
    print(f"python loop, zero controller   : {n / best_z:12,.0f} steps/s ({best_z:.3f} s): "
          "mj_step and the Python loop")
    print(f"controller alone in the python loop: compiled {(best_c - best_z) / n * 1e6:.1f} "
          f"us/tick, numpy {(best_p - best_z) / n * 1e6:.1f} us/tick")
    print(f"largest |q_simulate_mujoco - q_numpy_loop| over the run: {diff:.3e} rad "
          f"(compiled tick loop: {float(np.max(np.abs(Qc - Qp))):.3e})")
    print(f"steps_per_s={n / best_s:.0f} ratio_vs_python_controller={best_p / best_s:.2f}")

if __name__ == "__main__":
    main()
