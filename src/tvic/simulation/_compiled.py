r"""The compiled closed-loop simulator for models with compiled kernels.

Fixed-step RK4 on the grid ``t_k = k dt``. The state is ``(q, dq, rho_hat)``; the control
law is one of the kernels of :mod:`tvic.controllers.laws` (the only implementation), the
model functions arrive as first-class compiled functions, so one compiled loop serves every
analytic model and every controller without a second copy of any law.

Continuous control evaluates the controller at every RK4 stage (the paper's setting).
Sampled control evaluates it at ``t_k`` every ``hold`` steps and holds the torque (zero-order
hold); the adaptive law then runs in the controller at that rate (forward Euler of (11)),
and acceleration feedback (law (4) with constant H) uses the last measured acceleration.

Performance notes: every helper below is an allocation-free ``kernel`` (compiled without
numba's reference counting); only :func:`run` allocates, once, its workspaces.
"""
from __future__ import annotations

import numpy as np

from .._nb import kernel, njit, solve_into, sym_min_eig
from ..controllers import laws
from ..profiles import compiled_signal_eval

_sig = compiled_signal_eval()

KIND_MRAC = 0
KIND_MODEL_BASED = 1

# integer options
I_LAMBDA_DOT, I_FORCE_COMP, I_ADAPT, I_GAIN_EST, I_H_MODEL, I_D_THM2, I_SAME, I_GDIAG = range(8)
# float options
F_GAMMA, F_FLOOR, F_ALPHA, F_DGAMMA = range(4)

# status codes
OK, NONFINITE, SINGULAR_GAIN, SINGULAR_PLANT = 0, 1, 2, 3
QUANTITIES = ("q", "dq", "rho_hat", "tau_a")


@kernel
def _reference(t, traj, Ksig, Dsig, has_D, load, qd, dqd, ddqd, Kf, dKf, tmpf, Df, tau_e, tmpn):
    _sig(t, traj[0], traj[1], traj[2], traj[3], qd, dqd, ddqd)
    _sig(t, Ksig[0], Ksig[1], Ksig[2], Ksig[3], Kf, dKf, tmpf)
    if has_D:
        _sig(t, Dsig[0], Dsig[1], Dsig[2], Dsig[3], Df, tmpf, tmpf)
    _sig(t, load[0], load[1], load[2], load[3], tau_e, tmpn, tmpn)


@kernel
def _control(kind, ci, cf, Ginv, Hin, rho_g, rho_m, fns, q, dq, rho_hat, qd, dqd, ddqd, K,
             Dprof, tau_e, ws, tau, A, rho_dot, s, Dout, diag):
    """Controller at one instant. Returns (status, kd_min_eig); D(t) and the K_D
    eigenvalue are computed only when ``diag`` (the logged stage)."""
    mass, reg, dyn = fns[0][0], fns[3][0], fns[4][0]
    (Mg, Cg, Ng, Md, Minv, work, t1, t2, e, de, dqr, ddqr, Y, KD, tp) = ws
    n = q.shape[0]
    if kind == KIND_MRAC:
        if ci[I_GAIN_EST]:
            dyn(q, dq, rho_hat, Mg, Cg, Ng)
            laws.shift_to_floor(Mg, cf[F_FLOOR], Md)
        else:
            dyn(q, dq, rho_g, Mg, Cg, Ng)
        if not laws.mrac_reference(cf[F_GAMMA], ci[I_LAMBDA_DOT] != 0, q, dq, qd, dqd, ddqd,
                                    Mg, Cg, Minv, work, t1, t2, e, de, dqr, ddqr, s):
            return SINGULAR_GAIN, np.nan
        reg(q, dq, dqr, ddqr, Y)
        laws.mrac_output(cf[F_GAMMA], ci[I_ADAPT] != 0, ci[I_FORCE_COMP] != 0, K, Mg,
                          Cg, Y, rho_hat, s, tau_e, Ginv, ci[I_GDIAG] != 0, KD, tp, tau, rho_dot)
        for i in range(n):
            for j in range(n):
                A[i, j] = 0.0
        if diag:
            laws.theorem2_damping(cf[F_GAMMA], K, Mg, Dout)
            return OK, sym_min_eig(KD, Md)
        return OK, np.nan
    # model-based law (4)
    for i in range(n):
        e[i] = q[i] - qd[i]
        de[i] = dq[i] - dqd[i]
    dyn(q, dq, rho_m, Mg, Cg, Ng)
    if ci[I_D_THM2]:
        mass(q, rho_g, Md)
        laws.theorem2_damping(cf[F_DGAMMA], K, Md, Dout)
    else:
        for i in range(n):
            for j in range(n):
                Dout[i, j] = Dprof[i, j]
    if ci[I_H_MODEL]:
        laws.model_based_law(e, de, dqd, ddqd, K, Dout, Mg, Mg, Cg, Ng, tau, A)
    else:
        laws.model_based_law(e, de, dqd, ddqd, K, Dout, Hin, Mg, Cg, Ng, tau, A)
    for i in range(n):
        s[i] = np.nan
    return OK, np.nan


@kernel
def _plant(fns, rho_p, q, dq, tau, A, tau_e, pw, ddq, same, ws):
    """Forward dynamics with acceleration feedback: ``(M - A) q'' = tau0 + tau_e - C dq - N``.

    With ``same`` the controller has just evaluated the model at the plant's parameters and
    this state (``ws[0:3]``), and that evaluation is reused.
    """
    (Mp, Cp, Np, rhs, Ma, sw) = pw
    n = q.shape[0]
    if same:
        Mp = ws[0]
        Cp = ws[1]
        Np = ws[2]
    else:
        fns[4][0](q, dq, rho_p, Mp, Cp, Np)
    for i in range(n):
        acc = tau[i] + tau_e[i] - Np[i]
        for j in range(n):
            acc -= Cp[i, j] * dq[j]
            Ma[i, j] = Mp[i, j] - A[i, j]
        rhs[i] = acc
    return solve_into(Ma, rhs, ddq, sw)


@kernel
def _finite(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return i
    return -1


@kernel
def _log(k, kind, ci, cf, fns, rho_p, rho_m, Gamma, Hin, q, dq, rho, qd, dqd, tau_app, tau_e,
         s, K, Dout, kdmin, e, de, Mlog, rho_err, tmpn, tmpp, logs):
    (L_q, L_dq, L_qd, L_dqd, L_tau, L_te, L_rho, L_s, L_V, L_K, L_D, L_kd) = logs
    n = q.shape[0]
    p = rho.shape[0]
    mass = fns[0][0]
    mass(q, rho_p, Mlog)
    for i in range(n):
        L_q[k, i] = q[i]
        L_dq[k, i] = dq[i]
        L_qd[k, i] = qd[i]
        L_dqd[k, i] = dqd[i]
        L_tau[k, i] = tau_app[i]
        L_te[k, i] = tau_e[i]
        L_s[k, i] = s[i]
        for jj in range(n):
            L_K[k, i, jj] = K[i, jj]
            L_D[k, i, jj] = Dout[i, jj]
    for i in range(p):
        L_rho[k, i] = rho[i]
    L_kd[k] = kdmin
    if kind == KIND_MRAC:
        for i in range(p):
            rho_err[i] = rho[i] - rho_p[i]
        L_V[k] = laws.mrac_lyapunov(s, Mlog, rho_err, Gamma, ci[I_GDIAG] != 0, tmpn, tmpp)
    elif ci[I_H_MODEL]:
        mass(q, rho_m, Mlog)
        L_V[k] = laws.remark1_lyapunov(cf[F_ALPHA], e, de, Mlog, K, Dout)
    else:
        L_V[k] = laws.remark1_lyapunov(cf[F_ALPHA], e, de, Hin, K, Dout)


@njit
def run(fns, rho_p, kind, ci, cf, Ginv, Gamma, Hin, rho_g, rho_m, traj, Ksig, Dsig, has_D,
        load, q0, dq0, rho0, dt, n_steps, sampled, hold, logs):
    """Run the closed loop; fill ``logs`` at ``t_k = k dt``, k = 0..n_steps.

    Stage 0 of each RK4 step is the logged sample. Returns ``(status, step, quantity,
    index)``; on a non-finite value the logs stop at the last finite sample.
    """
    n = q0.shape[0]
    p = rho0.shape[0]
    nn = n * n
    # workspaces, allocated once
    qd, dqd, ddqd = np.empty(n), np.empty(n), np.empty(n)
    Kf, dKf, tmpf, Df = np.empty(nn), np.empty(nn), np.empty(nn), np.zeros(nn)
    K = Kf.reshape((n, n))
    Dprof = Df.reshape((n, n))
    tau_e, tmpn = np.empty(n), np.empty(n)
    ws = (np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty((n, n)),
          np.empty((n, 2 * n)), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
          np.empty(n), np.empty((n, p)), np.empty((n, n)), np.empty(p))
    pw = (np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n), np.empty((n, n)),
          np.empty((n, n + 1)))
    e, de = ws[8], ws[9]
    tau, A, s, Dout = np.empty(n), np.zeros((n, n)), np.empty(n), np.empty((n, n))
    rho_dot = np.zeros(p)
    rho_err, tmpp = np.empty(p), np.empty(p)
    q, dq, rho = q0.copy(), dq0.copy(), rho0.copy()
    qs, dqs, rhos = np.empty(n), np.empty(n), np.empty(p)
    kq = np.empty((4, n))
    kdq = np.empty((4, n))
    krho = np.zeros((4, p))
    ddq = np.zeros(n)
    ddq_meas = np.zeros(n)
    tau_app = np.zeros(n)
    A_zero = np.zeros((n, n))
    Mlog = np.empty((n, n))
    cstage = np.array([0.0, 0.5, 0.5, 1.0])
    same = ci[I_SAME] != 0
    kdmin = np.nan
    for k in range(n_steps + 1):
        t = k * dt
        n_stages = 1 if k == n_steps else 4
        for stage in range(n_stages):
            h = cstage[stage] * dt
            if stage == 0:
                for i in range(n):
                    qs[i] = q[i]
                    dqs[i] = dq[i]
                for i in range(p):
                    rhos[i] = rho[i]
            else:
                for i in range(n):
                    qs[i] = q[i] + h * kq[stage - 1, i]
                    dqs[i] = dq[i] + h * kdq[stage - 1, i]
                for i in range(p):
                    rhos[i] = rho[i] + h * krho[stage - 1, i]
            if stage != 2:  # stage 2 is at the same time as stage 1
                # stage times on the exact grid: (k + c) dt, not t_k + c dt (6.0 must be 6.0)
                _reference((k + cstage[stage]) * dt, traj, Ksig, Dsig, has_D, load, qd, dqd, ddqd, Kf, dKf, tmpf,
                           Df, tau_e, tmpn)
            if stage == 0 or not sampled:
                st, kd = _control(kind, ci, cf, Ginv, Hin, rho_g, rho_m, fns, qs, dqs, rhos, qd,
                                  dqd, ddqd, K, Dprof, tau_e, ws, tau, A, rho_dot, s, Dout,
                                  stage == 0)
                if st != OK:
                    return st, k, 0, 0
                if stage == 0:
                    kdmin = kd
            if sampled:
                if stage == 0 and k % hold == 0:
                    for i in range(n):
                        acc = tau[i]
                        for j in range(n):
                            acc += A[i, j] * ddq_meas[j]
                        tau_app[i] = acc
                okp = _plant(fns, rho_p, qs, dqs, tau_app, A_zero, tau_e, pw, ddq,
                             same and stage == 0, ws)
            else:
                okp = _plant(fns, rho_p, qs, dqs, tau, A, tau_e, pw, ddq, same, ws)
            if not okp:
                return SINGULAR_PLANT, k, 0, 0
            for i in range(n):
                kq[stage, i] = dqs[i]
                kdq[stage, i] = ddq[i]
            if not sampled:
                for i in range(p):
                    krho[stage, i] = rho_dot[i]
            if stage == 0:
                if not sampled:
                    for i in range(n):  # applied torque tau0 + A q''
                        acc = tau[i]
                        for j in range(n):
                            acc += A[i, j] * ddq[j]
                        tau_app[i] = acc
                j = _finite(tau_app)
                if j >= 0:
                    return NONFINITE, k, 3, j
                _log(k, kind, ci, cf, fns, rho_p, rho_m, Gamma, Hin, q, dq, rho, qd, dqd,
                     tau_app, tau_e, s, K, Dout, kdmin, e, de, Mlog, rho_err, tmpn, tmpp, logs)
                for i in range(n):
                    ddq_meas[i] = ddq[i]
                if sampled and k % hold == 0:
                    for i in range(p):
                        rho[i] += hold * dt * rho_dot[i]
        if k == n_steps:
            break
        if not sampled:
            for i in range(p):
                rho[i] += dt / 6.0 * (krho[0, i] + 2 * krho[1, i] + 2 * krho[2, i] + krho[3, i])
        for i in range(n):
            q[i] += dt / 6.0 * (kq[0, i] + 2 * kq[1, i] + 2 * kq[2, i] + kq[3, i])
            dq[i] += dt / 6.0 * (kdq[0, i] + 2 * kdq[1, i] + 2 * kdq[2, i] + kdq[3, i])
        j = _finite(q)
        if j >= 0:
            return NONFINITE, k + 1, 0, j
        j = _finite(dq)
        if j >= 0:
            return NONFINITE, k + 1, 1, j
        j = _finite(rho)
        if j >= 0:
            return NONFINITE, k + 1, 2, j
    return OK, n_steps, 0, 0
