"""Each failure mode listed in issue 11's "Why" that belongs to the loader, the CLI or the
profiles, as a regression test: exit 2 with a message naming the key, never a traceback."""
from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic import profiles as P
from tvic.cli import app
from tvic.cli.simulate import Signals
from tvic.errors import ValidationError

runner = CliRunner()

GOOD = """
[robot]
name = "planar2r"
[[controllers]]
type = "mrac"
[trajectory]
shape = "paper"
[stiffness]
shape = "paper"
[load]
shape = "step"
value = [1.0, -1.0]
t_on = 0.05
[simulation]
horizon = 0.1
"""

HUGE = "1" + "0" * 400  # an integer beyond the float range


def _sim(tmp_path, *args, text=GOOD, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    res = runner.invoke(app, ["simulate", str(p), "-o", str(tmp_path / "o"), "-q",
                              "--no-figures", *args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


@pytest.mark.parametrize("override,key", [
    (f"simulation.horizon={HUGE}", "simulation.horizon"),
    (f"controllers.0.gamma={HUGE}", "controllers[0].gamma"),
    (f"initial.dq=[{HUGE}, 0]", "initial.dq"),
    (f"load.value=[{HUGE}, 0]", "load.value"),
    (f"load.t_on={HUGE}", "load.t_on"),
    ("stiffness=1", "stiffness"),
    (f"scenario.seed={HUGE}", "scenario.seed"),
    ("simulation.dt=5e-324", "simulation.horizon"),
    ("simulation.dt=1e-300", "simulation.horizon"),
    ("simulation.control_period=1e308", "simulation.control_period"),
])
def test_overflowing_numbers_exit_2_naming_the_key(tmp_path, override, key):
    res = _sim(tmp_path, "--set", override)
    assert res.exit_code == 2, res.output
    assert key in res.output and "Traceback" not in res.output


def test_nul_byte_and_symlink_loop_in_the_scenario_path_exit_2(tmp_path):
    res = runner.invoke(app, ["simulate", str(tmp_path / "a\x00b.toml")])
    assert res.exit_code == 2
    loop = tmp_path / "loop.toml"
    os.symlink(loop, loop)
    res = runner.invoke(app, ["simulate", str(loop)])
    assert res.exit_code == 2 and "symbolic links" in res.output
    csv_nul = GOOD.replace('[trajectory]\nshape = "paper"',
                           '[trajectory]\nshape = "waypoints"\ncsv = "a\\u0000b.csv"')
    res = _sim(tmp_path, text=csv_nul)
    assert res.exit_code == 2 and "trajectory.csv" in res.output


def test_robot_name_is_never_read_as_a_path(tmp_path):
    for name in ("/etc/passwd", "../../robot.urdf", "sub/robot"):
        res = _sim(tmp_path, "--set", f"robot.name={name!r}")
        assert res.exit_code == 2
        assert "robot.name: expected a registered robot" in res.output
        assert "well-formed" not in res.output  # nothing was opened


def test_urdf_files_are_capped_like_the_other_files(tmp_path):
    from tvic.scenario import MAX_FILE_BYTES

    big = tmp_path / "big.urdf"
    with open(big, "wb") as f:  # sparse: the size without the disk
        f.truncate(MAX_FILE_BYTES + 1)
    text = GOOD.replace('name = "planar2r"', 'urdf = "big.urdf"')
    res = _sim(tmp_path, text=text)
    assert res.exit_code == 2
    assert f"robot.urdf: expected a file of at most {MAX_FILE_BYTES} bytes" in res.output


def test_step_profile_checks_its_arguments_at_construction():
    with pytest.raises(ValidationError, match="t_off"):
        P.Step([1.0], 1.0, -math.inf)
    with pytest.raises(ValidationError, match="t_off"):
        P.Step([1.0], 1.0, math.nan)
    with pytest.raises(ValidationError, match="t_off"):
        P.Step([1.0], 2.0, 1.0)
    with pytest.raises(ValidationError, match="t_on"):
        P.Step([1.0], math.inf)
    s = P.Step([2.0], 1.0)  # +inf: stays on
    assert s(0.5)[0] == 0.0 and s(1e9)[0] == 2.0
    s = P.Step([2.0], 1.0, 3.0)
    assert [s(t)[0] for t in (1.0, 1.5, 3.0, 3.5)] == [0.0, 2.0, 2.0, 0.0]


def test_profiles_refuse_overflowing_waypoints_and_non_vector_diagonals():
    with pytest.raises(ValidationError, match="times"):
        P.PiecewiseLinear([0.0, 5e-324], [[0.0], [1.0]])
    with pytest.raises(ValidationError, match="times"):
        P.MinimumJerk([0.0, 1e-70], [[0.0], [1.0]])  # 15 / (1e-70)^5 overflows
    m = P.MinimumJerk([0.0, 1e-3], [[0.0], [1.0]])  # close but finite: accepted
    assert m(1e-3)[0] == pytest.approx(1.0)
    with pytest.raises(ValidationError, match="diagonal"):
        P.Diagonal(P.Constant(np.eye(2)))
    with pytest.raises(ValidationError, match="diagonal"):
        P.Diagonal(np.ones(2))


def test_signals_are_held_back_while_results_are_written():
    with Signals() as sigs:
        with sigs.deferred():
            os.kill(os.getpid(), signal.SIGTERM)  # no KeyboardInterrupt inside
            for _ in range(100):
                pass
        assert sigs.received == signal.SIGTERM and sigs.exit_code == 143
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100):
                pass
    assert signal.getsignal(signal.SIGTERM) is not sigs._handler  # restored


def test_warnings_of_the_run_do_not_reach_a_quiet_user(tmp_path):
    res = _sim(tmp_path)  # -q: the Theorem 1 pre-check warns on this schedule
    assert res.exit_code == 0 and res.output.strip() == ""


def test_plot_with_a_bad_out_exits_2(tmp_path):
    res = _sim(tmp_path)
    assert res.exit_code == 0
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (str(tmp_path / "a\x00b"), str(f / "figs")):
        r = runner.invoke(app, ["plot", str(tmp_path / "o"), "--out", out, "-q"])
        assert r.exit_code == 2 and "--out" in r.output, r.output
        assert r.exception is None or isinstance(r.exception, SystemExit)
