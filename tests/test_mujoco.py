"""The MuJoCo plant (tvic.mujoco): the 2R's MJCF against the paper's equations, the
cross-check against tvic's RK4 plant, contact against the target impedance (31), pictures
with and without GL, the missing extra, and the scenario-file and CLI entry points."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tvic.controllers import MRAC
from tvic.errors import ConfigError, ValidationError
from tvic.models import Planar2R
from tvic.paper import paper_scenario

mujoco = pytest.importorskip("mujoco")

from tvic.mujoco import MujocoPlant, Push, Wall, simulate_mujoco  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def spec_mass(p, q):
    """SPEC section 1 / paper (37), from the link parameters (hand derivation)."""
    r1 = p["I1"] + p["m1"] * p["Lc1"] ** 2 + p["I2"] + p["m2"] * (p["L1"] ** 2 + p["Lc2"] ** 2)
    r2 = p["I2"] + p["m2"] * p["Lc2"] ** 2
    r3 = p["m2"] * p["L1"] * p["Lc2"]
    c2 = np.cos(q[1])
    return np.array([[r1 + 2 * r3 * c2, r2 + r3 * c2], [r2 + r3 * c2, r2]]), r3


def spec_coriolis_dq(p, q, dq):
    _, r3 = spec_mass(p, q)
    h = r3 * np.sin(q[1])
    C = np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])
    return C @ dq


PARAMS = [dict(m1=2.0, m2=2.0, L1=0.5, L2=0.6, Lc1=0.3, Lc2=0.4, I1=0.18, I2=0.32),
          dict(m1=1.3, m2=0.7, L1=0.45, L2=0.35, Lc1=0.2, Lc2=0.15, I1=0.05, I2=0.011)]


@pytest.mark.parametrize("p", PARAMS)
def test_mjcf_2r_mass_and_coriolis_match_the_paper_to_1e12(p, rng):
    plant = MujocoPlant.planar2r(Planar2R(**p))
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2)
        M_ref, _ = spec_mass(p, q)
        np.testing.assert_allclose(plant.mass_matrix(q), M_ref, rtol=0, atol=1e-12)
        Cdq, N = plant.bias(q, dq)
        np.testing.assert_allclose(Cdq, spec_coriolis_dq(p, q, dq), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(N, np.zeros(2))


def test_free_space_mjcf_has_no_damping_armature_friction_or_contact():
    m = MujocoPlant.planar2r(timestep=2e-3, integrator="rk4").mj_model
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)
    assert np.all(m.dof_frictionloss == 0)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 2e-3
    np.testing.assert_array_equal(m.opt.gravity, np.zeros(3))


def test_paper_scenario_on_mujoco_matches_tvic_rk4_sampled_within_1e3():
    """The paper's 20 s on MuJoCo (RK4, 1 ms) against tvic's RK4 plant under the same
    sampled control (1 ms, zero-order hold). Both step the same grid and the controller sees
    the same states at the same ticks (the task as written at t_k, so both take the first
    piece of (39) at t = 6 s): until the load switches on at 10 s the runs agree to rounding.
    After it they differ only through the load on the step that starts at a breakpoint
    (tvic's RK4 evaluates (40) at the stage times, MuJoCo holds the mid-step value)."""
    from tvic.simulation import simulate

    P, sc = Planar2R.paper(), paper_scenario()
    r = simulate_mujoco(MujocoPlant.planar2r(), MRAC.paper(P), sc.task, sc.load, horizon=20.0)
    s = simulate(P, MRAC.paper(P), sc.task, sc.load, horizon=20.0, control="sampled",
                 control_period=1e-3)
    assert r.ok and s.ok
    assert r.meta["integrator"] == "RK4" and r.meta["timestep"] == 1e-3
    np.testing.assert_array_equal(r.t, s.t)
    before = r.t <= 10.0
    assert np.max(np.abs(r.q[before] - s.q[before])) < 1e-12
    rmse = np.sqrt(np.mean((r.q - s.q) ** 2, axis=0))
    assert np.all(rmse < 1e-3), rmse
    # the held torque is the stepper's command, the applied load the mid-step value
    np.testing.assert_array_equal(r.tau_e[10000], sc.load(10.0005))


def _wall_run():
    from tvic.mujoco.scenario import run_scenario
    from tvic.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "contact_wall.toml")
    return sc, run_scenario(sc)["mrac"]


def test_wall_contact_force_against_the_target_impedance():
    """At rest against the wall the MRAC law gives tau_a = -K(t) e exactly, so the contact
    torque MuJoCo measures equals K(t) e, before and after K doubles; the force is then at
    most lambda_max(K) |e| / |J^T n| (|J^T n| f = |K e|); the tip's distance behind its
    desired position is the desired depth plus the tip radius minus the penetration."""
    from tvic.mujoco.contact import impedance_check, tip_jacobian

    sc, r = _wall_run()
    assert r.ok
    w = Wall(point=[0.85, 0.0], normal=[-1.0, 0.0])
    f, pen = r.f_contact[:, 0], r.penetration[:, 0]
    assert np.all(np.isfinite(f)) and np.all(f >= 0) and np.all(np.isfinite(pen))
    assert f.max() > 0 and pen.max() < 0.02  # in contact, never through the tip sphere
    chk = impedance_check(r, sc.plant, w, 5.0)
    finals = []
    for t_rest in (2.49, 4.99):
        k = int(round(t_rest / 1e-3))
        assert np.max(np.abs(r.dq[k])) < 1e-5  # at rest
        Ke = r.K[k] @ r.e[k]
        np.testing.assert_allclose(r.tau_contact[k], Ke, rtol=1e-4, atol=1e-6)
        g = tip_jacobian(sc.plant, r.q[k]).T @ w.normal
        np.testing.assert_allclose(g * f[k], r.tau_contact[k], rtol=1e-9, atol=1e-9)
        assert f[k] <= np.linalg.eigvalsh(r.K[k]).max() * np.linalg.norm(r.e[k]) / \
            np.linalg.norm(g) * (1 + 1e-4)  # K = 30 I, 60 I: equality, to the rtol above
        np.testing.assert_allclose(chk["deflection"][k], chk["depth_desired"][k] + 0.02 - pen[k],
                                   atol=1e-9)
        finals.append(f[k])
    assert finals[1] > 1.5 * finals[0]  # K doubled while in contact: the force follows


def test_push_on_a_link_follows_the_target_impedance():
    """adapt = false with rho_hat = rho: the closed loop is (31) with tau_e = J_p^T F, up to
    the zero-order hold: its residual stays within two per-step torque changes (the held
    torque differs from the continuous law by at most one change over a period, and e'' is a
    central difference across two periods)."""
    from tvic.mujoco.figures import push_residual
    from tvic.mujoco.scenario import run_scenario
    from tvic.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "contact_push.toml")
    r = run_scenario(sc)["mrac"]
    assert r.ok
    k = int(round(2.0 / 1e-3))
    q = r.q[k]
    p = sc.plant
    s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q.sum()), np.cos(q.sum())
    Jp = np.array([[-p.L1 * s1 - 0.3 * s12, -0.3 * s12], [p.L1 * c1 + 0.3 * c12, 0.3 * c12]])
    np.testing.assert_allclose(r.tau_push[k], Jp.T @ np.array([0.0, -20.0]), rtol=1e-9)
    res = push_residual(r, p, 5.0)
    dtau = np.abs(np.diff(r.tau_a, axis=0))
    for a, b in ((0.0, 0.99), (1.01, 2.49), (2.51, 3.99), (4.01, 5.5)):
        m = (r.t >= a) & (r.t <= b)
        bound = 2 * dtau[m[:-1]].max() + 1e-9
        assert np.abs(res[m]).max() <= bound, (a, b)


def test_paper_task_with_a_wall_appearing_runs_and_stays_finite():
    from tvic.mujoco.scenario import run_scenario
    from tvic.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "contact_obstacle.toml", overrides=["simulation.horizon=2.0"])
    r = run_scenario(sc)["mrac"]
    assert r.ok
    before = r.t < 1.0
    assert np.all(r.f_contact[before] == 0)  # the wall is not there yet (it acts on t > 1 s)
    assert r.f_contact[~before].max() > 0 and np.all(np.isfinite(r.f_contact))
    # the wall appears around the tip (it is 4.7 cm past the face at 1 s) and pushes it out:
    # the tip sphere's centre is one radius in front of the face plus the penetration
    x, pen = r.x_tip[:, 0], r.penetration[:, 0]
    assert np.all(x[~before] <= 0.95 - 0.02 + pen[~before] + 1e-9)
    assert pen[r.t > 1.5].max() < 0.02


@settings(max_examples=40, deadline=None)
@given(st.floats(-10, 10), st.floats(-10, 10))
def test_wall_refuses_bad_solref(a, b):
    assume(not ((a > 0 and b > 0) or (a < 0 and b <= 0)))
    with pytest.raises(ValidationError, match="solref"):
        Wall(point=[1, 0], normal=[-1, 0], solref=(a, b))


def test_wall_and_push_refuse_bad_geometry():
    with pytest.raises(ValidationError, match="normal"):
        Wall(point=[1, 0], normal=[0, 0])
    with pytest.raises(ValidationError, match="t_off"):
        Push(body="link2", force=[0, 1], t_on=2.0, t_off=1.0)
    with pytest.raises(ValidationError, match="push.body"):
        simulate_mujoco(MujocoPlant.planar2r(), MRAC.paper(Planar2R.paper()), paper_scenario().task,
                        horizon=0.01, pushes=[Push(body="nope", force=[0, 1])])


def _short_run():
    P, sc = Planar2R.paper(), paper_scenario()
    return P, simulate_mujoco(MujocoPlant.planar2r(), MRAC.paper(P), sc.task, sc.load,
                              horizon=0.2)


def test_pictures_fall_back_to_matplotlib_without_gl(monkeypatch, tmp_path):
    from PIL import Image

    import tvic.render as R

    P, r = _short_run()
    plant = MujocoPlant.planar2r()

    def no_gl(*a, **k):
        raise RuntimeError("no OpenGL context (forced by the test)")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    monkeypatch.setattr(R, "_GL", {})
    assert R.gl_available() is False and "forced" in R._GL["why"]
    out = R.filmstrip(r, P, tmp_path / "s.png", frames=3, backend="mujoco", plant=plant)
    assert out["backend"] == "matplotlib" and out["frames"] == 3
    img = Image.open(out["path"])
    assert img.size == (3 * 320, 240)
    a = R.animation(r, P, tmp_path / "a.gif", frames=4, plant=plant)
    assert a["backend"] == "matplotlib" and Image.open(a["path"]).n_frames == 4
    monkeypatch.setenv("TVIC_NO_GL", "1")
    monkeypatch.setattr(R, "_GL", {"ok": True})
    assert R.pick_backend("auto", plant) == "matplotlib"


def test_matplotlib_drawing_uses_the_forward_kinematics():
    from tvic.render import link_points

    P = Planar2R.paper()
    q = np.array([0.3, -1.1])
    pts = link_points(P, q)
    np.testing.assert_allclose(pts[1], [0.5 * np.cos(0.3), 0.5 * np.sin(0.3)])
    np.testing.assert_allclose(pts[2], pts[1] + 0.6 * np.array([np.cos(-0.8), np.sin(-0.8)]))


def test_scenario_file_checks_the_plant_and_contact_tables():
    from tvic.scenario import load_scenario

    with pytest.raises(ConfigError, match="plant.engine"):
        load_scenario(EXAMPLES / "contact_wall.toml", overrides=['plant.engine="tvic"'])
    with pytest.raises(ConfigError, match="simulation.control"):
        load_scenario(EXAMPLES / "contact_wall.toml", overrides=['simulation.control="continuous"'])
    with pytest.raises(ConfigError, match=r"contact\[0\].force"):
        load_scenario(EXAMPLES / "contact_push.toml", overrides=["contact=[{type='push', "
                                                                  "point=[0, 0], body='link2', t_off=1.0}]"])


def test_tvic_simulate_refuses_a_mujoco_scenario():
    from tvic.scenario import load_scenario

    sc = load_scenario(EXAMPLES / "contact_wall.toml")
    with pytest.raises(ValidationError, match="plant.engine"):
        sc.run()


def test_cli_mujoco_writes_signals_pictures_and_report(tmp_path):
    from typer.testing import CliRunner

    from tvic.cli import app

    res = CliRunner().invoke(app, ["mujoco", str(EXAMPLES / "contact_push.toml"), "--out",
                                   str(tmp_path), "--backend", "matplotlib", "--frames", "2",
                                   "--gif-frames", "3"])
    assert res.exit_code == 0, res.output
    for f in ("mrac.npz", "mrac.json", "filmstrip_mrac.png", "motion_mrac.gif", "report.md",
              "mujoco.json"):
        assert (tmp_path / f).is_file(), f
    assert "filmstrip_mrac.png" in (tmp_path / "report.md").read_text()


def test_control_stepper_takes_lists_refuses_nan_and_leaves_inputs_alone():
    from tvic.simulation import ControlStepper

    P, sc = Planar2R.paper(), paper_scenario()
    a = ControlStepper(MRAC.paper(P), sc.task, 1e-3)
    b = ControlStepper(MRAC.paper(P), sc.task, 1e-3)
    q = np.array([0.7, -0.6])
    for k in range(3):
        np.testing.assert_array_equal(a.tick(k * 1e-3, q, np.zeros(2)),
                                      b.tick(k * 1e-3, q.tolist(), [0, 0]))
    with pytest.raises(ValidationError, match="q"):
        a.tick(0.003, np.array([np.nan, 0.0]), np.zeros(2))
    acc = np.array([1.0, 2.0])
    a.tick(0.004, q, np.zeros(2), acc)
    a.tick(0.005, q, np.zeros(2))
    np.testing.assert_array_equal(acc, [1.0, 2.0])


def test_panda_urdf_compiled_by_mujoco_matches_pinocchio(rng):
    """The Panda's URDF (fingers fixed, as tvic locks them) compiled by MuJoCo against
    Pinocchio's own CRBA and RNEA on the same file."""
    import pinocchio as pin

    from tvic import load_robot

    panda = load_robot("panda")
    plant = MujocoPlant.from_urdf(panda.source, panda)
    pm = panda.pinocchio_model
    pm = pm() if callable(pm) else pm
    data = pm.createData()
    assert plant.integrator == "RK4" and plant.n_dof == 7
    for _ in range(5):
        q, dq = rng.uniform(-1.5, 1.5, 7), rng.uniform(-2, 2, 7)
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(plant.mass_matrix(q), M, rtol=0, atol=1e-12)
        Cdq, N = plant.bias(q, dq)
        g = pin.rnea(pm, data, q, np.zeros(7), np.zeros(7))
        np.testing.assert_allclose(N, g, rtol=0, atol=1e-11)
        np.testing.assert_allclose(Cdq, pin.rnea(pm, data, q, dq, np.zeros(7)) - g, rtol=0,
                                   atol=1e-11)


def test_an_unstable_loop_stops_as_diverged_with_finite_logs(tmp_path, monkeypatch):
    """The paper's gains sampled at 50 Hz destabilise the 2R: the run stops at the step
    MuJoCo's acceleration blows up (MuJoCo would reset the state silently), keeping the
    finite part, and MuJoCo's warnings do not land in a MUJOCO_LOG.TXT of the folder."""
    monkeypatch.chdir(tmp_path)
    P, sc = Planar2R.paper(), paper_scenario()
    r = simulate_mujoco(MujocoPlant.planar2r(), MRAC.paper(P), sc.task, sc.load, horizon=5.0,
                        control_period=0.02)
    assert r.status == "diverged" and "step" in r.message
    assert r.t[-1] < 5.0
    for name in ("q", "dq", "tau_a", "tau_cmd"):
        assert np.all(np.isfinite(r.signals[name])), name
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_cli_mujoco_compare_reports_the_distance_to_tvic_rk4(tmp_path):
    """Free space, no breakpoint of the load within 0.5 s: the two plants under the same
    sampled control coincide to rounding (see the cross-check test for the full 20 s)."""
    import json

    from typer.testing import CliRunner

    from tvic.cli import app

    f = tmp_path / "paper_mujoco.toml"
    f.write_text('[robot]\nname = "planar2r"\n[[controllers]]\ntype = "mrac"\n'
                 '[trajectory]\nshape = "paper"\n[stiffness]\nshape = "paper"\n'
                 '[load]\nshape = "paper"\n[simulation]\nhorizon = 0.5\ncontrol = "sampled"\n'
                 '[plant]\nengine = "mujoco"\n')
    res = CliRunner().invoke(app, ["mujoco", str(f), "--out", str(tmp_path / "out"),
                                   "--compare", "--backend", "matplotlib", "--frames", "2",
                                   "--gif-frames", "0"])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "out" / "mujoco.json").read_text())
    assert info["integrator"] == "RK4" and info["timestep"] == 1e-3
    assert max(info["runs"]["mrac"]["rmse_vs_tvic_rk4"]) < 1e-12


def test_chain_and_log_every_on_the_mujoco_plant_match_tvic_sampled():
    """The sensing and actuation chain runs in the stepper (the engine's compiled tick): the
    MuJoCo run with a delay, a rate limit and saturation at a 2 ms period equals tvic's
    sampled run with the same chain (no load breakpoint within 0.3 s); log_every keeps
    every k-th sample of the grid."""
    from tvic.simulation import Chain, simulate
    from tvic.simulation.chain import Delay, RateLimit, Saturation

    P, sc = Planar2R.paper(), paper_scenario()
    chain = (Delay(1), RateLimit(500.0), Saturation(60.0))
    r = simulate_mujoco(MujocoPlant.planar2r(), MRAC.paper(P), sc.task, sc.load, horizon=0.3,
                        control_period=2e-3, chain=Chain(chain), log_every=3)
    s = simulate(P, MRAC.paper(P), sc.task, sc.load, horizon=0.3, control="sampled",
                 control_period=2e-3, chain=Chain(chain))
    assert r.ok and r.meta["control_period"] == 2e-3
    np.testing.assert_allclose(r.t, np.arange(0, 301, 3) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.q, s.q[::3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.tau_a, s.tau_a[::3], rtol=0, atol=1e-9)
    assert r.meta["chain_counters"]["delay"]["count"] == s.chain["delay"]["count"]


@pytest.mark.parametrize("which", ["mrac_chain", "model_based", "diverging"])
def test_compiled_mujoco_loop_equals_the_python_loop(which):
    """Without walls and pushes the loop runs compiled (controller ticks and mj_step in one
    compiled loop, tvic.mujoco._loop); it is the same loop as the Python one, so every
    logged signal agrees to rounding, for MRAC with a chain and log_every, for an
    acceleration-feedback law (model-based, fed MuJoCo's qacc), and for a run that
    diverges (same status, same stopping step, same kept rows)."""
    from tvic.controllers import ModelBased
    from tvic.simulation import Chain
    from tvic.simulation.chain import Delay, GaussianNoise, RateLimit

    P, sc = Planar2R.paper(), paper_scenario()
    kw = dict(horizon=0.4, control_period=2e-3)
    if which == "mrac_chain":
        ctl = MRAC.paper(P)
        kw.update(chain=Chain((GaussianNoise(1e-4, 1e-3, seed=3), Delay(1), RateLimit(800.0))),
                  log_every=3)
    elif which == "model_based":
        ctl = ModelBased(P, P.parameters(), H=np.diag([0.5, 0.2]))
        assert ctl.acc_feedback
        from tvic.controllers import ImpedanceTask
        from tvic.profiles import Constant
        sc_task = ImpedanceTask(sc.task.trajectory, sc.task.stiffness,
                                Constant(np.diag([3.0, 3.0])))
        kw.update(horizon=0.3)
    else:
        ctl = MRAC.paper(P)
        kw.update(horizon=5.0, control_period=0.02)
    task = sc_task if which == "model_based" else sc.task
    runs = [simulate_mujoco(MujocoPlant.planar2r(), ctl, task, sc.load, compiled=c, **kw)
            for c in (True, False)]
    fast, slow = runs
    assert fast.meta["loop"] == "compiled" and slow.meta["loop"] == "python"
    assert fast.status == slow.status
    assert fast.t.shape == slow.t.shape and fast.t.shape[0] > 2
    if which == "diverging":
        assert fast.status == "diverged" and fast.message == slow.message
    for name in ("q", "dq", "q_d", "tau_cmd", "tau_a", "tau_e", "rho_hat", "K", "x_tip"):
        np.testing.assert_allclose(fast.signals[name], slow.signals[name], rtol=0,
                                   atol=1e-12, err_msg=name)
