r"""The control laws, written once as compiled kernels on plain arrays.

This module is tvic's documented internal interface to the laws: the controllers' compiled
steps, the certificates, the diagnostics and the pre-run checks all call these functions
(equations (27) and (32) exist only here, as :func:`theorem2_kd` and
:func:`theorem2_damping`).

These kernels are the only implementation of each law. The compiled simulation loop
(analytic models) calls them directly; the Python controller objects
(:mod:`tvic.controllers`) call the same kernels with matrices from any model (Pinocchio
included). Every kernel writes into caller-owned buffers and allocates nothing.

MRAC law (paper (6), (7), (10), (11)) with the Theorem 2 gains (27), split at the
regressor, which the caller evaluates between the two halves:

1. :func:`mrac_reference`: :math:`\Lambda = \gamma M_g^{-1}`,
   :math:`\dot q_r = \dot q_d - \Lambda e`,
   :math:`\ddot q_r = \ddot q_d - \Lambda \dot e - \dot\Lambda e` with
   :math:`\dot\Lambda = -\gamma M_g^{-1} (C_g + C_g^T) M_g^{-1}` (optional),
   :math:`s = \dot q - \dot q_r`.
2. caller: :math:`Y = Y(q, \dot q, \dot q_r, \ddot q_r)`.
3. :func:`mrac_output`: :math:`K_D = K(t) M_g / \gamma - C_g`,
   :math:`\tau = Y\hat\rho - K_D s\ [- \tau_e]`, :math:`\dot{\hat\rho} = -\Gamma^{-1} Y^T s`.

Model-based law (4) with acceleration feedback written as
:math:`\tau = \tau_0 + A\,\ddot q`, :math:`A = \hat M - H`, so a simulator can solve the
algebraic loop exactly (:func:`model_based_law`).
"""
from __future__ import annotations

import numpy as np

from .._nb import inline_kernel, inv_into, matmul_into, matTvec_into, matvec_into, sym_min_eig


@inline_kernel
def mrac_reference(gamma, include_lambda_dot, q, dq, qd, dqd, ddqd, Mg, Cg,
                   Minv, work, tmp1, tmp2, e, de, dqr, ddqr, s):
    """First half of the MRAC law: reference velocity and acceleration, and ``s``.

    Parameters (all float64, C-contiguous)
    ----------
    gamma : float
        Theorem 2 coefficient, > 0 [Nm s/rad per (kg m^2)/s... see (27)].
    include_lambda_dot : bool
        Include the ``-Lambda' e`` term in ``ddqr`` (exact derivative of ``dqr``).
    q, dq : shape (n,)
        Joint position [rad] and velocity [rad/s].
    qd, dqd, ddqd : shape (n,)
        Desired position, velocity and acceleration.
    Mg, Cg : shape (n, n)
        Inertia and Coriolis matrices of the model used for the gains.
    Minv, work, tmp1, tmp2 : workspace, shapes (n, n), (n, 2n), (n,), (n,)
    e, de, dqr, ddqr, s : outputs, shape (n,): ``e = q - q_d``, ``de = dq - dq_d``.

    Returns
    -------
    ok : bool
        False when ``Mg`` is singular (outputs are then not valid).
    """
    n = dq.shape[0]
    for i in range(n):
        e[i] = q[i] - qd[i]
        de[i] = dq[i] - dqd[i]
    if not inv_into(Mg, Minv, work):
        return False
    matvec_into(Minv, e, tmp1)  # M^-1 e
    matvec_into(Minv, de, tmp2)  # M^-1 de
    for i in range(n):
        dqr[i] = dqd[i] - gamma * tmp1[i]
        ddqr[i] = ddqd[i] - gamma * tmp2[i]
        s[i] = dq[i] - dqr[i]
    if include_lambda_dot:
        # -Lambda' e = gamma M^-1 (C + C^T) M^-1 e
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += (Cg[i, j] + Cg[j, i]) * tmp1[j]
            tmp2[i] = acc
        matvec_into(Minv, tmp2, tmp1)
        for i in range(n):
            ddqr[i] += gamma * tmp1[i]
    return True


@inline_kernel
def theorem2_kd(gamma, K, Mg, Cg, KD):
    """``K_D = K(t) M_g / gamma - C_g`` (paper (27)), written into ``KD`` (n, n).

    Theorem 1 needs its symmetric part positive definite; the gains do not guarantee it
    (``tvic._nb.sym_min_eig(KD)`` measures it)."""
    matmul_into(K, Mg, KD)
    n = K.shape[0]
    for i in range(n):
        for j in range(n):
            KD[i, j] = KD[i, j] / gamma - Cg[i, j]


@inline_kernel
def mrac_output(gamma, adapt, force_comp, K, Mg, Cg, Y, rho_hat, s, tau_e, Ginv, gdiag,
                KD, tmp_p, tau, rho_dot):
    """Second half of the MRAC law: ``K_D``, torque (10) or (36) and adaptation (11).

    Parameters
    ----------
    K : shape (n, n)
        Desired stiffness K(t) [Nm/rad].
    Y : shape (n, p)
        Regressor at ``(q, dq, dqr, ddqr)``.
    rho_hat : shape (p,)
        Current parameter estimate.
    tau_e : shape (n,)
        Measured external torque, used only when ``force_comp`` (law (36)).
    Ginv : shape (p, p)
        ``Gamma^{-1}``.
    gdiag : bool
        ``Gamma`` is diagonal: only the diagonal of ``Ginv`` is read (O(p) instead of O(p^2)).
    KD, tmp_p, tau, rho_dot : outputs/workspace, shapes (n, n), (p,), (n,), (p,)

    ``K_D`` is left in ``KD``; Theorem 1 needs its symmetric part positive definite
    (``tvic._nb.sym_min_eig(KD)``).

    Returns
    -------
    bool
        True when the torque and ``rho_hat'`` are finite.
    """
    n = s.shape[0]
    p = rho_hat.shape[0]
    theorem2_kd(gamma, K, Mg, Cg, KD)
    matvec_into(Y, rho_hat, tau)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += KD[i, j] * s[j]
        tau[i] -= acc
        if force_comp:
            tau[i] -= tau_e[i]
    if adapt:
        matTvec_into(Y, s, tmp_p)
        if gdiag:
            for k in range(p):
                rho_dot[k] = -Ginv[k, k] * tmp_p[k]
        else:
            matvec_into(Ginv, tmp_p, rho_dot)
            for k in range(p):
                rho_dot[k] = -rho_dot[k]
    else:
        for k in range(p):
            rho_dot[k] = 0.0
    for i in range(n):
        if not np.isfinite(tau[i]):
            return False
    for k in range(p):
        if not np.isfinite(rho_dot[k]):
            return False
    return True


@inline_kernel
def theorem2_damping(gamma, K, M, D):
    """``D = gamma I + K M / gamma`` (paper (32)), written into ``D``."""
    matmul_into(K, M, D)
    n = K.shape[0]
    for i in range(n):
        for j in range(n):
            D[i, j] /= gamma
        D[i, i] += gamma


@inline_kernel
def model_based_law(e, de, dqd, ddqd, K, D, H, Mh, Ch, Nh, tau0, A):
    r"""Model-based time-varying impedance law (4), acceleration term kept symbolic.

    .. math::

        \tau = \hat M \ddot q_d + \hat C \dot q_d + \hat N + (\hat M - H)\ddot e
               + (\hat C - D)\dot e - K e = \tau_0 + A \ddot q,

    with :math:`A = \hat M - H` and
    :math:`\tau_0 = H \ddot q_d + \hat C \dot q_d + \hat N + (\hat C - D)\dot e - K e`.
    With an exact model the closed loop is (2): :math:`H\ddot e + D\dot e + K e = \tau_e`.
    """
    n = e.shape[0]
    for i in range(n):
        acc = Nh[i]
        for j in range(n):
            acc += H[i, j] * ddqd[j] + Ch[i, j] * dqd[j] + (Ch[i, j] - D[i, j]) * de[j] \
                - K[i, j] * e[j]
            A[i, j] = Mh[i, j] - H[i, j]
        tau0[i] = acc


@inline_kernel
def impedance_pd(e, de, K, D, tau):
    """``tau = -D e' - K e``: law (4) with a zero model and ``H = M^`` (the comparison
    controller of SPEC section 4)."""
    n = e.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= D[i, j] * de[j] + K[i, j] * e[j]
        tau[i] = acc


@inline_kernel
def mrac_lyapunov(s, M, rho_err, Gamma, gdiag, tmp_n, tmp_p):
    """Theorem 1's ``V = 1/2 (s^T M s + rho~^T Gamma rho~)`` with ``M`` the plant's;
    ``gdiag``: ``Gamma`` is diagonal (only its diagonal is read, O(p) instead of O(p^2))."""
    matvec_into(M, s, tmp_n)
    v = 0.0
    for i in range(s.shape[0]):
        v += s[i] * tmp_n[i]
    if gdiag:
        for k in range(rho_err.shape[0]):
            v += Gamma[k, k] * rho_err[k] * rho_err[k]
        return 0.5 * v
    matvec_into(Gamma, rho_err, tmp_p)
    for k in range(rho_err.shape[0]):
        v += rho_err[k] * tmp_p[k]
    return 0.5 * v


@inline_kernel
def remark1_lyapunov(alpha, e, de, H, K, D):
    """Remark 1's ``V = 1/2 z^T H z + 1/2 e^T (K + alpha D - alpha^2 H) e``, ``z = de + alpha e``."""
    n = e.shape[0]
    v = 0.0
    for i in range(n):
        zi = de[i] + alpha * e[i]
        for j in range(n):
            zj = de[j] + alpha * e[j]
            v += zi * H[i, j] * zj + e[i] * (K[i, j] + alpha * D[i, j] - alpha * alpha * H[i, j]) * e[j]
    return 0.5 * v


@inline_kernel
def shift_to_floor(M, floor, work):
    """Guard for the estimate-based gains: if ``lambda_min(M) < floor``, add
    ``(floor - lambda_min) I`` so that ``M`` is positive definite. Returns the shift.
    ``work``: (n, n) workspace."""
    lam = sym_min_eig(M, work)
    if lam < floor:
        d = floor - lam
        for i in range(M.shape[0]):
            M[i, i] += d
        return d
    return 0.0
