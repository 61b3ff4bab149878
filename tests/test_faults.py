"""The fault suite at reduced length (120 s instead of 600 s) on the paper's 2R.

Checks the pass figures that the theory of docs/robustness.md guarantees or the issue
states: the box-projected estimate never leaves its box under any fault (exact with the
step cap), the box law's runs stay finite, the RMSE under the 0.01 rad / 0.05 rad/s noise is
within 2 x the noise-free RMSE, sigma-modification keeps the drift under the disturbance
below 1 % of |rho| and below the plain law's (the reference it improves on). Each figure is
recomputed here from the logged signals, not read from the suite's own verdicts."""
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic.cli import app
from tvic.faults import DRIFT_MAX, FAULTS, paper_base, run_faults, run_one, _faults

HORIZON = 120.0
SUBSET = ("none", "noise", "delay1", "drop5", "friction", "disturbance", "payload",
          "saturation")


@pytest.fixture(scope="module")
def suite():
    return run_faults(paper_base(), horizon=HORIZON, faults=SUBSET, log_every=20)


def _row(suite, fault, law):
    return next(r for r in suite["rows"] if r["fault"] == fault and r["law"] == law)


def test_every_fault_and_law_ran(suite):
    assert {(r["fault"], r["law"]) for r in suite["rows"]} == \
        {(f, l) for f in SUBSET for l in ("plain", "sigma", "box")}
    assert set(SUBSET) <= set(FAULTS)


def test_box_estimate_stays_in_its_box_under_every_fault():
    base = paper_base()
    box = base.law("box").adaptation
    for f in _faults(2):
        if f.name not in SUBSET:
            continue
        r = run_one(base, f, "box", HORIZON, log_every=20)
        assert r.status == "ok", (f.name, r.message)
        for k, v in r.signals.items():
            assert np.all(np.isfinite(v)), (f.name, k)
        x = r.signals["rho_hat"]
        assert np.all(x >= box.lower - 1e-12) and np.all(x <= box.upper + 1e-12), f.name


def test_noise_rmse_within_twice_the_noise_free(suite):
    for law in ("plain", "sigma", "box"):
        clean, noisy = _row(suite, "none", law), _row(suite, "noise", law)
        assert noisy["status"] == "ok"
        assert noisy["rmse"] <= 2.0 * clean["rmse"], law
        assert noisy["noise_rmse"] is True


def test_sigma_modification_stops_the_drift_under_the_disturbance():
    base = paper_base()
    f = next(x for x in _faults(2) if x.name == "disturbance")
    nr = np.linalg.norm(base.plant.parameters())
    drift = {}
    for law in ("plain", "sigma"):
        x = run_one(base, f, law, HORIZON, log_every=20).signals["rho_hat"]
        drift[law] = np.linalg.norm(x[-1] - x[len(x) // 2]) / nr
    assert drift["sigma"] < DRIFT_MAX
    assert drift["sigma"] < 0.1 * drift["plain"]   # the reference it improves on


def test_report_and_cli(tmp_path, suite):
    from tvic.faults import write_report

    out = write_report(suite, tmp_path / "rep")
    text = (out / "report.md").read_text()
    # one table row per run, with the fault and the law
    for r in suite["rows"]:
        assert f"| {r['fault']} | {r['law']} |" in text
    assert (out / "drift.png").stat().st_size > 0
    data = json.loads((out / "faults.json").read_text())
    assert data["n_checks"] == len([1 for r in suite["rows"] for k in
                                    ("finite", "in_set", "drift_pass", "noise_rmse") if k in r])
    res = CliRunner().invoke(app, ["faults", "--horizon", "1", "--fault", "payload",
                                   "--no-safe-start", "--out", str(tmp_path / "cli")])
    assert res.exit_code in (0, 1), res.output
    assert (tmp_path / "cli" / "report.md").exists()
    res = CliRunner().invoke(app, ["faults", "--horizon", "1", "--fault", "nope",
                                   "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2


def test_a_diverged_run_does_not_pass_the_drift_or_noise_figures():
    # a run stopped early: its RMSE and drift are of the part before the stop, which
    # proves nothing; the same arrays with status "ok" pass both figures
    from tvic.faults import _figures
    from tvic.simulation import SimulationResult

    base = paper_base()
    m = 11
    t = np.arange(m) * 1e-3
    rho = base.plant.parameters()
    sig = {"t": t, "e": np.full((m, 2), 1e-3), "rho_hat": np.tile(rho, (m, 1)),
           "tau_a": np.ones((m, 2)), "dq": np.zeros((m, 2)), "q": np.zeros((m, 2))}
    for status, expect in (("ok", True), ("diverged", False)):
        fig = _figures(base, "sigma", SimulationResult(dict(sig), status=status), 1e-3)
        assert fig["drift"] == 0.0 and fig["noise_ratio"] == 1.0
        assert fig["drift_pass"] is expect and fig["noise_rmse"] is expect


def test_drift_figure_marks_the_runs_that_stopped(tmp_path):
    from tvic.faults import _plot

    rows = [{"fault": "payload", "law": "plain", "status": "ok", "drift": 0.2, "rmse": 1e-3},
            {"fault": "payload", "law": "sigma", "status": "diverged", "drift": 0.01,
             "rmse": 2.0},
            {"fault": "noise", "law": "plain", "status": "ok", "drift": 0.0, "rmse": 5e-4},
            {"fault": "noise", "law": "sigma", "status": "ok", "drift": 1e-4, "rmse": np.nan}]
    suite = {"rows": rows, "base": "paper", "horizon": 1.0}
    hatched = _plot(suite, tmp_path / "drift.png")
    assert hatched == [("payload", "sigma")]
    assert (tmp_path / "drift.png").stat().st_size > 0
