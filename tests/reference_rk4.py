"""A textbook closed-loop RK4 in plain Python and numpy: the engine's reference in the tests.

It calls only public API (the controller's ``__call__``, the model's ``mass_matrix``,
``coriolis`` and ``gravity``, the task's ``reference``), writes the chain elements from their
definitions in SPEC section 6 and tvic.simulation.chain's docstring (SplitMix64 and
Box-Muller included), and allocates new arrays everywhere. It is slow on purpose and shares
no code path with the engine's loop.
"""
from __future__ import annotations

import numpy as np

_MASK = (1 << 64) - 1


class SplitMix64:
    """SplitMix64 (Steele, Lea and Flood 2014), from its published definition."""

    def __init__(self, state: int):
        self.s = state & _MASK

    def uniform(self) -> float:
        self.s = (self.s + 0x9E3779B97F4A7C15) & _MASK
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        z ^= z >> 31
        return (z >> 11) * 2.0**-53

    def gaussian(self) -> float:
        u1 = 1.0 - self.uniform()
        u2 = self.uniform()
        return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def seed_state(seed: int) -> int:
    return (seed * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) % 2**64


def _accel(plant, rho, q, dq, tau0, A, te):
    M = plant.mass_matrix(q, rho)
    h = plant.coriolis(q, dq, rho) @ dq + plant.gravity(q, rho)
    if A is None:
        return np.linalg.solve(M, tau0 + te - h)
    return np.linalg.solve(M - A, tau0 + te - h)


def rk4_continuous(plant, ctrl, task, load, horizon, dt, q0, dq0, x0, sat=None, sched=None):
    """Controller at every stage; ``sat`` a per-joint saturation limit (static map)."""
    n_steps = round(horizon / dt)
    rho_of = (lambda t: plant.parameters()) if sched is None else (lambda t: sched(t))

    def f(t, q, dq, x):
        ref, te = task.reference(t), load(t)
        out = ctrl(t, q, dq, ref, x, te, diagnostics=False)
        tau = out.tau if sat is None else np.clip(out.tau, -sat, sat)
        ddq = _accel(plant, rho_of(t), q, dq, tau, out.acc_gain, te)
        applied = tau if out.acc_gain is None else tau + out.acc_gain @ ddq
        return dq, ddq, out.dstate, applied

    q, dq, x = q0.copy(), dq0.copy(), x0.copy()
    Q, TAU, X = [q], [], [x]
    for k in range(n_steps + 1):
        t = k * dt
        k1 = f(t, q, dq, x)
        TAU.append(k1[3])
        if k == n_steps:
            break
        th, t1 = (k + 0.5) * dt, (k + 1) * dt
        k2 = f(th, q + 0.5 * dt * k1[0], dq + 0.5 * dt * k1[1], x + 0.5 * dt * k1[2])
        k3 = f(th, q + 0.5 * dt * k2[0], dq + 0.5 * dt * k2[1], x + 0.5 * dt * k2[2])
        k4 = f(t1, q + dt * k3[0], dq + dt * k3[1], x + dt * k3[2])
        q = q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dq = dq + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        x = x + dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        Q.append(q)
        X.append(x)
    return np.array(Q), np.array(TAU), np.array(X)


class Chain:
    """The SPEC section 6 chain: noise -> quantisation; delay -> rate limit -> saturation ->
    drop/hold. Arguments as the tvic elements' (None: element absent)."""

    def __init__(self, n, period, noise=None, quant=None, delay=None, rate=None, sat=None,
                 drop=None):
        self.n, self.T = n, period
        self.noise, self.quant, self.delay, self.rate, self.sat, self.drop = (
            noise, quant, delay, rate, sat, drop)
        self.rng_noise = SplitMix64(seed_state(noise["seed"] if noise else 0))
        self.rng_drop = SplitMix64(seed_state((drop["seed"] if drop else 0) + 0x5DEECE66D))
        self.sent = []       # commands after the delay's input, by tick
        self.prev = np.zeros(n)
        self.last = np.zeros(n)
        self.q_prev = None
        self.consec = 0
        self.tick = 0

    def sense(self, q, dq):
        yq, ydq = q.astype(float).copy(), dq.astype(float).copy()
        if self.noise:
            for i in range(self.n):
                if self.noise["q_std"][i] > 0:
                    yq[i] += self.noise["q_std"][i] * self.rng_noise.gaussian()
                if self.noise["dq_std"][i] > 0:
                    ydq[i] += self.noise["dq_std"][i] * self.rng_noise.gaussian()
        if self.quant:
            r = self.quant["resolution"]
            yq = np.round(yq / r) * r
            if self.quant["velocity"] == "difference":
                if self.q_prev is not None:
                    ydq = (yq - self.q_prev) / self.T
                self.q_prev = yq.copy()
        return yq, ydq

    def actuate(self, t, u):
        """Returns (applied torque, failed)."""
        u = u.copy()
        tick = self.tick
        self.tick += 1
        if self.delay:
            self.sent.append(u.copy())
            u = self.sent[tick - self.delay].copy() if tick >= self.delay else np.zeros(self.n)
        if self.rate is not None:
            step = self.rate * self.T
            u = np.minimum(np.maximum(u, self.prev - step), self.prev + step)
            self.prev = u.copy()
        if self.sat is not None:
            u = np.clip(u, -self.sat, self.sat)
        if self.drop:
            dropped = any(a <= t < b for a, b in self.drop["bursts"])
            if self.drop["probability"] > 0 and self.rng_drop.uniform() < self.drop["probability"]:
                dropped = True
            if dropped:
                self.consec += 1
                return self.last.copy(), self.consec > self.drop["max_burst"]
            self.consec = 0
        self.last = u.copy()
        return u, False


def rk4_sampled(plant, ctrl, task, load, horizon, dt, hold, q0, dq0, x0, chain: Chain):
    """Zero-order hold at every ``hold`` steps, the state advanced by forward Euler at the
    ticks, acceleration feedback with the last measured acceleration."""
    n_steps = round(horizon / dt)
    T = hold * dt
    q, dq, x = q0.copy(), dq0.copy(), x0.copy()
    Q, TAU, X = [q], [], [x]
    tau_hold = np.zeros(len(q0))
    ddq_meas = np.zeros(len(q0))
    rho = plant.parameters()
    for k in range(n_steps + 1):
        t = k * dt
        x_log = x
        if k % hold == 0:
            yq, ydq = chain.sense(q, dq)
            out = ctrl(t, yq, ydq, task.reference(t), x, load(t), diagnostics=False)
            cmd = out.tau if out.acc_gain is None else out.tau + out.acc_gain @ ddq_meas
            tau_hold, failed = chain.actuate(t, cmd)
            if failed:
                return np.array(Q), np.array(TAU), np.array(X), k
            x = x + T * out.dstate
        TAU.append(tau_hold)
        f = lambda ts, qs, vs: _accel(plant, rho, qs, vs, tau_hold, None, load(ts))  # noqa: E731
        a1 = f(t, q, dq)
        ddq_meas = a1
        X[-1] = x_log
        if k == n_steps:
            break
        th, t1 = (k + 0.5) * dt, (k + 1) * dt
        v2 = dq + 0.5 * dt * a1
        a2 = f(th, q + 0.5 * dt * dq, v2)
        v3 = dq + 0.5 * dt * a2
        a3 = f(th, q + 0.5 * dt * v2, v3)
        v4 = dq + dt * a3
        a4 = f(t1, q + dt * v3, v4)
        q = q + dt / 6 * (dq + 2 * v2 + 2 * v3 + v4)
        dq = dq + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        Q.append(q)
        X.append(x)
    return np.array(Q), np.array(TAU), np.array(X), None
