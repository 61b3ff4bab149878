"""`tvic simulate` warns before running when the Theorem 2 gains violate Theorem 1."""
import re
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from tvic.cli import app
from tvic.paper import paper_scenario

EX = Path(__file__).resolve().parents[1] / "examples"


def test_simulate_warns_before_running_the_paper_scenario(tmp_path):
    args = ["simulate", str(EX / "paper.toml"), "--horizon", "2", "--set", "metrics.windows=[]",
            "-o", str(tmp_path / "a"), "--no-figures"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "warning:" in r.output and "K_D" in r.output
    m = re.search(r"lambda_min\(sym K_D\) = (-?[0-9.]+) at t = ([0-9.]+) s", r.output)
    assert m, r.output
    worst, t_worst = float(m.group(1)), float(m.group(2))
    # brute force, independently: K_D = K(t) M(q_d)/gamma - C(q_d, dq_d) along the desired
    # motion on a 0.1 ms grid of [0, 2] s, with the model's public M and C
    sc = paper_scenario()
    ts = np.arange(0.0, 2.0 + 1e-12, 1e-4)
    lam = []
    for t in ts:
        ref = sc.task.reference(t)
        KD = ref.K @ sc.plant.mass_matrix(ref.qd) / 0.04 - sc.plant.coriolis(ref.qd, ref.dqd)
        lam.append(np.linalg.eigvalsh(0.5 * (KD + KD.T))[0])
    lam = np.array(lam)
    assert abs(worst - lam.min()) <= 0.01 * abs(lam.min())  # printed to 4 digits, sampled grid
    assert abs(t_worst - ts[np.argmin(lam)]) < 5e-3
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
