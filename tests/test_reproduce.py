"""`tvic reproduce`: files, schema, the paper's numbers beside ours, claims, and the CLI."""
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic.cli import app
from tvic.paper import PAPER_RMSE


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    res = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_metrics_schema(repro):
    m = json.loads((repro / "metrics.json").read_text())
    assert set(m["variants"]) == {"as_written", "opposite_sign"}
    for v in m["variants"].values():
        assert set(v) == {"mrac", "comparison"}
        for ctrl, d in v.items():
            for key in ("rmse_position", "rmse_torque", "peak_error", "rho_hat_final", "mean_tau_load"):
                assert key in d, (ctrl, key)
            assert len(d["rmse_position"]) == 2 and np.all(np.isfinite(d["rmse_position"]))
        assert np.isfinite(v["mrac"]["max_lyapunov_increase"])
        assert np.isfinite(v["mrac"]["min_kd_eigenvalue"])
        assert len(v["mrac"]["rho_hat_final"]) == 3
    # SPEC section 3: in the paper's scenario K_D is indefinite during part of the run
    assert m["variants"]["as_written"]["mrac"]["min_kd_eigenvalue"] < 0
    # the load balance, as written: tau_a -> -tau_e = (-5, 5)
    np.testing.assert_allclose(m["variants"]["as_written"]["mrac"]["mean_tau_load"], [-5, 5], atol=0.1)
    np.testing.assert_allclose(m["variants"]["opposite_sign"]["mrac"]["mean_tau_load"], [5, -5], atol=0.1)


def test_metrics_match_an_independent_computation(repro):
    """The RMSE in metrics.json equals the RMSE recomputed here from a fresh run."""
    from tvic.paper import paper_scenario

    m = json.loads((repro / "metrics.json").read_text())
    sc = paper_scenario(-1.0)
    r = sc.run(sc.mrac())
    e = r.q - r.q_d
    np.testing.assert_allclose(m["variants"]["opposite_sign"]["mrac"]["rmse_position"],
                               np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)
    assert r.n_samples == 20001


def test_report_contents(repro):
    rep = (repro / "report.md").read_text()
    for ctrl, nums in PAPER_RMSE.items():
        assert "(%.3f, %.3f)" % nums in rep
    for phrase in ("Assumptions", "opposite", "He et al. 2020", "80 I", "horizon 20 s", "claims"):
        assert phrase in rep
    assert rep.count("| pass |") + rep.count("| **fail** |") >= 20
    figs = sorted(p.name for p in (repro / "as_written").glob("*.png"))
    assert len(figs) == 9 and "fig9_lyapunov.png" in figs
    assert (repro / "opposite_sign" / "fig5_torques_zoom.png").stat().st_size > 10_000


def test_cli_help_is_complete():
    r = CliRunner().invoke(app, ["--help"])
    assert r.exit_code == 0 and "reproduce" in r.output
    r = CliRunner().invoke(app, ["reproduce", "--help"])
    assert r.exit_code == 0 and "--out" in r.output and "report.md" in r.output


def test_cli_version_and_unknown_command():
    from tvic import __version__

    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output
    r = CliRunner().invoke(app, ["no-such-command"])
    assert r.exit_code == 2
