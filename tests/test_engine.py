"""The one engine against a textbook RK4, and each chain element against its definition."""
import numpy as np
import pytest
from scipy import stats

from reference_rk4 import Chain as RefChain
from reference_rk4 import rk4_continuous, rk4_sampled
from tvic.controllers import MRAC, ImpedanceTask, ModelBased, comparison_controller
from tvic.errors import ValidationError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.profiles import Constant, Step
from tvic.simulation import Bounds, ControlStepper, simulate
from tvic.simulation.chain import (Chain, Delay, GaussianNoise, PacketDrop, Quantization,
                                   RateLimit, Saturation, gaussian)

PLANT = Planar2R.paper()
SC = paper_scenario()
LOAD = Step([1.0, -0.5], 0.2, 0.4)


def controllers():
    rho = PLANT.parameters()
    return {
        "mrac": MRAC.paper(PLANT),
        "mrac_estimate_gains": MRAC(PLANT, 0.04, 80.0, gain_rho=None, mass_floor=0.05),
        "force_comp": MRAC.paper(PLANT, force_compensation=True),
        "no_lambda_dot": MRAC.paper(PLANT, include_lambda_dot=False),
        "comparison": comparison_controller(PLANT, 0.04),
        "model_based_H": ModelBased(PLANT, rho, H=np.diag([0.6, 0.3]), alpha=2.0),
    }


def _task(name):
    D = Constant(np.diag([3.0, 1.0])) if name == "model_based_H" else None
    return ImpedanceTask(SC.task.trajectory, SC.task.stiffness, D)


@pytest.mark.parametrize("name", sorted(controllers()))
def test_continuous_matches_textbook_rk4(name):
    ctrl, task = controllers()[name], _task(name)
    r = simulate(PLANT, ctrl, task, LOAD, horizon=0.5)
    x0 = ctrl.initial_state()
    Q, TAU, X = rk4_continuous(PLANT, ctrl, task, LOAD, 0.5, 1e-3, task.reference(0).qd,
                               np.zeros(2), x0)
    assert r.ok
    np.testing.assert_allclose(r.q, Q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.tau_a, TAU, rtol=1e-10, atol=1e-9)
    if x0.size:
        np.testing.assert_allclose(r.rho_hat, X, rtol=0, atol=1e-10)


def test_continuous_saturation_matches_textbook_rk4():
    ctrl = MRAC.paper(PLANT)
    lim = np.array([30.0, 10.0])
    r = simulate(PLANT, ctrl, SC.task, LOAD, horizon=0.5, chain=Chain((Saturation(lim),)))
    Q, TAU, X = rk4_continuous(PLANT, ctrl, SC.task, LOAD, 0.5, 1e-3, SC.task.reference(0).qd,
                               np.zeros(2), np.zeros(3), sat=lim)
    np.testing.assert_allclose(r.q, Q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.tau_a, TAU, rtol=0, atol=1e-9)
    assert np.all(np.abs(r.tau_a) <= lim)
    assert r.chain["saturation"]["count"] > 0


CHAINS = {
    "none": ((), {}),
    "noise": ((GaussianNoise([1e-3, 2e-3], [1e-2, 5e-3], seed=7),),
              dict(noise=dict(q_std=[1e-3, 2e-3], dq_std=[1e-2, 5e-3], seed=7))),
    "quantization": ((Quantization(1e-3, "difference"),),
                     dict(quant=dict(resolution=1e-3, velocity="difference"))),
    "delay": ((Delay(3),), dict(delay=3)),
    "rate_limit": ((RateLimit([400.0, 200.0]),), dict(rate=np.array([400.0, 200.0]))),
    "saturation": ((Saturation([40.0, 15.0]),), dict(sat=np.array([40.0, 15.0]))),
    "packet_drop": ((PacketDrop(0.2, bursts=((0.1, 0.12),), max_burst=30, seed=3),),
                    dict(drop=dict(probability=0.2, bursts=((0.1, 0.12),), max_burst=30, seed=3))),
}


@pytest.mark.parametrize("chain", sorted(CHAINS))
@pytest.mark.parametrize("name", ["mrac", "comparison", "model_based_H", "mrac_estimate_gains"])
def test_sampled_with_each_chain_element_matches_textbook_rk4(name, chain):
    ctrl, task = controllers()[name], _task(name)
    els, ref_kw = CHAINS[chain]
    r = simulate(PLANT, ctrl, task, LOAD, horizon=0.5, control="sampled", control_period=2e-3,
                 chain=Chain(els))
    x0 = ctrl.initial_state()
    Q, TAU, X, failed = rk4_sampled(PLANT, ctrl, task, LOAD, 0.5, 1e-3, 2, task.reference(0).qd,
                                    np.zeros(2), x0, RefChain(2, 2e-3, **ref_kw))
    assert r.ok and failed is None, r.message
    np.testing.assert_allclose(r.q, Q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.tau_a, TAU, rtol=1e-10, atol=1e-9)
    if x0.size:
        np.testing.assert_allclose(r.rho_hat, X, rtol=0, atol=1e-10)


def _sampled(chain, horizon=1.0, period=2e-3, ctrl=None):
    return simulate(PLANT, ctrl or MRAC.paper(PLANT), SC.task, SC.load, horizon=horizon,
                    control="sampled", control_period=period, chain=Chain(chain))


def test_saturation_never_exceeded():
    lim = np.array([25.0, 8.0])
    r = _sampled((Saturation(lim),))
    assert np.all(np.abs(r.tau_a) <= lim) and np.any(np.abs(r.tau_cmd) > lim)
    c = r.chain["saturation"]
    # counted at the ticks where the command was clipped, first and last time
    ticks = np.arange(0, r.n_samples, 2)
    clipped = ticks[np.any(np.abs(r.tau_cmd[ticks]) > lim, axis=1)]
    assert c["count"] == clipped.size
    assert c["first_t"] == pytest.approx(r.t[clipped[0]]) and c["last_t"] == pytest.approx(r.t[clipped[-1]])


def test_rate_limit_never_exceeded():
    rate = np.array([300.0, 100.0])
    r = _sampled((RateLimit(rate),))
    ticks = np.arange(0, r.n_samples, 2)
    steps = np.abs(np.diff(np.vstack([np.zeros(2), r.tau_a[ticks]]), axis=0))
    assert np.all(steps <= rate * 2e-3 * (1 + 1e-12))
    assert np.any(steps >= rate * 2e-3 * (1 - 1e-9))  # it did act
    assert r.tau_a[0] @ r.tau_a[0] <= (rate * 2e-3) @ (rate * 2e-3) * (1 + 1e-12)


@pytest.mark.parametrize("n_delay", [1, 5])
def test_delay_shifts_the_command_by_whole_periods(n_delay):
    r = _sampled((Delay(n_delay),))
    ticks = np.arange(0, r.n_samples - 1, 2)
    applied, cmd = r.tau_a[ticks], r.tau_cmd[ticks]
    np.testing.assert_array_equal(applied[:n_delay], 0.0)
    np.testing.assert_array_equal(applied[n_delay:], cmd[:-n_delay])


def test_noise_generator_statistics():
    rng = np.array([12345, 0], dtype=np.uint64)
    x = np.array([gaussian(rng, 0) for _ in range(20000)])
    assert abs(x.mean()) < 4 / np.sqrt(x.size)
    assert abs(x.std() - 1.0) < 4 * np.sqrt(0.5 / x.size)
    assert stats.kstest(x, "norm").pvalue > 1e-3


def test_seeded_noise_runs_repeat_exactly_and_seeds_differ():
    a = _sampled((GaussianNoise(1e-3, 1e-2, seed=1), PacketDrop(0.05, seed=2)), horizon=0.5)
    b = _sampled((GaussianNoise(1e-3, 1e-2, seed=1), PacketDrop(0.05, seed=2)), horizon=0.5)
    c = _sampled((GaussianNoise(1e-3, 1e-2, seed=9), PacketDrop(0.05, seed=2)), horizon=0.5)
    clean = _sampled((), horizon=0.5)
    for k in ("q", "tau_a", "rho_hat", "V"):
        np.testing.assert_array_equal(a.signals[k], b.signals[k])
    assert np.abs(a.q - c.q).max() > 1e-9 and np.abs(a.q - clean.q).max() > 1e-9
    assert a.chain == b.chain and a.chain["packet_drop"]["count"] > 0


def test_drop_burst_beyond_limit_stops_with_named_error():
    r = _sampled((PacketDrop(bursts=((0.3, 0.5),), max_burst=10),))
    assert r.status == "failed"
    # the 11th consecutive drop: tick at 0.3 + 10 * 2 ms
    assert "11 consecutive control packets dropped" in r.message and "t = 0.32 s" in r.message
    assert r.t[-1] < 0.32 and r.n_samples > 100
    ok = _sampled((PacketDrop(bursts=((0.3, 0.32),), max_burst=10),))
    assert ok.ok and ok.chain["packet_drop"]["count"] == 10
    # during the burst the last applied torque is held
    k0, k1 = int(round(0.3 / 1e-3)), int(round(0.32 / 1e-3))
    np.testing.assert_array_equal(ok.tau_a[k0:k1], np.broadcast_to(ok.tau_a[k0 - 1], (k1 - k0, 2)))


def test_quantization_rounds_to_the_resolution():
    res = 2 * np.pi / 2**12
    st = ControlStepper(comparison_controller(PLANT), SC.task, 1e-3,
                        chain=Chain((Quantization(res),)))
    plain = ControlStepper(comparison_controller(PLANT), SC.task, 1e-3)
    q = np.array([0.1234567, -0.7654321])
    qq = np.round(q / res) * res
    np.testing.assert_array_equal(st.tick(0.0, q, np.zeros(2)), plain.tick(0.0, qq, np.zeros(2)))
    assert st.counters["quantization"]["count"] == 1


def test_control_stepper_drives_an_outside_plant_like_the_engine():
    """A plant stepped outside the engine (here textbook RK4 in Python) calling
    ControlStepper.tick once per period reproduces the engine's sampled run."""
    ctrl = MRAC.paper(PLANT)
    chain = (Delay(1), RateLimit(500.0), Saturation(60.0))
    r = _sampled(chain, horizon=0.3, ctrl=ctrl)
    st = ControlStepper(ctrl, SC.task, 2e-3, chain=Chain(chain), load=SC.load)
    q, dq = SC.task.reference(0).qd, np.zeros(2)
    dt = 1e-3
    f = lambda q, dq, tau, t: np.linalg.solve(PLANT.mass_matrix(q), tau + SC.load(t) - PLANT.coriolis(q, dq) @ dq)  # noqa: E731
    for k in range(300):
        t = k * dt
        if k % 2 == 0:
            tau = st.tick(t, q, dq)
        np.testing.assert_allclose(q, r.q[k], atol=1e-11)
        a1 = f(q, dq, tau, t)
        v2 = dq + 0.5 * dt * a1
        a2 = f(q + 0.5 * dt * dq, v2, tau, t + 0.5 * dt)
        v3 = dq + 0.5 * dt * a2
        a3 = f(q + 0.5 * dt * v2, v3, tau, t + 0.5 * dt)
        v4 = dq + dt * a3
        a4 = f(q + dt * v3, v4, tau, t + dt)
        q, dq = q + dt / 6 * (dq + 2 * v2 + 2 * v3 + v4), dq + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def test_log_every_keeps_exactly_every_kth_sample():
    full = SC.run(SC.mrac(), horizon=1.0)
    thin = SC.run(SC.mrac(), horizon=1.0, log_every=7)
    np.testing.assert_array_equal(thin.t, np.arange(0, 1001, 7) * 1e-3)
    for k in ("q", "tau_a", "rho_hat", "V", "K", "D", "kd_min_eig"):
        np.testing.assert_array_equal(thin.signals[k], full.signals[k][::7])


def test_first_chunk_is_a_tenth_of_a_second_at_the_last_measured_speed():
    """A configuration's first run starts with FIRST_CHUNK steps; later runs with
    CHUNK_SECONDS at the speed its last chunk measured (one compiled call for a short run)."""
    import tvic.simulation as SIM

    seen = []
    SC.run(SC.mrac(), horizon=5.0, progress=lambda k, n: seen.append(k))
    assert seen[:2] == [0, SIM.FIRST_CHUNK] and seen[-1] == 5000
    assert len(SIM._RATES) == 1 and all(r > 0 for r in SIM._RATES.values())
    for key in SIM._RATES:  # as if this configuration ran at 10,000 steps/s ...
        SIM._RATES[key] = 10_000.0
    seen.clear()
    SC.run(SC.mrac(), horizon=5.0, progress=lambda k, n: seen.append(k))
    assert seen[:2] == [0, 1000]  # ... 0.1 s of it
    for key in SIM._RATES:  # ... or at a million: the 5000 steps are one chunk
        SIM._RATES[key] = 1e6
    seen.clear()
    r = SC.run(SC.mrac(), horizon=5.0, progress=lambda k, n: seen.append(k))
    assert seen == [0, 5000] and r.ok
    # another configuration (sampled control) has no measured speed yet
    seen.clear()
    SC.run(SC.mrac(), horizon=5.0, control="sampled", progress=lambda k, n: seen.append(k))
    assert seen[:2] == [0, SIM.FIRST_CHUNK]


def test_runs_share_the_constant_parts_of_absent_options_and_never_write_them():
    """Without task damping, parameter schedule or plant effects, every run reads the same
    memoised constant arrays (zeros for D and the effects, the plant's own rho for the
    schedule). A run that wrote one would change the next run's plant: after runs of two
    plants they still hold exactly what a fresh Constant profile gives."""
    import tvic.simulation as SIM

    heavy = Planar2R(m1=3.0, m2=2.5)
    for plant in (PLANT, heavy, PLANT):
        assert simulate(plant, MRAC.paper(plant), SC.task, SC.load, horizon=2.0).ok
    assert {k[1] for k in SIM._CONSTANT_ARRAYS} >= {np.zeros((2, 2)).tobytes(),
                                                   PLANT.parameters().tobytes(),
                                                   heavy.parameters().tobytes()}
    for (shape, raw), arrays in SIM._CONSTANT_ARRAYS.items():
        value = np.frombuffer(raw).reshape(shape)
        for got, want in zip(arrays, Constant(value.copy()).signal.arrays()):
            np.testing.assert_array_equal(got, want)
    fc, fv, _, has_fric, dist, has_dist = SIM._NO_EFFECTS[2]
    assert not has_fric and not has_dist and not fc.any() and not fv.any()
    for got, want in zip(dist, Constant(np.zeros(2)).signal.arrays()):
        np.testing.assert_array_equal(got, want)


def test_keyboard_interrupt_keeps_the_computed_part():
    calls = []

    def progress(k, n):
        calls.append(k)
        if len(calls) == 2:
            raise KeyboardInterrupt

    r = SC.run(SC.mrac(), horizon=20.0, progress=progress)
    assert r.status == "interrupted" and "interrupted" in r.message
    assert 0 < r.n_samples < 20001
    full = SC.run(SC.mrac(), horizon=20.0)
    np.testing.assert_array_equal(r.q, full.q[:r.n_samples])


def test_divergence_stops_at_the_physical_bound_and_names_it():
    """dt = 0.1 s makes RK4 of this stiff loop blow up; the run stops when the torque first
    leaves its bound, long before overflow, and says so."""
    r = SC.run(SC.mrac(), horizon=20.0, dt=0.1)
    assert r.status == "diverged"
    assert "beyond its bound" in r.message and "Bounds." in r.message
    assert np.all(np.isfinite(r.tau_a)) and np.abs(r.tau_a).max() < 1e7
    tight = SC.run(SC.mrac(), horizon=2.0, bounds=Bounds(tau=100.0))
    assert tight.status == "diverged" and "tau_a of q1 (index 0)" in tight.message
    assert "step 0 " in tight.message  # the paper's 1305 Nm start-up torque
    assert "singular" not in r.message and "singular" not in tight.message


def test_singular_gain_message_only_when_singular():
    ctrl = MRAC(PLANT, 0.04, 80.0, gain_rho=np.zeros(3))  # M(q; 0) = 0: singular gains
    r = SC.run(ctrl, horizon=0.1)
    assert r.status == "diverged" and "singular" in r.message


def test_engine_refuses_inconsistent_settings():
    with pytest.raises(ValidationError, match="control"):
        SC.run(SC.mrac(), horizon=0.1, chain=Chain((Delay(1),)))
    with pytest.raises(ValidationError, match="dt"):
        SC.run(SC.mrac(), horizon=0.1, dt=0.2)
    with pytest.raises(ValidationError, match="control_period"):
        SC.run(SC.mrac(), horizon=0.1, control="sampled", control_period=0.2)
    with pytest.raises(ValidationError, match="rtol"):
        SC.run(SC.mrac(), horizon=0.1, method="scipy", rtol=-1.0)
    with pytest.raises(ValidationError, match="horizon"):
        SC.run(SC.mrac(), horizon=1e6, dt=1e-4)  # a log of ~ 300 GB
    with pytest.raises(ValidationError, match="chain"):
        Chain((Delay(1), Delay(2)))
    with pytest.raises(ValidationError, match="chain"):
        SC.run(ModelBased(PLANT, PLANT.parameters(), H=np.eye(2), damping_gamma=0.04),
               horizon=0.1, chain=Chain((Saturation(10.0),)))


def test_scipy_method_keeps_partial_results_within_its_budget():
    """A stiff start (initial.dq = 1e12) that DOP853 cannot step through: the run stops by
    its budget of right-hand-side evaluations, keeps what it integrated, and says why; an
    ordinary scipy run agrees with RK4 on the grid."""
    r = SC.run(SC.mrac(), horizon=0.5, method="scipy", dq0=[1e12, 0.0], max_evaluations=20000)
    assert r.status in ("failed", "diverged") and r.message
    assert r.meta["rhs_evaluations"] <= 20001
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau_a))
    ok = SC.run(SC.mrac(), horizon=0.2, method="scipy")
    rk = SC.run(SC.mrac(), horizon=0.2)
    assert ok.ok and ok.n_samples == 201
    np.testing.assert_allclose(ok.q, rk.q, atol=1e-6)  # RK4 at 1 ms is within 1.2e-7 rad here
    late = SC.run(SC.mrac(), horizon=0.5, method="scipy", max_seconds=1e-3)
    assert late.status == "failed" and "wall-clock" in late.message and late.n_samples >= 1


class _Captured(Exception):
    pass


@pytest.mark.parametrize("control", ["continuous", "sampled"])
def test_per_joint_settings_reuse_the_compiled_loop(monkeypatch, control):
    """Settings given per joint or as one number hand the loop records of the same numba
    types (a read-only or differently laid-out array would compile the loop again)."""
    import numba

    import tvic.simulation as S
    from tvic.simulation import PlantEffects

    types = []

    def capture(*args):
        types.append(tuple(numba.typeof(a) for a in args[:11]))
        raise _Captured

    monkeypatch.setattr(S.E, "run", capture)
    ctrl = MRAC.paper(PLANT)
    kw = dict(control=control, control_period=2e-3) if control == "sampled" else {}

    def types_of(chain, effects, bounds, c=ctrl):
        with pytest.raises(_Captured):
            simulate(PLANT, c, SC.task, LOAD, horizon=0.01, chain=Chain(chain),
                     effects=effects, bounds=bounds, **kw)
        return types[-1]

    sat = (Saturation(40.0),) if control == "continuous" else \
        (GaussianNoise(1e-3, 1e-2, seed=1), RateLimit(400.0), Saturation(40.0))
    sat_j = (Saturation([40.0, 15.0]),) if control == "continuous" else \
        (GaussianNoise([1e-3, 2e-3], [1e-2, 5e-3], seed=1), RateLimit([400.0, 200.0]),
         Saturation([40.0, 15.0]))
    scalar = types_of(sat, PlantEffects(0.1, 0.2), Bounds(q=10.0, tau=1e4))
    per_joint = types_of(sat_j, PlantEffects([0.1, 0.2], [0.2, 0.3]),
                         Bounds(q=[10.0, 20.0], tau=[1e4, 2e4]))
    # a user's read-only arrays (here the gains' parameters and Gamma) change nothing either
    ro_rho, ro_gamma = PLANT.parameters().copy(), 80.0 * np.eye(3)
    ro_rho.flags.writeable = ro_gamma.flags.writeable = False
    read_only = types_of(sat, PlantEffects(0.1, 0.2), Bounds(q=10.0, tau=1e4),
                         MRAC(PLANT, 0.04, ro_gamma, gain_rho=ro_rho))
    assert len(types) == 3
    for a, b, c in zip(scalar, per_joint, read_only):
        assert a == b == c, (a, b, c)
