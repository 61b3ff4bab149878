"""Simulation engines: agreement, sampled control, loads, variants, divergence, determinism."""
import numpy as np
import pytest

from tvic.controllers import MRAC, comparison_controller
from tvic.errors import NumericalError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.simulation import simulate

PLANT = Planar2R.paper()
SIGNALS = ("q", "dq", "tau_a", "rho_hat", "s", "V", "K", "D", "kd_min_eig")


def test_time_grid_is_exact():
    sc = paper_scenario()
    r = sc.run(sc.mrac(), horizon=2.0)
    assert r.n_samples == 2001
    np.testing.assert_array_equal(r.t, np.arange(2001) * 1e-3)
    assert r.q.shape == (2001, 2) and r.K.shape == (2001, 2, 2) and r.rho_hat.shape == (2001, 3)


def test_sampled_control_holds_torque():
    sc = paper_scenario()
    r = sc.run(sc.mrac(), horizon=1.0, control="sampled", control_period=5e-3)
    # zero-order hold: constant within each 5-sample window starting at k = 0, 5, 10, ...
    blocks = r.tau_a[:1000].reshape(200, 5, 2)
    assert np.all(blocks == blocks[:, :1, :])
    assert not np.all(blocks[1:, 0] == blocks[:-1, 0])
    # the adaptive estimate changes only at the control instants
    d = np.abs(np.diff(r.rho_hat[:1001], axis=0)).sum(axis=1)
    changed = np.flatnonzero(d > 0)
    assert changed.size > 0 and np.all((changed + 1) % 5 == 1)


def test_sampled_converges_to_continuous():
    sc = paper_scenario()
    c = sc.run(sc.mrac(), horizon=3.0)
    e = {}
    for hold in (4, 2):
        s = sc.run(sc.mrac(), horizon=3.0, control="sampled", control_period=hold * 1e-3)
        e[hold] = np.abs(s.q - c.q).max()
    assert e[2] < e[4] < 0.1


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_mean_actuation_balances_the_loads(sign):
    sc = paper_scenario(sign)
    for ctrl in (sc.mrac(), sc.comparison()):
        r = sc.run(ctrl)
        m = (r.t > 10.0) & (r.t <= 14.0)
        np.testing.assert_allclose(r.tau_a[m].mean(0), -sign * np.array([5.0, -5.0]), atol=0.1)


def test_force_compensation_removes_the_load_from_the_error():
    """(36): with the measured load subtracted the closed loop is (31) again, so the
    deviation under load is far smaller than with (10)."""
    sc = paper_scenario()
    plain = sc.run(sc.mrac())
    comp = sc.run(sc.mrac(force_compensation=True))
    m = (plain.t > 10.0) & (plain.t <= 14.0)
    assert np.abs(comp.e[m]).max() < 0.2 * np.abs(plain.e[m]).max()


def test_estimate_based_gains_are_guarded():
    """rho_hat(0) = 0 makes M(rho_hat) singular; the floor keeps the gains finite."""
    sc = paper_scenario()
    r = sc.run(MRAC(PLANT, 0.04, 80.0, gain_rho=None, mass_floor=0.05), horizon=6.0)
    assert r.ok and np.all(np.isfinite(r.tau_a))


def test_divergence_stops_at_first_value_beyond_its_bound():
    """gamma = 1e-3 makes K_D ~ K M / gamma so stiff that RK4 at 1 kHz blows up; the run
    stops at the first value beyond its physical bound, before any overflow."""
    sc = paper_scenario()
    r = sc.run(MRAC.paper(PLANT, gamma=1e-3), horizon=0.5)
    assert r.status == "diverged"
    assert "step" in r.message and "beyond its bound" in r.message
    assert any(f"{qty} of q" in r.message for qty in ("q", "dq", "tau_a"))
    n = r.n_samples
    assert 0 < n < 501
    for k in ("q", "dq", "tau_a", "V"):
        assert np.all(np.isfinite(r.signals[k])), k
    m = r.metrics()
    assert m["status"] == "diverged"


def test_controller_never_returns_nan():
    sc = paper_scenario()
    ctrl = sc.mrac()
    ref = sc.task.reference(0.1)
    with pytest.raises(NumericalError):
        ctrl(0.1, np.array([np.nan, 0.0]), np.zeros(2), ref, np.zeros(3))
    with pytest.raises(NumericalError):
        comparison_controller(PLANT)(0.1, np.array([0.0, np.inf]), np.zeros(2), ref, np.zeros(0))
    out = ctrl(0.1, np.array([0.5, -0.5]), np.zeros(2), ref, np.zeros(3))
    assert np.all(np.isfinite(out.tau)) and out.dstate.shape == (3,)


def test_controller_is_pure():
    """The same call gives the same output, whatever was called in between, with or
    without a reused workspace, and the inputs are left untouched."""
    sc = paper_scenario()
    ctrl = sc.mrac()
    ref = sc.task.reference(0.3)
    q, dq, st = np.array([0.4, -0.2]), np.array([0.1, 0.3]), np.array([0.2, 0.1, 0.05])
    work = ctrl.new_workspace()
    a = ctrl(0.3, q, dq, ref, st, work=work)
    other = ctrl(2.1, -q, 3 * dq, sc.task.reference(2.1), 10 * st, tau_e=[1.0, 2.0], work=work)
    b = ctrl(0.3, q.copy(), dq.copy(), ref, st.copy(), work=work)
    c = ctrl(0.3, q, dq, ref, st)
    assert not np.allclose(other.tau, a.tau)
    for x in (b, c):
        np.testing.assert_array_equal(a.tau, x.tau)
        np.testing.assert_array_equal(a.dstate, x.dstate)
        np.testing.assert_array_equal(a.s, x.s)
    np.testing.assert_array_equal(st, [0.2, 0.1, 0.05])
    np.testing.assert_array_equal(q, [0.4, -0.2])


def test_mass_floor_acts_on_estimate_based_gains():
    """rho_hat = 0 gives M(q; 0) = 0 and C = 0; the floor makes M_g = floor I, so by hand
    Lambda = gamma / floor I, Lambda' = 0, s = de + gamma/floor e and
    tau = Y 0 - K floor / gamma s."""
    sc = paper_scenario()
    floor, gamma = 0.05, 0.04
    ctrl = MRAC(PLANT, gamma, 80.0, gain_rho=None, mass_floor=floor)
    ref = sc.task.reference(0.7)
    q, dq = ref.qd + np.array([0.1, -0.05]), ref.dqd + np.array([0.2, 0.3])
    out = ctrl(0.7, q, dq, ref, np.zeros(3))
    e, de = q - ref.qd, dq - ref.dqd
    s = de + gamma / floor * e
    np.testing.assert_allclose(out.s, s, rtol=1e-12)
    np.testing.assert_allclose(out.tau, -(ref.K * floor / gamma) @ s, rtol=1e-12)
    bigger = MRAC(PLANT, gamma, 80.0, gain_rho=None, mass_floor=2 * floor)(0.7, q, dq, ref, np.zeros(3))
    assert not np.allclose(bigger.tau, out.tau)


def test_result_save_and_load(tmp_path):
    sc = paper_scenario()
    r = sc.run(sc.mrac(), horizon=0.5)
    r.save(tmp_path)
    r2 = type(r).load(tmp_path)
    assert r2.status == "ok" and r2.meta["controller"] == "mrac"
    for k in SIGNALS:
        np.testing.assert_array_equal(r.signals[k], r2.signals[k])
    with np.load(tmp_path / "signals.npz") as z:
        import json
        assert json.loads(str(z["__units__"]))["tau_a"] == "Nm"


def test_progress_callback():
    sc = paper_scenario()
    calls = []
    sc.run(sc.mrac(), horizon=20.0, progress=lambda k, n: calls.append((k, n)))
    assert calls[0] == (0, 20000) and all(n == 20000 for _, n in calls)
    ks = [k for k, _ in calls]
    assert ks == sorted(ks) and ks[-1] == 20000 and len(calls) >= 3
