r"""The one closed-loop engine (compiled): plant, sensing chain, controller, actuation chain.

Every model with compiled dynamics (:meth:`tvic.models.base.ManipulatorModel.compiled`) and
every controller type (:meth:`tvic.controllers.Controller.compiled`) runs through the
functions below; the engine calls the controller's compiled ``step`` through numba's
first-class function types and reads nothing inside its constants.

- :func:`deriv`: the closed-loop right-hand side at one instant under continuous control
  (controller at every evaluation, saturation as a static map, the plant's forward dynamics
  with the acceleration-feedback loop solved exactly). The RK4 stages and the adaptive
  solver's right-hand side (:func:`rhs`) are this function.
- :func:`tick`: one control period of sampled control (sensing chain, controller, actuation
  chain, forward Euler of the controller state). The fixed-step loop calls it, and so does a
  plant stepped by an outside engine (:class:`tvic.simulation.ControlStepper`).
- :func:`run`: the fixed-step RK4 driver on the exact grid ``t_k = k dt``, continuous or
  sampled, over steps ``[k0, k1)`` of a run whose whole state lives in the workspace records
  (so a run proceeds in chunks: Python signal handlers and progress bars run between them),
  logging every ``log_every``-th step, stopping at the first non-finite value or bound.
- :func:`run_static`: the same loop compiled for one configuration
  (``simulate(..., specialize=True)``, :mod:`tvic._static`): the records' static fields
  (the options) are types, the scratch and state are copied to the stack, the constants
  and the controller's arguments get fixed-shape views. Same body, same numbers.

Records (named tuples, built by :mod:`tvic.simulation`): ``P`` the plant (compiled model
functions, data and scratch, its parameters and their schedule), ``Cm`` the controller's
model, ``ctl`` the controller (step, diag, constants, scratch), ``T`` the task signals,
``ga``/``gb`` reference slots for the grid and half-step times, ``S`` the engine state,
``cc``/``cs`` the chain's constants and state, ``L`` the log, ``O`` the options.
"""
from __future__ import annotations

import numpy as np

import numba as nb

from .. import _dispatch as D
from .._nb import cholesky_solve_into, inline_kernel, solve_into
from .._signal_kernel import signal_eval
from .._static import on_entry, on_exit, static, with_field
from .chain import actuate, saturate, sense
from .streaming import fold_row

#: The loops (they allocate nothing after entry; the GIL is released, so runs in several
#: threads proceed in parallel).
njit_nogil = nb.njit(cache=True, error_model="numpy", nogil=True, _nrt=False)

# status codes of the engine (S.info[0])
OK, CONTROLLER, SINGULAR_PLANT, NONFINITE, BOUND, DROP_BURST = range(6)
#: Quantities named in S.info[2] when the status is NONFINITE or BOUND.
QUANTITIES = ("q", "dq", "rho_hat", "tau_a")


@inline_kernel
def eval_slot(T, g, t):
    """Task, load and plant parameters at ``t`` into the slot ``g`` (memoised on ``t``)."""
    if g.t[0] == t:
        return
    tr = T.traj
    signal_eval(t, tr[0], tr[1], tr[2], tr[3], g.ref.qd, g.ref.dqd, g.ref.ddqd)
    k = T.K
    signal_eval(t, k[0], k[1], k[2], k[3], g.Kf, g.dKf, g.snn)
    if static(T.has_D):
        d = T.D
        signal_eval(t, d[0], d[1], d[2], d[3], g.Df, g.snn, g.snn)
    ld = T.load
    signal_eval(t, ld[0], ld[1], ld[2], ld[3], g.te, g.sn, g.sn)
    if static(T.has_sched):
        sc = T.sched
        signal_eval(t, sc[0], sc[1], sc[2], sc[3], g.rho, g.sp, g.sp)
    g.t[0] = t


@inline_kernel
def plant_accel(P, rho, t, q, dq, tau, A, use_A, te, S, ddq):
    """The plant's acceleration at time ``t`` under ``tau + A q''``, the load ``te`` and the
    plant effects (:mod:`tvic.simulation.effects`): ``(M - A) q'' = tau + te + tau_f(dq)
    + d(t) - C dq - N`` (M and h left in ``S``). False when singular."""
    n = q.shape[0]
    D.mass(P.data, P.work, q, rho, S.Mp)
    D.bias(P.data, P.work, q, dq, rho, S.h)
    for i in range(n):
        S.rhs[i] = tau[i] + te[i] - S.h[i]
    if static(P.has_fric):
        for i in range(n):
            S.rhs[i] -= P.fv[i] * dq[i] + P.fc[i] * np.tanh(dq[i] / P.vc)
    if static(P.has_dist):
        d = P.dist
        signal_eval(t, d[0], d[1], d[2], d[3], P.dv[0], P.dv[1], P.dv[2])
        for i in range(n):
            S.rhs[i] += P.dv[0, i]
    if use_A:
        for i in range(n):
            for j in range(n):
                S.Ma[i, j] = S.Mp[i, j] - A[i, j]
        return solve_into(S.Ma, S.rhs, ddq, S.sw)
    return cholesky_solve_into(S.Mp, S.rhs, ddq, S.Ma)


@inline_kernel
def deriv(P, Cm, ctl, T, g, S, cc, cs, t, q, dq, x, kq, kv, kx, count):
    """Continuous-control closed loop at ``(t, q, dq, x)``: writes ``(q', q'', x')`` into
    ``(kq, kv, kx)``, the command ``S.tau_cmd`` and the applied torque ``S.tau_app``.
    Returns an engine status (the controller's own code in ``S.info[2]``)."""
    n = q.shape[0]
    eval_slot(T, g, t)
    rho = g.rho if static(T.has_sched) else P.rho
    st = D.step(ctl.consts, ctl.work, Cm.data, Cm.work, t, q, dq, g.ref, x, g.te,
                S.tau, S.A, kx, ctl.tk_step)
    if st != 0:
        S.info[2] = st
        return CONTROLLER
    saturate(cc, cs, t, S.tau, count)
    if not plant_accel(P, rho, t, q, dq, S.tau, S.A, static(ctl.acc), g.te, S, kv):
        return SINGULAR_PLANT
    for i in range(n):
        kq[i] = dq[i]
        acc = S.tau[i]
        if static(ctl.acc):
            for j in range(n):
                acc += S.A[i, j] * kv[j]
        S.tau_cmd[i] = acc
        S.tau_app[i] = acc
    return OK


@inline_kernel
def tick(Cm, ctl, g, S, cc, cs, t, q, dq, x, ddq_meas, period):
    """One control period of sampled control at the tick time ``t`` (the slot ``g`` holds
    the task at ``t``): sense, control, actuate; the held torque goes to ``S.tau_hold`` and
    the controller state is advanced by forward Euler over ``period``. Returns a status."""
    n = q.shape[0]
    sense(cc, cs, t, q, dq, S.yq, S.ydq)
    st = D.step(ctl.consts, ctl.work, Cm.data, Cm.work, t, S.yq, S.ydq, g.ref, x,
                g.te, S.tau, S.A, S.dx, ctl.tk_step)
    if st != 0:
        S.info[2] = st
        return CONTROLLER
    for i in range(n):
        acc = S.tau[i]
        if static(ctl.acc):
            for j in range(n):
                acc += S.A[i, j] * ddq_meas[j]
        S.tau_cmd[i] = acc
    burst = actuate(cc, cs, t, S.tau_cmd, S.tau_hold)
    if burst > 0:
        S.info[2] = burst
        return DROP_BURST
    for i in range(x.shape[0]):
        x[i] += period * S.dx[i]
    return OK


@inline_kernel
def _first_bad(x, bound):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return i, True
        if abs(x[i]) > bound[i]:
            return i, False
    return -1, False


@inline_kernel
def _check(S, O, k, which, x):
    """Non-finite values or bound violations of quantity ``which`` at step ``k``."""
    b = O.bq if which == 0 else (O.bdq if which == 1 else (O.bx if which == 2 else O.btau))
    j, nonfinite = _first_bad(x, b)
    if j < 0:
        return False
    S.info[0] = NONFINITE if nonfinite else BOUND
    S.info[1] = k
    S.info[2] = which
    S.info[3] = j
    S.val[0] = x[j]
    S.val[1] = b[j]
    return True


@inline_kernel
def write_row(L, row, q, dq, ref, tau_cmd, tau_app, te, x, diag, K, n):
    off = L.off
    r = L.rows[row]
    for i in range(n):
        r[off[0] + i] = q[i]
        r[off[1] + i] = dq[i]
        r[off[2] + i] = ref.qd[i]
        r[off[3] + i] = ref.dqd[i]
        r[off[4] + i] = q[i] - ref.qd[i]
        r[off[5] + i] = dq[i] - ref.dqd[i]
        r[off[6] + i] = tau_cmd[i]
        r[off[7] + i] = tau_app[i]
        r[off[8] + i] = te[i]
    for i in range(x.shape[0]):
        r[off[9] + i] = x[i]
    for i in range(n * n):
        r[off[10] + i] = K[i]
    # the controller's diagnostics block: s (n), V, kd_min_eig, D (n*n)
    for i in range(diag.shape[0]):
        r[off[11] + i] = diag[i]


@inline_kernel
def _log(P, Cm, ctl, g, S, L, row, q, dq, x):
    """Row ``row`` of the log at the current state (``S.Mp`` holds the plant's M there)."""
    n = q.shape[0]
    rho = g.rho if static(L.sched) else P.rho
    D.diag(ctl.consts, ctl.work, Cm.data, Cm.work, q, dq, g.ref, x, S.Mp, rho,
           S.diag, ctl.tk_diag)
    # a ring log keeps only the latest row (a run that keeps its window metrics only)
    i = 0 if static(L.ring) else row
    write_row(L, i, q, dq, g.ref, S.tau_cmd, S.tau_app, g.te, x, S.diag, g.Kf, n)
    if static(L.fold):
        # the row's samples go into the window metrics as they are logged
        fold_row(L.W, row, L.rows[i])
    S.n_rows[0] = row + 1


@njit_nogil
def run_static(P, Cm, ctl, T, ga, gb, S, cc, cs, L, O, k0, k1, tok, share):
    """:func:`run` specialised for one configuration (:mod:`tvic._static`): the records'
    static fields are encoded as types, ``tok = (tP, tCm, tctl, tg, tS, tO, tT, tL)``
    moves the plant's, the controller model's and the controller's scratch and the engine
    state ``S`` onto the stack and gives fixed-shape views to the constants, the task's
    signals, the log's offsets and window sums; ``share`` (a static flag) makes the
    controller's model use the plant's stacked scratch (the one model scratch of
    :meth:`tvic.simulation.ClosedLoop.workspace`). The same loop body runs;
    the stack arrays are copied back on return, so a run can continue in the next chunk
    through either entry."""
    P2 = on_entry(P, tok[0])
    Cm2 = on_entry(Cm, tok[1])
    if static(share):
        Cm2 = with_field(Cm2, "work", P2.work)
    ctl2 = on_entry(ctl, tok[2])
    ga2 = on_entry(ga, tok[3])
    gb2 = on_entry(gb, tok[3])
    S2 = on_entry(S, tok[4])
    O2 = on_entry(O, tok[5])
    T2 = on_entry(T, tok[6])
    L2 = on_entry(L, tok[7])
    st = _run_body(P2, Cm2, ctl2, T2, ga2, gb2, S2, cc, cs, L2, O2, k0, k1)
    on_exit(P, P2, tok[0])
    if not static(share):
        on_exit(Cm, Cm2, tok[1])
    on_exit(ctl, ctl2, tok[2])
    on_exit(S, S2, tok[4])
    return st


def _run(P, Cm, ctl, T, ga, gb, S, cc, cs, L, O, k0, k1):
    """Steps ``k0 <= k < k1`` of the run (``k = n_steps`` only logs). Returns the engine
    status; on a stop ``S.info`` holds (status, step, quantity or code, index), ``S.val``
    the offending value and its bound, and ``S.n_rows[0]`` the rows written."""
    n = S.q.shape[0]
    p = S.x.shape[0]
    dt = O.dt
    h = 0.5 * dt
    q, dq, x = S.q, S.dq, S.x
    kq, kv, kx = S.kq, S.kv, S.kx
    for k in range(k0, k1):
        t = k * dt
        logged = k % L.every == 0
        row = k // L.every
        is_tick = static(O.sampled) and k % O.hold == 0
        # the four RK4 stages share one call site of the closed loop (continuous) or of the
        # plant (sampled): each inlined site costs compilation time. The first stage also
        # runs the controller's tick (sampled), checks the torque and logs.
        for stage in range(4):
            if stage == 0:
                qa, dqa, xa, g, ts = q, dq, x, ga, t
            else:
                c = h if stage < 3 else dt
                for i in range(n):
                    S.qs[i] = q[i] + c * kq[stage - 1, i]
                    S.dqs[i] = dq[i] + c * kv[stage - 1, i]
                if not static(O.sampled):
                    for i in range(p):
                        S.xs[i] = x[i] + c * kx[stage - 1, i]
                qa, dqa, xa = S.qs, S.dqs, S.xs
                g = gb if stage < 3 else ga
                ts = (k + 0.5) * dt if stage < 3 else (k + 1) * dt
            if static(O.sampled):
                eval_slot(T, g, ts)
                if is_tick and stage == 0:
                    st = tick(Cm, ctl, ga, S, cc, cs, t, q, dq, x, S.ddq_meas, O.hold * dt)
                    if st != OK:
                        return _stop(S, st, k)
                rho = g.rho if static(T.has_sched) else P.rho
                if not plant_accel(P, rho, ts, qa, dqa, S.tau_hold, S.A0, False, g.te, S,
                                   kv[stage]):
                    return _stop(S, SINGULAR_PLANT, k)
                for i in range(n):
                    kq[stage, i] = dqa[i]
                if stage == 0:
                    for i in range(n):
                        S.tau_app[i] = S.tau_hold[i]
            else:
                st = deriv(P, Cm, ctl, T, g, S, cc, cs, ts, qa, dqa, xa, kq[stage], kv[stage],
                           kx[stage], stage == 0)
                if st != OK:
                    return _stop(S, st, k)
            if stage == 0:
                if _check(S, O, k, 3, S.tau_app):
                    return S.info[0]
                if logged:
                    if static(O.sampled) and (static(O.diag_step) or not is_tick):
                        # diagnostics at the true state and the state before this tick's
                        # update: the controller's work from a step there (the tick's own
                        # when it saw the true state)
                        st = D.step(ctl.consts, ctl.work, Cm.data, Cm.work, t, q, dq,
                                    ga.ref, S.x_log, ga.te, S.tau, S.A, S.dx2, ctl.tk_step)
                        if st != 0:
                            S.info[2] = st
                            return _stop(S, CONTROLLER, k)
                    _log(P, Cm, ctl, ga, S, L, row, q, dq, S.x_log if static(O.sampled) else x)
                if static(O.sampled):
                    for i in range(n):
                        S.ddq_meas[i] = kv[0, i]
                if k == O.n_steps:
                    return OK
        if not static(O.sampled):
            w = dt / 6.0
            for i in range(p):
                x[i] += w * (kx[0, i] + 2.0 * kx[1, i] + 2.0 * kx[2, i] + kx[3, i])
        w = dt / 6.0
        for i in range(n):
            q[i] += w * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
            dq[i] += w * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
        for i in range(p):
            S.x_log[i] = x[i]
        if _check(S, O, k + 1, 0, q) or _check(S, O, k + 1, 1, dq) or _check(S, O, k + 1, 2, x):
            return S.info[0]
    return OK


#: The generic loop: one compiled version per (controller type, model family).
run = njit_nogil(_run)
#: The same loop inlined into :func:`run_static` (compiled once per configuration there).
_run_body = nb.njit(cache=True, error_model="numpy", nogil=True, _nrt=False,
                    forceinline=True)(_run)


@inline_kernel
def _stop(S, status, k):
    S.info[0] = status
    S.info[1] = k
    return status


@njit_nogil
def rhs(P, Cm, ctl, T, g, S, cc, cs, t, y, ydot):
    """The closed-loop right-hand side for an adaptive solver: ``y = (q, dq, x)``."""
    n = S.q.shape[0]
    q = y[:n]
    dq = y[n:2 * n]
    x = y[2 * n:]
    st = deriv(P, Cm, ctl, T, g, S, cc, cs, t, q, dq, x, ydot[:n], ydot[n:2 * n], ydot[2 * n:],
               False)
    return st


@njit_nogil
def log_states(P, Cm, ctl, T, g, S, cc, cs, L, O, Y, times, n_rows):
    """Log the states ``Y`` (rows ``(q, dq, x)``) at ``times`` (an adaptive solver's grid)."""
    n = S.q.shape[0]
    for r in range(n_rows):
        y = Y[r]
        q = y[:n]
        dq = y[n:2 * n]
        x = y[2 * n:]
        st = deriv(P, Cm, ctl, T, g, S, cc, cs, times[r], q, dq, x, S.kq[0], S.kv[0], S.kx[0],
                   True)
        if st != OK:
            S.info[0] = st
            S.info[1] = r
            return r
        _log(P, Cm, ctl, g, S, L, r, q, dq, x)
    return n_rows
