"""The scenario commands: tvic simulate, check, plot (exit statuses, files, no tracebacks)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tvic.cli import app

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SRC = Path(__file__).resolve().parent.parent / "src"
runner = CliRunner()

GOOD = """
[robot]
name = "planar2r"
[[controllers]]
type = "mrac"
[[controllers]]
type = "comparison"
[trajectory]
shape = "paper"
[stiffness]
shape = "paper"
[load]
shape = "step"
value = [1.0, -1.0]
t_on = 0.1
[simulation]
horizon = 0.3
"""


def _run(*args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def test_help_on_every_scenario_command():
    for cmd in ("simulate", "check", "plot"):
        res = _run(cmd, "--help")
        assert res.exit_code == 0
        assert "--quiet" in res.output and "--out" in res.output
    for cmd in ("simulate", "check"):
        assert "--seed" in _run(cmd, "--help").output


def test_simulate_writes_the_standard_files(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(GOOD)
    out = tmp_path / "out"
    res = _run("simulate", scen, "--out", out)
    assert res.exit_code == 0, res.output
    assert "rmse_e" in res.output and "mrac" in res.output and "comparison" in res.output
    for f in ("signals.npz", "metrics.json", "scenario.toml", "runs.json", "report.md",
              "figures/errors.png"):
        assert (out / f).is_file(), f
    with np.load(out / "signals.npz") as z:
        units = json.loads(str(z["__units__"]))
        assert units["q"] == "rad" and units["tau_a"] == "Nm"
        assert z["mrac/q"].shape == (301, 2) and z["comparison/t"][-1] == pytest.approx(0.3)
        assert z["mrac/K"].shape == (301, 2, 2)  # time-first
        # the stored signals are the run's: e = q - q_d
        assert np.array_equal(z["mrac/e"], z["mrac/q"] - z["mrac/q_d"])
    m = json.loads((out / "metrics.json").read_text())
    e = np.load(out / "signals.npz")["mrac/e"]
    assert m["controllers"]["mrac"]["windows"]["all"]["rmse_e"] == \
        pytest.approx(np.sqrt(np.mean(e**2, axis=0)).tolist(), rel=1e-12)
    report = (out / "report.md").read_text()
    assert "| mrac |" in report and "| comparison |" in report and "figures/errors.png" in report


def test_rerun_of_saved_scenario_reproduces_metrics_json(tmp_path):
    out1, out2 = tmp_path / "a", tmp_path / "b"
    assert _run("simulate", EXAMPLES / "waypoints.toml", "-o", out1, "-q",
                "--no-figures").exit_code == 0
    assert _run("simulate", out1 / "scenario.toml", "-o", out2, "-q",
                "--no-figures").exit_code == 0
    assert (out1 / "metrics.json").read_bytes() == (out2 / "metrics.json").read_bytes()


def test_seed_is_recorded(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(GOOD)
    assert _run("simulate", scen, "-o", tmp_path / "o", "-q", "--seed", "42",
                "--no-figures").exit_code == 0
    import tomllib

    assert tomllib.loads((tmp_path / "o" / "scenario.toml").read_text())["scenario"]["seed"] == 42
    assert _run("simulate", scen, "-o", tmp_path / "o2", "-q", "--seed", "-3").exit_code == 2


def test_quiet_prints_nothing(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(GOOD)
    res = _run("simulate", scen, "-o", tmp_path / "o", "--quiet", "--no-figures")
    assert res.exit_code == 0 and res.stdout.strip() == ""


def test_diverged_run_exits_1(tmp_path):
    scen = tmp_path / "s.toml"
    # an enormous adaptation rate with estimate-based gains blows the 2R up
    scen.write_text(GOOD.replace('type = "mrac"', 'type = "mrac"\nGamma = 1e-9\n'
                                 'gain_model = "estimate"\nmass_floor = 1e-9')
                    .replace("horizon = 0.3", "horizon = 2.0"))
    res = _run("simulate", scen, "-o", tmp_path / "o", "--no-figures")
    assert res.exit_code == 1, res.output
    runs = json.loads((tmp_path / "o" / "runs.json").read_text())
    assert runs["mrac"]["status"] == "diverged" and runs["mrac"]["message"]
    assert runs["comparison"]["status"] == "ok"


HOSTILE = {
    "wrong type": GOOD.replace("horizon = 0.3", 'horizon = "long"'),
    "missing section": GOOD.replace("[simulation]\nhorizon = 0.3", ""),
    "negative dt": GOOD + "dt = -0.001\n",
    "nan": GOOD.replace("value = [1.0, -1.0]", "value = [nan, -1.0]"),
    "inf": GOOD.replace("horizon = 0.3", "horizon = inf"),
    "unknown key": GOOD.replace("[robot]", "[robot]\ncolour = 'red'"),
    "huge array": GOOD.replace("value = [1.0, -1.0]",
                               "value = [" + ", ".join(["1.0"] * 200_001) + "]"),
    "path outside": GOOD.replace('[stiffness]\nshape = "paper"',
                                 '[stiffness]\nshape = "waypoints"\ncsv = "../../k.csv"'),
    "absolute csv": GOOD.replace('[stiffness]\nshape = "paper"',
                                 '[stiffness]\nshape = "waypoints"\ncsv = "/etc/passwd"'),
    "urdf outside": GOOD.replace('name = "planar2r"', 'urdf = "../../../x.urdf"'),
    "not toml": "[robot\nname=",
    "binary": "\x00\x01\x02",
    "empty": "",
    "top-level array": "robot = [1, 2]",
    "deep": "a = " + "[" * 2000 + "]" * 2000,
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_files_exit_2_with_a_clear_message(tmp_path, name):
    d = tmp_path / "a" / "b"
    d.mkdir(parents=True)
    scen = d / "s.toml"
    scen.write_text(HOSTILE[name])
    for cmd in ("simulate", "check"):
        res = _run(cmd, scen, "-o", tmp_path / "o")
        assert res.exit_code == 2, (name, cmd, res.output)
        assert "Traceback" not in res.output
        assert "error" in res.output


def test_missing_file_and_directory_exit_2(tmp_path):
    assert _run("simulate", tmp_path / "nope.toml").exit_code == 2
    assert _run("simulate", tmp_path).exit_code == 2
    res = _run("plot", tmp_path)
    assert res.exit_code == 2 and "not a tvic result" in res.output


def test_error_names_key_range_and_value(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(GOOD + "dt = -0.001\n" + '[[controllers]]\ntype = "mrac"\ngamma = 0\n')
    res = _run("simulate", scen)
    assert res.exit_code == 2
    assert "simulation.dt: expected a number > 0" in res.output and "-0.001" in res.output
    assert "controllers[2].gamma: expected a number > 0" in res.output
    assert "2 problems" in res.output


def test_plot_redraws_figures(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(GOOD)
    out = tmp_path / "o"
    assert _run("simulate", scen, "-o", out, "-q", "--no-figures").exit_code == 0
    assert not (out / "figures").exists()
    res = _run("plot", out, "--format", "svg", "-o", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "figs" / "errors.svg").is_file()
    assert _run("plot", out, "--format", "gif").exit_code == 2


def test_check_passes_for_a_certified_schedule_and_fails_otherwise(tmp_path):
    base = """
[robot]
name = "planar2r"
[[controllers]]
type = "model_based"
H = [1.0, 0.5]
alpha = 2.0
[trajectory]
shape = "paper"
[stiffness]
shape = "sinusoid"
offset = [20.0, 20.0]
amplitude = [5.0, 5.0]
frequency = 0.5
[damping]
shape = "constant"
value = [DAMP]
[simulation]
horizon = 5.0
"""
    # (3b) D - alpha H > 0 needs D > (2, 1): (6, 4) holds, (1.5, 4) does not (margin -0.5)
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(base.replace("DAMP", "6.0, 4.0"))
    bad.write_text(base.replace("DAMP", "1.5, 4.0"))
    res = _run("check", good, "-o", tmp_path / "g")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "g" / "margins.png").is_file()
    cert = json.loads((tmp_path / "g" / "certificate.json").read_text())
    assert cert["passed"] is True
    res = _run("check", bad, "-o", tmp_path / "b")
    assert res.exit_code == 1, res.output
    cert = json.loads((tmp_path / "b" / "certificate.json").read_text())
    c3b = [c for c in cert["controllers"]["model_based"]["conditions"] if c["key"] == "3b"][0]
    assert c3b["status"] == "fail" and c3b["margin"] == pytest.approx(-0.5, abs=1e-9)


def test_no_traceback_through_the_real_entry_point(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(HOSTILE["negative dt"])
    p = subprocess.run([sys.executable, "-m", "tvic.cli", "simulate", str(scen)],
                       capture_output=True, text=True, env={"PYTHONPATH": str(SRC),
                                                            "PATH": "/usr/bin:/bin"})
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "simulation.dt" in p.stderr


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(alphabet=st.sampled_from(list("[]=\"'.,{}\n #-_0123456789abcdeinrstuxy")),
               max_size=120))
def test_hypothesis_cli_exit_status_is_0_1_or_2(tmp_path, text):
    scen = tmp_path / "h.toml"
    scen.write_text(GOOD + "\n" + text)
    res = runner.invoke(app, ["simulate", str(scen), "-o", str(tmp_path / "o"), "-q",
                              "--no-figures"])
    assert res.exit_code in (0, 1, 2)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception


def test_check_on_the_paper_scenario_reports_the_indefinite_K_D(tmp_path):
    """SPEC section 3: in the paper's scenario sym(K_D) is indefinite during part of the
    first 6 s and q_d' jumps at t = 6 s; the comparison controller has no applicable check."""
    res = _run("check", EXAMPLES / "paper.toml", "-o", tmp_path / "c", "--horizon", "8",
               "--set", "metrics.windows=[]")
    assert res.exit_code == 1, res.output
    cert = json.loads((tmp_path / "c" / "certificate.json").read_text())
    rows = {c["key"]: c for c in cert["controllers"]["mrac (Theorem 1)"]["conditions"]}
    assert rows["kd"]["status"] == "fail" and rows["kd"]["margin"] < 0
    assert 0.0 <= rows["kd"]["worst_time"] < 6.0
    assert rows["Gamma"]["status"] == "pass" and rows["Gamma"]["margin"] == pytest.approx(80.0)
    assert rows["continuity"]["status"] == "fail" and rows["continuity"]["worst_time"] == \
        pytest.approx(6.0)
    assert "not_checked" in cert["controllers"]["comparison"]
    assert (tmp_path / "c" / "margins.png").is_file()
