"""The Python engines: fixed-step RK4 and the adaptive scipy cross-check, for any model.

They call the controller objects, whose arithmetic is the compiled law kernels, so they
compute exactly what the compiled loop computes (tested), and work with Pinocchio models.
"""
from __future__ import annotations

import numpy as np

from .. import _nb
from ..controllers import laws
from ..errors import NumericalError
from . import _compiled as C
from .result import SimulationResult

_QIDX = {"q": 0, "dq": 1, "rho_hat": 2, "tau_a": 3}


class _Closed:
    """The closed-loop right-hand side at one instant (plant + controller)."""

    def __init__(self, plant, controller, task, load, plant_params=None):
        self.plant, self.ctrl, self.task, self.load = plant, controller, task, load
        self.rho_p = plant.parameters()
        self.plant_params = plant_params
        self.n = plant.n_dof
        self._cache = {}

    def at(self, t):
        """Set the plant's parameters for time ``t`` (a payload picked up mid-run)."""
        if self.plant_params is not None:
            self.rho_p = np.ascontiguousarray(self.plant_params(t))

    def reference(self, t):
        """Task reference and load at ``t``, memoised for the last two times (RK4 stages 2
        and 3 share a time, and stage 4 is the next step's stage 1)."""
        c = self._cache
        if t in c:
            return c[t]
        v = (self.task.reference(t), self.load(t))
        if len(c) >= 2:
            c.pop(next(iter(c)))
        c[t] = v
        return v

    def control(self, t, q, dq, state, diagnostics=True):
        self.at(t)
        ref, te = self.reference(t)
        out = self.ctrl(t, q, dq, ref, state, tau_e=te, diagnostics=diagnostics)
        return ref, te, out

    def accel(self, q, dq, tau0, A, te):
        p = self.plant
        if A is None:
            return p._forward_dynamics(q, dq, tau0 + te, self.rho_p)
        M = p._mass(q, self.rho_p)
        rhs = tau0 + te - p._coriolis(q, dq, self.rho_p) @ dq - p._gravity(q, self.rho_p)
        return np.linalg.solve(M - A, rhs)

    def log_row(self, t, q, dq, state, tau_applied, ref, te, out):
        M = self.plant._mass(q, self.rho_p)
        V = self.ctrl.lyapunov(q, dq, ref, state, M, self.rho_p, out)
        return (q, dq, ref.qd, ref.dqd, tau_applied, te, state,
                out.s if out.s is not None else np.full(self.n, np.nan), V, ref.K, out.D,
                out.kd_min_eig)


def _store(logs, k, row):
    for arr, val in zip(logs, row):
        arr[k] = val


def _finish(logs, dt, n_kept, p_state, meta, status="ok", message=""):
    from . import _signals_from_logs

    res = SimulationResult(_signals_from_logs(logs, dt, n_kept, p_state), status, message, meta)
    return res


def _bad(x):
    if _nb.all_finite(x):
        return -1
    return int(np.flatnonzero(~np.isfinite(x))[0])


def _fail(plant, step, qname, index, dt):
    from . import failure_message

    return failure_message(C.NONFINITE, step, _QIDX[qname], index, dt, plant.joint_names,
                           plant.parameter_names)


def _row_width(n, p):
    return 7 * n + p + 2 + 2 * n * n


def _row_logs(rows, n, p):
    """The signal arrays (views) of the row-major log ``rows`` (see the fast path)."""
    widths = [n, n, n, n, n, n, p, n, 1, n * n, n * n, 1]
    out, c = [], 0
    for w in widths:
        out.append(rows[:, c:c + w])
        c += w
    N = rows.shape[0]
    out[8] = out[8][:, 0]
    out[11] = out[11][:, 0]
    out[9] = out[9].reshape(N, n, n)
    out[10] = out[10].reshape(N, n, n)
    return tuple(out)


def _substage(stage, ts, q, dq, st, h, kq, kv, ks, buf=None):
    """One RK4 stage at ``x + h k``: returns the stage's (q', q'', state')."""
    qs, dqs, sts = buf if buf is not None else (np.empty_like(q), np.empty_like(dq),
                                                np.empty_like(st))
    _nb.stage_state(q, dq, st, h, kq, kv, ks, qs, dqs, sts)
    ddq, dst = stage(ts, qs, dqs, sts)
    return dqs, ddq, dst


class _Slot:
    """A reference and load of the task at one time, in buffers ``fill(t)`` overwrites."""

    def __init__(self, task, load):
        self.ref, fill_ref = task.reference_buffer()
        n = task.n_dof
        self.te = np.zeros(n)
        fill_load = load.signal.evaluator(self.te, np.zeros(n), np.zeros(n))

        def fill(t):
            fill_ref(t)
            fill_load(t)

        self.fill = fill


class _Plant:
    """The plant's dynamics bound to its parameters, rebound when ``plant_params(t)``
    changes them (a payload picked up mid-run)."""

    def __init__(self, plant, plant_params):
        self.plant, self.params = plant, plant_params
        self._bound = {}
        self.bind(plant.parameters())

    def bind(self, rho):
        key = rho.tobytes()
        b = self._bound.get(key)
        if b is None:
            b = self._bound[key] = self.plant._bind(rho)
        self.rho, self.mass, self.fd = b.rho, b.mass, b.forward_dynamics

    def at(self, t):
        if self.params is not None:
            rho = np.ascontiguousarray(self.params(t), dtype=float)
            if rho.tobytes() != self.rho.tobytes():
                self.bind(rho)


def _run_mrac(plant, ctrl, task, load, q0, dq0, state0, dt, n_steps, meta, plant_params,
              progress):
    """RK4 of the plant under a controller with ``step_into`` (the MRAC law), the law
    evaluated at every stage.

    Allocation-free bookkeeping: the law's buffers (:meth:`MRAC.step_into`), the
    references of the two stage times of a step in buffers (stage 4's is the next step's
    stage 1), the plant and the gain model bound to their parameters, and one compiled
    call per stage for the RK4 sums. Each logged row is written with one C-level copy.
    """
    n, p = plant.n_dof, state0.size
    ws = ctrl.new_workspace()
    step_into, diagnostics = ctrl.step_into, ctrl.diagnostics_into
    G, H = _Slot(task, load), _Slot(task, load)  # grid time t_k and half time t_k + dt/2
    refG, teG, refH, teH = G.ref, G.te, H.ref, H.te
    sig = load.signal
    zero_load = not (np.any(sig.poly) or np.any(sig.sins[..., 0]))
    pl = _Plant(plant, plant_params)
    varying = plant_params is not None
    q, dq, st = q0.copy(), dq0.copy(), state0.copy()
    qs, vs, ss = np.empty(n), np.empty(n), np.empty(p)
    Aq, Av, As = np.empty(n), np.empty(n), np.empty(p)
    tau_app, rho_err, tmpn, tmpp = np.empty(n), np.empty(p), np.empty(n), np.empty(p)
    rows = np.zeros((n_steps + 1, _row_width(n, p)))
    K_flat, D_flat = refG.K.reshape(-1), ws.D.reshape(-1)  # views of the buffers logged
    Gamma, gdiag = ctrl.Gamma, ctrl._gdiag
    stage, last, add, sub, lyap = (_nb.rk4_stage, _nb.rk4_last, _nb.add_into, _nb.subtract_into,
                                   laws.mrac_lyapunov)
    h, w1, w2 = 0.5 * dt, dt / 6.0, dt / 3.0

    def accel(qx, vx, sx, ref, te):
        """The law at a stage (left in ``ws``) and the plant's acceleration under it."""
        step_into(qx, vx, ref, sx, te, ws)
        if zero_load:
            return pl.fd(qx, vx, ws.tau)
        add(ws.tau, te, tau_app)  # the torque on the plant: the law's plus the load
        return pl.fd(qx, vx, tau_app)

    def enter(slot, t):
        """Task, load and plant parameters at the stage time ``t``."""
        slot.fill(t)
        if varying:
            pl.at(t)

    every = max(1, n_steps // 200)
    enter(G, 0.0)
    k = 0
    try:
        for k in range(n_steps + 1):
            if progress is not None and k % every == 0:
                progress(k, n_steps)
            # stage 1 at t_k = k dt (entered by the previous step's stage 4), logged
            ddq = accel(q, dq, st, refG, teG)
            kd, _ = diagnostics(refG, ws)  # D(t) left in ws.D
            sub(st, pl.rho, rho_err)
            V = lyap(ws.s, pl.mass(q), rho_err, Gamma, gdiag, tmpn, tmpp)
            np.concatenate((q, dq, refG.qd, refG.dqd, ws.tau, teG, st, ws.s, (V,), K_flat,
                            D_flat, (kd,)), out=rows[k])
            if k == n_steps:
                break
            stage(q, dq, st, dq, ddq, ws.rho_dot, w1, h, True, Aq, Av, As, qs, vs, ss)
            # stages 2 and 3 at t_k + dt/2 (the exact grid time (k + 1/2) dt)
            enter(H, (k + 0.5) * dt)
            ddq = accel(qs, vs, ss, refH, teH)
            stage(q, dq, st, vs, ddq, ws.rho_dot, w2, h, False, Aq, Av, As, qs, vs, ss)
            ddq = accel(qs, vs, ss, refH, teH)
            stage(q, dq, st, vs, ddq, ws.rho_dot, w2, dt, False, Aq, Av, As, qs, vs, ss)
            # stage 4 at t_{k+1}; its reference is the next step's stage 1
            enter(G, (k + 1) * dt)
            ddq = accel(qs, vs, ss, refG, teG)
            if not last(vs, ddq, ws.rho_dot, w1, Aq, Av, As, q, dq, st):
                for name, x in (("q", q), ("dq", dq), ("rho_hat", st)):
                    j = _bad(x)
                    if j >= 0:
                        return _finish(_row_logs(rows, n, p), dt, k + 1, p, meta, "diverged",
                                       _fail(plant, k + 1, name, j, dt))
    except (NumericalError, np.linalg.LinAlgError) as exc:
        return _finish(_row_logs(rows, n, p), dt, k, p, meta, "diverged",
                       f"diverged at step {k} (t = {k * dt:.6g} s): {exc}")
    return _finish(_row_logs(rows, n, p), dt, n_steps + 1, p, meta)


def run_python(plant, controller, task, load, q0, dq0, state0, dt, n_steps, sampled, hold, meta,
               plant_params=None, progress=None):
    from . import _alloc_logs

    if hasattr(controller, "step_into") and not sampled:
        return _run_mrac(plant, controller, task, load, q0, dq0, state0, dt, n_steps, meta,
                         plant_params, progress)
    cl = _Closed(plant, controller, task, load, plant_params)
    n, p = plant.n_dof, state0.size
    logs = _alloc_logs(n_steps + 1, n, max(p, 1))
    logs = logs[:6] + (np.zeros((n_steps + 1, p)),) + logs[7:]
    q, dq, st = q0.copy(), dq0.copy(), state0.copy()
    tau_hold = np.zeros(n)
    ddq_meas = np.zeros(n)

    ctrl, fd, reference = controller, plant._forward_dynamics, cl.reference
    varying = plant_params is not None

    def stage(t, q, dq, st):
        if varying:
            cl.at(t)
        ref, te = reference(t)
        out = ctrl(t, q, dq, ref, st, te, False)
        if out.acc_gain is None:
            return fd(q, dq, out.tau + te, cl.rho_p), out.dstate
        return cl.accel(q, dq, out.tau, out.acc_gain, te), out.dstate

    every = max(1, n_steps // 200)
    for k in range(n_steps + 1):
        t = k * dt
        if progress is not None and k % every == 0:
            progress(k, n_steps)
        try:
            ref, te, out = cl.control(t, q, dq, st)
            if sampled:
                if k % hold == 0:
                    tau_hold = out.tau if out.acc_gain is None else out.tau + out.acc_gain @ ddq_meas
                tau = tau_hold
                ddq = plant._forward_dynamics(q, dq, tau + te, cl.rho_p)
            else:
                ddq = cl.accel(q, dq, out.tau, out.acc_gain, te)
                tau = out.tau if out.acc_gain is None else out.tau + out.acc_gain @ ddq
        except (NumericalError, np.linalg.LinAlgError) as exc:
            return _finish(logs, dt, k, p, meta, "diverged", f"diverged at step {k} (t = {t:.6g} s): {exc}")
        j = _bad(tau)
        if j >= 0:
            return _finish(logs, dt, k, p, meta, "diverged", _fail(plant, k, "tau_a", j, dt))
        _store(logs, k, cl.log_row(t, q, dq, st, tau, ref, te, out))
        if k == n_steps:
            break
        ddq_meas = ddq
        th, t1 = (k + 0.5) * dt, (k + 1) * dt  # stage times on the exact grid
        try:
            if sampled:
                if k % hold == 0:
                    st = st + hold * dt * out.dstate

                def f(ts, qs, dqs):
                    cl.at(ts)
                    return plant._forward_dynamics(qs, dqs, tau_hold + cl.reference(ts)[1], cl.rho_p)
                k1q, k1v = dq, ddq
                k2q = dq + 0.5 * dt * k1v
                k2v = f(th, q + 0.5 * dt * k1q, k2q)
                k3q = dq + 0.5 * dt * k2v
                k3v = f(th, q + 0.5 * dt * k2q, k3q)
                k4q = dq + dt * k3v
                k4v = f(t1, q + dt * k3q, k4q)
            else:
                k1q, k1v, k1s = dq, ddq, out.dstate
                h = 0.5 * dt
                k2q, k2v, k2s = _substage(stage, th, q, dq, st, h, k1q, k1v, k1s)
                k3q, k3v, k3s = _substage(stage, th, q, dq, st, h, k2q, k2v, k2s)
                k4q, k4v, k4s = _substage(stage, t1, q, dq, st, dt, k3q, k3v, k3s)
                st = st.copy()
                _nb.rk4_combine(st, dt, k1s, k2s, k3s, k4s)
        except (NumericalError, np.linalg.LinAlgError) as exc:
            return _finish(logs, dt, k + 1, p, meta, "diverged",
                           f"diverged at step {k + 1} (t = {(k + 1) * dt:.6g} s): {exc}")
        q, dq = q.copy(), dq.copy()
        _nb.rk4_combine(q, dt, k1q, k2q, k3q, k4q)
        _nb.rk4_combine(dq, dt, k1v, k2v, k3v, k4v)
        for name, x in (("q", q), ("dq", dq), ("rho_hat", st)):
            j = _bad(x)
            if j >= 0:
                return _finish(logs, dt, k + 1, p, meta, "diverged", _fail(plant, k + 1, name, j, dt))
    return _finish(logs, dt, n_steps + 1, p, meta)


def run_scipy(plant, controller, task, load, q0, dq0, state0, dt, n_steps, rtol, atol, meta,
              plant_params=None):
    """Adaptive DOP853 between consecutive breakpoints; piecewise definitions evaluated on
    the open-left interval they hold on (t just after a breakpoint uses the right piece)."""
    from scipy.integrate import solve_ivp

    from . import _alloc_logs

    cl = _Closed(plant, controller, task, load, plant_params)
    n, p = plant.n_dof, state0.size
    T = n_steps * dt
    grid = np.arange(n_steps + 1) * dt
    bps = [b for b in meta["breakpoints"] if 0.0 < b < T]
    edges = [0.0] + bps + [T]
    X = np.empty((n_steps + 1, 2 * n + p))
    x = np.concatenate([q0, dq0, state0])
    X[0] = x
    for a, b in zip(edges[:-1], edges[1:]):
        t_left = np.nextafter(a, np.inf)

        def rhs(t, x):
            te = t_left if t <= a else t
            q, dq, st = x[:n], x[n:2 * n], x[2 * n:]
            ref, tau_e, out = cl.control(te, q, dq, st, diagnostics=False)
            ddq = cl.accel(q, dq, out.tau, out.acc_gain, tau_e)
            return np.concatenate([dq, ddq, out.dstate])

        idx = np.flatnonzero((grid > a) & (grid <= b + 1e-12))
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=rtol, atol=atol,
                        t_eval=grid[idx], dense_output=False)
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            logs = _alloc_logs(1, n, p)
            return SimulationResult({}, "diverged", f"scipy solver failed on ({a}, {b}]: {sol.message}",
                                    meta)
        X[idx] = sol.y.T
        x = sol.y[:, -1]
    logs = _alloc_logs(n_steps + 1, n, max(p, 1))
    logs = logs[:6] + (np.zeros((n_steps + 1, p)),) + logs[7:]
    for k, t in enumerate(grid):
        q, dq, st = X[k, :n], X[k, n:2 * n], X[k, 2 * n:]
        ref, te, out = cl.control(t, q, dq, st)
        ddq = cl.accel(q, dq, out.tau, out.acc_gain, te)
        tau = out.tau if out.acc_gain is None else out.tau + out.acc_gain @ ddq
        _store(logs, k, cl.log_row(t, q, dq, st, tau, ref, te, out))
    return _finish(logs, dt, n_steps + 1, p, meta)
