"""Metrics against hand-computed values."""
import numpy as np
import pytest

from tvic.errors import ValidationError
from tvic.metrics import lyapunov_increase, peak, quiet_steps, rmse, window_mask, window_mean


def test_rmse_peak_mean():
    x = np.array([[3.0, 0.0], [4.0, -2.0]])
    np.testing.assert_allclose(rmse(x), [np.sqrt(12.5), np.sqrt(2.0)])
    np.testing.assert_allclose(peak(x), [4.0, 2.0])
    np.testing.assert_allclose(window_mean(x, np.array([False, True])), [4.0, -2.0])


def test_windows():
    t = np.arange(21) * 0.5
    m = window_mask(t, (2.0, 4.0))
    np.testing.assert_array_equal(t[m], [2.0, 2.5, 3.0, 3.5, 4.0])
    m = window_mask(t, (2.0, 4.0), left_open=True)
    np.testing.assert_array_equal(t[m], [2.5, 3.0, 3.5, 4.0])
    assert window_mask(t).all()
    with pytest.raises(ValidationError, match="window"):
        window_mask(t, (20.0, 30.0))
    with pytest.raises(ValidationError, match="window"):
        window_mask(t, (4.0, 2.0))


def test_lyapunov_increase_skips_loads_and_breakpoints():
    t = np.arange(10) * 1.0
    V = np.array([5, 4, 6, 3, 2, 9, 1, 0.5, 0.4, 0.3])
    te = np.zeros((10, 1))
    te[5] = 1.0                                    # load at sample 5: steps 4->5 and 5->6 excluded
    inc, at = lyapunov_increase(t, V, te, breakpoints=[1.5])  # step 1->2 crosses 1.5
    assert inc == pytest.approx(-0.1) and at == pytest.approx(7.0)
    inc, at = lyapunov_increase(t, V, np.zeros((10, 1)), breakpoints=[])
    assert inc == 7.0 and at == 4.0
    ok = quiet_steps(t, te, [1.5])
    assert ok.tolist() == [True, False, True, True, False, False, True, True, True]


def _result(t, e, tau, kd=None, V=None, tau_e=None, breakpoints=()):
    from tvic.simulation.result import SimulationResult

    n = t.size
    sig = {"t": t, "e": e, "tau_a": tau,
           "kd_min_eig": np.full(n, np.nan) if kd is None else kd,
           "V": np.zeros(n) if V is None else V,
           "tau_e": np.zeros((n, e.shape[1])) if tau_e is None else tau_e,
           "rho_hat": np.zeros((n, 0))}
    return SimulationResult(sig, "ok", "", {"dt": float(t[1] - t[0]),
                                            "breakpoints": list(breakpoints)})


def test_window_metrics_by_hand():
    from tvic.metrics import METRIC_UNITS, window_metrics

    t = np.arange(11) * 0.1                     # 0.0 ... 1.0
    e = np.stack([t, -2 * t], axis=1)
    tau = np.stack([np.ones(11), np.arange(11.0)], axis=1)
    V = np.array([5, 4, 3, 3.5, 2, 1, 1, 1, 0.5, 0.4, 0.3])
    kd = np.linspace(-1.0, 1.0, 11)
    m = window_metrics(_result(t, e, tau, kd=kd, V=V), 0.2, 0.5)   # samples 0.2 .. 0.5
    assert set(m) == set(METRIC_UNITS)
    assert m["n_samples"] == 4
    x = np.array([0.2, 0.3, 0.4, 0.5])
    assert m["rmse_e"] == pytest.approx([np.sqrt(np.mean(x**2)), 2 * np.sqrt(np.mean(x**2))])
    assert m["peak_e"] == pytest.approx([0.5, 1.0])
    assert m["mean_tau"] == pytest.approx([1.0, 3.5])          # (2 + 3 + 4 + 5) / 4
    assert m["rmse_tau"] == pytest.approx([1.0, np.sqrt((4 + 9 + 16 + 25) / 4)])
    assert m["peak_tau"] == pytest.approx([1.0, 5.0])
    # K_D margin is only defined when finite everywhere in the window
    assert m["min_kd_eig"] == pytest.approx(-0.6)
    # V on samples 2..5: 3, 3.5, 2, 1: the largest rise is +0.5 (sample 2 -> 3)
    assert m["max_V_rise"] == pytest.approx(0.5)
    empty = window_metrics(_result(t, e, tau), 2.0, 3.0)
    assert empty["n_samples"] == 0 and empty["rmse_e"] == [None, None]


def test_summary_uses_the_same_names_and_a_load_window():
    from tvic.metrics import summary, window_metrics

    t = np.arange(21) * 0.5
    e = np.stack([np.sin(t), np.cos(t)], axis=1)
    r = _result(t, e, e.copy())
    s = summary(r, load_window=(2.0, 4.0))
    whole = window_metrics(r, 0.0, np.inf)
    assert {k: s[k] for k in whole} == whole
    assert s["load"] == window_metrics(r, 2.0, 4.0)
    assert s["load"]["n_samples"] == 5 and s["status"] == "ok"
