"""How far the engine is from a single-purpose loop: the paper run written by hand.

Issue 9 sets the paper run at 2,000,000 steps/s and quotes a hand-written single-purpose
compiled loop at about 3.8 million. This script writes such a loop (below, independent of
tvic's code: the 2R's M, C and regressor, the MRAC law (10)-(11) with the gains (27) and the
Lambda' term, RK4 at 1 kHz, the controller at every stage, every signal of tvic's log row
written at every step, all in scalar local variables) and runs it beside the engine over the
same 20 s:

1. the hand-written loop, checked against the engine: every logged signal at every step
   (the 33 columns of the log row) to 1e-9 of its scale;
2. tvic's engine in the loop alone, the generic loop (:func:`tvic.simulation.engine.run`)
   and the loop compiled for this configuration (:func:`tvic.simulation.engine.run_static`,
   ``simulate(..., specialize=True)``), on the records that :func:`tvic.simulation.simulate`
   builds; the time of ``simulate`` around it is printed apart.

The hand-written loop is a reference for the ratio only; it is not part of tvic (it serves
one robot, one controller and one scenario; the engine serves every registered controller,
model, chain and option through one compiled loop).

Usage: python benchmarks/bench_ceiling.py [--repeat N]
Last line: ceiling_steps_per_s=<N> engine_loop_fraction=<F>, F the specialised loop's speed
as a fraction of the hand-written loop's
"""
from __future__ import annotations

import argparse
import math
import time

import numba as nb
import numpy as np

PI = math.pi


@nb.njit(inline="always")
def _task(t):
    """q_d, q_d', q_d'' (39), the diagonal of K(t) and tau_e (40) at ``t``."""
    if t <= 6.0:
        w = 2.0 * PI
        s = math.sin(w * t)
        c = math.cos(w * t)
        qd0, qd1 = PI / 4 + PI / 6 * s, -PI / 4 + PI / 5 * s
        dqd0, dqd1 = PI / 6 * w * c, PI / 5 * w * c
        ddqd0, ddqd1 = -PI / 6 * w * w * s, -PI / 5 * w * w * s
    else:
        qd0, qd1 = PI / 4, -PI / 4
        dqd0 = dqd1 = ddqd0 = ddqd1 = 0.0
    k0 = 5.0 + 4.0 * math.sin(PI * t)
    k1 = 5.0 - 4.0 * math.cos(PI * t)
    te0 = 5.0 if 10.0 < t <= 14.0 else 0.0
    return qd0, qd1, dqd0, dqd1, ddqd0, ddqd1, k0, k1, te0, -te0


@nb.njit(inline="always")
def _f(t, q0, q1, v0, v1, r0, r1, r2, rho, g, G, out):
    """The closed loop at one instant: returns (q', q'', rho_hat'); the values the log needs
    at this instant go to ``out``."""
    qd0, qd1, dqd0, dqd1, ddqd0, ddqd1, k0, k1, te0, te1 = _task(t)
    s2 = math.sin(q1)
    c2 = math.cos(q1)
    m00 = rho[0] + 2.0 * rho[2] * c2
    m01 = rho[1] + rho[2] * c2
    m11 = rho[1]
    hh = rho[2] * s2
    C00, C01, C10 = -hh * v1, -hh * (v0 + v1), hh * v0
    e0, e1, de0, de1 = q0 - qd0, q1 - qd1, v0 - dqd0, v1 - dqd1
    idet = 1.0 / (m00 * m11 - m01 * m01)
    i00, i01, i11 = m11 * idet, -m01 * idet, m00 * idet
    a0, a1 = i00 * e0 + i01 * e1, i01 * e0 + i11 * e1          # M^-1 e
    b0, b1 = i00 * de0 + i01 * de1, i01 * de0 + i11 * de1      # M^-1 e'
    w0, w1 = dqd0 - g * a0, dqd1 - g * a1                      # q_r'
    u0 = 2.0 * C00 * a0 + (C01 + C10) * a1                     # (C + C^T) M^-1 e
    u1 = (C10 + C01) * a0
    x0 = ddqd0 - g * b0 + g * (i00 * u0 + i01 * u1)            # q_r''
    x1 = ddqd1 - g * b1 + g * (i01 * u0 + i11 * u1)
    sv0, sv1 = v0 - w0, v1 - w1                                # s
    Y02 = (2.0 * x0 + x1) * c2 - (v1 * w0 + v0 * w1 + v1 * w1) * s2
    Y11 = x0 + x1
    Y12 = x0 * c2 + v0 * w0 * s2
    kd00, kd01 = k0 * m00 / g - C00, k0 * m01 / g - C01        # K_D (27)
    kd10, kd11 = k1 * m01 / g - C10, k1 * m11 / g
    tau0 = x0 * r0 + x1 * r1 + Y02 * r2 - (kd00 * sv0 + kd01 * sv1)
    tau1 = Y11 * r1 + Y12 * r2 - (kd10 * sv0 + kd11 * sv1)
    dr0 = -(x0 * sv0) / G
    dr1 = -(x1 * sv0 + Y11 * sv1) / G
    dr2 = -(Y02 * sv0 + Y12 * sv1) / G
    # the plant: M q'' = tau + tau_e - C(q, q') q', by Cholesky
    rhs0 = tau0 + te0 + hh * (2.0 * v0 * v1 + v1 * v1)
    rhs1 = tau1 + te1 - hh * v0 * v0
    l00 = math.sqrt(m00)
    l10 = m01 / l00
    l11 = math.sqrt(m11 - l10 * l10)
    y0 = rhs0 / l00
    y1 = (rhs1 - l10 * y0) / l11
    z1 = y1 / l11
    z0 = (y0 - l10 * z1) / l00
    out[0], out[1], out[2], out[3] = qd0, qd1, dqd0, dqd1
    out[4], out[5], out[6], out[7] = tau0, tau1, te0, te1
    out[8], out[9], out[10], out[11] = k0, k1, sv0, sv1
    out[12], out[13], out[14] = m00, m01, m11
    out[15], out[16], out[17], out[18] = kd00, kd01, kd10, kd11
    return v0, v1, z0, z1, dr0, dr1, dr2


@nb.njit(nogil=True, error_model="numpy")
def hand_run(n_steps, dt, rho, g, G, L, o):
    """The paper run, 20 s: logs ``L`` (n_steps + 1, 33) in tvic's row order."""
    q0, q1, v0, v1 = PI / 4, -PI / 4, 0.0, 0.0
    r0 = r1 = r2 = 0.0
    h = 0.5 * dt
    for k in range(n_steps + 1):
        t = k * dt
        a = _f(t, q0, q1, v0, v1, r0, r1, r2, rho, g, G, o)
        row = L[k]
        row[0], row[1], row[2], row[3] = q0, q1, v0, v1
        row[4], row[5], row[6], row[7] = o[0], o[1], o[2], o[3]
        row[8], row[9], row[10], row[11] = q0 - o[0], q1 - o[1], v0 - o[2], v1 - o[3]
        row[12], row[13], row[14], row[15] = o[4], o[5], o[4], o[5]
        row[16], row[17], row[18], row[19], row[20] = o[6], o[7], r0, r1, r2
        row[21], row[22], row[23], row[24] = o[8], 0.0, 0.0, o[9]
        s0, s1 = o[10], o[11]
        row[25], row[26] = s0, s1
        row[27] = 0.5 * (s0 * (o[12] * s0 + o[13] * s1) + s1 * (o[13] * s0 + o[14] * s1)) \
            + 0.5 * G * ((r0 - rho[0]) ** 2 + (r1 - rho[1]) ** 2 + (r2 - rho[2]) ** 2)
        ka, kd, kb = o[15], o[18], 0.5 * (o[16] + o[17])
        row[28] = 0.5 * (ka + kd) - math.sqrt(0.25 * (ka - kd) ** 2 + kb * kb)
        row[29], row[30] = g + o[8] * o[12] / g, o[8] * o[13] / g
        row[31], row[32] = o[9] * o[13] / g, g + o[9] * o[14] / g
        if k == n_steps:
            break
        b = _f(t + h, q0 + h * a[0], q1 + h * a[1], v0 + h * a[2], v1 + h * a[3],
               r0 + h * a[4], r1 + h * a[5], r2 + h * a[6], rho, g, G, o)
        c = _f(t + h, q0 + h * b[0], q1 + h * b[1], v0 + h * b[2], v1 + h * b[3],
               r0 + h * b[4], r1 + h * b[5], r2 + h * b[6], rho, g, G, o)
        d = _f((k + 1) * dt, q0 + dt * c[0], q1 + dt * c[1], v0 + dt * c[2], v1 + dt * c[3],
               r0 + dt * c[4], r1 + dt * c[5], r2 + dt * c[6], rho, g, G, o)
        w = dt / 6.0
        q0 += w * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0])
        q1 += w * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1])
        v0 += w * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2])
        v1 += w * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3])
        r0 += w * (a[4] + 2.0 * b[4] + 2.0 * c[4] + d[4])
        r1 += w * (a[5] + 2.0 * b[5] + 2.0 * c[5] + d[5])
        r2 += w * (a[6] + 2.0 * b[6] + 2.0 * c[6] + d[6])
    return L


def main():
    import tvic.simulation as sim
    from tvic.paper import paper_scenario
    from tvic.simulation.layout import LogLayout

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    args = ap.parse_args()
    sc = paper_scenario()
    ctrl = sc.mrac()
    res = sc.run(ctrl)  # compiles, or loads the cache
    res_s = sc.run(ctrl, specialize=True)
    for k in res.signals:
        np.testing.assert_array_equal(res.signals[k], res_s.signals[k], err_msg=k)
    n = res.meta["n_steps"]
    rho = sc.plant.parameters().copy()
    o = np.zeros(19)
    L = hand_run(n, sc.dt, rho, 0.04, 80.0, np.empty((n + 1, 33)), o)
    layout = LogLayout(2, 3)
    names = list(layout.offsets)
    mine = layout.views(L, sc.dt)
    worst = max(float(np.abs(mine[k] - res.signals[k]).max()
                      / max(1.0, float(np.abs(res.signals[k]).max()))) for k in names)
    assert worst < 1e-9, worst

    def best_of(f):
        best = math.inf
        for _ in range(args.repeat):
            t0 = time.process_time()
            f()
            best = min(best, time.process_time() - t0)
        return best

    th = best_of(lambda: hand_run(n, sc.dt, rho, 0.04, 80.0, np.empty((n + 1, 33)), o))
    # the engine's loop alone, on the records simulate() builds, and simulate() whole

    def engine(name, specialize):
        inner = [0.0]
        run0 = getattr(sim.E, name)

        def timed_run(*a):
            t0 = time.process_time()
            st = run0(*a)
            inner[0] += time.process_time() - t0
            return st

        loops = []

        def one():
            inner[0] = 0.0
            sc.run(ctrl, specialize=specialize)
            loops.append(inner[0])

        setattr(sim.E, name, timed_run)
        try:
            te = best_of(one)
        finally:
            setattr(sim.E, name, run0)
        return min(loops), te

    tl, te = engine("run", False)
    ts, tes = engine("run_static", True)
    print(f"1. hand-written single-purpose loop: {n} steps, best {th * 1e3:.2f} ms -> "
          f"{n / th:,.0f} steps/s, {th / n * 1e9:.0f} ns/step (every logged signal equals "
          f"the engine's to {worst:.1e} of its scale)")
    print(f"2. tvic engine, loop alone, generic:     best {tl * 1e3:.2f} ms -> {n / tl:,.0f} "
          f"steps/s, {tl / n * 1e9:.0f} ns/step; simulate() whole {te * 1e3:.2f} ms -> "
          f"{n / te:,.0f} steps/s")
    print(f"3. tvic engine, loop alone, specialised: best {ts * 1e3:.2f} ms -> {n / ts:,.0f} "
          f"steps/s, {ts / n * 1e9:.0f} ns/step; simulate() whole {tes * 1e3:.2f} ms -> "
          f"{n / tes:,.0f} steps/s")
    print(f"the engine's loop runs at {th / tl:.2f} (generic) and {th / ts:.2f} (specialised) "
          f"of the hand-written loop's speed (best of {args.repeat} CPU times each)")
    print(f"ceiling_steps_per_s={n / th:.0f} engine_loop_fraction={th / ts:.2f}")


if __name__ == "__main__":
    main()
