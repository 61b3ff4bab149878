"""Profiles: exact derivatives (against finite differences), right-closed segments, breakpoints,
derivative bounds."""
import numpy as np
import pytest

from tvic.paper import paper_load, paper_stiffness, paper_trajectory
from tvic.profiles import (Constant, Diagonal, MinimumJerk, Piecewise, PiecewiseLinear, Sinusoid, Step)

PROFILES = {
    "sinusoid": Sinusoid([1.0, -2.0], [0.5, 0.2], [3.0, 1.5], [0.1, -0.4]),
    "paper_K": paper_stiffness(),
    "paper_qd": paper_trajectory(),
    "minjerk": MinimumJerk([0.0, 1.0, 2.5], [[0.0, 1.0], [1.0, -1.0], [0.5, 0.0]]),
    "pwlinear": PiecewiseLinear([0.0, 1.0, 3.0], [[1.0], [2.0], [0.0]]),
    "piecewise": Piecewise((1.0, 2.0), (Sinusoid([0.0], [1.0], 2.0), MinimumJerk([1.0, 2.0], [[0.0], [1.0]]),
                                        Constant([3.0]))),
}


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_derivatives_match_finite_differences(name, rng):
    p = PROFILES[name]
    bps = p.breakpoints
    h = 1e-6
    for t in rng.uniform(-0.5, 4.0, 200):
        if bps.size and np.min(np.abs(bps - t)) < 1e-3:
            continue
        v, d1, d2 = p.evaluate(t)
        vp, d1p, _ = p.evaluate(t + h)
        vm, d1m, _ = p.evaluate(t - h)
        np.testing.assert_allclose(d1, (vp - vm) / (2 * h), atol=1e-6 * (1 + np.abs(d1).max()))
        np.testing.assert_allclose(d2, (d1p - d1m) / (2 * h), atol=1e-5 * (1 + np.abs(d2).max()))


def test_paper_profiles_values():
    K = paper_stiffness()
    np.testing.assert_allclose(K(0.5), np.diag([9.0, 5.0]), atol=1e-14)
    np.testing.assert_allclose(K(1.0), np.diag([5.0, 9.0]), atol=1e-14)
    qd = paper_trajectory()
    t = 0.1
    np.testing.assert_allclose(qd(t), [np.pi / 4 + np.pi / 6 * np.sin(2 * np.pi * t),
                                       -np.pi / 4 + np.pi / 5 * np.sin(2 * np.pi * t)], atol=1e-15)
    np.testing.assert_allclose(qd(7.0), [np.pi / 4, -np.pi / 4])
    np.testing.assert_allclose(qd.derivative(7.0), [0, 0])


def test_sinusoids_of_one_frequency_rotated_by_their_phases_match_the_formula():
    """The evaluator computes A sin(w t + phi) as A (sin(w t) cos(phi) + cos(w t) sin(phi)),
    one sin/cos of w t for the channels of one frequency: against the closed forms."""
    off = np.array([1.0, -2.0, 0.5, 0.0])
    amp = np.array([0.7, 3.0, -1.5, 2.0])
    ph = np.array([0.0, -np.pi / 2, np.pi, 2.3])
    w = np.array([np.pi, np.pi, np.pi, 7.0])
    p = Sinusoid(off, amp, w, ph)
    arr = p.signal.arrays()
    np.testing.assert_array_equal(arr.sins[..., :3], p.signal.sins)
    np.testing.assert_array_equal(arr.sins[..., 3], np.cos(p.signal.sins[..., 2]))
    np.testing.assert_array_equal(arr.sins[..., 4], np.sin(p.signal.sins[..., 2]))
    for t in (0.0, 0.3, 1.0, 6.25, 1234.5):
        v, d1, d2 = p.evaluate(t)
        a = w * t + ph
        np.testing.assert_allclose(v, off + amp * np.sin(a), rtol=0, atol=1e-12)
        np.testing.assert_allclose(d1, amp * w * np.cos(a), rtol=0, atol=1e-11)
        np.testing.assert_allclose(d2, -amp * w * w * np.sin(a), rtol=0, atol=1e-10)
    # phase 0: the rotation is the identity, the value is A sin(w t) itself
    assert p.evaluate(0.3)[0][0] == off[0] + amp[0] * np.sin(np.pi * 0.3)


def test_segments_closed_on_the_right():
    """(39) and (40) as written: t <= 6 s is the sinusoid; the load holds on (10, 14]."""
    qd = paper_trajectory()
    assert qd.derivative(6.0)[0] == pytest.approx(np.pi / 6 * 2 * np.pi)   # still moving at t = 6
    assert qd.derivative(np.nextafter(6.0, 7.0))[0] == 0.0
    L = paper_load()
    np.testing.assert_array_equal(L(10.0), [0, 0])
    np.testing.assert_array_equal(L(np.nextafter(10.0, 11.0)), [5, -5])
    np.testing.assert_array_equal(L(14.0), [5, -5])
    np.testing.assert_array_equal(L(np.nextafter(14.0, 15.0)), [0, 0])
    np.testing.assert_array_equal(L.breakpoints, [10.0, 14.0])
    np.testing.assert_array_equal(qd.breakpoints, [6.0])


def test_minimum_jerk_rest_to_rest():
    p = MinimumJerk([1.0, 3.0], [[0.0], [2.0]])
    for t in (1.0, 3.0):
        v, d1, d2 = p.evaluate(t)
        assert abs(d1[0]) < 1e-12 and abs(d2[0]) < 1e-12
    assert p(2.0)[0] == pytest.approx(1.0)
    assert p(10.0)[0] == 2.0 and p(-1.0)[0] == 0.0


def test_step_and_diagonal():
    s = Step([1.0, 2.0], 0.5, 1.5)
    assert s(1.0).tolist() == [1.0, 2.0] and s(2.0).tolist() == [0.0, 0.0]
    D = Diagonal(PiecewiseLinear([0, 1], [[1, 2], [3, 4]]))
    np.testing.assert_allclose(D(0.5), np.diag([2.0, 3.0]))


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_derivative_bound_is_an_upper_bound(name):
    p = PROFILES[name]
    t = np.linspace(-0.5, 4.0, 4001)
    d = np.abs(np.stack([p.derivative(ti) for ti in t]))
    b = p.signal.derivative_bound(-0.5, 4.0)
    assert np.all(d <= b + 1e-9)
    # and not absurdly loose for the sinusoid
    if name == "sinusoid":
        np.testing.assert_allclose(b, [1.5, 0.3])


def test_bad_profiles():
    with pytest.raises(ValueError, match="times"):
        PiecewiseLinear([0.0, 0.0], [[1.0], [2.0]])
    with pytest.raises(ValueError, match="values"):
        MinimumJerk([0.0, 1.0], [[1.0]])
    with pytest.raises(ValueError, match="pieces"):
        Piecewise((1.0,), (Constant([1.0]),))
    with pytest.raises(ValueError, match="amplitude"):
        Sinusoid([0.0, 0.0], [1.0, 2.0, 3.0], 1.0)
    with pytest.raises(ValueError, match="offset"):
        Sinusoid([np.nan], [1.0], 1.0)
