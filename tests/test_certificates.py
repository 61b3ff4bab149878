"""Stability certificates (issue 4): hand-derived answers, independent references, validation.

Every expected number below is derived by hand in the comment next to it (or computed by an
independent brute-force reference in the test), never taken from the code under test.
"""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tvic.certificates import (CertificateReport, ConfigurationBox, StabilityWarning, certify,
                               check_varying_loop,
                               alpha_interval, check_mrac, check_mrac_controller,
                               check_schedule, check_theorem2_loop, lyapunov_monitor,
                               minimal_damping, plot_margins, repair_rate, simple_damping,
                               warn_theorem1)
from tvic.certificates._bnb import certified_min
from tvic.certificates._signals import bound_segment, eval_segment, segment_of
from tvic.errors import ArgumentTypeError, ValidationError
from tvic.models import Planar2R
from tvic.profiles import (Constant, Diagonal, MinimumJerk, Piecewise, PiecewiseLinear,
                           Sinusoid)

PI = np.pi
I1 = np.eye(1)


def diag1(p):
    return Diagonal(p)


def sin_K(k0, k1, w, phase=0.0):
    """Scalar K(t) = k0 + k1 sin(w t + phase) as a (1, 1) profile."""
    return Diagonal(Sinusoid([k0], [k1], w, [phase]))


# ------------------------------------------------------------------------ signal helpers
PROFILES = [
    Sinusoid([1.0, -2.0], [0.5, 3.0], [2.0, 7.0], [0.3, -1.0]),
    MinimumJerk([0.0, 0.7, 2.0], [[0.0, 1.0], [2.0, -1.0], [0.5, 0.5]]),
    PiecewiseLinear([0.0, 1.0, 1.5], [[0.0], [3.0], [-1.0]]),
    Piecewise((0.8,), (Sinusoid([1.0], [2.0], 5.0), MinimumJerk([0.8, 1.9], [[3.0], [0.0]]))),
]


@pytest.mark.parametrize("prof", PROFILES)
def test_segment_evaluation_matches_the_compiled_evaluator(prof):
    sig = prof.signal
    rng = np.random.default_rng(1)
    for t in rng.uniform(-0.5, 2.5, 40):
        seg = segment_of(sig, t)
        ref = sig.evaluate(t)
        for order in range(3):
            got = eval_segment(sig, seg, [t], order)[0].reshape(sig.shape)
            np.testing.assert_allclose(got, ref[order], rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("prof", PROFILES)
def test_derivative_bounds_hold_and_tighten(prof):
    sig = prof.signal
    rng = np.random.default_rng(2)
    edges = np.concatenate(([-1.0], sig.breaks, [3.0]))
    for _ in range(25):
        i = int(rng.integers(0, edges.size - 1))
        a = rng.uniform(edges[i], edges[i + 1])
        h = rng.uniform(0, edges[i + 1] - a)
        tt = np.linspace(a, a + h, 801)
        for order in range(3):
            true = np.max(np.abs(eval_segment(sig, i, tt, order)), axis=0)
            b = bound_segment(sig, i, [a], [a + h], order)[0]
            assert np.all(b >= true - 1e-9 * (1 + true))
    # tightness: on a tiny interval the bound is the local value (+ O(h))
    a = 0.37
    seg = segment_of(sig, a)
    v = np.abs(eval_segment(sig, seg, [a + 5e-7], 1)[0])
    b = bound_segment(sig, seg, [a], [a + 1e-6], 1)[0]
    assert np.all(b <= v + 1e-3)


def test_certified_min_brackets_a_known_minimum():
    # f = sin t on [0, 2 pi] with |f'| <= 1: inf = -1 at 3 pi / 2
    ev = lambda pid, t: (np.sin(t), np.ones_like(t))
    lip = lambda pid, ta, tb: np.ones_like(ta)
    r = certified_min([(0.0, 2 * PI)], ev, lip, n_init=7, tol=1e-6)
    assert r.complete and r.bounded
    assert r.lower <= -1.0 <= r.best <= -1.0 + 1e-6
    assert abs(r.t_best - 1.5 * PI) < 2e-3


# ------------------------------------------------------------------------ conditions (3)
def test_passing_schedule_hand_margins():
    # H = 2, K = 5 + 3 sin 2t, D = 4, alpha = 1 on [0, pi]:
    # (3a) min K + D - H = 2 + 4 - 2 = 4; (3b) D - H = 2;
    # (3c) 2K - K' = 10 + 6 sin 2t - 6 cos 2t >= 10 - 6 sqrt 2; Omega = max |6 cos 2t| = 6
    c = check_schedule(2 * I1, sin_K(5, 3, 2.0), [[4.0]], 1.0, (0, PI))
    assert c.passed and c.certified
    m = {k: c.condition(k) for k in ("3a", "3b", "3c")}
    assert m["3a"].margin == pytest.approx(4.0, abs=1e-5)
    assert m["3b"].margin == pytest.approx(2.0, abs=1e-12)
    assert m["3c"].margin == pytest.approx(10 - 6 * np.sqrt(2), abs=1e-5)
    assert m["3c"].lower_bound <= 10 - 6 * np.sqrt(2) + 1e-12
    assert m["3c"].lower_bound > 0
    # 10 + 6 sin 2t - 6 cos 2t is smallest where 2t = -pi/4 + 2 pi, t = 7 pi / 8
    assert m["3c"].worst_time == pytest.approx(7 * PI / 8, abs=1e-3)
    assert c.Omega == pytest.approx(6.0, abs=1e-6)
    assert c.Omega_bound >= 6.0
    assert all(r.passed for r in c.rows)


def test_fails_only_3a():
    # K = -3, D = 4.5 - 7 t, H = 1, alpha = 1 on [0, 0.4]:
    # (3a) K + D - H = 0.5 - 7t (min -2.3 at 0.4); (3b) D - H = 3.5 - 7t >= 0.7;
    # (3c) 2K - K' - D' = -6 + 7 = 1
    D = diag1(PiecewiseLinear([0.0, 0.4], [[4.5], [1.7]]))
    c = check_schedule(I1, [[-3.0]], D, 1.0, (0, 0.4))
    a, b, cc = (c.condition(k) for k in ("3a", "3b", "3c"))
    assert a.status == "fail" and a.margin == pytest.approx(-2.3, abs=1e-9)
    assert a.worst_time == pytest.approx(0.4)
    assert b.status == "pass" and b.margin == pytest.approx(0.7, abs=1e-6) and b.certified
    assert cc.status == "pass" and cc.margin == pytest.approx(1.0, abs=1e-9)
    assert not c.passed


def test_fails_only_3b():
    # K = 10, D: 2 -> 0.5 -> 2 piecewise linear (slopes -/+7.5), H = 1, alpha = 1:
    # (3b) D - 1 >= -0.5 at t = 0.5; (3a) 10 + D - 1 >= 9.5; (3c) 20 - D' >= 12.5
    D = diag1(PiecewiseLinear([0.3, 0.5, 0.7], [[2.0], [0.5], [2.0]]))
    c = check_schedule(I1, [[10.0]], D, 1.0, (0, 1))
    a, b, cc = (c.condition(k) for k in ("3a", "3b", "3c"))
    assert b.status == "fail" and b.margin == pytest.approx(-0.5) and b.worst_time == pytest.approx(0.5)
    assert a.status == "pass" and a.margin == pytest.approx(9.5)
    assert cc.status == "pass" and cc.margin == pytest.approx(12.5)


def test_fails_only_3c_and_passes_with_larger_alpha():
    # K = 5 + 4 sin(pi t), H = 1, D = 2, alpha = 0.1 on [0, 2]:
    # (3c) 0.2 K - K' = 1 + 0.8 sin - 4 pi cos >= 1 - sqrt(0.64 + 16 pi^2)
    K = sin_K(5, 4, PI)
    c = check_schedule(I1, K, [[2.0]], 0.1, (0, 2))
    assert c.condition("3c").status == "fail"
    assert c.condition("3c").margin == pytest.approx(1 - np.sqrt(0.64 + 16 * PI ** 2), abs=1e-5)
    assert c.condition("3a").passed and c.condition("3b").passed
    # alpha = 2.5, D = 3: (3c) 5 K - K' = 25 + 20 sin - 4 pi cos >= 25 - sqrt(400 + 16 pi^2) > 0
    c = check_schedule(I1, K, [[3.0]], 2.5, (0, 2))
    assert c.passed
    assert c.condition("3c").margin == pytest.approx(25 - np.sqrt(400 + 16 * PI ** 2), abs=1e-5)


def _narrow_dip():
    """D = 2 except on (0.5, 0.52], where 1.25 + 0.75 sin(w t + ph) dips to 0.5 at t = 0.51."""
    w = 2 * PI / 0.02
    ph = PI / 2 - w * 0.5
    return diag1(Piecewise((0.5, 0.52), (Constant([2.0]), Sinusoid([1.25], [0.75], w, ph),
                                         Constant([2.0]))))


def test_violation_only_between_samples_is_caught():
    D = _narrow_dip()
    coarse = np.linspace(0, 1, 51)  # spacing 0.02: every sample has D = 2
    assert min(D(t)[0, 0] for t in coarse) - 1.0 == pytest.approx(1.0)
    c = check_schedule(I1, [[200.0]], D, 1.0, (0, 1), n_samples=51)
    b = c.condition("3b")
    assert b.status == "fail" and b.certified
    assert b.margin == pytest.approx(-0.5, abs=1e-6)   # 0.5 - alpha H
    assert b.worst_time == pytest.approx(0.51, abs=1e-4)
    assert not c.passed


class _Opaque:
    """A schedule without derivative bounds (only evaluate), e.g. a user callback."""

    def __init__(self, prof):
        self.prof = prof

    def evaluate(self, t):
        return self.prof.evaluate(t)


def test_no_derivative_bound_refuses_to_certify():
    c = check_schedule(I1, [[200.0]], _Opaque(_narrow_dip()), 1.0, (0, 1), n_samples=50)
    b = c.condition("3b")
    # the samples miss the dip: the checker must not claim a pass
    assert b.status == "unknown" and not b.certified and not b.passed
    assert "no derivative bound" in b.note
    assert not c.passed


def test_upward_jump_of_stiffness_fails_the_rate_condition():
    up = diag1(Piecewise((1.0,), (Constant([5.0]), Constant([8.0]))))
    down = diag1(Piecewise((1.0,), (Constant([5.0]), Constant([3.0]))))
    c = check_schedule(I1, up, [[3.0]], 1.0, (0, 2))
    r = c.condition("3c")
    assert r.status == "fail" and r.margin == -np.inf and r.worst_time == 1.0
    assert r.where["jumps"][0]["lambda_max"] == pytest.approx(3.0)
    assert check_schedule(I1, down, [[3.0]], 1.0, (0, 2)).condition("3c").passed


def test_asymmetric_stiffness_is_flagged():
    K = np.array([[5.0, 1.0], [0.0, 5.0]])
    c = check_schedule(np.eye(2), K, 4 * np.eye(2), 1.0, (0, 1))
    s = c.condition("sym")
    assert s.status == "fail" and s.margin == pytest.approx(-0.5)  # ||skew|| = 1/2
    assert not c.passed


# ------------------------------------------------------------------------ alpha interval
def test_alpha_interval_scalar_hand_case():
    # H = 2, K = 5 + 3 sin 2t, D = 4 over a period:
    # (3b) alpha < D/H = 2; (3a) implied by (3b) and K > 0;
    # (3c) alpha > max k1 w cos / (2 (k0 + k1 sin)) = k1 w / (2 sqrt(k0^2 - k1^2)) = 0.75
    ai = alpha_interval(2 * I1, sin_K(5, 3, 2.0), [[4.0]], (0, PI))
    assert not ai.empty and ai.certified
    assert ai.lo == pytest.approx(0.75, abs=1e-6) and ai.hi == pytest.approx(2.0, abs=1e-9)
    assert ai.lo <= ai.inner[0] <= ai.inner[1] <= ai.hi
    assert ai.inner[0] - 0.75 < 1e-3 and 2.0 - ai.inner[1] < 1e-3
    assert ai.contains(1.0) is True
    assert ai.contains(0.7) is False and ai.contains(2.01) is False
    assert ai.binding_lo[0] == "3c" and ai.binding_hi[0] == "3b"
    # check_schedule picks alpha inside and passes
    c = check_schedule(2 * I1, sin_K(5, 3, 2.0), [[4.0]], None, (0, PI))
    assert c.passed and 0.75 < c.alpha < 2.0


def test_alpha_interval_empty_when_rate_needs_more_than_damping_allows():
    # K = 5 + 4 sin(pi t): (3c) needs alpha > 4 pi / (2 * 3) = 2.0944; D = 2, H = 1: alpha < 2
    ai = alpha_interval(I1, sin_K(5, 4, PI), [[2.0]], (0, 2))
    assert ai.empty and ai.inner is None and ai.contains(1.0) is False
    ai = alpha_interval(I1, sin_K(5, 4, PI), [[3.0]], (0, 2))
    assert ai.lo == pytest.approx(2 * PI / 3, abs=1e-6) and ai.hi == pytest.approx(3.0)
    c = check_schedule(I1, sin_K(5, 4, PI), [[2.0]], None, (0, 2))
    assert not c.passed and "no alpha" in c.notes[0]


# ------------------------------------------------------------------------ synthesis
def test_simple_damping_value_and_its_rate_limit():
    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    D = simple_damping(H, 1.5, 0.1)
    np.testing.assert_allclose(D(3.0), 1.5 * H + 0.1 * np.eye(2))
    # with constant K, (5) satisfies (3) for any alpha
    assert check_schedule(H, 4 * np.eye(2), D, 1.5, (0, 1)).passed
    # with the paper's K, (3c) reduces to K' - 2 alpha K < 0, whatever eps:
    # needs alpha > 4 pi / (2 sqrt(5^2 - 4^2)) = 2.0944 (joint 1 alone gives this bound)
    K = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], PI, [0.0, -PI / 2]))
    for eps in (0.01, 10.0):
        assert not check_schedule(np.eye(2), K, simple_damping(np.eye(2), 2.0, eps), 2.0, (0, 2)).passed
        assert check_schedule(np.eye(2), K, simple_damping(np.eye(2), 2.2, eps), 2.2, (0, 2)).passed


def test_minimal_damping_hand_solution():
    # H = 1, alpha = 1, K = 1 + 10 t on [0, 1]: l = 0, r = 2K - K' = 20 t - 8,
    # phi*(t) = sup_{s >= t} -int_t^s r = 10 (0.4 - t)^2 for t <= 0.4, 0 after.
    K = diag1(PiecewiseLinear([0.0, 1.0], [[1.0], [11.0]]))
    eps = eta = 1e-3
    md = minimal_damping(I1, K, 1.0, (0, 1), eps=eps, rate_margin=eta, n_grid=2000)
    exact = 10 * np.clip(0.4 - md.times, 0, None) ** 2
    h = 1.0 / 2000
    slack = eps + eta * 1.0 + 20 * h / 2 * 1.0 + 1e-9   # margins + grid (|r'| = 20)
    assert np.all(md.phi >= exact)                    # never below the minimum
    assert np.all(md.phi - exact <= slack)
    assert md.certificate.passed and md.certificate.certified
    # minimal: 10% less damping at the start breaks (3)
    t = md.times
    less = diag1(PiecewiseLinear(t, (1.0 + np.where(t < 0.4, 0.9, 1.0) * md.phi)[:, None]))
    assert not check_schedule(I1, K, less, 1.0, (0, 1)).passed


def test_minimal_damping_reduces_to_simple_damping_for_constant_stiffness():
    H = np.array([[2.0, 0.3], [0.3, 1.0]])
    md = minimal_damping(H, 3 * np.eye(2), 0.8, (0, 5), eps=0.05)
    np.testing.assert_allclose(md.phi, 0.05, atol=1e-12)
    np.testing.assert_allclose(md.damping(2.0), simple_damping(H, 0.8, 0.05)(2.0), atol=1e-12)
    assert md.certificate.passed


def test_minimal_damping_paper_stiffness_is_certified():
    # the paper's K(t) with alpha = 1 < 2.0944: constant damping cannot work, minimal can
    K = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], PI, [0.0, -PI / 2]))
    assert not check_schedule(np.eye(2), K, simple_damping(np.eye(2), 1.0, 0.1), 1.0, (0, 4)).passed
    md = minimal_damping(np.eye(2), K, 1.0, (0, 4), n_grid=1000)
    assert md.certificate.passed
    assert md.phi.max() > 0.1  # it has to exceed the simple choice somewhere


def test_repair_rate_hand_solution():
    # k: 1 until t = 1, rises to 11 at t = 1.1 (slope 100), then 11; alpha = 1, eta = 1e-3, D' = 0.
    # Greatest admissible minorant: k~ = eta/2 + (1 - eta/2) exp(2 (t - 1)) from t = 1 until it
    # reaches 11 at t* = 1 + ln((11 - eta/2) / (1 - eta/2)) / 2, then 11.
    eta = 1e-3
    K = diag1(PiecewiseLinear([0.0, 1.0, 1.1, 4.0], [[1.0], [1.0], [11.0], [11.0]]))
    assert not check_schedule(I1, K, [[5.0]], 1.0, (0, 4)).condition("3c").passed
    rep = repair_rate(K, 1.0, (0, 4), margin=eta, n_grid=8000)
    assert rep.changed and rep.rate.passed and rep.rate.certified
    t, k = rep.times, rep.values[:, 0]
    exact = lambda s: np.where(s <= 1, 1.0, np.minimum(11.0, eta / 2 + (1 - eta / 2) * np.exp(2 * (s - 1))))
    tstar = 1 + np.log((11 - eta / 2) / (1 - eta / 2)) / 2
    assert np.max(np.abs(k - exact(t))) < 0.02 * 11      # O(h) discretisation
    assert np.all(k <= rep.requested[:, 0] + 1e-12)      # never stiffer than requested
    assert rep.stiffness(1.5)[0, 0] == pytest.approx(exact(1.5), rel=2e-3)
    assert abs(t[np.argmax(k >= 11 - 1e-9)] - tstar) < 2e-3
    # nothing larger is admissible: raising one node of the lagging part breaks (3c)
    i = int(np.searchsorted(t, 1.5))
    k2 = k.copy(); k2[i] *= 1.01
    bumped = diag1(PiecewiseLinear(t, k2[:, None]))
    assert not check_schedule(I1, bumped, [[5.0]], 1.0, (0, 4)).condition("3c").passed


def test_repair_rate_keeps_an_admissible_schedule():
    K = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], PI, [0.0, -PI / 2]))
    rep = repair_rate(K, 2.5, (0, 2), n_grid=2000)    # 2.5 > 2.0944: already admissible
    assert not rep.changed
    np.testing.assert_allclose(rep.values, rep.requested, atol=1e-12)
    rep = repair_rate(K, 1.0, (0, 2), n_grid=2000)
    assert rep.changed and rep.rate.passed and np.all(rep.max_reduction > 0)


def test_repair_rate_uses_the_damping_rate():
    # D' = +1 reduces the admissible rate: k~' <= 2 alpha k~ - alpha - eta
    K = diag1(PiecewiseLinear([0.0, 1.0], [[1.0], [3.0]]))   # slope 2 = 2 alpha k(0)
    D = diag1(PiecewiseLinear([0.0, 1.0], [[5.0], [6.0]]))
    assert not check_schedule(I1, K, D, 1.0, (0, 1)).condition("3c").passed
    rep = repair_rate(K, 1.0, (0, 1), D=D, margin=1e-3)
    assert rep.changed and rep.rate.passed
    assert check_schedule(I1, rep.stiffness, D, 1.0, (0, 1)).condition("3c").passed


def test_repair_rate_refuses_non_diagonal():
    with pytest.raises(ValidationError):
        repair_rate(np.array([[2.0, 0.1], [0.1, 2.0]]), 1.0, (0, 1))


# ------------------------------------------------------------------------ MRAC
@pytest.fixture(scope="module")
def paper():
    from tvic.paper import paper_scenario

    return paper_scenario()


def _kd_reference(model, K, q, dq, gamma):
    """Independent K_D margin: the MRAC controller's own diagnostic (the law kernel, the one
    implementation of (27)), through the public controller interface."""
    from tvic.controllers import MRAC, Reference

    ctrl = MRAC.paper(model, gamma=gamma)
    z = np.zeros(model.n_dof)
    ref = Reference(q, dq, z, np.ascontiguousarray(K), np.zeros_like(K), None)
    return float(ctrl(0.0, q, dq, ref, np.zeros(model.n_params)).kd_min_eig)


def test_kd_margin_matches_the_law_kernel():
    model = Planar2R.paper()
    rng = np.random.default_rng(3)
    m = 25
    t = np.arange(m) * 0.1
    q = rng.uniform(-3, 3, (m, 2)); dq = rng.uniform(-4, 4, (m, 2))
    K = np.stack([np.diag(rng.uniform(0.5, 9, 2)) for _ in range(m)])
    c = check_mrac(model, np.eye(2), 0.04, 80.0, along={"t": t, "q": q, "dq": dq, "K": K})
    ref = [_kd_reference(model, K[k], q[k], dq[k], 0.04) for k in range(m)]
    np.testing.assert_allclose(c.condition("kd").values, ref, rtol=1e-10, atol=1e-9)


def test_paper_selection_violates_theorem1_in_the_first_6_s(paper):
    model, task = paper.plant, paper.task
    with pytest.warns(StabilityWarning, match="not positive definite"):
        c = warn_theorem1(model, task, 0.04, 80.0, t_span=(0, 6))
    kd = c.condition("kd")
    assert kd.status == "fail"
    # independent brute force on a 1 ms grid with the public model API
    ts = np.linspace(0, 6, 6001)
    ref = []
    for t in ts:
        r = task.reference(t)
        A = r.K @ model.mass_matrix(r.qd) / 0.04 - model.coriolis(r.qd, r.dqd)
        ref.append(np.linalg.eigvalsh(0.5 * (A + A.T))[0])
    ref = np.array(ref)
    assert kd.margin <= ref.min() + 1e-12
    assert kd.margin == pytest.approx(ref.min(), abs=5e-3)
    # K(t) has period 2 s and q_d(t) period 1 s: the worst instant repeats every 2 s
    assert ts[np.argmin(ref)] % 2 == pytest.approx(kd.worst_time % 2, abs=2e-3)
    assert kd.where["negative_fraction"] == pytest.approx(np.mean(ref <= 0), abs=2e-3)
    assert c.condition("continuity").status == "pass"      # the jump at 6 s is at the end
    c = check_mrac(model, task, 0.04, 80.0, t_span=(0, 7))
    assert c.condition("continuity").status == "fail"
    assert c.condition("continuity").worst_time == 6.0      # q_d' jumps at t = 6 s
    assert c.condition("Gamma").passed and c.condition("lambda").passed


def test_isotropic_stiffness_at_rest_satisfies_theorem1():
    # K = k I, q_d constant: K_D = k M / gamma (C = 0 at rest): margin k lambda_min(M) / gamma
    from tvic.controllers import ImpedanceTask

    model = Planar2R.paper()
    q0 = np.array([0.3, 1.1])
    task = ImpedanceTask(Constant(q0), 5 * np.eye(2))
    r1, r2, r3 = model.parameters()
    c2 = np.cos(q0[1])
    m11, m12, m22 = r1 + 2 * r3 * c2, r2 + r3 * c2, r2
    lam = 0.5 * (m11 + m22) - np.sqrt(0.25 * (m11 - m22) ** 2 + m12 ** 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        c = warn_theorem1(model, task, 0.04, 80.0, t_span=(0, 1))
    assert c.passed
    assert c.condition("kd").margin == pytest.approx(5 * lam / 0.04, rel=1e-12)
    assert c.condition("lambda").margin == pytest.approx(0.04 / (m11 + m22 - lam), rel=1e-12)


def test_box_minimum_is_at_a_velocity_vertex_and_certified_in_time():
    model = Planar2R.paper()
    q = np.array([0.2, -0.9])
    box = ConfigurationBox(q, q, [-2.0, -3.0], [2.0, 3.0])
    K = 3 * np.eye(2)
    c = check_mrac(model, K, 0.04, 80.0, along=box, t_span=(0, 1))
    kd = c.condition("kd")
    # dense brute force over the velocity box (reference)
    g1, g2 = np.meshgrid(np.linspace(-2, 2, 41), np.linspace(-3, 3, 41))
    vals = []
    for v in np.stack([g1.ravel(), g2.ravel()], 1):
        A = K @ model.mass_matrix(q) / 0.04 - model.coriolis(q, v)
        vals.append(np.linalg.eigvalsh(0.5 * (A + A.T))[0])
    assert kd.margin == pytest.approx(min(vals), abs=1e-9)   # the grid contains the vertices
    assert np.all(np.isin(np.abs(kd.where["dq"]), [2.0, 3.0]))
    # time-varying K at one configuration, dq = 0: certified bracket vs a fine reference
    Kt = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], PI, [0.0, -PI / 2]))
    box0 = ConfigurationBox(q, q, [0.0, 0.0], [0.0, 0.0])
    c = check_mrac(model, Kt, 0.04, 80.0, along=box0, t_span=(0, 2))
    kd = c.condition("kd")
    ts = np.linspace(0, 2, 20001)
    M = model.mass_matrix(q)
    ref = min(np.linalg.eigvalsh(0.5 * (Kt(t) @ M + (Kt(t) @ M).T) / 0.04)[0] for t in ts)
    # both the reference grid and the certificate's best sample are upper bounds of the
    # infimum; the certified lower bound is below both, and the bracket is tight
    assert kd.lower_bound <= min(ref, kd.margin) + 1e-12
    assert abs(kd.margin - ref) < 1e-6 * abs(ref)
    assert kd.margin - kd.lower_bound < 1e-5 * abs(ref)


def test_logged_run_matches_logged_kd_and_monitor_explains_rises(paper):
    res = paper.run(paper.mrac(), horizon=2.0)
    c = check_mrac_controller(paper.mrac(), paper.task, along=res)
    np.testing.assert_allclose(c.condition("kd").values, res.signals["kd_min_eig"], atol=1e-9)
    mon = lyapunov_monitor(res)
    assert mon.n_rises > 0 and not mon.passed          # V rises early in the paper's run
    assert mon.n_unexplained == 0                       # ... only where K_D is indefinite
    assert all(e.kd_min <= 0 for e in mon.episodes)


# ------------------------------------------------------------------------ Theorem 2 loop
def test_theorem2_loop_isotropic_at_rest_hand_margins():
    # K = k I, q constant (M' = 0), alpha = k / gamma: D = gamma I + k M / gamma (symmetric),
    # (3a*) K + alpha D - alpha^2 M = 2 k I; (3b*) D - alpha M = gamma I; (3c*) 2 alpha K = 2k^2/gamma I;
    # rate LMI: blockdiag(alpha k I, gamma I) -> min(k^2/gamma, gamma) = gamma
    from tvic.controllers import ImpedanceTask

    model = Planar2R.paper()
    k, g = 5.0, 0.04
    task = ImpedanceTask(Constant([0.3, 1.1]), k * np.eye(2))
    c = check_theorem2_loop(model, task, g, alpha=k / g, t_span=(0, 1), n_samples=11)
    got = {r.key: r.margin for r in c.conditions}
    assert got["3a*"] == pytest.approx(2 * k, rel=1e-9)
    assert got["3b*"] == pytest.approx(g, rel=1e-9)
    assert got["3c*"] == pytest.approx(2 * k * k / g, rel=1e-9)
    assert got["rate"] == pytest.approx(g, rel=1e-9)
    assert c.passed


def test_theorem2_loop_paper_damping_is_not_symmetric_nor_positive(paper):
    c = check_theorem2_loop(paper.plant, paper.task, 0.04, t_span=(0, 2), n_samples=2001)
    assert c.condition("sym").status == "fail"
    assert c.condition("3b*").status == "fail"
    # sym(D) = gamma I + sym(K M)/gamma is indefinite: no alpha makes D - alpha M > 0
    ts = np.linspace(0, 2, 2001)
    lam = []
    for t in ts:
        r = paper.task.reference(t)
        D = 0.04 * np.eye(2) + r.K @ paper.plant.mass_matrix(r.qd) / 0.04
        lam.append(np.linalg.eigvalsh(0.5 * (D + D.T))[0])
    assert min(lam) < 0


# ------------------------------------------------------------------------ monitor, report
def _synthetic_run():
    t = np.arange(11.0)
    V = np.array([10, 9, 8, 7, 8, 7, 6, 9, 5, 9, 4], dtype=float)
    te = np.zeros((11, 2))
    te[7] = [1.0, 0.0]                   # load at t = 7: steps 6->7 and 7->8 skipped
    kd = np.ones(11)
    kd[4] = -1.0                         # K_D indefinite at t = 4
    return {"t": t, "V": V, "tau_e": te, "kd_min_eig": kd, "breakpoints": [8.5]}


def test_monitor_flags_exactly_the_hand_placed_rise():
    run = _synthetic_run()
    mon = lyapunov_monitor(run)
    # rises: 3->4 (+1, checked), 6->7 (+3, load), 8->9 (+4, breakpoint 8.5)
    assert mon.n_rises == 1
    assert mon.t_left[0] == 3.0 and mon.rise[0] == 1.0 and mon.explained[0]
    assert mon.n_load == 2 and mon.n_breakpoint == 1 and mon.n_checked == 7
    assert not mon.passed and mon.n_unexplained == 0
    run["kd_min_eig"] = np.ones(11)
    mon = lyapunov_monitor(run)
    assert mon.n_unexplained == 1 and not mon.rows[1].passed
    run["V"] = np.arange(11.0)[::-1]
    assert lyapunov_monitor(run).passed


def test_report_table_json_and_plot(tmp_path):
    import matplotlib

    backend = matplotlib.get_backend()
    a = check_schedule(2 * I1, sin_K(5, 3, 2.0), [[4.0]], 1.0, (0, PI))
    b = check_schedule(I1, [[200.0]], _narrow_dip(), 1.0, (0, 1))
    mon = lyapunov_monitor(_synthetic_run())
    rep = CertificateReport.of(a, b, mon, labels=["good", "dip", "monitor"])
    assert len(rep.rows) == len(a.rows) + len(b.rows) + len(mon.rows)
    assert not rep.passed and CertificateReport.of(a).passed
    d = json.loads(rep.to_json())
    assert d["passed"] is False
    assert [r["name"] for r in d["rows"]][0].startswith("good: (3a)")
    assert "FAIL" in rep.format_table()
    out = plot_margins(rep, tmp_path / "m.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.get_backend() == backend


# ------------------------------------------------------------------------ validation
H_BAD = st.sampled_from([
    np.array([[1.0, 0.0], [0.0, -1.0]]),          # not positive definite
    np.array([[1.0, 2.0], [0.0, 1.0]]),           # not symmetric
    np.array([[np.nan, 0.0], [0.0, 1.0]]),        # NaN
    np.ones((2, 3)),                              # not square
    np.ones(2),                                   # not a matrix
    np.eye(3),                                    # wrong size for K, D
])
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(H=H_BAD)
def test_bad_H_is_a_validation_error(H):
    for f in (lambda: check_schedule(H, np.eye(2), np.eye(2), 1.0, (0, 1)),
              lambda: alpha_interval(H, np.eye(2), np.eye(2), (0, 1)),
              lambda: minimal_damping(H, np.eye(2), 1.0, (0, 1)),
              lambda: simple_damping(H if H.shape != (3, 3) else np.eye(3) * np.nan, 1.0, 0.1)):
        with pytest.raises(ValidationError):
            f()


@FAST
@given(alpha=st.one_of(st.floats(max_value=0.0), st.just(float("nan")), st.just(float("inf"))),
       span=st.sampled_from([(1.0, 0.0), (0.0, 0.0), (0.0, float("nan")), (0.0,), None, "ab"]))
def test_bad_alpha_and_span(alpha, span):
    with pytest.raises(ValidationError):
        check_schedule(np.eye(1), [[1.0]], [[2.0]], alpha, (0, 1))
    with pytest.raises((ValidationError, ArgumentTypeError)):  # "ab": a wrong type
        check_schedule(np.eye(1), [[1.0]], [[2.0]], 1.0, span)
    with pytest.raises(ValidationError):
        simple_damping(np.eye(1), alpha, 0.1)
    with pytest.raises(ValidationError):
        repair_rate(np.eye(1), alpha, (0, 1))


@FAST
@given(K=st.sampled_from([np.ones((2, 3)), np.full((2, 2), np.nan), np.eye(3),
                          Diagonal(Sinusoid([1.0, 2.0, 3.0], [0.1] * 3, 1.0))]))
def test_bad_K_or_D_shape(K):
    with pytest.raises(ValidationError):
        check_schedule(np.eye(2), K, np.eye(2), 1.0, (0, 1))
    with pytest.raises(ValidationError):
        check_schedule(np.eye(2), np.eye(2), K, 1.0, (0, 1))


@FAST
@given(gamma=st.one_of(st.floats(max_value=0.0), st.just(float("nan"))),
       Gamma=st.sampled_from([np.ones((2, 2)), np.full((3, 3), np.nan), "x"]))
def test_bad_mrac_inputs(gamma, Gamma):
    model = Planar2R.paper()
    with pytest.raises(ValidationError):
        check_mrac(model, np.eye(2), gamma, 80.0, along=_box(), t_span=(0, 1))
    with pytest.raises((ValidationError, TypeError)):
        check_mrac(model, np.eye(2), 0.04, Gamma, along=_box(), t_span=(0, 1))


def _box():
    return ConfigurationBox([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])


def test_mrac_rejects_misuse():
    model = Planar2R.paper()
    with pytest.raises(ValidationError):          # a bare stiffness has no trajectory
        check_mrac(model, np.eye(2), 0.04, 80.0, t_span=(0, 1))
    with pytest.raises(ValidationError):          # the estimate is unknown offline
        check_mrac(model, np.eye(2), 0.04, 80.0, "estimate", along=_box(), t_span=(0, 1))
    with pytest.raises(ValidationError):
        check_mrac(model, np.eye(3), 0.04, 80.0, along=_box(), t_span=(0, 1))
    with pytest.raises(ValidationError):
        ConfigurationBox([0.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    # a non-positive-definite Gamma is a failed condition, not an input error
    c = check_mrac(model, np.eye(2), 0.04, -np.eye(3), along=_box(), t_span=(0, 1))
    assert c.condition("Gamma").status == "fail"


@FAST
@given(bad=st.sampled_from(["nan_V", "short", "unsorted", "shape"]))
def test_bad_monitor_inputs(bad):
    run = _synthetic_run()
    if bad == "nan_V":
        run["V"] = run["V"].copy(); run["V"][3] = np.nan
    elif bad == "short":
        run = {"t": [0.0], "V": [1.0]}
    elif bad == "unsorted":
        run["t"] = run["t"][::-1].copy()
    else:
        run["V"] = run["V"][:5]
    with pytest.raises(ValidationError):
        lyapunov_monitor(run)


# ------------------------------------------------------------------------ dispatch
def test_varying_loop_at_rest_equals_the_constant_inertia_check():
    # at a fixed configuration H = M(q0) is constant: the varying-loop rows must equal the
    # certified constant-H check (an independent code path), and the rate row is
    # min(alpha k, lambda_min(D - alpha M)) (block-diagonal V' matrix, K' = D' = M' = 0)
    from tvic.controllers import ImpedanceTask

    model = Planar2R.paper()
    q0 = np.array([0.4, -0.7])
    M0 = model.mass_matrix(q0)
    k, d, a = 6.0, 4.0, 1.3
    task = ImpedanceTask(Constant(q0), k * np.eye(2), d * np.eye(2))
    c = check_varying_loop(model, task, a, t_span=(0, 1), n_samples=11)
    ref = check_schedule(M0, k * np.eye(2), d * np.eye(2), a, (0, 1))
    for key in ("3a", "3b", "3c"):
        assert c.condition(key + "*").margin == pytest.approx(ref.condition(key).margin, rel=1e-12)
    lam = np.linalg.eigvalsh(d * np.eye(2) - a * M0)[0]
    assert c.condition("rate").margin == pytest.approx(min(a * k, lam), rel=1e-12)


def test_certify_dispatches_per_controller(paper):
    from tvic.controllers import ImpedanceTask, ModelBased

    rep = certify(paper.mrac(), paper.task, t_span=(0, 2), n_samples=2001)
    names = [r.name for r in rep.rows]
    assert any(n.startswith("Theorem 1 along q_d (sampled): K_D") for n in names)
    assert any(n.startswith("Lemma 1 as stated, for (31)-(32)") for n in names)
    # Lemma 1 as stated does not decide (D of (32) is not symmetric); Theorem 1 over the box
    # does (the controller adapts) and fails for the paper's K(t)
    assert all(not r.gate for r in rep.rows if r.name.startswith("Lemma 1 as stated"))
    kd = [r for r in rep.rows if r.name.startswith("MRAC over the box: Theorem 1") and r.gate]
    assert kd and kd[0].status == "fail" and kd[0].margin < 0
    assert not rep.passed
    # model-based law with constant H = I, D = 4 I, K = 5 + 3 sin 2t on both joints:
    # (3) holds for alpha in (0.75, 4) (hand: see test_alpha_interval_scalar_hand_case with H = 1)
    model = paper.plant
    ctrl = ModelBased(model, model.parameters(), H=np.eye(2))
    task = ImpedanceTask(Constant([0.0, 0.0]), Diagonal(Sinusoid([5.0, 5.0], [3.0, 3.0], 2.0)),
                         4 * np.eye(2))
    rep = certify(ctrl, task, t_span=(0, PI))
    assert rep.passed and all(r.certified for r in rep.rows)
    alpha = rep.certificates[0][1].alpha
    assert 0.75 < alpha < 4.0
    assert not certify(ctrl, task, t_span=(0, PI), alpha=0.5).passed   # below 0.75


def test_dispatch_and_loop_validation(paper):
    with pytest.raises(ValidationError):
        certify("not a controller", paper.task, t_span=(0, 1))
    with pytest.raises(ValidationError):
        certify(paper.mrac(), paper.task.stiffness, t_span=(0, 1))
    with pytest.raises(ValidationError):
        certify(paper.mrac(), paper.task, t_span=(1, 0))
    with pytest.raises(ValidationError):
        check_varying_loop(paper.plant, paper.task, 1.0, t_span=(0, 1))  # no damping given
    with pytest.raises(ValidationError):
        check_varying_loop(paper.plant, paper.task, 1.0, damping_gamma=0.04, H=-np.eye(2),
                           t_span=(0, 1))
    with pytest.raises(ValidationError):
        check_theorem2_loop(paper.plant, paper.task, float("nan"), t_span=(0, 1))


def test_paper_report_short_horizon():
    from tvic.certificates.paper import paper_report

    rep = paper_report(horizon=2.0, run=False, box_span=0.5)
    d = json.loads(rep.to_json())
    assert d["passed"] is False
    failing = {r["name"].split(":")[0] for r in d["rows"] if not r["passed"]}
    assert "MRAC along q_d, [0, 6] s" in failing and "(3) for the loop (31)-(32)" in failing
    assert "(3) for K(t) with (5), H = I, alpha = 2.2" not in failing
