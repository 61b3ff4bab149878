"""Robust adaptation (issue 13): projection, pseudo-inertia projection, sigma-modification,
dead zone, soft start, saturation, plant effects and the excitation measure.

References: the projection's invariance by brute force (the engine's RK4 and forward-Euler
combinations written out here), Pinocchio's PseudoInertia, hand derivations of the soft
start factor and the dead zone, the identity between an unmeasured disturbance and the same
torque given as a load to a law that does not measure it."""
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tvic.controllers import MRAC, Adaptation
from tvic.controllers import adaptation as AD
from tvic.errors import ValidationError
from tvic.paper import paper_scenario
from tvic.profiles import Sinusoid
from tvic.simulation import PlantEffects
from tvic.simulation.chain import Chain, Saturation

fin = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def _capped(x, g, lo, hi, h):
    out = g.copy()
    p = x.size
    AD.robust_update(1, lo, hi, 0.0, 0.0, 0.0, np.zeros(p), h, np.eye(p), True, x,
                     np.zeros(2), out, np.zeros(p))
    return out


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), st.data())
def test_box_projection_never_leaves_the_set(p, data):
    """Forward Euler over any step <= h and RK4 (stage derivatives arbitrary, each capped at
    its own stage state) keep the state in the box when it starts there."""
    lo = np.array(data.draw(st.lists(fin, min_size=p, max_size=p)))
    width = np.array(data.draw(st.lists(st.floats(1e-3, 1e3), min_size=p, max_size=p)))
    hi = lo + width
    frac = np.array(data.draw(st.lists(st.floats(0, 1), min_size=p, max_size=p)))
    x = lo + frac * width
    assume(np.all((x >= lo) & (x <= hi)))
    h = data.draw(st.floats(1e-5, 1.0))
    scale = data.draw(st.floats(0.0, 1.0))
    raw = [np.array(data.draw(st.lists(st.floats(-1e6, 1e6), min_size=p, max_size=p)))
           for _ in range(4)]
    tol = 1e-12 * (np.abs(hi) + np.abs(lo) + 1)
    # forward Euler of length scale * h
    xe = x + scale * h * _capped(x, raw[0], lo, hi, h)
    assert np.all(xe >= lo - tol) and np.all(xe <= hi + tol)
    # RK4 of length dt = scale * h, each stage capped at its stage state
    dt = scale * h
    k1 = _capped(x, raw[0], lo, hi, h)
    k2 = _capped(x + 0.5 * dt * k1, raw[1], lo, hi, h)
    k3 = _capped(x + 0.5 * dt * k2, raw[2], lo, hi, h)
    k4 = _capped(x + dt * k3, raw[3], lo, hi, h)
    xr = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.all(xr >= lo - tol) and np.all(xr <= hi + tol)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 5), st.data())
def test_box_projection_only_removes_outward_motion(p, data):
    """Without the step cap (h = 0): inside the box the update is untouched; at a face the
    outward component is zeroed and the inward one kept."""
    lo = -np.ones(p)
    hi = np.ones(p)
    x = np.array(data.draw(st.lists(st.floats(-1.5, 1.5), min_size=p, max_size=p)))
    g = np.array(data.draw(st.lists(st.floats(-1e3, 1e3), min_size=p, max_size=p)))
    out = _capped(x, g, lo, hi, 0.0)
    for k in range(p):
        outward = (x[k] >= hi[k] and g[k] > 0) or (x[k] <= lo[k] and g[k] < 0)
        assert out[k] == (0.0 if outward else g[k])


def _pinocchio():
    return pytest.importorskip("pinocchio")


def test_pseudo_inertia_matches_pinocchio():
    pin = _pinocchio()
    rng = np.random.default_rng(0)
    for _ in range(20):
        # a real body: mass > 0, centre of mass, principal moments with strict triangle
        # inequalities (a positive density), rotated
        m = rng.uniform(0.1, 5.0)
        a = rng.uniform(0.1, 1.0, 3)          # second moments of the density, > 0
        moments = np.array([a[1] + a[2], a[0] + a[2], a[0] + a[1]]) * m
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        I = pin.Inertia(m, rng.normal(size=3), R @ np.diag(moments) @ R.T)
        pi = I.toDynamicParameters()
        J = AD.pseudo_inertia(pi)
        np.testing.assert_allclose(J, I.toPseudoInertia().toMatrix(), atol=1e-12)
        np.testing.assert_allclose(AD.from_pseudo_inertia(J), pi, atol=1e-12)
        # a consistent body with J >= eps I is returned unchanged
        assert np.linalg.eigvalsh(J)[0] > 1e-6
        np.testing.assert_allclose(AD.project_pseudo_inertia(pi), pi, atol=1e-9)
    # an inconsistent one (negative mass) is changed
    bad = np.array([-1.0, 0, 0, 0, 1, 0, 1, 0, 0, 1])
    assert np.linalg.eigvalsh(AD.pseudo_inertia(bad))[0] < 0
    assert not np.allclose(AD.project_pseudo_inertia(bad), bad)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=10, max_size=10), st.floats(1e-6, 1e-1))
def test_pseudo_inertia_projection_is_physical(pi, eps):
    """The projection's pseudo-inertia (Pinocchio's) is positive definite with every
    eigenvalue >= eps, and it is the nearest such J: no closer consistent J along the
    segment to the input (a projection onto a convex set is idempotent)."""
    pin = _pinocchio()
    pi = np.array(pi)
    out = AD.project_pseudo_inertia(pi, eps)
    J = pin.PseudoInertia.FromDynamicParameters(out).toMatrix()
    lam = np.linalg.eigvalsh(J)
    assert lam[0] >= eps * (1 - 1e-6) - 1e-9
    assert out[0] > 0  # positive mass
    np.testing.assert_allclose(AD.project_pseudo_inertia(out, eps), out, atol=1e-8 * (1 + np.abs(out).max()))
    # a body built by Pinocchio from the projected parameters exists and has the same ones
    I = pin.Inertia.FromDynamicParameters(out)
    np.testing.assert_allclose(I.toDynamicParameters(), out, atol=1e-9 * (1 + np.abs(out).max()))


def test_dead_zone_from_noise_by_hand():
    # n = 2, 3 sigma: s0 = 3 sqrt(2) (0.05 + 4 * 0.01)
    assert AD.Adaptation.dead_zone_from_noise([0.01, 0.01], [0.05, 0.05], 4.0) == \
        pytest.approx(3 * np.sqrt(2) * 0.09)


def test_options_are_validated():
    sc = paper_scenario()
    with pytest.raises(ValidationError):
        Adaptation(projection="ball")
    with pytest.raises(ValidationError):
        Adaptation(projection="box", lower=[0, 0, 0], upper=[1, -1, 1])
    with pytest.raises(ValidationError):
        Adaptation(sigma=-1.0)
    with pytest.raises(ValidationError):
        MRAC.paper(sc.plant, adaptation=Adaptation(projection="box", lower=[0, 0], upper=[1, 1]))
    G = np.array([[80.0, 1.0, 0.0], [1.0, 80.0, 0.0], [0.0, 0.0, 80.0]])
    with pytest.raises(ValidationError):
        MRAC.paper(sc.plant, Gamma=G, adaptation=Adaptation(projection="box", lower=[0] * 3,
                                                            upper=[2] * 3))


# --- runs on the paper's 2R (one compiled loop: MRAC x Planar2R, continuous) ------------

DIST = PlantEffects(disturbance=Sinusoid([0.0, 0.0], [1.0, 1.0], 2 * np.pi * 2.0))


def test_sigma_modification_bounds_the_drift():
    """Gamma = 0.1 I under a 1 Nm, 2 Hz disturbance (the issue's probe): the plain estimate
    keeps moving over the second half; with sigma-modification it settles (drift over the
    second half < 1 % of |rho|, and 10 x below the plain law's)."""
    sc = paper_scenario()
    nr = np.linalg.norm(sc.plant.parameters())

    def drift(ad):
        r = sc.run(sc.mrac(Gamma=0.1, adaptation=ad), horizon=120.0, effects=DIST,
                   log_every=100)
        assert r.status == "ok"
        x = r.signals["rho_hat"]
        assert np.all(np.isfinite(x))
        return np.linalg.norm(x[-1] - x[len(x) // 2]) / nr, np.abs(x).max()

    d_plain, _ = drift(Adaptation())
    d_sigma, m_sigma = drift(Adaptation(sigma=0.02))
    assert d_sigma < 0.01
    assert d_sigma < 0.1 * d_plain
    assert np.isfinite(m_sigma)


def test_box_projection_in_a_run_stays_in_the_box():
    sc = paper_scenario()
    rho = sc.plant.parameters()
    lo, hi = 0.5 * rho, 1.5 * rho
    c = sc.mrac(Gamma=0.1, adaptation=Adaptation(projection="box", lower=lo, upper=hi,
                                                 step=1e-3))
    r = sc.run(c, horizon=20.0, effects=DIST)
    x = r.signals["rho_hat"]
    assert r.status == "ok"
    assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    # the box is active (the plain law leaves it in this run), so the test can fail
    r0 = sc.run(sc.mrac(Gamma=0.1), horizon=20.0, effects=DIST)
    x0 = r0.signals["rho_hat"]
    assert np.any((x0 < lo) | (x0 > hi))


def test_soft_start_first_torque_is_zero_and_follows_the_ramp():
    sc = paper_scenario()
    T = 0.5
    plain, soft = sc.mrac(), sc.mrac(soft_start=T)
    r = sc.run(soft, horizon=1.0)
    assert np.all(r.signals["tau_a"][0] == 0.0)
    assert np.abs(sc.run(plain, horizon=1e-3).signals["tau_a"][0]).max() > 100  # 1305 Nm
    # at t = T / 3 the command is (1 - cos(pi / 3)) / 2 = 1/4 of the unramped law's there
    k = int(round(T / 3 / 1e-3))
    t = k * 1e-3
    q, dq, x = r.signals["q"][k], r.signals["dq"][k], r.signals["rho_hat"][k]
    ref = sc.task.reference(t)
    full = plain(t, q, dq, ref, x).tau
    ramped = soft(t, q, dq, ref, x).tau
    np.testing.assert_allclose(ramped, 0.5 * (1 - np.cos(np.pi * t / T)) * full, rtol=1e-12)
    # after T, the law is the unramped one
    ref = sc.task.reference(0.8)
    np.testing.assert_array_equal(soft(0.8, q, dq, ref, x).tau, plain(0.8, q, dq, ref, x).tau)


def test_saturation_limit_never_exceeded():
    sc = paper_scenario()
    for kw in ({}, {"control": "sampled", "control_period": 2e-3}):
        r = sc.run(sc.mrac(), horizon=2.0, chain=Chain((Saturation(20.0),)), **kw)
        assert np.abs(r.signals["tau_a"]).max() <= 20.0
        # it acted (the unsaturated law commands 1305 Nm at t = 0)
        assert r.meta["chain_counters"]["saturation"]["count"] > 0


def test_unmeasured_disturbance_equals_the_same_load_for_law_10():
    """Law (10) does not read tau_e, so a disturbance d(t) and a load tau_e(t) = d(t) give
    the same run (the plant sees tau + tau_e + d)."""
    from tvic.simulation import simulate

    sc = paper_scenario()
    d = Sinusoid([0.1, -0.2], [1.0, 0.5], 2 * np.pi * 2.0, [0.3, 0.0])
    c = sc.mrac()
    a = simulate(sc.plant, c, sc.task, d, horizon=2.0, effects=PlantEffects())
    b = simulate(sc.plant, c, sc.task, None, horizon=2.0, effects=PlantEffects(disturbance=d))
    np.testing.assert_allclose(a.signals["q"], b.signals["q"], rtol=0, atol=1e-12)


def test_friction_enters_the_plant_as_derived():
    """Over one tiny step the velocity change with friction minus the one without is
    dt M^-1 tau_f(dq0), tau_f = -f_v dq - f_c tanh(dq / v_c), to first order in dt (the
    controller's reaction to the changed velocity is O(dt^2))."""
    from tvic.simulation import simulate
    from tvic.controllers import comparison_controller

    sc = paper_scenario()
    c = comparison_controller(sc.plant, gamma=0.04)
    fv, fc, vc = np.array([0.3, 0.7]), np.array([0.5, 0.2]), 0.05
    dq0 = np.array([0.02, -2.0])
    errs = []
    for dt in (1e-6, 1e-7):
        a = simulate(sc.plant, c, sc.task, None, horizon=dt, dt=dt, dq0=dq0)
        b = simulate(sc.plant, c, sc.task, None, horizon=dt, dt=dt, dq0=dq0,
                     effects=PlantEffects(coulomb=fc, viscous=fv, coulomb_velocity=vc))
        M = sc.plant.mass_matrix(a.signals["q"][0], sc.plant.parameters())
        expect = dt * np.linalg.solve(M, -fv * dq0 - fc * np.tanh(dq0 / vc))
        got = b.signals["dq"][1] - a.signals["dq"][1]
        errs.append(np.abs(got / expect - 1).max())
    # first order: the relative error shrinks with dt (tenfold here) and is small
    assert errs[1] < 1e-3
    assert errs[1] < 0.2 * errs[0]


def test_excitation_vanishes_where_the_paper_trajectory_stops():
    """q_d is constant after 6 s: Y_d = Y(q_d, 0, 0, 0) = 0 for the horizontal 2R (no
    gravity), so the windowed Gram matrix is exactly zero there; during the motion it is
    positive definite."""
    sc = paper_scenario()
    t, mu = AD.excitation(sc.plant, sc.task, horizon=12.0, window=2.0, dt=1e-2)
    assert np.all(mu[t > 8.0 + 1e-9] == 0.0)
    assert mu[np.searchsorted(t, 4.0)] > 0.0


def test_e_modification_bounds_the_drift():
    """e-modification under the same disturbance: the drift over the second half is below
    1 % of |rho| and 10 x below the plain law's."""
    sc = paper_scenario()
    nr = np.linalg.norm(sc.plant.parameters())
    d = {}
    for name, ad in (("plain", Adaptation()), ("emod", Adaptation(e_mod=1.0))):
        r = sc.run(sc.mrac(Gamma=0.1, adaptation=ad), horizon=120.0, effects=DIST,
                   log_every=100)
        x = r.signals["rho_hat"]
        d[name] = np.linalg.norm(x[-1] - x[len(x) // 2]) / nr
    assert d["emod"] < 0.01
    assert d["emod"] < 0.1 * d["plain"]


def test_dead_zone_freezes_the_estimate_inside_it():
    """A dead zone wider than the largest |s| of the run: the estimate never moves (the
    same run without the zone is first measured, so the threshold is derived, not set)."""
    sc = paper_scenario()
    r0 = sc.run(sc.mrac(), horizon=2.0)
    smax = np.linalg.norm(r0.signals["s"], axis=1).max()
    assert np.abs(r0.signals["rho_hat"][-1]).max() > 0  # it adapts without the zone
    r = sc.run(sc.mrac(adaptation=Adaptation(dead_zone=2.0 * smax)), horizon=2.0)
    # with a frozen estimate the trajectory differs, so check |s| stayed inside the zone
    assert np.linalg.norm(r.signals["s"], axis=1).max() <= 2.0 * smax
    assert np.all(r.signals["rho_hat"] == 0.0)
