"""The first hour of a new user (issue 11, item 7): one report of every problem, suggestions,
--quiet, tables labelled by joint, help texts with their defaults."""
from __future__ import annotations

from types import SimpleNamespace

import pytest
from rich.console import Console
from typer.testing import CliRunner

from tvic.cli import app
from tvic.cli.simulate import metric_table
from tvic.errors import ConfigError
from tvic.scenario import load_scenario

runner = CliRunner()

MANY_MISTAKES = """
[robot]
name = "planar2r"
[[controllers]]
type = "mracc"
[[controllers]]
type = "comparison"
gamma = -1
[trajectory]
shape = "waypoints"
csv = "missing.csv"
[stiffness]
shape = "constant"
value = [1.0, 2.0, 3.0]
[load]
shape = "step"
value = [1.0, 1.0]
t_on = 5.0
t_off = 2.0
[simulation]
horizon = 1.0
dt = -0.001
[metrics]
windows = [{name = "w", start = 0.0, end = 5.0}]
"""


def test_every_problem_of_a_scenario_in_one_report(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(MANY_MISTAKES)
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    errs = info.value.errors
    expected = [
        "controllers[0].type: expected one of 'mrac', 'comparison', 'model_based', got 'mracc' "
        "(did you mean 'mrac'?)",
        "controllers[1].gamma: expected a number > 0",
        "simulation.dt: expected a number > 0",
        "trajectory.csv: cannot read",                       # missing file
        "stiffness.value: expected a number, 2 numbers",     # shape
        "load.t_off: expected a time > t_on = 5.0",          # t_off before t_on
        "metrics.windows[0].end: expected a time <= horizon = 1.0",  # window beyond horizon
    ]
    for e in expected:
        assert sum(x.startswith(e) for x in errs) == 1, (e, errs)
    assert len(errs) == len(expected), errs
    res = runner.invoke(app, ["simulate", str(p)])
    assert res.exit_code == 2 and "7 problems" in res.output


def test_quiet_prints_errors_only_and_warnings_go_into_the_result(tmp_path):
    from tests.test_cli import GOOD

    p = tmp_path / "s.toml"
    p.write_text(GOOD)  # the paper's gains on this schedule: the Theorem 1 pre-check warns
    loud = runner.invoke(app, ["simulate", str(p), "-o", str(tmp_path / "a"), "--no-figures"])
    assert loud.exit_code == 0 and "warning:" in loud.output
    quiet = runner.invoke(app, ["simulate", str(p), "-o", str(tmp_path / "b"), "--no-figures",
                                "-q"])
    assert quiet.exit_code == 0 and quiet.output.strip() == ""
    report = (tmp_path / "b" / "report.md").read_text()
    assert "## Warnings" in report and "Theorem 1" in report


def _fake_study(n_joints):
    per = [0.1 * (j + 1) for j in range(n_joints)]
    m = {"rmse_e": per, "peak_e": per, "rmse_tau": per, "mean_tau": [-x for x in per]}
    metrics = {"windows": {"all": [0.0, 1.0]},
               "controllers": {"mrac": {"status": "ok", "windows": {"all": m}}}}
    return SimpleNamespace(name="x", metrics=metrics, not_run={},
                           metric_rows=lambda: [("mrac", "all", "ok", m)])


def _render(table):
    con = Console(width=200, record=True)
    con.print(table)
    return con.export_text()


def test_metric_table_is_labelled_by_joint():
    two = _render(metric_table(_fake_study(2)))
    assert "j1 0.1" in two and "j2 0.2" in two
    seven = _render(metric_table(_fake_study(7)))
    # the largest |value| over the 7 joints, with its joint: 0.7 at joint 7 (and -0.7)
    assert "0.7 (j7)" in seven and "-0.7 (j7)" in seven and "largest |value|" in seven
    assert seven.count("(j7)") == 4  # one cell per metric, not 7 unlabelled lines


@pytest.mark.parametrize("cmd", ["simulate", "plot", "reproduce"])
def test_help_shows_defaults_without_lost_placeholders(cmd):
    res = runner.invoke(app, [cmd, "--help"], terminal_width=200)
    assert res.exit_code == 0
    assert "results//" not in res.output and "[default: results/]" not in res.output
    if cmd in ("simulate", "reproduce"):
        assert "results/" in res.output and "NNN" in res.output
        assert "--overwrite" in res.output


def test_a_broken_robot_does_not_hide_the_other_problems(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(MANY_MISTAKES.replace('name = "planar2r"', 'name = "planar3r"'))
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    errs = info.value.errors
    for e in ("robot.name: expected a registered robot", "trajectory.csv: cannot read",
              "load.t_off: expected a time > t_on = 5.0",
              "metrics.windows[0].end: expected a time <= horizon = 1.0",
              "controllers[0].type: expected one of"):
        assert sum(x.startswith(e) for x in errs) == 1, (e, errs)
