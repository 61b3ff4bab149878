"""Speed of the paper scenario (20 s, 20,000 RK4 steps at 1 kHz, controller at every stage).

Runs, side by side over the same full 20 s:

1. tvic's engine, every signal logged at every step (the paper's run), twice: the loop
   compiled for this configuration (``simulate(..., specialize=True)``, its sizes and
   options compile-time constants, its scratch on the stack) and the generic loop (one
   compilation per controller type and model family); every signal of the two is checked
   equal to the last bit;
2. the same engine with the chain on (1 kHz sampled control, noise on q and dq, a delay of
   one period, a 1e5 Nm/s rate limit and saturation at 2000 Nm; with libfranka's 1000 Nm/s
   the paper's gains lose the trajectory and the run diverges at t = 9.25 s), both loops;
3. a straightforward per-step numpy loop of the same closed loop (MRAC law (10)-(11),
   Theorem 2 gains (27) with the Lambda' term, RK4), checked against 1.;
4. scipy's solve_ivp (RK45, rtol 1e-6) on the naive right-hand side, reported as
   equivalent 1 kHz steps per second.

The naive loops are references for the ratios only; they are not part of tvic.

Usage: python benchmarks/bench_paper2r.py [--repeat N] [--naive-horizon S]
Last line: steps_per_s=<N> ratio_vs_naive=<R>, N the specialised paper run (median)
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from tvic.paper import paper_scenario


def naive_rhs():
    """The paper's closed loop as a per-step numpy function ``f(t, x)`` (independent of
    tvic's code)."""
    r1, r2, r3 = 1.5, 0.64, 0.4
    gamma, Ginv = 0.04, np.eye(3) / 80.0

    def M_C(q, dq):
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        M = np.array([[r1 + 2 * r3 * c2, r2 + r3 * c2], [r2 + r3 * c2, r2]])
        h = r3 * s2
        C = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
        return M, C

    def Y(q, v, w, a):
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        return np.array([[a[0], a[1], (2 * a[0] + a[1]) * c2 - (v[1] * w[0] + v[0] * w[1] + v[1] * w[1]) * s2],
                         [0.0, a[0] + a[1], a[0] * c2 + v[0] * w[0] * s2]])

    def ref(t):
        if t <= 6.0:
            w = 2 * np.pi
            qd = np.array([np.pi / 4 + np.pi / 6 * np.sin(w * t), -np.pi / 4 + np.pi / 5 * np.sin(w * t)])
            dqd = np.array([np.pi / 6 * w * np.cos(w * t), np.pi / 5 * w * np.cos(w * t)])
            ddqd = np.array([-np.pi / 6 * w * w * np.sin(w * t), -np.pi / 5 * w * w * np.sin(w * t)])
        else:
            qd, dqd, ddqd = np.array([np.pi / 4, -np.pi / 4]), np.zeros(2), np.zeros(2)
        K = np.diag([5 + 4 * np.sin(np.pi * t), 5 - 4 * np.cos(np.pi * t)])
        te = np.array([5.0, -5.0]) if 10.0 < t <= 14.0 else np.zeros(2)
        return qd, dqd, ddqd, K, te

    def f(t, x):
        q, dq, rho = x[:2], x[2:4], x[4:]
        qd, dqd, ddqd, K, te = ref(t)
        M, C = M_C(q, dq)
        Minv = np.linalg.inv(M)
        e, de = q - qd, dq - dqd
        Lam = gamma * Minv
        Lamdot = -gamma * Minv @ (C + C.T) @ Minv
        dqr = dqd - Lam @ e
        ddqr = ddqd - Lam @ de - Lamdot @ e
        s = dq - dqr
        Yr = Y(q, dq, dqr, ddqr)
        KD = K @ M / gamma - C
        tau = Yr @ rho - KD @ s
        ddq = np.linalg.solve(M, tau + te - C @ dq)
        return np.concatenate([dq, ddq, -Ginv @ Yr.T @ s])

    return f


def naive_run(horizon: float, dt: float = 1e-3):
    """Textbook RK4 of :func:`naive_rhs` on the grid k dt."""
    f = naive_rhs()
    n = int(round(horizon / dt))
    x = np.concatenate([[np.pi / 4, -np.pi / 4], [0.0, 0.0], np.zeros(3)])
    out = np.empty((n + 1, 7))
    out[0] = x
    for k in range(n):
        t = k * dt
        k1 = f(t, x)
        k2 = f((k + 0.5) * dt, x + 0.5 * dt * k1)
        k3 = f((k + 0.5) * dt, x + 0.5 * dt * k2)
        k4 = f((k + 1) * dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


def main():
    from scipy.integrate import solve_ivp

    from tvic.simulation import Chain
    from tvic.simulation.chain import Delay, GaussianNoise, RateLimit, Saturation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--naive-horizon", type=float, default=20.0,
                    help="seconds simulated by the (slow) naive loop (default: the full run)")
    args = ap.parse_args()
    sc = paper_scenario()
    ctrl = sc.mrac()
    chain = Chain((GaussianNoise(1e-4, 1e-3, seed=0), Delay(1), RateLimit(1.0e5),
                   Saturation(2000.0)))
    sampled = dict(control="sampled", control_period=1e-3, chain=chain)
    t0 = time.perf_counter()
    res = sc.run(ctrl)  # compiles, or loads the cache
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ress = sc.run(ctrl, specialize=True)
    first_s = time.perf_counter() - t0
    sc.run(ctrl, horizon=0.01, **sampled)
    sc.run(ctrl, horizon=0.01, specialize=True, **sampled)
    for k in res.signals:
        np.testing.assert_array_equal(res.signals[k], ress.signals[k], err_msg=k)

    def timed(**kw):
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            r = sc.run(ctrl, **kw)
            times.append(time.perf_counter() - t0)
        return r, float(np.median(times)), min(times)

    # interleaved: the host's speed drifts
    res, med, best = timed()
    ress, meds, bests = timed(specialize=True)
    resc, medc, bestc = timed(**sampled)
    rescs, medcs, bestcs = timed(specialize=True, **sampled)
    assert res.ok and resc.ok, (res.message, resc.message)
    for k in resc.signals:
        np.testing.assert_array_equal(resc.signals[k], rescs.signals[k], err_msg=k)
    n_steps = res.meta["n_steps"]
    generic, fast, fast_chain_g, fast_chain = (n_steps / med, n_steps / meds, n_steps / medc,
                                               n_steps / medcs)
    t0 = time.perf_counter()
    naive = naive_run(args.naive_horizon)
    tn = time.perf_counter() - t0
    n_naive = naive.shape[0] - 1
    slow = n_naive / tn
    dev = np.abs(naive[:, :2] - res.q[: n_naive + 1]).max()
    f = naive_rhs()
    x0 = np.concatenate([[np.pi / 4, -np.pi / 4], [0.0, 0.0], np.zeros(3)])
    t0 = time.perf_counter()
    sol = solve_ivp(f, (0.0, 20.0), x0, method="RK45", rtol=1e-6, atol=1e-9)
    ts = time.perf_counter() - t0
    print(f"first call (compile or cache load): generic {first:.2f} s, specialised "
          f"{first_s:.2f} s")
    print(f"1. tvic engine, paper run:      {n_steps} steps (4 controller evaluations per step, "
          f"every signal logged), {args.repeat} runs each")
    print(f"   specialised loop:            median {meds * 1e3:.1f} ms, best {bests * 1e3:.1f} ms "
          f"-> {fast:,.0f} steps/s")
    print(f"   generic loop:                median {med * 1e3:.1f} ms, best {best * 1e3:.1f} ms "
          f"-> {generic:,.0f} steps/s (the same signals to the last bit)")
    print(f"2. tvic engine, chain on:       specialised median {medcs * 1e3:.1f} ms -> "
          f"{fast_chain:,.0f} steps/s; generic median {medc * 1e3:.1f} ms -> "
          f"{fast_chain_g:,.0f} steps/s (sampled at 1 kHz: noise, delay, rate limit, "
          "saturation)")
    print(f"3. naive numpy RK4 loop:        {n_naive} steps in {tn:.2f} s -> {slow:,.0f} steps/s "
          f"(max |q_tvic - q_naive| = {dev:.2e} rad)")
    print(f"4. scipy solve_ivp RK45 1e-6:   20 s in {ts:.2f} s ({sol.nfev} evaluations) -> "
          f"{20000 / ts:,.0f} equivalent steps/s")
    print(f"ratios: tvic / naive = {fast / slow:.1f} (generic loop {generic / slow:.1f}), "
          f"tvic / scipy = {fast * ts / 20000:.1f}, chain on / naive = {fast_chain / slow:.1f}")
    print(f"steps_per_s={fast:.0f} ratio_vs_naive={fast / slow:.1f}")


if __name__ == "__main__":
    main()
