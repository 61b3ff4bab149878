"""`tvic simulate` warns before running when the Theorem 2 gains violate Theorem 1."""
from pathlib import Path

from typer.testing import CliRunner

from tvic.cli import app

EX = Path(__file__).resolve().parents[1] / "examples"


def test_simulate_warns_before_running_the_paper_scenario(tmp_path):
    args = ["simulate", str(EX / "paper.toml"), "--horizon", "2", "--set", "metrics.windows=[]",
            "-o", str(tmp_path / "a"), "--no-figures"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "warning:" in r.output and "K_D" in r.output and "-11.79" in r.output
    r = CliRunner().invoke(app, args + ["--no-precheck", "--overwrite"])  # same -o folder
    assert r.exit_code == 0 and "warning:" not in r.output


def test_no_warning_when_theorem1_holds(tmp_path):
    """Isotropic constant K on the 2R held at rest: K_D = k M / gamma > 0, nothing to warn."""
    f = tmp_path / "rest.toml"
    f.write_text("""
[robot]
name = "planar2r"

[[controllers]]
type = "mrac"
gamma = 0.04
Gamma = 80.0

[trajectory]
shape = "constant"
value = [0.785, -0.785]

[stiffness]
shape = "constant"
value = [5.0, 5.0]

[simulation]
horizon = 1.0
dt = 0.001
""")
    r = CliRunner().invoke(app, ["simulate", str(f), "-o", str(tmp_path / "b"), "--no-figures"])
    assert r.exit_code == 0, r.output
    assert "warning:" not in r.output, r.output
