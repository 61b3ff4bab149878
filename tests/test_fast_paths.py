"""The allocation-free paths of the Python engine against the plain ones they replace.

- ``model._bind(rho)`` gives the same M, C, N and forward dynamics as the unbound methods,
  for the analytic 2R, a Pinocchio model (physical and non-physical parameters: the
  latter take the offset route) and a base-parameter model;
- ``Signal.evaluator`` and ``ImpedanceTask.reference_buffer`` write exactly what
  ``evaluate`` and ``reference`` return, in the same buffers every time, and refuse
  buffers they cannot fill;
- the MRAC fast path of the Python engine (in-place RK4 sums, reference buffers, bound
  dynamics) gives the trajectory of the general path, which calls the controller object,
  on the Panda with a payload picked up mid-run and on the 2R with an external load.
"""
import numpy as np
import pytest

from tvic.controllers import MRAC, ImpedanceTask
from tvic.errors import ValidationError
from tvic.models import Planar2R
from tvic.models.base_params import BaseParameterModel, base_parameters
from tvic.models.mismatch import nominal_model, payload_schedule
from tvic.models.robots import load_robot
from tvic.paper import paper_scenario
from tvic.profiles import Constant, Diagonal, MinimumJerk, Piecewise, Sinusoid, Step
from tvic.simulation import simulate

Q_READY = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _models(panda):
    rng = np.random.default_rng(7)
    base = BaseParameterModel(panda, base_parameters(panda))
    return [
        (Planar2R(g=9.81), Planar2R(g=9.81).parameters() * 1.3),
        (panda, panda.parameters()),
        (panda, nominal_model(panda, 0.3).parameters()),
        (panda, rng.normal(size=panda.n_params)),  # not physical: the offset route
        (base, base.parameters() * 0.9),
    ]


def test_bound_dynamics_equal_unbound(panda):
    rng = np.random.default_rng(3)
    for model, rho in _models(panda):
        b = model._bind(rho)
        np.testing.assert_array_equal(b.rho, rho)
        n = model.n_dof
        for _ in range(5):
            q, dq, tau = rng.uniform(-2, 2, n), rng.normal(size=n), 10 * rng.normal(size=n)
            np.testing.assert_allclose(b.mass(q), model.mass_matrix(q, rho), rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(b.coriolis(q, dq), model.coriolis(q, dq, rho), rtol=1e-13,
                                       atol=1e-13)
            np.testing.assert_allclose(b.gravity(q), model.gravity(q, rho), rtol=1e-13, atol=1e-12)
            ref = np.linalg.solve(model.mass_matrix(q, rho),
                                  tau - model.coriolis(q, dq, rho) @ dq - model.gravity(q, rho))
            np.testing.assert_allclose(b.forward_dynamics(q, dq, tau), ref, rtol=1e-8,
                                       atol=1e-8 * (1 + np.abs(ref).max()))


def test_bound_dynamics_keep_their_parameters(panda):
    rho = nominal_model(panda, 0.3).parameters()
    b = panda._bind(rho)
    q = Q_READY + 0.1
    M = b.mass(q)
    rho[:] = 0.0  # the caller's array changes; the binding does not
    panda._bind(panda.parameters()).mass(q)  # other parameters on the same model
    np.testing.assert_array_equal(b.mass(q), M)


def _profiles():
    return [
        Constant(np.array([1.0, -2.0])),
        Sinusoid(np.array([0.1, 0.2]), np.array([1.0, 0.5]), 3.0, np.array([0.0, 0.4])),
        MinimumJerk(np.array([0.0, 0.6, 1.0]), np.array([[0.0, 0.0], [1.0, 2.0], [0.5, 0.5]])),
        Step(np.array([1.0, -0.5]), 0.2, 0.4),
        Diagonal(Sinusoid(np.array([20.0, 10.0]), 5.0, 2.0)),
        Piecewise((0.5,), (Constant(np.array([0.0, 1.0])), Sinusoid(np.array([0.0, 1.0]), 1.0, 2.0))),
    ]


def test_signal_evaluator_equals_evaluate():
    for prof in _profiles():
        sig = prof.signal
        bufs = [np.empty(sig.shape) for _ in range(3)]
        fill = sig.evaluator(*bufs)
        ids = [id(b) for b in bufs]
        for t in (0.0, 0.2, 0.2 + 1e-15, 0.4, 0.5, 0.7312, 3.0):  # breakpoints included
            fill(t)
            for got, want in zip(bufs, sig.evaluate(t)):
                np.testing.assert_array_equal(got, want)
        assert [id(b) for b in bufs] == ids


def test_signal_evaluator_refuses_bad_buffers():
    sig = Sinusoid(np.zeros(3), 1.0, 1.0).signal
    good = np.empty(3)
    ro = np.empty(3)
    ro.setflags(write=False)
    for bad in (np.empty(4), np.empty(3, dtype=np.float32), np.empty((3, 2))[:, 0], ro, [0.0] * 3):
        with pytest.raises(ValidationError, match="val"):
            sig.evaluator(bad, good, good)
    with pytest.raises(ValidationError, match="d2"):
        sig.evaluator(good, good, np.empty(2))


def test_reference_buffer_equals_reference():
    traj = Sinusoid(np.array([0.1, 0.2]), np.array([1.0, 0.5]), 3.0)
    K = Diagonal(Piecewise((0.5,), (Constant(np.array([30.0, 10.0])),
                                    Sinusoid(np.array([20.0, 5.0]), 5.0, 2.0))))
    for task in (ImpedanceTask(traj, K), ImpedanceTask(traj, K, np.diag([3.0, 1.0]))):
        ref, fill = task.reference_buffer()
        arrays = [a for a in ref if a is not None]
        for t in (0.0, 0.5, 0.51, 2.0):
            fill(t)
            want = task.reference(t)
            for name, got, exp in zip(ref._fields, ref, want):
                if exp is None:
                    assert got is None, name
                else:
                    np.testing.assert_array_equal(got, exp, err_msg=name)
        assert all(a is b for a, b in zip(arrays, [a for a in ref if a is not None]))


def _reference_rk4(plant, ctrl, task, load, q0, rho0, dt, n_steps, plant_params=None):
    """Textbook RK4 of the closed loop through the public controller call (new arrays at
    every stage, nothing reused): q, dq, rho_hat, tau_a, V and lambda_min(K_D) per step."""
    rho_p = (lambda t: plant.parameters()) if plant_params is None else plant_params
    te = (lambda t: np.zeros(plant.n_dof)) if load is None else load

    def f(t, x):
        n = plant.n_dof
        q, dq, st = x[:n], x[n:2 * n], x[2 * n:]
        out = ctrl(t, q, dq, task.reference(t), st, te(t), diagnostics=False)
        ddq = plant.forward_dynamics(q, dq, out.tau + te(t), rho_p(t))
        return np.concatenate([dq, ddq, out.dstate])

    n = plant.n_dof
    x = np.concatenate([q0, np.zeros(n), rho0])
    rows = []
    for k in range(n_steps + 1):
        t = k * dt
        q, dq, st = x[:n], x[n:2 * n], x[2 * n:]
        ref = task.reference(t)
        out = ctrl(t, q, dq, ref, st, te(t))
        V = ctrl.lyapunov(q, dq, ref, st, plant.mass_matrix(q, rho_p(t)), rho_p(t), out)
        rows.append((q.copy(), dq.copy(), st.copy(), out.tau, V, out.kd_min_eig))
        k1 = f(t, x)
        k2 = f((k + 0.5) * dt, x + 0.5 * dt * k1)
        k3 = f((k + 0.5) * dt, x + 0.5 * dt * k2)
        k4 = f((k + 1) * dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return {name: np.array([r[i] for r in rows])
            for i, name in enumerate(("q", "dq", "rho_hat", "tau_a", "V", "kd_min_eig"))}


def _check_same(res, ref):
    assert res.ok
    for k, y in ref.items():
        x = res.signals[k]
        np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-10 * (1 + np.abs(y).max()), err_msg=k)


def test_fast_path_equals_general_path_panda_payload(panda):
    nominal = nominal_model(panda, 0.3).parameters()
    traj = Sinusoid(Q_READY, 0.2, 2 * np.pi * 0.5)
    K0 = np.array([400.0, 400.0, 300.0, 300.0, 100.0, 80.0, 30.0])
    task = ImpedanceTask(traj, Diagonal(Sinusoid(K0, 0.3 * K0, 2 * np.pi * 0.7)))
    ctrl = MRAC(panda, 1.0, 20.0, gain_rho=nominal)
    pp = payload_schedule(panda, 2.0, 0.05)
    fast = simulate(panda, ctrl, task, horizon=0.12, dt=1e-3, q0=Q_READY, rho0=nominal,
                    backend="python", plant_params=pp)
    _check_same(fast, _reference_rk4(panda, ctrl, task, None, Q_READY, nominal, 1e-3, 120, pp))
    still = simulate(panda, ctrl, task, horizon=0.12, dt=1e-3, q0=Q_READY, rho0=nominal,
                     backend="python")
    assert np.abs(fast.signals["q"][-1] - still.signals["q"][-1]).max() > 1e-4  # the payload acted


def test_fast_path_equals_general_path_2r_load():
    sc = paper_scenario()
    load = Step([1.0, -0.5], 0.1, 0.3)
    for ctrl in (sc.mrac(), MRAC(sc.plant, 0.04, 80.0, gain_rho=None, mass_floor=0.05)):
        q0 = sc.task.reference(0.0).qd
        fast = simulate(sc.plant, ctrl, sc.task, load, horizon=0.4, dt=1e-3, q0=q0,
                        dq0=np.zeros(2), backend="python")
        assert np.abs(fast.signals["tau_e"]).max() == 1.0
        _check_same(fast, _reference_rk4(sc.plant, ctrl, sc.task, load, q0,
                                         ctrl.initial_state(), 1e-3, 400))
