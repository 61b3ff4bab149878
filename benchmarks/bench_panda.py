"""Speed of the MRAC controller on the Panda (7 DOF, 70 parameters, gravity), in Python.

Measures, on one state of the Panda study's task (gains from a nominal model 30 % off):

1. one MRAC control step through the library, ``tvic.controllers.MRAC.__call__``
   (gain model M, C; reference q_r', q_r'', s; Slotine-Li regressor; K_D, torque,
   adaptation law), median and 99th percentile over many calls;
2. where its time goes: the Pinocchio calls, tvic's model methods around them, the law
   kernels, and the rest (the controller's own glue);
3. a lean step: exactly the same model methods and the same law kernels
   (:mod:`tvic.controllers.laws`), with buffers allocated once -- what the controller
   object can cost (it must return the same torque and rho_hat', checked);
4. the naive numpy reference step (independent code: numpy inverse, three-call
   regressor, numpy products), beside it, with the ratio; its torque is checked too;
5. 10 s of Panda simulation at 1 kHz, RK4 with the controller at every stage and every
   signal logged at every step, through ``tvic.simulate`` (Python engine), after a short
   run that compiles the engine's kernels;
6. the naive reference loop: textbook RK4 with the naive step at every stage, ``pin.aba``
   for the plant and new numpy arrays everywhere, on a shorter horizon (``--naive-horizon``,
   extrapolated to 10 s), checked against ``tvic.simulate``'s state at its end. Not tvic
   code.

7. the compiled control step: the Panda's compiled tree kernels
   (``PinocchioModel.compiled()``: M and C at the nominal rho, the Slotine-Li regressor) and
   the same law kernels, called from one small numba function with buffers allocated once
   (what the compiled engine does per RK4 stage); timed inside the compiled loop in
   batches of ``--batch`` steps (median and 99th percentile of the per-step time of each
   batch; the clock is read through numba's object mode), checked against
   ``MRAC.__call__``'s torque and rho_hat'; beside it the compiled M, C and regressor,
   timed the same way, and the Pinocchio calls they replace, timed from Python.

Usage: python benchmarks/bench_panda.py [--calls N] [--horizon S] [--naive-horizon S]
[--batch N]
Second-last line: the simulation against the naive loop (ratio_vs_naive); last line:
median_us=<N> p99_us=<N> sim10s_s=<N>: the compiled control step (7.) and the library
simulation (5., today's Python engine).
"""
from __future__ import annotations

import argparse
import gc
import time

import numba as nb
import numpy as np
import pinocchio as pin

from tvic import _nb
from tvic.controllers import MRAC, ImpedanceTask, laws
from tvic.models.mismatch import nominal_model
from tvic.models.robots import load_robot
from tvic.profiles import Diagonal, Sinusoid
from tvic.simulation import simulate

Q_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
GAMMA, GAMMA_W = 1.0, 20.0  # the Panda study's gains


def setup():
    panda = load_robot("panda")
    nominal = nominal_model(panda, 0.3).parameters()
    n = panda.n_dof
    traj = Sinusoid(Q_READY, np.array([0.3, 0.25, 0.3, 0.3, 0.4, 0.3, 0.4]), 2 * np.pi * 0.25,
                    0.4 * np.arange(n))
    K0 = np.array([400.0, 400.0, 300.0, 300.0, 100.0, 80.0, 30.0])
    task = ImpedanceTask(traj, Diagonal(Sinusoid(K0, 0.3 * K0, 2 * np.pi * 0.2, 0.7 * np.arange(n))))
    ctrl = MRAC(panda, GAMMA, GAMMA_W, gain_rho=nominal)
    return panda, nominal, task, ctrl


def timeit(f, calls):
    for _ in range(min(500, calls)):
        f()
    ts = np.empty(calls)
    gc.disable()
    try:
        for i in range(calls):
            t0 = time.perf_counter_ns()
            f()
            ts[i] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    ts *= 1e-3
    return float(np.median(ts)), float(np.percentile(ts, 99))


class LeanStep:
    """The MRAC step with the library's model methods and law kernels, buffers reused."""

    def __init__(self, ctrl: MRAC):
        m = ctrl.model
        n, p = m.n_dof, m.n_params
        self.c, self.m = ctrl, m
        self.rho_g = ctrl.gain_rho
        self.Ginv = np.linalg.inv(ctrl.Gamma)
        z = np.empty
        self.e, self.de, self.t1, self.t2 = z(n), z(n), z(n), z(n)
        self.dqr, self.ddqr, self.s, self.tau, self.te = z(n), z(n), z(n), z(n), np.zeros(n)
        self.Minv, self.work, self.KD, self.S = z((n, n)), z((n, 2 * n)), z((n, n)), z((n, n))
        self.tp, self.rho_dot = z(p), z(p)

    def __call__(self, q, dq, ref, rho_hat):
        m, c = self.m, self.c
        Mg = m._mass(q, self.rho_g)
        Cg = m._coriolis(q, dq, self.rho_g)
        laws.mrac_reference(c.gamma, c.include_lambda_dot, q, dq, ref.qd, ref.dqd, ref.ddqd,
                             Mg, Cg, self.Minv, self.work, self.t1, self.t2, self.e, self.de,
                             self.dqr, self.ddqr, self.s)
        Y = m._regressor(q, dq, self.dqr, self.ddqr)
        laws.mrac_output(c.gamma, c.adapt, c.force_compensation, ref.K, Mg, Cg, Y, rho_hat, self.s,
                          self.te, self.Ginv, c.Gamma_is_diagonal, self.KD, self.tp, self.tau, self.rho_dot)
        return self.tau, self.rho_dot


@nb.njit(cache=True, _nrt=False)
def _steps(k, fm, fc, fy, data, work, q, dq, qd, dqd, ddqd, K, rho_g, rho_hat, Ginv,
           gamma, lam_dot, adapt, force_comp, gdiag, Mg, Cg, Minv, wk, t1, t2, e, de,
           dqr, ddqr, s, Y, te, KD, tp, tau, rho_dot):
    """``k`` MRAC control steps through the compiled model functions and the law kernels."""
    ok = True
    for _ in range(k):
        fm[0](data, work, q, rho_g, Mg)
        fc[0](data, work, q, dq, rho_g, Cg)
        ok &= laws.mrac_reference(gamma, lam_dot, q, dq, qd, dqd, ddqd, Mg, Cg, Minv, wk, t1, t2,
                                  e, de, dqr, ddqr, s)
        fy[0](data, work, q, dq, dqr, ddqr, Y)
        ok &= laws.mrac_output(gamma, adapt, force_comp, K, Mg, Cg, Y, rho_hat, s, te, Ginv, gdiag,
                               KD, tp, tau, rho_dot)
    return ok


@nb.njit(cache=True)
def _clock():
    with nb.objmode(t="int64"):
        t = time.perf_counter_ns()
    return t


@nb.njit(cache=True)
def timed_steps(out, batch, *args):
    """Per-step time [ns] of ``out.size`` batches of ``batch`` compiled steps, timed inside
    the compiled loop (the clock is read through numba's object mode, about 0.5 us a pair,
    spread over the batch and included)."""
    for b in range(out.shape[0]):
        t0 = _clock()
        _steps(batch, *args)
        out[b] = (_clock() - t0) / max(batch, 1)


@nb.njit(cache=True)
def timed_mass(out, batch, f, d, w, q, rho, M):
    for b in range(out.shape[0]):
        t0 = _clock()
        for _ in range(batch):
            f[0](d, w, q, rho, M)
        out[b] = (_clock() - t0) / max(batch, 1)


@nb.njit(cache=True)
def timed_coriolis(out, batch, f, d, w, q, dq, rho, C):
    for b in range(out.shape[0]):
        t0 = _clock()
        for _ in range(batch):
            f[0](d, w, q, dq, rho, C)
        out[b] = (_clock() - t0) / max(batch, 1)


@nb.njit(cache=True)
def timed_regressor(out, batch, f, d, w, q, dq, v, a, Y):
    for b in range(out.shape[0]):
        t0 = _clock()
        for _ in range(batch):
            f[0](d, w, q, dq, v, a, Y)
        out[b] = (_clock() - t0) / max(batch, 1)


def stats_us(ns):
    """Median and 99th percentile [us] of per-step times in ns."""
    return float(np.median(ns)) * 1e-3, float(np.percentile(ns, 99)) * 1e-3


class CompiledStep:
    """The MRAC step of ``ctrl`` on the compiled tree of its model, buffers allocated once."""

    def __init__(self, ctrl: MRAC):
        m = ctrl.model
        n, p = m.n_dof, m.n_params
        self.cm = m.compiled()
        self.work = self.cm.make_work()
        self.c = ctrl
        z = np.zeros
        self.bufs = dict(Mg=z((n, n)), Cg=z((n, n)), Minv=z((n, n)), wk=z((n, 2 * n)), t1=z(n),
                         t2=z(n), e=z(n), de=z(n), dqr=z(n), ddqr=z(n), s=z(n), Y=z((n, p)),
                         te=z(n), KD=z((n, n)), tp=z(p), tau=z(n), rho_dot=z(p))

    def args(self, q, dq, ref, rho_hat):
        c, f, b = self.c, self.cm.fns, self.bufs
        return (f.mass, f.coriolis, f.regressor, self.cm.data, self.work, q, dq, ref.qd, ref.dqd,
                ref.ddqd, ref.K, c.gain_rho, rho_hat, np.linalg.inv(c.Gamma), c.gamma, c.include_lambda_dot,
                c.adapt, c.force_compensation, c.Gamma_is_diagonal, *b.values())

    def run(self, k, q, dq, ref, rho_hat):
        return _steps(k, *self.args(q, dq, ref, rho_hat))

    def timed(self, n_batches, batch, q, dq, ref, rho_hat):
        out = np.empty(n_batches)
        args = self.args(q, dq, ref, rho_hat)
        timed_steps(out[:2], batch, *args)  # compile / warm up
        gc.disable()
        try:
            timed_steps(out, batch, *args)
        finally:
            gc.enable()
        return out


def naive_loop(panda, task, nominal, rho0, horizon, Ginv, dt=1e-3):
    """Textbook RK4 of the closed loop with the naive step at every stage, ``pin.aba`` for
    the plant and numpy state vectors (new arrays everywhere); returns the final state."""
    pm, pd = panda._model, panda._model.createData()
    nom_m = panda._workspace(nominal)[0]
    nom_d, reg_d = nom_m.createData(), pm.createData()
    n = panda.n_dof

    def f(t, x):
        q, dq, st = x[:n], x[n:2 * n], x[2 * n:]
        tau, rd, _ = naive_step(pm, reg_d, nom_m, nom_d, q, dq, task.reference(t), st, Ginv,
                                eig=False)
        return np.concatenate([dq, pin.aba(pm, pd, q, dq, tau), rd])

    r0 = task.reference(0.0)
    x = np.concatenate([r0.qd, r0.dqd, rho0])
    for k in range(round(horizon / dt)):
        k1 = f(k * dt, x)
        k2 = f((k + 0.5) * dt, x + 0.5 * dt * k1)
        k3 = f((k + 0.5) * dt, x + 0.5 * dt * k2)
        k4 = f((k + 1) * dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:n], x[n:2 * n], x[2 * n:]


def naive_step(panda_pin, data, Mnom_model, Mnom_data, q, dq, ref, rho_hat, Ginv, eig=True):
    """Straightforward numpy MRAC step (independent of tvic's code paths)."""
    M = pin.crba(Mnom_model, Mnom_data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(Mnom_model, Mnom_data, q, dq)
    Minv = np.linalg.inv(M)
    e, de = q - ref.qd, dq - ref.dqd
    Lam = GAMMA * Minv
    Lamdot = -GAMMA * Minv @ (C + C.T) @ Minv
    dqr = ref.dqd - Lam @ e
    ddqr = ref.ddqd - Lam @ de - Lamdot @ e
    s = dq - dqr
    R = lambda v, a: pin.computeJointTorqueRegressor(panda_pin, data, q, v, a).copy()
    z = np.zeros_like(q)
    Y = 0.25 * (R(dq + dqr, 2 * ddqr) - R(dq - dqr, -2 * ddqr)) + R(z, z)
    KD = ref.K @ M / GAMMA - C
    tau = Y @ rho_hat - KD @ s
    rho_dot = -Ginv @ (Y.T @ s)
    kd_min = np.linalg.eigvalsh(0.5 * (KD + KD.T))[0] if eig else np.nan
    return tau, rho_dot, kd_min


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--batch", type=int, default=20,
                    help="compiled steps per timed batch (section 7)")
    ap.add_argument("--naive-horizon", type=float, default=1.0,
                    help="horizon of the naive loop [s], extrapolated to 10 s")
    args = ap.parse_args(argv)

    panda, nominal, task, ctrl = setup()
    rng = np.random.default_rng(0)
    t = 1.3
    ref = task.reference(t)
    q = ref.qd + 0.01 * rng.standard_normal(7)
    dq = ref.dqd + 0.05 * rng.standard_normal(7)
    rho_hat = nominal + 0.01 * rng.standard_normal(70) * np.abs(nominal)
    print(f"Panda: n_dof={panda.n_dof}, n_params={panda.n_params}, gravity {panda.gravity_vector}")

    # 1. library step
    out = ctrl(t, q, dq, ref, rho_hat, diagnostics=False)
    med, p99 = timeit(lambda: ctrl(t, q, dq, ref, rho_hat, diagnostics=False), args.calls)
    print(f"library MRAC.__call__            median {med:7.2f} us   p99 {p99:7.2f} us"
          "   (the control step; diagnostics=False, as the simulator's RK4 stages call it)")
    md, pd = timeit(lambda: ctrl(t, q, dq, ref, rho_hat), max(2000, args.calls // 5))
    print(f"  with diagnostics (D(t), eig K_D; logged samples only) median {md:7.2f} us   p99 {pd:7.2f} us")

    # 2. breakdown
    m = panda
    mg, dg, _ = m._workspace(nominal)
    z = np.zeros(7)
    parts = {
        "pin.crba (gain model)": lambda: pin.crba(mg, dg, q),
        "pin.computeCoriolisMatrix": lambda: pin.computeCoriolisMatrix(mg, dg, q, dq),
        "pin.computeJointTorqueRegressor x2": lambda: (
            pin.computeJointTorqueRegressor(m._m_reg, m._d_reg, q, dq, out.s),
            pin.computeJointTorqueRegressor(m._m_reg0, m._d_reg0, q, dq, z)),
        "model._mass": lambda: m._mass(q, nominal),
        "model._coriolis": lambda: m._coriolis(q, dq, nominal),
        "model._regressor": lambda: m._regressor(q, dq, dq, dq),
    }
    lean = LeanStep(ctrl)
    n = 7
    e, de = q - ref.qd, dq - ref.dqd
    Mg, Cg = m._mass(q, nominal), m._coriolis(q, dq, nominal)
    bufs = [np.empty((n, n)), np.empty((n, 2 * n)), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
            np.empty(n)]
    Y = m._regressor(q, dq, dq, dq)
    bufs = bufs[:4] + [e.copy(), de.copy()] + bufs[4:]
    parts["laws.mrac_reference"] = lambda: laws.mrac_reference(
        GAMMA, True, q, dq, ref.qd, ref.dqd, ref.ddqd, Mg, Cg, *bufs)
    ob = [np.empty((n, n)), np.empty(70), np.empty(n), np.empty(70)]
    parts["laws.mrac_output"] = lambda: laws.mrac_output(
        GAMMA, True, False, ref.K, Mg, Cg, Y, rho_hat, out.s, np.zeros(n), np.linalg.inv(ctrl.Gamma), ctrl.Gamma_is_diagonal, *ob)
    KD = ob[0]
    parts["_nb.sym_min_eig (K_D)"] = lambda: _nb.sym_min_eig(KD, np.empty_like(KD))
    D = np.empty((n, n))
    parts["laws.theorem2_damping"] = lambda: laws.theorem2_damping(GAMMA, ref.K, Mg, D)
    parts["joint_names + parameter_names"] = lambda: (m.joint_names, m.parameter_names)
    costs = {}
    for name, f in parts.items():
        costs[name] = timeit(f, max(2000, args.calls // 5))[0]
        print(f"  {name:36s} median {costs[name]:7.2f} us")
    pin_total = (costs["pin.crba (gain model)"] + costs["pin.computeCoriolisMatrix"]
                 + costs["pin.computeJointTorqueRegressor x2"])
    model_total = costs["model._mass"] + costs["model._coriolis"] + costs["model._regressor"]
    print(f"  Pinocchio calls {pin_total:.1f} us; tvic model methods {model_total:.1f} us "
          f"(wrapping {model_total - pin_total:.1f} us). The law kernels are compiled to be "
          "called from compiled code: timed one by one from Python they measure numba's "
          "argument handling, not the law; the compiled step below times them in place.")

    # 3. lean step, same kernels
    tau_l, rd_l = lean(q, dq, ref, rho_hat)
    np.testing.assert_allclose(tau_l, out.tau, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(rd_l, out.dstate, rtol=1e-13, atol=1e-12)
    lmed, lp99 = timeit(lambda: lean(q, dq, ref, rho_hat), args.calls)
    print(f"lean step (same kernels, buffers reused) median {lmed:7.2f} us   p99 {lp99:7.2f} us")

    # 4. naive numpy reference
    nd = panda._model.createData()
    tau_n, rd_n, kd_n = naive_step(panda._model, nd, mg, mg.createData(), q, dq, ref, rho_hat,
                                   np.linalg.inv(ctrl.Gamma))
    np.testing.assert_allclose(tau_n, out.tau, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(rd_n, out.dstate, rtol=1e-10, atol=1e-9)
    kd_lib = ctrl(t, q, dq, ref, rho_hat).kd_min_eig  # with diagnostics
    assert abs(kd_n - kd_lib) <= 1e-9 * max(1.0, abs(kd_n))
    md2 = mg.createData()
    nmed, np99 = timeit(lambda: naive_step(panda._model, nd, mg, md2, q, dq, ref, rho_hat,
                                           np.linalg.inv(ctrl.Gamma)), max(2000, args.calls // 4))
    print(f"naive numpy reference step       median {nmed:7.2f} us   p99 {np99:7.2f} us   "
          f"(library is {nmed / med:.2f}x faster, lean {nmed / lmed:.2f}x)")

    # 7. the compiled control step (tree kernels + law kernels in one compiled call)
    cstep = CompiledStep(ctrl)
    assert cstep.run(1, q, dq, ref, rho_hat)
    b = cstep.bufs
    scale_tau = 1e-10 * (1 + np.abs(out.tau).max())
    np.testing.assert_allclose(b["tau"], out.tau, rtol=0, atol=scale_tau)
    np.testing.assert_allclose(b["rho_dot"], out.dstate, rtol=0,
                               atol=1e-10 * (1 + np.abs(out.dstate).max()))
    n_batches = max(200, args.calls // args.batch)
    cmed, cp99 = stats_us(cstep.timed(n_batches, args.batch, q, dq, ref, rho_hat))
    clock = stats_us(cstep.timed(n_batches, 0, q, dq, ref, rho_hat))[0]  # the clock pair alone
    print(f"compiled control step (tree kernels M, C at nominal rho, regressor + law kernels, "
          f"compiled) median {cmed:7.2f} us   p99 {cp99:7.2f} us   (timed inside the compiled "
          f"loop in {n_batches} batches of {args.batch}, clock {clock / args.batch:.3f} us per step "
          f"included; same torque and rho_hat' as MRAC.__call__, checked; {med / cmed:.1f}x faster "
          f"than MRAC.__call__, {nmed / cmed:.1f}x than the naive numpy step)")
    cm, w = cstep.cm, cstep.work
    fns, dat = cm.fns, cm.data
    Mb, Cb, Yb = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, 70))
    dqr, ddqr = b["dqr"].copy(), b["ddqr"].copy()
    out = np.empty(n_batches)

    def kt(fun, *a):
        fun(out[:2], args.batch, *a)
        fun(out, args.batch, *a)
        return stats_us(out)[0]

    kern = {
        "M (CRBA)": (kt(timed_mass, fns.mass, dat, w, q, nominal, Mb),
                     costs["pin.crba (gain model)"], "pin.crba"),
        "C (Christoffel)": (kt(timed_coriolis, fns.coriolis, dat, w, q, dq, nominal, Cb),
                            costs["pin.computeCoriolisMatrix"], "pin.computeCoriolisMatrix"),
        "Y (Slotine-Li regressor)": (kt(timed_regressor, fns.regressor, dat, w, q, dq, dqr, ddqr, Yb),
                                     costs["pin.computeJointTorqueRegressor x2"],
                                     "pin.computeJointTorqueRegressor x2"),
    }
    print("  compiled kernel (timed in the compiled loop)  vs the Pinocchio call it replaces "
          "(from Python)")
    for name, (kmed, pin_us, pin_name) in kern.items():
        print(f"  {name:26s} median {kmed:6.2f} us   {pin_name:36s} {pin_us:6.2f} us")

    # 5. simulation (a short run first: numba compiles the engine's kernels once)
    q0, dq0 = task.reference(0.0).qd, task.reference(0.0).dqd
    run = lambda T: simulate(panda, ctrl, task, horizon=T, dt=1e-3, q0=q0, dq0=dq0, rho0=nominal)
    run(0.01)
    w0 = time.perf_counter()
    res = run(args.horizon)
    sim = time.perf_counter() - w0
    assert res.ok, res.message
    stages = 4 * round(args.horizon / 1e-3)
    print(f"tvic.simulate, {args.horizon:g} s at 1 kHz (RK4, controller at every stage, every "
          f"signal logged at every step): {sim:.2f} s wall, {1e6 * sim / stages:.1f} us per stage")

    # 5b. two independent runs in two threads (the loop releases the GIL) against the same
    # two runs one after the other
    import threading

    T2 = min(args.horizon, 5.0)
    w0 = time.perf_counter()
    run(T2)
    run(T2)
    serial = time.perf_counter() - w0
    out2 = [None, None]

    def work(i):
        out2[i] = run(T2)

    th = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    w0 = time.perf_counter()
    for x in th:
        x.start()
    for x in th:
        x.join()
    par = time.perf_counter() - w0
    assert all(r is not None and r.ok for r in out2)
    np.testing.assert_array_equal(out2[0].q, out2[1].q)
    print(f"two {T2:g} s runs: one after the other {serial:.2f} s, in two threads {par:.2f} s "
          f"(ratio {par / serial:.2f}; the same trajectory in both threads, checked)")

    # 6. the naive RK4 loop, on a shorter horizon, checked against tvic.simulate
    T = min(args.naive_horizon, args.horizon)
    w0 = time.perf_counter()
    qn, dqn, stn = naive_loop(panda, task, nominal, nominal, T, np.linalg.inv(ctrl.Gamma))
    nsim = time.perf_counter() - w0
    S = res.signals
    kT = round(T / 1e-3)
    np.testing.assert_allclose(qn, S["q"][kT], rtol=0, atol=1e-9)
    np.testing.assert_allclose(stn, S["rho_hat"][kT], rtol=0, atol=1e-8 * (1 + np.abs(stn).max()))
    scale = 10.0 / args.horizon
    n10 = nsim * 10.0 / T
    print(f"naive RK4 loop (naive step, pin.aba, numpy), {T:g} s: {nsim:.2f} s wall, "
          f"{1e6 * nsim / (4 * kT):.1f} us per stage, {n10:.1f} s per 10 s "
          f"(same state at {T:g} s as tvic.simulate, checked)")
    print(f"simulation: tvic {sim * scale:.2f} s vs naive {n10:.1f} s per 10 s "
          f"(ratio_vs_naive={n10 / (sim * scale):.1f})")
    print(f"median_us={cmed:.1f} p99_us={cp99:.1f} sim10s_s={sim * scale:.2f}")


if __name__ == "__main__":
    main()
