"""The loop compiled for one configuration (``simulate(..., specialize=True)``,
:mod:`tvic._static`) against the generic loop and the textbook RK4; and the devices it is
made of (static fields, stack scratch, fixed-shape views) on small functions."""
import numba as nb
import numpy as np
import pytest
from typing import NamedTuple

from reference_rk4 import rk4_continuous
from tvic import _static
from tvic.controllers import MRAC, Adaptation, ImpedanceTask, ModelBased
from tvic.errors import ValidationError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.profiles import Constant, MinimumJerk
from tvic.simulation import MAX_FIXED_SEGMENTS, Bounds, TaskRec, _task_token, simulate
from tvic.simulation.chain import (Chain, Delay, GaussianNoise, PacketDrop, Quantization,
                                   RateLimit, Saturation)

PLANT = Planar2R.paper()
SC = paper_scenario()


def _same(a, b):
    """Every logged signal equal to the last bit (NaN where NaN), and the same status."""
    assert (a.status, a.message) == (b.status, b.message)
    assert sorted(a.signals) == sorted(b.signals)
    for k in a.signals:
        np.testing.assert_array_equal(a.signals[k], b.signals[k], err_msg=k)


# --- the paper's configuration -----------------------------------------------------------
def test_paper_run_specialised_equals_generic_bit_for_bit():
    # with a progress callback the driver runs chunks (of 2048 steps, then longer), so the
    # stack state is copied back and picked up again between them
    ctrl = SC.mrac()
    seen = []
    g = SC.run(ctrl, horizon=5.0)
    s = SC.run(ctrl, horizon=5.0, specialize=True, progress=lambda k, n: seen.append(k))
    assert len(seen) >= 3 and seen[1] == 2048
    assert s.meta["specialized"] and not g.meta["specialized"]
    assert g.ok and s.meta["n_steps"] == 5000
    _same(g, s)
    # other values of the same configuration reuse its loop and still agree
    c2 = MRAC.paper(PLANT, Gamma=np.diag([10.0, 40.0, 160.0]), gamma=0.1)
    _same(SC.run(c2, horizon=1.0), SC.run(c2, horizon=1.0, specialize=True))


def test_specialised_run_stops_interrupts_thins_and_streams_like_the_generic_one():
    ctrl = SC.mrac()
    calls = []

    def progress(k, n):
        calls.append(k)
        if len(calls) == 2:
            raise KeyboardInterrupt

    r = SC.run(ctrl, horizon=5.0, progress=progress, specialize=True)
    full = SC.run(ctrl, horizon=5.0, specialize=True)
    assert r.status == "interrupted" and 0 < r.q.shape[0] < 5001
    np.testing.assert_array_equal(r.q, full.q[:r.q.shape[0]])  # the computed part is kept
    b = Bounds(q=1.0)  # q2 starts at -pi/4 and leaves [-1, 1] within 0.1 s
    _same(SC.run(ctrl, horizon=1.0, bounds=b), SC.run(ctrl, horizon=1.0, bounds=b,
                                                      specialize=True))
    assert SC.run(ctrl, horizon=1.0, bounds=b, specialize=True).status == "diverged"
    thin = SC.run(ctrl, horizon=5.0, log_every=7, specialize=True)
    np.testing.assert_array_equal(thin.q, full.q[::7])
    w = [("all", 0.0, float("inf")), ("late", 2.0, 5.0)]
    lean = SC.run(ctrl, horizon=5.0, keep_signals=False, windows=w, specialize=True)
    assert lean.meta["window_metrics"] == SC.run(ctrl, horizon=5.0, keep_signals=False,
                                                 windows=w).meta["window_metrics"]


def test_paper_run_specialised_matches_textbook_rk4():
    ctrl = SC.mrac()
    r = SC.run(ctrl, horizon=0.5, specialize=True)
    Q, TAU, X = rk4_continuous(PLANT, ctrl, SC.task, SC.load, 0.5, 1e-3,
                               SC.task.reference(0).qd, np.zeros(2), ctrl.initial_state())
    np.testing.assert_allclose(r.q, Q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.tau_a, TAU, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(r.rho_hat, X, rtol=0, atol=1e-10)


# --- every option the paper run leaves out -----------------------------------------------
def _robust_mrac():
    return MRAC(PLANT, 0.04, np.diag([20.0, 40.0, 80.0]), gain_rho=None, mass_floor=0.05,
                adaptation=Adaptation(projection="box", lower=[0.0, 0.0, 0.0],
                                      upper=[2.0, 1.0, 1.0], sigma=0.05, dead_zone=1e-3,
                                      step=2e-3),
                soft_start=0.05, force_compensation=True)


def _chain(max_burst=40):
    return Chain((GaussianNoise([1e-4, 2e-4], [1e-3, 5e-4], seed=7),
                  Quantization(1e-4, "difference"), Delay(2), RateLimit([2000.0, 1000.0]),
                  Saturation([40.0, 15.0]),
                  PacketDrop(0.1, bursts=((0.3, 0.33),), max_burst=max_burst, seed=3)))


def test_sampled_chain_and_robust_options_specialised_equal_generic():
    ctrl = _robust_mrac()
    kw = dict(horizon=1.0, control="sampled", control_period=2e-3, chain=_chain())
    g = SC.run(ctrl, **kw)
    s = SC.run(ctrl, specialize=True, **kw)
    assert g.ok, g.message
    _same(g, s)
    assert g.chain == s.chain
    # the options acted: every element counted, the box held
    assert all(g.chain[k]["count"] > 0 for k in g.chain), g.chain
    assert np.all(g.rho_hat <= np.array([2.0, 1.0, 1.0]) + 1e-12)


def test_drop_burst_stop_is_the_same_in_both_loops():
    ctrl = _robust_mrac()
    kw = dict(horizon=1.0, control="sampled", control_period=2e-3, chain=_chain(5))
    g = SC.run(ctrl, **kw)
    s = SC.run(ctrl, specialize=True, **kw)
    assert g.status == "failed" and "burst" in g.message
    _same(g, s)


def test_model_based_with_acceleration_feedback_specialised():
    """Also a trajectory of more segments than get a fixed shape (its arrays stay of
    run-time shape in the specialised loop) beside the paper's stiffness (fixed)."""
    ts = np.linspace(0.0, 0.5, MAX_FIXED_SEGMENTS + 3)
    qs = np.column_stack([np.pi / 4 + 0.3 * np.sin(7 * ts), -np.pi / 4 + 0.2 * np.cos(5 * ts)])
    traj = MinimumJerk(ts, qs)
    assert traj.signal.origins.size > MAX_FIXED_SEGMENTS
    ctrl = ModelBased(PLANT, PLANT.parameters(), H=np.diag([0.6, 0.3]), alpha=2.0)
    task = ImpedanceTask(traj, SC.task.stiffness, Constant(np.diag([3.0, 1.0])))
    T = TaskRec(traj.signal.arrays(), SC.task.stiffness.signal.arrays(),
                Constant(np.zeros((2, 2))).signal.arrays(), True,
                SC.load.signal.arrays(), Constant(np.zeros(3)).signal.arrays(), False)
    tok = _task_token(T)
    assert tok[0] is None and tok[3] is None and tok[6] is None
    K = SC.task.stiffness.signal.arrays()
    assert tok[1] == tuple(_static.View(tuple((0,) * d for d in a.shape)) for a in K)
    assert K.sins.shape[-1] == 5 and K.breaks.shape == (0,)
    g = simulate(PLANT, ctrl, task, SC.load, horizon=0.5)
    s = simulate(PLANT, ctrl, task, SC.load, horizon=0.5, specialize=True)
    _same(g, s)
    Q, TAU, _ = rk4_continuous(PLANT, ctrl, task, SC.load, 0.5, 1e-3, task.reference(0).qd,
                               np.zeros(2), ctrl.initial_state())
    np.testing.assert_allclose(s.q, Q, rtol=0, atol=1e-10)


def test_specialize_is_validated():
    with pytest.raises(ValidationError, match="specialize"):
        SC.run(SC.mrac(), horizon=0.01, specialize="yes")


# --- the devices ---------------------------------------------------------------------------
class _Rec(NamedTuple):
    a: np.ndarray
    b: np.ndarray
    flag: bool
    kind: int
    gain: float

    STATIC = ("flag", "kind")


class _Outer(NamedTuple):
    r: _Rec
    c: np.ndarray


@nb.njit(_nrt=False)
def _body(w):
    acc = 0.0
    for i in range(w.r.a.shape[0]):
        if _static.static(w.r.flag):
            w.c[i] += w.r.a[i] * w.r.b[i, i] * w.r.gain
        acc += w.r.b.shape[1]
    return acc + 100.0 * _static.static(w.r.kind)


@nb.njit(_nrt=False)
def _entry(w, tok):
    w2 = _static.on_entry(w, tok)
    v = _body(w2)
    _static.on_exit(w, w2, tok)
    return v


@nb.njit(_nrt=False)
def _viewed(r, tok, c):
    return _body(_Outer(_static.fixed(r, tok), c))


def _rec(flag=True, kind=2):
    return _Rec(np.arange(3.0), 2.0 * np.eye(3) + 1.0, flag, kind, 0.5)


@pytest.mark.parametrize("flag,kind", [(True, 2), (False, 0), (True, 5)])
def test_static_fields_read_the_same_encoded_and_plain(flag, kind):
    r = _rec(flag, kind)
    rs = _static.specialise_static(r)
    assert rs.flag == (0,) * int(flag) and rs.kind == (0,) * kind and rs.gain == 0.5
    assert rs.a is r.a  # the arrays are the caller's
    w1, w2 = _Outer(r, np.zeros(3)), _Outer(rs, np.zeros(3))
    # by hand: c_i += a_i * b_ii * gain when flag; 3 rows of b.shape[1] = 3; 100 kind
    expect_c = r.a * 3.0 * 0.5 if flag else np.zeros(3)
    assert _entry(w1, None) == _entry(w2, None) == 9.0 + 100.0 * kind
    np.testing.assert_array_equal(w1.c, expect_c)
    np.testing.assert_array_equal(w2.c, expect_c)
    assert _static.static(rs.kind) == kind and _static.static(r.kind) == kind


def test_stack_scratch_is_copied_back_and_views_keep_the_memory():
    r = _static.specialise_static(_rec())
    w = _Outer(r, np.array([1.0, 2.0, 3.0]))
    tok = (_static.token(r), _static.Stack(((0, 0, 0),)))
    assert tok[0][0] == _static.View(((0, 0, 0),))
    assert _entry(w, tok) == 209.0
    np.testing.assert_array_equal(w.c, [1.0, 3.5, 6.0])  # the stack copy came back
    c = np.zeros(3)
    assert _viewed(r, _static.view_any(r), c) == 209.0
    np.testing.assert_array_equal(c, [0.0, 1.5, 3.0])


@pytest.mark.parametrize("bad", [0.5, -1, 65, "x", np.array([0.2])])
def test_static_fields_refuse_what_is_not_a_small_flag(bad):
    with pytest.raises(TypeError, match="static field"):
        _static.specialise_static(_rec()._replace(kind=bad))


def test_tokens_leave_out_what_they_cannot_fix():
    big = np.zeros(_static.MAX_STACK_ITEMS + 1)
    r = _rec()._replace(a=big, b=np.zeros((3, 4))[:, ::2])  # too big, not contiguous
    assert _static.token(r, stack=("a",)) is None
    assert _static.token(_rec(), skip=("a", "b")) is None
    assert _static.token(_rec(), stack=("b",)) == (_static.View(((0, 0, 0),)),
                                                   _static.Stack(((0, 0, 0), (0, 0, 0))),
                                                   None, None, None)
    with pytest.raises(TypeError):
        _static.token(np.zeros(3))


# --- the log buffers -------------------------------------------------------------------------
def _base(a):
    while a.base is not None:
        a = a.base
    return a


def test_a_log_buffer_is_reused_only_when_nothing_references_it():
    ctrl = SC.mrac()
    r1 = SC.run(ctrl, horizon=0.2)
    q_view, q_copy = r1.q, r1.q.copy()
    b1 = id(_base(r1.q))
    del r1  # its signals still live on through q_view
    r2 = SC.run(ctrl, horizon=0.2)
    r3 = SC.run(ctrl, horizon=0.2)
    assert len({b1, id(_base(r2.q)), id(_base(r3.q))}) == 3
    np.testing.assert_array_equal(q_view, q_copy)  # later runs did not write into it
    b3 = id(_base(r3.q))
    del r3
    r4 = SC.run(ctrl, horizon=0.2)  # r3's buffer is free: written again, warm
    assert id(_base(r4.q)) == b3
    np.testing.assert_array_equal(r4.q, r2.q)  # and every row shown is this run's
    assert SC.run(ctrl, horizon=0.3).q.shape == (301, 2)  # another size: a new buffer
