"""Simulation engines: agreement, sampled control, loads, variants, divergence, determinism."""
import numpy as np
import pytest

from tvic.controllers import MRAC, ImpedanceTask, ModelBased, comparison_controller
from tvic.errors import NumericalError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.profiles import Constant
from tvic.simulation import simulate

PLANT = Planar2R.paper()
SIGNALS = ("q", "dq", "tau_a", "rho_hat", "s", "V", "K", "D", "kd_min_eig")


def _controllers():
    rho = PLANT.parameters()
    return {
        "mrac": MRAC.paper(PLANT),
        "mrac_estimate_gains": MRAC(PLANT, 0.04, 80.0, gain_rho=None, mass_floor=0.05),
        "force_comp": MRAC.paper(PLANT, force_compensation=True),
        "comparison": comparison_controller(PLANT, 0.04),
        "model_based_H": ModelBased(PLANT, rho, H=np.diag([0.6, 0.3]), alpha=2.0),
    }


@pytest.mark.parametrize("name", sorted(_controllers()))
@pytest.mark.parametrize("control", ["continuous", "sampled"])
def test_compiled_and_python_engines_agree(name, control):
    sc = paper_scenario()
    ctrl = _controllers()[name]
    task = ImpedanceTask(sc.task.trajectory, sc.task.stiffness,
                         Constant(np.diag([3.0, 1.0])) if name == "model_based_H" else None)
    kw = dict(horizon=0.6, dt=1e-3, control=control)
    if control == "sampled":
        kw["control_period"] = 2e-3
    # loads from t = 0.2 s so that the short run sees them
    from tvic.profiles import Step
    load = Step([1.0, -0.5], 0.2, 0.4)
    a = simulate(PLANT, ctrl, task, load, backend="compiled", **kw)
    b = simulate(PLANT, ctrl, task, load, backend="python", **kw)
    assert a.ok and b.ok and a.meta["backend"] == "compiled" and b.meta["backend"] == "python"
    for k in SIGNALS:
        np.testing.assert_allclose(a.signals[k], b.signals[k], rtol=1e-9, atol=1e-9, err_msg=k)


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


def test_seeded_runs_repeat_exactly():
    sc = paper_scenario()
    a = sc.run(sc.mrac(), horizon=3.0)
    b = sc.run(sc.mrac(), horizon=3.0)
    for k in SIGNALS:
        np.testing.assert_array_equal(a.signals[k], b.signals[k])


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_divergence_stops_at_first_nonfinite_value(backend):
    """gamma = 1e-3 makes K_D ~ K M / gamma so stiff that RK4 at 1 kHz blows up."""
    sc = paper_scenario()
    r = sc.run(MRAC.paper(PLANT, gamma=1e-3), horizon=0.5, backend=backend)
    assert r.status == "diverged"
    assert "step" in r.message and "not finite" in r.message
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
    sc = paper_scenario()
    ctrl = sc.mrac()
    ref = sc.task.reference(0.3)
    q, dq, st = np.array([0.4, -0.2]), np.array([0.1, 0.3]), np.array([0.2, 0.1, 0.05])
    a = ctrl(0.3, q, dq, ref, st)
    b = ctrl(0.3, q.copy(), dq.copy(), ref, st.copy())
    np.testing.assert_array_equal(a.tau, b.tau)
    np.testing.assert_array_equal(st, [0.2, 0.1, 0.05])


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


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_progress_callback(backend):
    sc = paper_scenario()
    calls = []
    sc.run(sc.mrac(), horizon=0.4, backend=backend, progress=lambda k, n: calls.append((k, n)))
    assert calls[0] == (0, 400) and all(n == 400 for _, n in calls)
    ks = [k for k, _ in calls]
    assert ks == sorted(ks) and ks[-1] >= 398
    if backend == "python":
        assert len(calls) >= 100
