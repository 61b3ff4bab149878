"""URDF robots in the one compiled engine, against an independent Pinocchio-call reference.

The reference is textbook RK4 in numpy whose plant *and* control law are computed with
Pinocchio's own algorithms (CRBA, computeCoriolisMatrix, ABA, the joint-torque regressor
through the polarisation identity of SPEC section 1), sharing no code with the engine or
the compiled tree kernels.
"""
import numpy as np
import pinocchio as pin
import pytest

from tvic.controllers import MRAC, ImpedanceTask
from tvic.models.mismatch import nominal_model, payload_schedule
from tvic.models.robots import load_robot
from tvic.profiles import Diagonal, Sinusoid
from tvic.simulation import simulate

Q_READY = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
GAMMA, GW = 1.0, 20.0


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _pin_model(panda, rho):
    m = panda.pinocchio_model.copy()
    for j in range(1, m.njoints):
        m.inertias[j] = pin.Inertia.FromDynamicParameters(rho[10 * (j - 1):10 * j])
    return m


def _reference(panda, task, rho_gain, rho0, sched, horizon, dt=1e-3):
    """Pinocchio-call textbook RK4 of MRAC (10), (11), (27) with the Lambda' term."""
    n, p = panda.n_dof, panda.n_params
    mg = _pin_model(panda, rho_gain)
    dg = mg.createData()
    mr = panda.pinocchio_model
    dr = mr.createData()
    plants = {}

    def plant(t):
        rho = sched(t)
        key = rho.tobytes()
        if key not in plants:
            m = _pin_model(panda, rho)
            plants[key] = (m, m.createData())
        return plants[key]

    Ginv = np.eye(p) / GW

    def f(t, x):
        q, dq, rho_hat = x[:n], x[n:2 * n], x[2 * n:]
        ref = task.reference(t)
        M = pin.crba(mg, dg, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(mg, dg, q, dq).copy()
        Minv = np.linalg.inv(M)
        e, de = q - ref.qd, dq - ref.dqd
        dqr = ref.dqd - GAMMA * Minv @ e
        ddqr = ref.ddqd - GAMMA * Minv @ de + GAMMA * Minv @ (C + C.T) @ Minv @ e
        s = dq - dqr
        R = lambda v, a: pin.computeJointTorqueRegressor(mr, dr, q, v, a).copy()  # noqa: E731
        z = np.zeros(n)
        Y = 0.25 * (R(dq + dqr, 2 * ddqr) - R(dq - dqr, -2 * ddqr)) + R(z, z)
        tau = Y @ rho_hat - (ref.K @ M / GAMMA - C) @ s
        m, d = plant(t)
        return np.concatenate([dq, pin.aba(m, d, q, dq, tau), -Ginv @ (Y.T @ s)])

    x = np.concatenate([task.reference(0.0).qd, np.zeros(n), rho0])
    out = [x]
    for k in range(round(horizon / dt)):
        k1 = f(k * dt, x)
        k2 = f((k + 0.5) * dt, x + 0.5 * dt * k1)
        k3 = f((k + 0.5) * dt, x + 0.5 * dt * k2)
        k4 = f((k + 1) * dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


def test_panda_compiled_engine_equals_pinocchio_reference_with_payload(panda):
    nominal = nominal_model(panda, 0.3).parameters()
    K0 = np.array([400.0, 400.0, 300.0, 300.0, 100.0, 80.0, 30.0])
    task = ImpedanceTask(Sinusoid(Q_READY, 0.2, 2 * np.pi * 0.5),
                         Diagonal(Sinusoid(K0, 0.3 * K0, 2 * np.pi * 0.7)))
    ctrl = MRAC(panda, GAMMA, GW, gain_rho=nominal)
    sched = payload_schedule(panda, 2.0, 0.05)
    r = simulate(panda, ctrl, task, horizon=0.12, q0=Q_READY, rho0=nominal, plant_params=sched)
    assert r.ok, r.message
    X = _reference(panda, task, nominal, nominal, sched, 0.12)
    np.testing.assert_allclose(r.q, X[:, :7], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.dq, X[:, 7:14], rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.rho_hat, X[:, 14:], rtol=0, atol=1e-9 * (1 + np.abs(X[:, 14:]).max()))
    still = simulate(panda, ctrl, task, horizon=0.12, q0=Q_READY, rho0=nominal)
    assert np.abs(r.q[-1] - still.q[-1]).max() > 1e-4  # the payload acted
