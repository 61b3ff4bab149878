"""The paper's identities along simulated runs (Theorem 1, (31), Remark 5) and the
fixed-step integrator against a tight-tolerance adaptive solver."""
import numpy as np
import pytest

from tvic.controllers import MRAC, ImpedanceTask, ModelBased
from tvic.models import Planar2R
from tvic.paper import paper_scenario, paper_stiffness
from tvic.profiles import Constant, Sinusoid
from tvic.simulation import simulate

PLANT = Planar2R.paper()
SMOOTH = Sinusoid([np.pi / 4, -np.pi / 4], [np.pi / 6, np.pi / 5], 2 * np.pi)  # (39) without the switch


def _simpson_cum(f, h):
    return np.concatenate([[0.0], np.cumsum(h / 3 * (f[0:-2:2] + 4 * f[1:-1:2] + f[2::2]))])


def _theorem1_residual(plant, ctrl, r, dt):
    """max |V(t_k) - V(0) + int_0^t_k s^T K_D s| over k = 0, 4, 8, ..., and the Richardson
    estimate of the quadrature error of that integral (Simpson, h vs 2h)."""
    rho_g = ctrl.gain_rho
    f = np.array([s @ (K @ plant.mass_matrix(q, rho_g) / ctrl.gamma - plant.coriolis(q, dq, rho_g)) @ s
                  for s, K, q, dq in zip(r.s, r.K, r.q, r.dq)])
    S1 = _simpson_cum(f, dt)[::2]
    S2 = _simpson_cum(f[::2], 2 * dt)
    est = np.abs(S1 - S2).max() / 15.0
    resid = np.abs((r.V - r.V[0])[::4] + S1).max()
    return resid, est


@pytest.mark.parametrize("horizon", [0.5, 2.0])
def test_theorem1_identity(horizon):
    """V' = -s^T K_D s exactly (tau_e = 0, smooth reference, exact q_r''), whatever the sign
    of K_D: the change of V equals minus the integral, to the quadrature error.

    Tolerance: 3x the Richardson estimate of the Simpson error of the integral (the RK4 error
    in V is far smaller at dt = 0.25 ms) plus 1e-9 J; measured residual ~4e-6 J on 2 s."""
    dt = 2.5e-4
    task = ImpedanceTask(SMOOTH, paper_stiffness())
    ctrl = MRAC.paper(PLANT)
    r = simulate(PLANT, ctrl, task, horizon=horizon, dt=dt)
    assert r.ok
    assert np.nanmin(r.kd_min_eig) < 0  # K_D indefinite on this run: the identity holds anyway
    resid, est = _theorem1_residual(PLANT, ctrl, r, dt)
    assert resid <= 3 * est + 1e-9, (resid, est)


def test_theorem1_identity_fails_without_lambda_dot():
    """The same check has teeth: dropping Lambda' breaks the identity by far more than the
    quadrature error."""
    dt = 2.5e-4
    task = ImpedanceTask(SMOOTH, paper_stiffness())
    ctrl = MRAC.paper(PLANT, include_lambda_dot=False)
    r = simulate(PLANT, ctrl, task, horizon=2.0, dt=dt)
    resid, est = _theorem1_residual(PLANT, ctrl, r, dt)
    assert resid > 100 * est


def test_V_never_rises_when_KD_is_positive_definite():
    """Isotropic K = 5 I and a slow reference keep sym(K_D) > 0 throughout (checked on
    every sample); then V is non-increasing."""
    traj = Sinusoid([0.5, -0.5], [0.2, 0.2], 1.0)
    task = ImpedanceTask(traj, Constant(5.0 * np.eye(2)))
    ctrl = MRAC.paper(PLANT)
    q0 = traj(0.0) + np.array([0.3, -0.2])
    r = simulate(PLANT, ctrl, task, horizon=5.0, dt=1e-3, q0=q0)
    assert r.ok and np.min(r.kd_min_eig) > 0
    assert np.max(np.diff(r.V)) <= 1e-10 * r.V[0]
    s_part0 = 0.5 * r.s[0] @ PLANT.mass_matrix(q0) @ r.s[0]
    assert r.V[0] - r.V[-1] > 0.5 * s_part0 > 0


def _accel(plant, r):
    return np.array([plant.forward_dynamics(q, dq, tau + te) for q, dq, tau, te in
                     zip(r.q, r.dq, r.tau_a, r.tau_e)])


def test_closed_loop_31_holds_sample_by_sample():
    """Without the Lambda' term, M e'' + D(t) e' + K(t) e = Y rho~ + tau_e ((31), (35)), with
    D = gamma I + K M / gamma (32), along the paper's run (loads included). Y rho~ is
    computed from the model (Y(q, dq, dqr, ddqr) rho_hat - M ddqr - C dqr), with dqr, ddqr
    re-derived here from their definitions."""
    sc = paper_scenario()
    ctrl = MRAC.paper(PLANT, include_lambda_dot=False)
    r = sc.run(ctrl, horizon=12.0)
    ddq = _accel(PLANT, r)
    ddqd = np.array([sc.task.trajectory.evaluate(t)[2] for t in r.t])
    worst = 0.0
    for k in range(0, r.n_samples, 7):
        q, dq, e, de, K = r.q[k], r.dq[k], r.e[k], r.de[k], r.K[k]
        M, C = PLANT.mass_matrix(q), PLANT.coriolis(q, dq)
        Lam = ctrl.gamma * np.linalg.inv(M)
        dqr = r.dq_d[k] - Lam @ e
        ddqr = ddqd[k] - Lam @ de
        Yrt = PLANT.regressor(q, dq, dqr, ddqr) @ r.rho_hat[k] - (M @ ddqr + C @ dqr)
        D = ctrl.gamma * np.eye(2) + K @ M / ctrl.gamma
        lhs = M @ (ddq[k] - ddqd[k]) + D @ de + K @ e
        np.testing.assert_allclose(r.D[k], D, rtol=1e-12)
        worst = max(worst, np.abs(lhs - Yrt - r.tau_e[k]).max())
    assert worst < 1e-9


def test_remark5_mrac_equals_model_based_law():
    """rho_hat = rho, no adaptation, no Lambda': the MRAC law and law (4) with H = M and
    D from (32) give the same trajectory (both realise M e'' + D e' + K e = tau_e)."""
    sc = paper_scenario()
    rho = PLANT.parameters()
    mrac = MRAC.paper(PLANT, adapt=False, include_lambda_dot=False)
    mb = ModelBased(PLANT, rho, H=None, damping_gamma=0.04, damping_rho=rho)
    r1 = sc.run(mrac, rho0=rho)
    r2 = sc.run(mb)
    assert r1.ok and r2.ok
    np.testing.assert_allclose(r1.q, r2.q, atol=1e-9)
    np.testing.assert_allclose(r1.tau_a, r2.tau_a, atol=1e-6)
    # and the adaptive run differs (the equivalence is not trivial)
    r3 = sc.run(MRAC.paper(PLANT, include_lambda_dot=False))
    assert np.abs(r3.q - r1.q).max() > 1e-2


def test_model_based_law_realises_target_impedance():
    """Law (4) with an exact model and a constant H (acceleration feedback solved exactly):
    H e'' + D e' + K e = tau_e holds sample by sample."""
    sc = paper_scenario()
    H = np.diag([0.5, 0.2])
    alpha = 2.0
    D = alpha * H + 0.1 * np.eye(2)          # the simple choice (5)
    task = ImpedanceTask(sc.task.trajectory, sc.task.stiffness, Constant(D))
    ctrl = ModelBased(PLANT, PLANT.parameters(), H=H, alpha=alpha)
    r = simulate(PLANT, ctrl, task, sc.load, horizon=12.0)
    ddq = _accel(PLANT, r)
    ddqd = np.array([task.trajectory.evaluate(t)[2] for t in r.t])
    lhs = np.einsum("ij,kj->ki", H, ddq - ddqd) + r.de @ D.T + np.einsum("kij,kj->ki", r.K, r.e)
    np.testing.assert_allclose(lhs, r.tau_e, atol=1e-9)


def test_rk4_agrees_with_adaptive_solver():
    """Fixed-step RK4 vs DOP853 (rtol 1e-10, split at the breakpoints) over the paper's first
    8 s. On the smooth part (t <= 6 s) they agree at RK4's truncation level (measured
    1.2e-7 rad in q, 7e-8 in rho_hat at 1 kHz). The reference switches at t = 6 s; the
    fixed-step run evaluates it as written at the stage times (SPEC section 4), so the first
    step after 6 s mixes both pieces: a first-order error (measured 1.2e-3 rad in q at 1 kHz)
    that shrinks in proportion to dt, which the second half of this test checks."""
    sc = paper_scenario()
    ctrl = sc.mrac()
    ref = sc.run(ctrl, horizon=8.0, dt=2.5e-4, method="scipy", rtol=1e-10, atol=1e-12)
    assert ref.ok
    errs = {}
    for dt in (1e-3, 2.5e-4):
        a = sc.run(ctrl, horizon=8.0, dt=dt)
        stride = int(round(dt / 2.5e-4))
        qr, rr, tr = ref.q[::stride], ref.rho_hat[::stride], ref.t[::stride]
        np.testing.assert_allclose(a.t, tr, atol=1e-12)
        m = a.t <= 6.0
        if dt == 1e-3:
            assert np.abs(a.q[m] - qr[m]).max() < 1e-6
            assert np.abs(a.rho_hat[m] - rr[m]).max() < 1e-6
        errs[dt] = np.abs(a.q[~m] - qr[~m]).max()
    assert errs[1e-3] < 5e-3
    assert errs[1e-3] / errs[2.5e-4] > 2.5   # first order in dt: caused by the switch only
