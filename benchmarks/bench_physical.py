"""Cost of the physically consistent projection (``Adaptation(projection="physical")``) on
the Panda (7 bodies, 70 parameters).

Measures:

1. 10 s of Panda simulation at 1 kHz (compiled engine, RK4, gains from a nominal model
   30 % off, rho_hat(0) = the nominal parameters) with the plain law and with the physical
   projection (the same block Gamma for both), after a short run that compiles the loop;
   the ratio physical / plain is the projection's overhead; then both again from
   rho_hat(0) = 0 (the projection active from the start), their status printed;
2. the projection's work per control evaluation (the law's estimate P(rho_hat), the
   tangent-cone projection and the discrete cap of the update), through the compiled
   kernels called in a compiled loop, against a naive numpy reference doing the same work
   (``numpy.linalg.eigh`` per body, new arrays everywhere; not tvic code), on states taken
   from the run; the outputs are checked equal.

Usage: python benchmarks/bench_physical.py [--horizon S] [--calls N]
Last line: plain_s=<N> physical_s=<N> overhead=<N> kernel_us=<N> naive_us=<N> ratio_vs_naive=<N>
"""
from __future__ import annotations

import argparse
import time

import numba as nb
import numpy as np

from tvic.controllers import MRAC, Adaptation, ImpedanceTask
from tvic.controllers import adaptation as AD
from tvic.models.mismatch import nominal_model
from tvic.models.robots import load_robot
from tvic.profiles import Diagonal, Sinusoid
from tvic.simulation import simulate

Q_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
EPS, H = 1e-6, 1e-3


@nb.njit(cache=True)
def _kernel_calls(k, X, Gs, nbody, jmap, jinv, eps, h, out, g, pj):
    for r in range(k):
        i = r % X.shape[0]
        AD.project_bodies_into(X[i], nbody, jmap, jinv, eps, out, pj)
        for j in range(g.shape[0]):
            g[j] = Gs[i, j]
        AD.physical_update(nbody, jmap, jinv, eps, h, X[i], g, pj)


def _naive(x, g, A, B, eps, h):
    """The same work in numpy: P(x), the tangent-cone projection of g, the cap."""
    nb_ = x.size // 10
    px, gp = x.copy(), g.copy()
    for b in range(nb_):
        sl = slice(10 * b, 10 * b + 10)
        J = (A @ x[sl]).reshape(4, 4)
        lam, Q = np.linalg.eigh(J)
        if lam[0] <= eps:
            px[sl] = B @ ((Q * np.maximum(lam, eps)) @ Q.T).ravel()
        act = lam <= eps * (1 + 1e-9)
        D = (A @ gp[sl]).reshape(4, 4)
        if act.any():
            V = Q[:, act]
            w, U = np.linalg.eigh(V.T @ D @ V)
            neg = w < 0
            if neg.any():
                W = V @ U[:, neg]
                D = D - (W * w[neg]) @ W.T
                gp[sl] = B @ D.ravel()
        Jy = (A @ (x[sl] + h * gp[sl])).reshape(4, 4)
        lam, Q = np.linalg.eigh(Jy)
        if lam[0] <= eps:
            gp[sl] = (B @ ((Q * np.maximum(lam, eps)) @ Q.T).ravel() - x[sl]) / h
    return px, gp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--calls", type=int, default=20000)
    a = ap.parse_args()
    panda = load_robot("panda")
    nominal = nominal_model(panda, 0.3).parameters()
    n = panda.n_dof
    traj = Sinusoid(Q_READY, np.array([0.3, 0.25, 0.3, 0.3, 0.4, 0.3, 0.4]), 2 * np.pi * 0.25,
                    0.4 * np.arange(n))
    K0 = np.array([400.0, 400.0, 300.0, 300.0, 100.0, 80.0, 30.0])
    task = ImpedanceTask(traj, Diagonal(Sinusoid(K0, 0.3 * K0, 2 * np.pi * 0.2,
                                                 0.7 * np.arange(n))))
    # c = 80: lambda_min(Gamma) = 80 x 0.25 = 20, Gamma >= 20 I (bench_panda.py uses 20 I)
    G = Adaptation.physical_gamma(panda, 80.0)
    q0 = task.reference(0.0).qd   # start on the desired trajectory
    laws = {"plain": MRAC(panda, 1.0, G, gain_rho=nominal),
            "physical": MRAC(panda, 1.0, G, gain_rho=nominal,
                             adaptation=Adaptation(projection="physical", eps=EPS, step=H))}
    secs, runs = {}, {}
    for name, c in laws.items():
        simulate(panda, c, task, horizon=0.01, q0=q0, rho0=nominal)   # compiles
        t0 = time.perf_counter()
        runs[name] = simulate(panda, c, task, horizon=a.horizon, q0=q0, rho0=nominal)
        secs[name] = time.perf_counter() - t0
        print(f"{name:>9}: {a.horizon:g} s simulated in {secs[name]:.3f} s "
              f"({runs[name].status})")
    print(f"overhead of the projection: {secs['physical'] / secs['plain']:.3f}x")
    for name, c in laws.items():
        t0 = time.perf_counter()
        r0 = simulate(panda, c, task, horizon=a.horizon, q0=q0)
        runs[name + "0"] = r0
        print(f"{name:>9} from rho_hat(0) = 0: {r0.status} after {r0.t[-1]:.3f} s "
              f"({time.perf_counter() - t0:.3f} s) {r0.message}")

    # the projection's work per evaluation, on states of the run from 0 (bodies at the
    # floor: the eigen-decompositions run) and random raw updates
    r = runs["physical0"]
    X = np.ascontiguousarray(r.rho_hat[:: max(1, len(r.rho_hat) // 200)])
    rng = np.random.default_rng(0)
    Gs = np.ascontiguousarray(rng.standard_normal(X.shape) * 10.0)
    kind, jmap, jinv, eps = laws["physical"].adaptation.physical_arrays(panda.n_params)
    out, g, pj = np.empty(panda.n_params), np.empty(panda.n_params), np.zeros((7, 4, 4))
    _kernel_calls(10, X, Gs, kind, jmap, jinv, eps, H, out, g, pj)
    t0 = time.perf_counter()
    _kernel_calls(a.calls, X, Gs, kind, jmap, jinv, eps, H, out, g, pj)
    k_us = (time.perf_counter() - t0) / a.calls * 1e6
    A, B = AD.pseudo_inertia_map()
    m = min(a.calls, 2000)
    t0 = time.perf_counter()
    for i in range(m):
        _naive(X[i % len(X)], Gs[i % len(X)], A, B, EPS, H)
    n_us = (time.perf_counter() - t0) / m * 1e6
    worst = 0.0
    for i in range(len(X)):
        px, gp = _naive(X[i], Gs[i], A, B, EPS, H)
        _kernel_calls(1, X[i:i + 1], Gs[i:i + 1], kind, jmap, jinv, eps, H, out, g, pj)
        worst = max(worst, np.abs(out - px).max(), np.abs(g - gp).max() * H)
    print(f"projection work per evaluation: compiled {k_us:.2f} us, naive numpy {n_us:.1f} us "
          f"(ratio {n_us / k_us:.1f}x); largest difference {worst:.2e} (on the parameters)")
    assert worst < 1e-9, worst
    print(f"plain_s={secs['plain']:.3f} physical_s={secs['physical']:.3f} "
          f"overhead={secs['physical'] / secs['plain']:.3f} kernel_us={k_us:.2f} "
          f"naive_us={n_us:.1f} ratio_vs_naive={n_us / k_us:.1f}")


if __name__ == "__main__":
    main()
