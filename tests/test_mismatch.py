"""Nominal models and payloads against references.

- a payload's extra gravity torque is ``-J_p^T m g`` with ``J_p`` the translational
  Jacobian of its centre of mass (computed independently by Pinocchio's frame Jacobian);
- a payload on the planar 2R URDF equals the analytic 2R with the payload merged into
  link 2 by the parallel-axis theorem;
- uniform scaling by s scales M, C, N by s; a centre-of-mass offset moves the body's
  centre of mass by exactly that offset, mass unchanged;
- (m, c, I_c) <-> 10 parameters round trip;
- a payload picked up mid-run: with the exact model and zero initial error the error stays
  at rounding level until the pick-up time and grows after it.
"""
import numpy as np
import pinocchio as pin
import pytest

from tvic.errors import ValidationError
from tvic.models import Planar2R
from tvic.models.base_params import BaseParameterModel
from tvic.models.mismatch import (inertial_to_parameters, nominal_model, parameters_to_inertial,
                                  payload_parameters, payload_schedule, perturbed, with_payload)
from tvic.models.robots import load_robot

Q_READY = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _frame_jacobian(model, frame, q, offset):
    m = model.pinocchio_model
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    pin.computeJointJacobians(m, d, q)
    fid = m.getFrameId(frame)
    J = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
    R = d.oMf[fid].rotation
    r = R @ offset  # payload CoM relative to the frame origin, world axes
    return J[:3] - pin.skew(r) @ J[3:]  # velocity of a point offset from the frame origin


@pytest.mark.parametrize("com", [np.zeros(3), np.array([0.02, -0.01, 0.05])])
def test_payload_gravity_torque_is_jacobian_transpose(panda, rng, com):
    loaded = with_payload(panda, 2.0, com=com)
    g = panda.gravity_vector
    for _ in range(10):
        q, *_ = panda.random_state(rng)
        Jp = _frame_jacobian(panda, "panda_hand_tcp", q, com)
        np.testing.assert_allclose(loaded.gravity(q) - panda.gravity(q), -Jp.T @ (2.0 * g),
                                   rtol=0, atol=1e-11)


def test_payload_changes_only_the_carrying_body(panda):
    d = payload_parameters(panda, 2.0)
    assert np.flatnonzero(d).min() >= 60  # the 7th body (hand, fingers and TCP frame)
    assert d[60] == 2.0


def test_planar2r_urdf_payload_equals_analytic():
    """2 kg at the tip: URDF model + payload vs analytic 2R with m2, Lc2, I2 merged."""
    pin2r = with_payload(load_robot("planar2r"), 2.0)
    ana = with_payload(Planar2R(), 2.0)
    m2, lc2 = 4.0, (2.0 * 0.4 + 2.0 * 0.6) / 4.0  # hand-merged: Lc2' = 0.5
    I2 = 0.32 + 2.0 * (0.4 - lc2) ** 2 + 2.0 * (0.6 - lc2) ** 2
    assert (ana.m2, ana.Lc2) == (pytest.approx(m2), pytest.approx(lc2))
    assert ana.I2 == pytest.approx(I2, rel=1e-14)
    for q in ([0.0, 0.0], [0.4, -1.1], [2.0, 2.5]):
        np.testing.assert_allclose(pin2r.mass_matrix(q), ana.mass_matrix(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin2r.coriolis(q, [0.3, -0.7]), ana.coriolis(q, [0.3, -0.7]),
                                   rtol=0, atol=1e-12)


def test_uniform_scaling_scales_the_dynamics(panda, rng):
    nom = nominal_model(panda, 0.3)
    np.testing.assert_allclose(nom.parameters(), 1.3 * panda.parameters(), rtol=1e-12, atol=1e-15)
    q, v, *_ = panda.random_state(rng)
    np.testing.assert_allclose(nom.mass_matrix(q), 1.3 * panda.mass_matrix(q), rtol=1e-11)
    np.testing.assert_allclose(nom.gravity(q), 1.3 * panda.gravity(q), rtol=1e-11, atol=1e-12)


def test_com_offset_moves_the_centre_of_mass(panda):
    off = np.array([0.01, -0.02, 0.03])
    nom = perturbed(panda, com_offset=off)
    for p0, p1 in zip(panda.body_parameters(), nom.body_parameters()):
        m0, c0, I0 = parameters_to_inertial(p0)
        m1, c1, I1 = parameters_to_inertial(p1)
        assert m1 == pytest.approx(m0, rel=1e-14)
        np.testing.assert_allclose(c1, c0 + off, rtol=0, atol=1e-14)
        np.testing.assert_allclose(I1, I0, rtol=0, atol=1e-12)


def test_inertial_round_trip(rng):
    for _ in range(20):
        m = rng.uniform(0.1, 5)
        c = rng.normal(size=3) * 0.2
        A = rng.normal(size=(3, 3))
        Ic = A @ A.T + 0.01 * np.eye(3)
        m1, c1, I1 = parameters_to_inertial(inertial_to_parameters(m, c, Ic))
        assert m1 == pytest.approx(m, rel=1e-15)
        np.testing.assert_allclose(c1, c, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(I1, Ic, rtol=1e-12, atol=1e-14)
    # against Pinocchio's own conversion
    I = pin.Inertia(2.0, np.array([0.1, 0.2, 0.3]), np.diag([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(inertial_to_parameters(2.0, [0.1, 0.2, 0.3], np.diag([1.0, 2.0, 3.0])),
                               I.toDynamicParameters(), rtol=1e-15)


def test_base_parameter_model_payload(panda, rng):
    bm = BaseParameterModel(panda)
    loaded_b = with_payload(bm, 2.0)
    loaded = with_payload(panda, 2.0)
    q, v, *_ = panda.random_state(rng)
    np.testing.assert_allclose(loaded_b.mass_matrix(q), loaded.mass_matrix(q), rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(loaded_b.gravity(q), loaded.gravity(q), rtol=1e-11, atol=1e-11)


def test_schedule_values_and_breakpoint(panda):
    s = payload_schedule(panda, 2.0, 0.5, 1.5)
    rho = panda.parameters()
    d = payload_parameters(panda, 2.0)
    np.testing.assert_array_equal(s(0.5), rho)  # closed on the right: (t_on, t_off]
    np.testing.assert_allclose(s(0.5 + 1e-9), rho + d)
    np.testing.assert_allclose(s(1.5), rho + d)
    np.testing.assert_array_equal(s(2.0), rho)
    np.testing.assert_array_equal(s.breakpoints, [0.5, 1.5])


def test_bad_arguments(panda):
    with pytest.raises(ValidationError):
        with_payload(panda, -1.0)
    with pytest.raises(ValidationError):
        with_payload(panda, 1.0, frame="no_such_frame")
    with pytest.raises(ValidationError):
        perturbed(panda, mass_scale=np.ones(3))
    with pytest.raises(ValidationError):
        perturbed(panda, mass_scale=-1.0)
    with pytest.raises(ValidationError):
        payload_schedule(panda, 1.0, 2.0, 1.0)
    with pytest.raises(ValidationError):
        perturbed(Planar2R(), com_offset=[0.0, 0.1, 0.0])
    with pytest.raises(ValidationError):
        perturbed(object())


def test_payload_picked_up_mid_run(panda):
    """Exact model, zero initial error, regulation: e stays at rounding level until the
    payload is picked up at t = 0.1 s, then the unmodelled 2 kg pulls the arm down."""
    from tvic.controllers import MRAC, ImpedanceTask
    from tvic.profiles import Constant
    from tvic.simulation import simulate

    task = ImpedanceTask(Constant(Q_READY), 300.0 * np.eye(7))
    ctrl = MRAC(panda, gamma=2.0, Gamma=1e3, gain_rho=panda.parameters(), adapt=False)
    res = simulate(panda, ctrl, task, horizon=0.2, rho0=panda.parameters(),
                   plant_params=payload_schedule(panda, 2.0, 0.1))
    assert res.ok
    t, e = res.signals["t"], res.signals["e"]
    assert np.abs(e[t <= 0.1]).max() < 1e-10
    assert np.abs(e[t > 0.15]).max() > 1e-4
