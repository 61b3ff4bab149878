"""`tvic reproduce`: studies over the paper's scenario file, the paper's numbers beside ours,
claims tested for their verdicts, files readable by `tvic plot` and StudyResult.load."""
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic import reproduce as R
from tvic.cli import app
from tvic.paper import PAPER_RMSE
from tvic.study import StudyResult

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "rep"
    res = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_the_scenario_is_the_example_file():
    assert R.PAPER_TOML.read_bytes() == (EXAMPLES / "paper.toml").read_bytes()


def test_metrics_use_the_names_of_tvic_simulate(repro):
    from tvic.metrics import METRIC_UNITS

    m = json.loads((repro / "metrics.json").read_text())
    assert set(m["variants"]) == {"as_written", "opposite_sign"}
    for v in m["variants"].values():
        assert set(v) == {"mrac", "comparison"}
        for ctrl, d in v.items():
            assert set(d["windows"]) == {"all", "tracking", "regulation", "loaded"}
            assert set(d["windows"]["all"]) == set(METRIC_UNITS)
            assert len(d["windows"]["all"]["rmse_e"]) == 2
        assert np.isfinite(v["mrac"]["windows"]["all"]["max_V_rise"])
        assert len(v["mrac"]["final_rho_hat"]) == 3
    # SPEC section 3: in the paper's scenario K_D is indefinite during part of the run
    assert m["variants"]["as_written"]["mrac"]["windows"]["all"]["min_kd_eig"] < 0
    # the load balance, as written: tau_a -> -tau_e = (-5, 5)
    load = m["variants"]["as_written"]["mrac"]["windows"]["loaded"]["mean_tau"]
    np.testing.assert_allclose(load, [-5, 5], atol=0.1)
    load = m["variants"]["opposite_sign"]["mrac"]["windows"]["loaded"]["mean_tau"]
    np.testing.assert_allclose(load, [5, -5], atol=0.1)
    assert sorted(m["sweeps"]["Gamma"], key=float) == [f"{g:g}" for g in R.GAMMA_SWEEP]


def test_metrics_match_an_independent_computation(repro):
    """The RMSE in metrics.json equals the RMSE recomputed here from a fresh run of
    tvic.paper_scenario (the paper set-up built in Python, not from the file)."""
    from tvic.paper import paper_scenario

    m = json.loads((repro / "metrics.json").read_text())
    sc = paper_scenario(-1.0)
    r = sc.run(sc.mrac())
    e = r.q - r.q_d
    np.testing.assert_allclose(m["variants"]["opposite_sign"]["mrac"]["windows"]["all"]["rmse_e"],
                               np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)
    assert r.n_samples == 20001


def test_study_folders_are_results_that_plot_and_load_read(repro):
    from tvic import _io

    _io.verify(repro)  # the whole reproduction, the study folders included
    man = json.loads((repro / "manifest.json").read_text())
    assert set(man["parts"]) == {"as_written", "opposite_sign", "sweep_Gamma", "sweep_gamma",
                                 "sensitivity_as_written", "sensitivity_opposite_sign"}
    st = StudyResult.load(repro / "as_written")
    assert st.labels == ["mrac", "comparison"] and st["mrac"].n_samples == 20001
    assert st.scenario["load"]["sign"] == 1
    assert StudyResult.load(repro / "opposite_sign").scenario["load"]["sign"] == -1
    assert CliRunner().invoke(app, ["plot", str(repro / "sweep_gamma"), "-q"]).exit_code == 0
    _io.verify(repro / "sweep_gamma")  # tvic plot keeps the manifest current


def test_report_contents(repro):
    rep = (repro / "report.md").read_text()
    for ctrl, nums in PAPER_RMSE.items():
        assert "(%.3f, %.3f)" % nums in rep
    for phrase in ("Assumptions", "opposite", "He et al. 2020", "80 I", "horizon 20 s", "claims"):
        assert phrase in rep
    m = json.loads((repro / "metrics.json").read_text())
    assert rep.count("| pass |") == sum(c["passed"] for c in m["claims"])
    assert rep.count("| **fail** |") == sum(not c["passed"] for c in m["claims"])
    figs = sorted(p.name for p in (repro / "figures" / "as_written").glob("*.png"))
    assert len(figs) == 9 and "fig9_lyapunov.png" in figs
    assert (repro / "figures" / "opposite_sign" / "fig5_torques_zoom.png").stat().st_size > 10_000


def test_claim_verdicts_of_the_run_agree_with_the_saved_signals(repro):
    """Verdicts recomputed here from the saved signals and metrics by the criteria stated in
    the claims (not by the claim functions)."""
    m = json.loads((repro / "metrics.json").read_text())
    claims = {(c["claim"], c["variant"]): c["passed"] for c in m["claims"]}
    for v in R.VARIANTS:
        st = StudyResult.load(repro / v)
        mr, cp = st["mrac"], st["comparison"]
        a = np.sqrt(np.mean(mr.e ** 2, axis=0))
        b = np.sqrt(np.mean(cp.e ** 2, axis=0))
        assert claims[("The MRAC controller tracks better than the comparison controller (RMSE)",
                       v)] == bool(np.all(a < b))
        pa, pb = np.abs(mr.e).max(0), np.abs(cp.e).max(0)
        assert claims[("The MRAC controller has the smaller peak error", v)] == \
            bool(np.all(pa < pb))
        w = (mr.t >= 9.0) & (mr.t <= 10.0)
        assert claims[("The actuation torques converge to zero before the loads", v)] == \
            bool(np.abs(mr.tau_a[w]).max() < 0.05)
        on = (mr.t >= 10.0 - 1e-9) & (mr.t <= 14.0 + 1e-9)
        mean = mr.tau_a[on].mean(0)
        assert claims[("The paper's text: mean tau_a = (5, -5) Nm during the loads", v)] == \
            bool(np.all(np.abs(mean - [5.0, -5.0]) < 0.1))
    sg = StudyResult.load(repro / "sweep_Gamma")
    rmse = [np.mean(np.sqrt(np.mean(sg[f"Gamma_{g:g}"].e ** 2, axis=0))) for g in R.GAMMA_SWEEP]
    # the saved sweep is decimated (every 10th sample): the RMSE order is that of the metrics
    mm = [np.mean(m["sweeps"]["Gamma"][f"{g:g}"]["windows"]["all"]["rmse_e"])
          for g in R.GAMMA_SWEEP]
    np.testing.assert_allclose(rmse, mm, rtol=0.02)
    assert claims[("Larger Gamma: larger position RMSE", "as_written")] == \
        bool(np.all(np.diff(mm) > 0))


# --- the claims' verdicts on inputs where the verdict is known by construction -----------

def _run(t, e, tau, rho=None, tau_e=None, q_d=None, status="ok"):
    n = t.size
    sig = {"t": t, "e": e, "tau_a": tau,
           "rho_hat": np.zeros((n, 3)) if rho is None else rho,
           "tau_e": np.zeros((n, 2)) if tau_e is None else tau_e,
           "q_d": np.zeros((n, 2)) + [0.8, -0.8] if q_d is None else q_d}
    return SimpleNamespace(signals=sig, status=status, ok=status == "ok",
                           meta={"dt": float(t[1] - t[0]), "gamma": 0.04})


def _metrics(rmse_e, peak_e=(1.0, 1.0), mean_loaded=(0.0, 0.0), status="ok", rmse_tau=(1.0, 1.0)):
    return {"status": status, "windows": {
        "all": {"rmse_e": list(rmse_e), "peak_e": list(peak_e), "rmse_tau": list(rmse_tau)},
        "loaded": {"mean_tau": list(mean_loaded)}}}


def _ev(runs=None, metrics=None, sweeps=None):
    return R.Evidence(runs or {}, metrics or {}, sweeps or {}, np.ones(3), lambda q: np.eye(2))


T = np.round(np.arange(20001) * 1e-3, 12)


def test_verdict_mrac_better_rmse_and_peak():
    good = _ev(metrics={"v": {"mrac": _metrics((0.1, 0.2), (0.5, 0.5)),
                              "comparison": _metrics((0.2, 0.3), (0.6, 0.6))}})
    assert R.claim_mrac_better_rmse(good, "v")[2] and R.claim_mrac_better_peak(good, "v")[2]
    # one joint worse: the claim says "on both joints"
    bad = _ev(metrics={"v": {"mrac": _metrics((0.1, 0.4), (0.5, 0.7)),
                             "comparison": _metrics((0.2, 0.3), (0.6, 0.6))}})
    assert not R.claim_mrac_better_rmse(bad, "v")[2]
    assert not R.claim_mrac_better_peak(bad, "v")[2]


def test_verdict_rmse_equals_paper_within_ten_percent():
    f = R._rmse_equals_paper("mrac")
    p = np.array(PAPER_RMSE["mrac"])
    ok = _ev(metrics={"v": {"mrac": _metrics(p * [1.09, 0.91])}})
    off = _ev(metrics={"v": {"mrac": _metrics(p * [1.11, 1.0])}})
    assert f(ok, "v")[2] and not f(off, "v")[2]


def test_verdict_errors_converge_and_bounded():
    decay = np.exp(-0.1 * T)[:, None] * [0.3, 0.2]
    run = _run(T, decay, np.zeros((T.size, 2)))
    ev = _ev(runs={"v": {"mrac": run}})
    assert R.claim_errors_converge(ev, "v")[2] and R.claim_bounded(ev, "v")[2]
    grow = np.exp(0.1 * T)[:, None] * [0.3, 0.2]
    ev = _ev(runs={"v": {"mrac": _run(T, grow, np.zeros((T.size, 2)))}})
    assert not R.claim_errors_converge(ev, "v")[2]
    nan = decay.copy()
    nan[-1] = np.nan
    assert not R.claim_bounded(_ev(runs={"v": {"mrac": _run(T, nan, nan)}}), "v")[2]


def test_verdict_estimates_settle_and_torques_vanish():
    rho = np.zeros((T.size, 3)) + 0.3
    tau = np.zeros((T.size, 2)) + 0.01
    ev = _ev(runs={"v": {"mrac": _run(T, np.zeros((T.size, 2)), tau, rho=rho)}})
    assert R.claim_estimates_settle(ev, "v")[2] and R.claim_torques_vanish(ev, "v")[2]
    rho = rho + (T[:, None] > 9.5) * 2e-3  # a step of 2e-3 inside [9, 10] s
    tau = tau + (T[:, None] > 9.5) * 0.06
    ev = _ev(runs={"v": {"mrac": _run(T, np.zeros((T.size, 2)), tau, rho=rho)}})
    assert not R.claim_estimates_settle(ev, "v")[2]
    assert not R.claim_torques_vanish(ev, "v")[2]


def test_verdict_load_balance_and_the_papers_text():
    tau_e = ((T > 10) & (T <= 14))[:, None] * np.array([5.0, -5.0])
    runs = {"v": {"mrac": _run(T, np.zeros((T.size, 2)), np.zeros((T.size, 2)), tau_e=tau_e)}}
    balanced = _ev(runs=runs, metrics={"v": {"mrac": _metrics((0, 0), mean_loaded=(-4.95, 4.95))}})
    assert R.claim_load_balanced(balanced, "v")[2]
    assert not R.claim_paper_load_text(balanced, "v")[2]
    text = _ev(runs=runs, metrics={"v": {"mrac": _metrics((0, 0), mean_loaded=(4.95, -4.95))}})
    assert not R.claim_load_balanced(text, "v")[2] and R.claim_paper_load_text(text, "v")[2]


def test_verdict_gain_sweeps():
    def sweep(values, key="rmse_e", status=None):
        return {g: {"status": (status or {}).get(g, "ok"),
                    "windows": {"all": {key: [v, v]}}} for g, v in values.items()}

    up = _ev(sweeps={"Gamma": sweep({10.0: 0.1, 20.0: 0.2, 40.0: 0.3})})
    assert R.claim_Gamma_rmse(up)[2]
    down = _ev(sweeps={"Gamma": sweep({10.0: 0.3, 20.0: 0.2, 40.0: 0.25})})
    assert not R.claim_Gamma_rmse(down)[2]
    tq = _ev(sweeps={"Gamma": sweep({10.0: 3.0, 20.0: 2.0, 40.0: 1.0}, "rmse_tau")})
    assert R.claim_Gamma_torque(tq)[2]
    # U-shaped over gamma with the best inside: degraded at both ends
    u = _ev(sweeps={"gamma": sweep({0.01: 0.5, 0.04: 0.2, 0.16: 0.4})})
    assert R.claim_gamma_optimum(u)[2]
    # best at an end: not the claim
    mono = _ev(sweeps={"gamma": sweep({0.01: 0.1, 0.04: 0.2, 0.16: 0.4})})
    assert not R.claim_gamma_optimum(mono)[2]
    # a diverged run counts as degraded, and is named
    div = _ev(sweeps={"gamma": sweep({0.01: 0.0, 0.04: 0.2, 0.16: 0.4}, status={0.01: "diverged"})})
    measured, _, passed = R.claim_gamma_optimum(div)
    assert passed and "diverged at 1 kHz for gamma = 0.01" in measured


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


def test_reproduce_refuses_an_existing_result_without_overwrite(repro):
    res = CliRunner().invoke(app, ["reproduce", "--out", str(repro), "-q"])
    assert res.exit_code == 2 and "--overwrite" in res.output


def test_interrupted_reproduction_keeps_the_finished_studies(tmp_path):
    """SIGTERM to a real `tvic reproduce`: exit 143, one line naming the folder, the finished
    studies saved as results (readable), metrics.json with status interrupted."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tvic import _io

    src = Path(__file__).resolve().parent.parent / "src"
    out = tmp_path / "rep"
    p = subprocess.Popen([sys.executable, "-m", "tvic", "reproduce", "--out", str(out)],
                         env=dict(os.environ, PYTHONPATH=str(src)), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    lock = tmp_path / ".rep.lock"
    t0 = time.monotonic()
    while not lock.exists() and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.02)
    time.sleep(1.0)  # the reproduction takes several seconds after its start
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=300)
    if p.returncode == 0:
        pytest.skip("the reproduction finished before the signal arrived")
    assert p.returncode == 143, err
    lines = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    _io.verify(out)
    m = json.loads((out / "metrics.json").read_text())
    for name in m["studies"]:
        StudyResult.load(out / name)
    if "after the reproduction was complete" in lines[0]:
        # the signal came while the files were written (held back): the result is whole
        assert m["status"] == "ok" and m["claims"]
        return
    assert m["status"] == "interrupted" and m["not_finished"]
    assert "interrupted" in (out / "report.md").read_text()
