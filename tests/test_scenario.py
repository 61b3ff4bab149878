"""Scenario files: examples, validation (every error at once), hostile input, round trips."""
from __future__ import annotations

import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tvic.errors import ConfigError
from tvic.scenario import load_scenario, parse_scenario
from tvic.scenario.tomlw import dumps

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _minimal(**sections):
    raw = {
        "robot": {"name": "planar2r"},
        "controllers": [{"type": "mrac"}],
        "trajectory": {"shape": "constant", "value": [0.5, -0.5]},
        "stiffness": {"shape": "constant", "value": [5.0, 5.0]},
        "simulation": {"horizon": 0.05, "dt": 0.001},
    }
    raw.update(sections)
    return raw


def _errors(raw, base_dir=None):
    with pytest.raises(ConfigError) as ei:
        parse_scenario(raw, base_dir=base_dir)
    return ei.value.errors


# --- the paper example is the paper scenario --------------------------------------------

def test_paper_example_equals_paper_scenario_exactly():
    from tvic.paper import paper_scenario

    study = load_scenario(EXAMPLES / "paper.toml").run()
    ps = paper_scenario()
    for label, ctrl in (("mrac", ps.mrac()), ("comparison", ps.comparison())):
        ref = ps.run(ctrl)
        got = study[label]
        assert set(ref.signals) == set(got.signals)
        for k in ref.signals:
            assert np.array_equal(ref.signals[k], got.signals[k], equal_nan=True), (label, k)


def test_paper_shortcut_shapes_equal_written_out_profiles():
    """shape = "paper" (K, q_d, tau_e) gives the same profiles as the explicit file."""
    full = load_scenario(EXAMPLES / "paper.toml")
    short = parse_scenario(_minimal(trajectory={"shape": "paper"}, stiffness={"shape": "paper"},
                                    load={"shape": "paper", "sign": -1}))
    for t in (0.0, 0.3, 6.0, 6.0005, 10.0, 10.0005, 14.0, 17.3):
        for a, b in ((full.task.trajectory, short.task.trajectory),
                     (full.task.stiffness, short.task.stiffness)):
            for x, y in zip(a.evaluate(t), b.evaluate(t)):
                assert np.array_equal(x, y)
        assert np.array_equal(full.load(t), -short.load(t))


def test_load_sign_flips_the_load():
    a = parse_scenario(_minimal(load={"shape": "step", "value": [5.0, -5.0], "t_on": 0.01}))
    b = parse_scenario(_minimal(load={"sign": -1, "shape": "step", "value": [5.0, -5.0],
                                      "t_on": 0.01}))
    assert np.array_equal(a.load(0.02), [5.0, -5.0])
    assert np.array_equal(b.load(0.02), [-5.0, 5.0])
    assert np.array_equal(b.load(0.005), [0.0, 0.0])


# --- every example runs ------------------------------------------------------------------

def test_waypoints_example_uses_the_csv_schedule():
    sc = load_scenario(EXAMPLES / "waypoints.toml", overrides=["simulation.horizon=0.5",
                                                                  "metrics.windows=[]"])
    rows = np.loadtxt(EXAMPLES / "stiffness.csv", delimiter=",", skiprows=1)
    for t, k1, k2 in rows:
        assert np.allclose(sc.task.stiffness(t), np.diag([k1, k2]), rtol=0, atol=1e-12)
    # linear in between: halfway between the 2nd and 3rd waypoints
    tm = 0.5 * (rows[1, 0] + rows[2, 0])
    assert np.allclose(np.diag(sc.task.stiffness(tm)), 0.5 * (rows[1, 1:] + rows[2, 1:]))
    # the resolved scenario has the CSV inlined and no csv key
    res = sc.resolved["stiffness"]
    assert "csv" not in res and res["times"] == rows[:, 0].tolist()
    study = sc.run()
    assert study.ok and set(study.labels) == {"mrac", "impedance"}
    assert study["mrac"].signals["rho_hat"].shape == (501, 5)  # gravity on: 5 parameters


def test_panda_example_runs():
    from tvic.errors import MissingDependencyError
    from tvic.models.robots import example_robot_data_dir

    try:
        example_robot_data_dir()
    except MissingDependencyError:
        pytest.skip("the Panda model needs example-robot-data (pip install tvic[robots])")
    sc = load_scenario(EXAMPLES / "panda.toml", overrides=["simulation.horizon=0.2",
                                                           "robot.payload.t_pick=0.1",
                                                           "metrics.windows=[]"])
    assert sc.n_dof == 7
    # the payload changes the plant's parameters at t_pick, and only the plant's
    assert not np.array_equal(sc.plant_params(0.15), sc.plant_params(0.05))
    assert np.array_equal(sc.plant_params(0.05), sc.plant.parameters())
    # nominal 30 % off: masses of the nominal model are 1.3 x the true ones
    m_true = sc.plant.parameters()[0::10]
    assert np.allclose(sc.nominal_rho[0::10], 1.3 * m_true)
    study = sc.run()
    assert study.ok
    assert study["mrac"].signals["q"].shape == (201, 7)
    # "fixed" does not adapt: its estimate stays at the nominal parameters
    rho = study["fixed"].signals["rho_hat"]
    assert np.array_equal(rho[-1], sc.nominal_rho)
    assert not np.array_equal(study["mrac"].signals["rho_hat"][-1], sc.nominal_rho)


# --- validation: all errors, key paths, ranges, values -----------------------------------

def test_all_errors_reported_at_once_with_paths_ranges_and_values():
    raw = _minimal(
        robot={"name": "planar2r", "mass": 3},
        controllers=[{"type": "mrac", "gamma": -1.0}, {"type": "comparison", "gamma": "x"}],
        simulation={"horizon": 1.0, "dt": -0.001},
        stiffness={"shape": "sinusoid", "offset": [1.0, 5.0], "amplitude": [2.0, 1.0],
                   "omega": 1.0},
        trajectory={"shape": "constant", "value": [1.0, 2.0, 3.0]},
    )
    errs = _errors(raw)
    text = "\n".join(errs)
    assert "robot.mass: unknown key" in text and "allowed keys" in text
    assert any(e.startswith("controllers[0].gamma") and "> 0" in e and "-1.0" in e for e in errs)
    assert any(e.startswith("controllers[1].gamma") and "'x'" in e for e in errs)
    assert any(e.startswith("simulation.dt") and "> 0" in e and "[s]" in e and "-0.001" in e
               for e in errs)
    assert any(e.startswith("stiffness") and "positive definite" in e for e in errs)
    assert any(e.startswith("trajectory.value") and "2 numbers" in e and "(3,)" in e for e in errs)
    assert len(errs) == 6


@pytest.mark.parametrize("patch, needle", [
    ({"simulation": {"horizon": 1.0, "dt": math.nan}}, "simulation.dt: expected a finite"),
    ({"simulation": {"horizon": math.inf}}, "simulation.horizon: expected a finite"),
    ({"simulation": {"horizon": 1.0, "dt": 0.0}}, "simulation.dt: expected a number > 0"),
    ({"simulation": {"horizon": 0.0105, "dt": 0.001}}, "whole number of steps"),
    ({"simulation": {"horizon": "1"}}, "simulation.horizon: expected a number"),
    ({"simulation": {"horizon": True}}, "simulation.horizon: expected a number"),
    ({"simulation": {"horizon": 5000.0, "dt": 1e-4}}, "GB"),
    ({"controllers": []}, "controllers: expected at least 1 items"),
    ({"controllers": [{"type": "pid"}]}, "controllers[0].type: expected one of 'mrac'"),
    ({"controllers": [{"type": "mracc"}]}, "got 'mracc' (did you mean 'mrac'?)"),
    ({"controllers": [{"gamma": 1.0}]}, "with a 'type' key"),
    ({"controllers": [{"type": "mrac", "Gamma": [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0],
                                                  [0.0, 0.0, 1.0]]}]}, "positive-definite"),
    ({"controllers": [{"type": "mrac", "Gamma": [1.0, 2.0]}]}, "3 x 3"),
    ({"controllers": [{"type": "mrac", "rho0": "guess"}]}, "'zero', 'true', 'nominal'"),
    ({"controllers": [{"type": "model_based"}]}, "needs a [damping] profile"),
    ({"controllers": [{"type": "mrac", "label": "a"}, {"type": "comparison", "label": "a"}]},
     "unique label"),
    ({"stiffness": {"shape": "constant", "value": [[5.0, 1.0], [0.0, 5.0]]}}, "symmetric"),
    ({"stiffness": {"shape": "constant", "value": [5.0, -1.0]}}, "positive-definite"),
    ({"stiffness": {"shape": "step", "value": 5.0, "t_on": 1.0}}, "positive definite at all t"),
    ({"damping": {"shape": "paper"}}, "damping is (32)"),
    ({"stiffness": {"shape": "sinusoid", "offset": 5.0, "amplitude": 1.0}}, "exactly one of"),
    ({"trajectory": {"shape": "waypoints", "times": [0.0, 1.0, 1.0],
                     "values": [[0.0, 0.0]] * 3}}, "strictly increasing"),
    ({"trajectory": {"shape": "waypoints", "times": [0.0, 1.0], "values": [[0.0, 0.0]] * 3}},
     "2 rows"),
    ({"trajectory": {"shape": "piecewise", "ends": [1.0, 2.0],
                     "pieces": [{"shape": "paper"}]}}, "trajectory.pieces: expected 3 profiles (one more than ends)"),
    ({"trajectory": {"shape": "constant", "value": [[1.0, 2.0], [3.0]]}}, "rectangular"),
    ({"trajectory": {"shape": "constant", "value": [1e300, 0.0]}}, "1e12"),
    ({"robot": {"name": "planar2r", "gravity": [0.0, 0.0, -9.81]}}, "in-plane gravity"),
    ({"robot": {"name": "planar2r", "urdf": "x.urdf"}}, "exactly one of 'name'"),
    ({"robot": {}}, "exactly one of 'name'"),
    ({"robot": {"name": "no-such-robot"}}, "robot.name: expected a registered robot"),
    ({"robot": {"name": "pandaa"}}, "(did you mean 'panda'?)"),
    ({"robot": {"name": "/etc/passwd"}}, "robot.name: expected a registered robot"),
    ({"robot": {"name": "planar2r", "parameters": {"m1": -2.0}}},
     "robot.parameters.m1: expected a number > 0"),
    ({"initial": {"q": [0.0]}}, "initial.q: expected a number or 2 numbers"),
    ({"metrics": {"windows": [{"name": "w", "start": 0.04, "end": 0.02}]}}, "end"),
    ({"metrics": {"windows": [{"name": "all", "start": 0.0, "end": 0.02}]}}, "unique name"),
    ({"metrics": {"windows": [{"name": "w", "start": 0.0, "end": 9.0}]}}, "<= horizon"),
    ({"log": {"signals": ["q", "bogus"]}}, "log.signals"),
    ({"load": {"sign": 2, "shape": "paper"}}, "load.sign: expected the integer 1 or -1"),
    ({"load": {"sign": True, "shape": "paper"}}, "load.sign"),
    ({"simulation": {"horizon": 1.0, "control_period": 0.002}}, "control = 'sampled'"),
    ({"simulation": {"horizon": 1.0, "control": "sampled", "control_period": 0.0015}},
     "whole multiple"),
    ({"simulation": {"horizon": 1.0, "method": "scipy", "control": "sampled"}}, "'rk4'"),
    ({"extra_section": {}}, "extra_section: unknown section"),
    ({"stifness": {"shape": "paper"}}, "did you mean [stiffness]"),
])
def test_bad_values_give_clear_config_errors(patch, needle):
    errs = _errors(_minimal(**patch))
    assert any(needle in e for e in errs), errs


def test_profile_section_errors_name_the_key_once():
    errs = _errors(_minimal(stiffness={"shape": "constant", "value": [math.nan, 5.0]}))
    assert len(errs) == 1 and errs[0].startswith("stiffness.value: expected a finite"), errs


def test_missing_sections_are_named():
    errs = _errors({"robot": {"name": "planar2r"}})
    for sec in ("controllers", "trajectory", "stiffness", "simulation"):
        assert any(e.startswith(f"{sec}: required section missing") for e in errs), errs


def test_huge_array_is_refused_before_use():
    raw = _minimal(trajectory={"shape": "waypoints", "times": list(range(200_001)),
                               "values": [0.0] * 200_001})
    errs = _errors(raw)
    assert any("at most" in e and "trajectory" in e for e in errs), errs


def test_deep_nesting_is_refused():
    piece = {"shape": "constant", "value": [0.0, 0.0]}
    for _ in range(30):
        piece = {"shape": "piecewise", "ends": [], "pieces": [piece]}
    errs = _errors(_minimal(trajectory=piece))
    assert any("nested" in e for e in errs), errs


def test_paths_outside_the_scenario_folder_are_refused(tmp_path):
    inner = tmp_path / "study"
    inner.mkdir()
    (tmp_path / "k.csv").write_text("0,5,5\n")
    for csv in ("../k.csv", str(tmp_path / "k.csv")):
        raw = _minimal(stiffness={"shape": "waypoints", "csv": csv})
        errs = _errors(raw, base_dir=inner)
        assert any(e.startswith("stiffness.csv") and ("inside the scenario's folder" in e
                                                      or "relative" in e) for e in errs), errs
    # a symlink that points outside is refused too
    (inner / "link.csv").symlink_to(tmp_path / "k.csv")
    errs = _errors(_minimal(stiffness={"shape": "waypoints", "csv": "link.csv"}), base_dir=inner)
    assert any("resolves outside" in e for e in errs), errs
    # ... and the URDF path
    errs = _errors(_minimal(robot={"urdf": "../arm.urdf"}), base_dir=inner)
    assert any(e.startswith("robot.urdf") for e in errs), errs


def test_csv_problems(tmp_path):
    def errs_for(text):
        (tmp_path / "k.csv").write_text(text)
        return _errors(_minimal(stiffness={"shape": "waypoints", "csv": "k.csv"}),
                       base_dir=tmp_path)

    assert any("columns" in e for e in errs_for("0,5,5\n1,5\n"))
    assert any("expected numbers" in e for e in errs_for("t,k1,k2\n0,5,x\n"))
    assert any("finite" in e for e in errs_for("0,5,nan\n"))
    assert any("at least one data row" in e for e in errs_for("t,k1,k2\n"))
    assert any("2 values" in e for e in errs_for("0,5,5,5\n"))
    assert any("positive-definite" in e for e in errs_for("0,5,5\n1,-1,5\n"))
    errs = _errors(_minimal(stiffness={"shape": "waypoints", "csv": "missing.csv"}),
                   base_dir=tmp_path)
    assert any("cannot read" in e for e in errs)


def test_full_matrix_waypoints_and_minimum_jerk(tmp_path):
    # 2x2 matrices row-major in the CSV: K(0) = [[6, 1], [1, 4]], K(1) = [[8, 0], [0, 8]]
    (tmp_path / "k.csv").write_text("t,k11,k12,k21,k22\n0,6,1,1,4\n1,8,0,0,8\n")
    sc = parse_scenario(_minimal(stiffness={"shape": "waypoints", "csv": "k.csv",
                                            "interpolation": "minimum_jerk"}),
                        base_dir=tmp_path)
    K0, K1 = np.array([[6.0, 1.0], [1.0, 4.0]]), np.array([[8.0, 0.0], [0.0, 8.0]])
    assert np.allclose(sc.task.stiffness(0.0), K0)
    assert np.allclose(sc.task.stiffness(1.0), K1)
    # quintic blend 10u^3 - 15u^4 + 6u^5 at u = 1/4
    u = 0.25
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    assert np.allclose(sc.task.stiffness(0.25), K0 + s * (K1 - K0), atol=1e-12)


def test_text_level_problems(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[robot\nname = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(p)
    p.write_bytes(b"\xff\xfe[robot]")
    with pytest.raises(ConfigError, match="UTF-8"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not a file"):
        load_scenario(tmp_path)
    p.write_text("x = 1\n" * 1_000_000)
    with pytest.raises(ConfigError, match="at most"):
        load_scenario(p)


def test_overrides_and_seed():
    sc = load_scenario(EXAMPLES / "paper.toml",
                       overrides=["simulation.horizon=1.5", "controllers.0.gamma=0.1",
                                  "metrics.windows=[]",
                                  "scenario.name=renamed"], seed=7)
    assert sc.sim["horizon"] == 1.5 and sc.controllers["mrac"].gamma == 0.1
    assert sc.name == "renamed" and sc.seed == 7 and sc.resolved["scenario"]["seed"] == 7
    with pytest.raises(ConfigError, match="does not address"):
        load_scenario(EXAMPLES / "paper.toml", overrides=["controllers.9.gamma=1"])
    with pytest.raises(ConfigError, match="KEY.PATH=VALUE"):
        load_scenario(EXAMPLES / "paper.toml", overrides=["nonsense"])
    with pytest.raises(ConfigError, match="seed"):
        load_scenario(EXAMPLES / "paper.toml", seed=-1)


def test_default_labels_are_unique():
    sc = parse_scenario(_minimal(controllers=[{"type": "mrac"}, {"type": "mrac", "gamma": 0.1},
                                              {"type": "comparison"}]))
    assert list(sc.controllers) == ["mrac", "mrac-2", "comparison"]
    assert sc.controllers["mrac-2"].gamma == 0.1


# --- resolved scenario: round trip and exact re-run -------------------------------------

def test_resolved_dump_reparses_to_the_same_resolved_data(tmp_path):
    for name in ("paper.toml", "waypoints.toml"):
        sc = load_scenario(EXAMPLES / name)
        p = sc.dump(tmp_path / f"r-{name}")
        again = load_scenario(p)
        assert again.resolved == sc.resolved
        pj = sc.dump(tmp_path / f"r-{name}.json")
        assert load_scenario(pj).resolved == sc.resolved


def test_saved_scenario_reruns_to_identical_metrics(tmp_path):
    sc = load_scenario(EXAMPLES / "waypoints.toml")
    sc.run().save(tmp_path / "a", figures=False)
    # the copy of the resolved scenario works from anywhere: move the result folder away
    shutil.move(tmp_path / "a", tmp_path / "moved")
    load_scenario(tmp_path / "moved" / "scenario.toml").run().save(tmp_path / "b", figures=False)
    a = (tmp_path / "moved" / "metrics.json").read_bytes()
    b = (tmp_path / "b" / "metrics.json").read_bytes()
    assert a == b
    m = json.loads(a)
    assert set(m["windows"]) == {"all", "moving", "contact", "settle"}


def test_toml_writer_round_trips_exact_floats_and_odd_strings():
    rng = np.random.default_rng(3)
    data = {"a": {"x": [float(v) for v in rng.standard_normal(20) * 10.0 ** rng.integers(-30, 30, 20)],
                  "s": 'quote " back \\ tab \t del \x7f unicode é', "b": True, "i": -3,
                  "nested": {"k": [[1.0, 2.0], [3.0, 4.0]]}},
            "arr": [{"p": 1, "q": {"r": [1e-300, 5e-324]}}, {"p": 2}],
            "weird key": 1.5}
    assert tomllib.loads(dumps(data)) == data


# --- hypothesis: never anything but ConfigError or a valid scenario ---------------------

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_values = st.recursive(_scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                     st.dictionaries(st.text(max_size=6), c,
                                                                     max_size=4)),
                       max_leaves=12)
_keys = st.sampled_from(["robot", "controllers", "trajectory", "stiffness", "damping", "load",
                         "initial", "simulation", "log", "metrics", "scenario", "shape", "value",
                         "name", "type", "horizon", "dt", "gamma", "offset", "amplitude",
                         "omega", "times", "values", "sign", "q", "ends", "pieces"])


def _mutate(draw, raw):
    """Replace a random path of a valid scenario by a random value."""
    node = raw
    path = []
    while isinstance(node, (dict, list)) and node and draw(st.booleans()):
        if isinstance(node, dict):
            k = draw(st.sampled_from(sorted(node)))
        else:
            k = draw(st.integers(0, len(node) - 1))
        path.append(k)
        node = node[k]
    value = draw(_values)
    target = raw
    for k in path[:-1]:
        target = target[k]
    if not path:
        raw[draw(_keys)] = value
    elif draw(st.booleans()) and isinstance(target, dict):
        target[draw(_keys)] = value
    else:
        target[path[-1]] = value
    return raw


@st.composite
def _scenarios(draw):
    base = _minimal(load={"shape": "step", "value": [1.0, -1.0], "t_on": 0.01, "t_off": 0.03},
                    controllers=[{"type": "mrac"}, {"type": "comparison"}],
                    metrics={"windows": [{"name": "w", "start": 0.0, "end": 0.02}]})
    for _ in range(draw(st.integers(1, 3))):
        base = _mutate(draw, base)
    return base


# mostly valid numbers, sometimes values at or beyond the bounds (about 1 in 10)
_num = st.one_of(*([st.floats(0.5, 50.0)] * 9),
                 st.sampled_from([0.0, -1.0, 1e-9, 1e9, 1e13, math.nan, math.inf]))


@st.composite
def _plausible(draw, _num=_num):
    """Scenarios built from values that straddle the valid ranges (some of them valid)."""
    ctrl = draw(st.sampled_from([
        {"type": "mrac", "gamma": draw(_num), "Gamma": draw(_num),
         "gain_model": draw(st.sampled_from(["true", "nominal", "estimate"])),
         "include_lambda_dot": draw(st.booleans()), "force_compensation": draw(st.booleans())},
        {"type": "comparison", "gamma": draw(_num),
         "law_model": draw(st.sampled_from(["zero", "true", "nominal"]))},
        {"type": "model_based", "H": draw(st.sampled_from(["model", [1.0, 0.5], [0.0, 1.0]])),
         "alpha": draw(_num), "model": draw(st.sampled_from(["true", "nominal", "zero"]))},
    ]))
    k = draw(st.sampled_from([
        {"shape": "constant", "value": [draw(_num), draw(_num)]},
        {"shape": "sinusoid", "offset": draw(_num), "amplitude": draw(_num),
         "frequency": draw(_num)},
        {"shape": "waypoints", "times": [0.0, draw(st.floats(0.0, 0.1))],
         "values": [[draw(_num), 5.0], [5.0, draw(_num)]]},
        {"shape": "paper"},
    ]))
    dt = draw(st.sampled_from([1e-3] * 6 + [5e-4, 2e-3, -1e-3, 0.0]))
    sim = {"horizon": draw(st.sampled_from([0.02] * 4 + [0.05, 0.0505, 0.0])), "dt": dt,
           "control": draw(st.sampled_from(["continuous", "sampled"]))}
    if sim["control"] == "sampled":
        sim["control_period"] = draw(st.sampled_from([abs(dt) or 1e-3, 2 * abs(dt) or 2e-3, 0.0015]))
    raw = _minimal(controllers=[ctrl, {"type": "mrac"}], stiffness=k, simulation=sim,
                   damping={"shape": "constant", "value": [draw(_num), 4.0]},
                   load={"sign": draw(st.sampled_from([1, -1])), "shape": "step",
                         "value": [draw(_num), 0.0], "t_on": draw(st.floats(0.0, 0.1))},
                   robot={"name": "planar2r", "gravity": draw(st.sampled_from([0.0, 9.81])),
                          "nominal": {"scale": draw(st.sampled_from([1.0] * 4 + [0.5, 2.0, -1.0]))}},
                   initial={"q": draw(st.sampled_from(["desired"] * 3 + [[0.1, 0.2]] * 2 + [[0.0]]))})
    return raw


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(_scenarios(), _plausible(), _plausible(st.floats(0.5, 50.0))))
def test_hypothesis_files_give_config_error_or_valid_run(raw):
    try:
        sc = parse_scenario(raw)
    except ConfigError as exc:
        assert exc.errors and all(isinstance(e, str) and e for e in exc.errors)
        return
    if sc.sim["horizon"] / sc.sim["dt"] > 2000:
        return  # valid, but too long for this test; the shape of the run is tested elsewhere
    study = sc.run()
    for r in study.results.values():
        assert r.status in ("ok", "diverged")
        assert np.all(np.isfinite(r.signals["tau_a"]))


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=300))
def test_hypothesis_random_text_never_crashes(text):
    from tvic.scenario import parse_text

    try:
        parse_scenario(parse_text(text))
    except ConfigError:
        pass


# --- the user guide ------------------------------------------------------------------------

def test_user_guide_key_reference_is_current_and_complete():
    from tvic.scenario import schema as S
    from tvic.scenario.docs import BEGIN, END, key_reference

    text = (EXAMPLES.parent / "docs" / "scenario.md").read_text()
    assert text.split(BEGIN)[1].split(END)[0].strip() == key_reference().strip()
    models = [S.ScenarioInfo, S.RobotSpec, S.Planar2RParams, S.NominalSpec, S.PayloadSpec,
              S.MRACSpec, S.ComparisonSpec, S.ModelBasedSpec, S.InitialSpec, S.SimulationSpec,
              S.LogSpec, S.MetricsSpec, S.WindowSpec, *S.PROFILE_SPECS.values()]
    for m in models:
        for name, f in m.model_fields.items():
            assert f.description, (m.__name__, name)
            assert f"| `{name}` |" in text, (m.__name__, name)


def test_user_guide_first_example_is_valid():
    text = (EXAMPLES.parent / "docs" / "scenario.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    sc = parse_scenario(tomllib.loads(block))
    assert list(sc.controllers) == ["mrac", "comparison"] and sc.sim["horizon"] == 10.0


def test_every_profile_shape_and_controller_type_has_a_builder():
    from tvic.controllers import CONTROLLERS
    from tvic.scenario.building import CONTROLLER_BUILDERS, PROFILE_BUILDERS

    assert set(PROFILE_BUILDERS) == set(S_PROFILE_SPECS())
    assert set(CONTROLLER_BUILDERS) == set(S_CONTROLLER_SPECS()) == set(CONTROLLERS)


def S_PROFILE_SPECS():
    from tvic.scenario import schema as S

    return S.PROFILE_SPECS


def S_CONTROLLER_SPECS():
    from tvic.scenario import schema as S

    return S.CONTROLLER_SPECS
