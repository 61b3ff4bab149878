"""The memos that keep a run's set-up short: the compiled-step lookup by fingerprint and the
remembered positive-definiteness checks. Both must tell apart what their reference does."""
import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tvic.controllers import check_spd_profile
from tvic.controllers.base import _fingerprint, compile_for
from tvic.errors import ValidationError
from tvic.profiles import Diagonal, Sinusoid


def _array(dtype, shape, order, step, writeable):
    a = np.zeros(shape, dtype=dtype, order=order)
    if step > 1 and a.ndim:
        a = a[::step]
    a.flags.writeable = writeable
    return a


arrays = st.builds(_array, st.sampled_from(["f8", "f4", "i8", "c16", "?"]),
                   st.lists(st.integers(0, 3), min_size=0, max_size=3).map(tuple),
                   st.sampled_from("CF"), st.integers(1, 2), st.booleans())
values = st.recursive(arrays | st.floats(allow_nan=False) | st.integers(-5, 5) | st.booleans()
                      | st.integers(2**63 - 2, 2**64 - 1) | st.sampled_from([np.float64(1.0), np.int64(2)]),
                      lambda inner: st.lists(inner, max_size=3).map(tuple), max_leaves=6)


@settings(max_examples=400, deadline=None)
@given(values, values)
def test_equal_fingerprints_mean_equal_numba_types(a, b):
    # numba's typeof is the reference: the memo may only share a compiled function between
    # arguments that numba would type alike
    if _fingerprint(a) == _fingerprint(b):
        assert nb.typeof(a) == nb.typeof(b)


def _sum(x, y):
    return x[0] + y


def test_compile_for_shares_equal_types_and_separates_others():
    f1 = compile_for(_sum, (np.zeros(3), 1.0), nb.float64)
    f2 = compile_for(_sum, (np.ones(5), 2.0), nb.float64)
    ro = np.zeros(3)
    ro.flags.writeable = False
    f3 = compile_for(_sum, (ro, 1.0), nb.float64)
    f4 = compile_for(_sum, (np.zeros(3, dtype=np.float32), 1.0), nb.float64)
    assert f1 is f2
    assert f3 is not f1 and f4 is not f1
    assert f1[0](np.array([2.0]), 3.0) == 5.0
    assert f3[0](ro, 1.5) == 1.5


def _late_dip():
    # K(t) = diag(5, 5 - 6 sin(pi t / 20)), no breakpoint: indefinite for 6.27 < t < 13.7 s
    # (sin > 5/6), positive definite on [0, 4]
    return Diagonal(Sinusoid([5.0, 5.0], [0.0, 6.0], np.pi / 20, [0.0, np.pi]))


def test_a_passed_check_is_remembered_only_for_its_horizon():
    K = _late_dip()
    check_spd_profile("K", K, t_end=4.0)
    check_spd_profile("K", K, t_end=4.0)  # remembered
    with pytest.raises(ValidationError, match="positive-definite"):
        check_spd_profile("K", K, t_end=10.0)
    with pytest.raises(ValidationError, match="positive-definite"):  # failures are not kept
        check_spd_profile("K", K, t_end=10.0)


def test_a_remembered_check_does_not_pass_a_different_profile_of_the_same_shape():
    good = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], np.pi))
    bad = Diagonal(Sinusoid([5.0, 5.0], [6.0, 4.0], np.pi))  # 5 - 6 < 0 at t = 1.5 s
    check_spd_profile("K", good, t_end=3.0)
    with pytest.raises(ValidationError, match="positive-definite"):
        check_spd_profile("K", bad, t_end=3.0)
