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
