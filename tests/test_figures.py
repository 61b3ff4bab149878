"""Figures that never crash and that a person can read (issue 11, items 4 and 8)."""
from __future__ import annotations

import copy

import matplotlib
import numpy as np
import pytest
from typer.testing import CliRunner

matplotlib.use("Agg")

from tvic import _study_plots as SP  # noqa: E402
from tvic import plotting as P  # noqa: E402
from tvic.cli import app  # noqa: E402
from tvic.scenario import parse_scenario  # noqa: E402
from tvic.study import StudyResult  # noqa: E402

BASE = {
    "scenario": {"name": "figs"},
    "robot": {"name": "planar2r"},
    "controllers": [{"type": "mrac"}, {"type": "comparison"}],
    "trajectory": {"shape": "piecewise", "ends": [0.1],
                   "pieces": [{"shape": "sinusoid", "offset": 0.3, "amplitude": 0.2,
                               "omega": 6.0},
                              {"shape": "constant", "value": 0.3}]},
    "stiffness": {"shape": "constant", "value": 5.0},
    "load": {"shape": "step", "value": [1.0, -1.0], "t_on": 0.1, "t_off": 0.15},
    "simulation": {"horizon": 0.2},
}


@pytest.fixture(scope="module")
def study():
    return parse_scenario(copy.deepcopy(BASE)).run()


def _pngs(d):
    return sorted(p.name for p in d.glob("*.png"))


def test_scale_axis_uses_symlog_for_a_spike_over_a_small_response():
    plt = P.pyplot()
    t = np.linspace(0, 20, 20001)
    spike = np.where(t < 0.05, 1300.0, 0.0) + np.where((t > 10) & (t <= 14), 5.0, 0.1)
    fig, ax = plt.subplots()
    # peak 1300 vs median 0.1: far beyond SYMLOG_RATIO
    assert P.scale_axis(ax, [spike]) == "symlog"
    assert ax.get_yscale() == "symlog"
    fig2, ax2 = plt.subplots()
    # a sinusoid: peak / median = 1 / sin(pi/4) ~ 1.41, linear
    assert P.scale_axis(ax2, [np.sin(t)]) == "linear"
    plt.close("all")


def test_huge_and_non_finite_values_still_give_every_figure(study, tmp_path):
    s = copy.deepcopy(study)
    for r in s.results.values():
        r.signals["tau_a"] = r.signals["tau_a"] * 1e300
        r.signals["tau_a"][-3:] = np.inf
        r.signals["q"][-2:] = np.nan
        r.signals["V"] = r.signals["V"] * 1e305
        r.signals["rho_hat"] = r.signals["rho_hat"] * 1e299
    paths = s.plot(tmp_path)
    assert s.figure_notes == []
    assert _pngs(tmp_path) == sorted(f"{k}.png" for k in SP.FIGURES)
    assert len(paths) == len(SP.FIGURES)


def test_a_figure_that_fails_is_skipped_with_a_note_and_the_rest_written(study, tmp_path,
                                                                        monkeypatch):
    def broken(s, sp, ev):
        raise RuntimeError("cannot draw this")

    monkeypatch.setitem(SP.FIGURES, "errors", broken)
    paths = study.plot(tmp_path)
    assert "errors.png" not in _pngs(tmp_path) and len(paths) == len(SP.FIGURES) - 1
    assert study.figure_notes == ["errors.png: not drawn (RuntimeError: cannot draw this)"]
    out = tmp_path / "r"
    study.save(out)
    assert "errors.png: not drawn" in (out / "report.md").read_text()
    reloaded = StudyResult.load(out)
    assert set(reloaded.results) == {"mrac", "comparison"}


def test_failed_figure_and_run_message_both_reach_the_user(tmp_path, monkeypatch):
    def broken(s, sp, ev):
        raise OverflowError("huge")

    monkeypatch.setitem(SP.FIGURES, "torques", broken)
    sc = tmp_path / "d.toml"
    # dt = 0.1 with K = 1e6: the RK4 step is far beyond its stability limit, the run diverges
    sc.write_text("""
[robot]
name = "planar2r"
[[controllers]]
type = "comparison"
[trajectory]
shape = "constant"
value = 0.0
[stiffness]
shape = "constant"
value = 1e6
[initial]
dq = 1.0
[simulation]
horizon = 50.0
dt = 0.1
""")
    res = CliRunner().invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "r"),
                                   "--no-precheck"])
    assert res.exit_code == 1, res.output
    assert "run failed:" in res.output and "figure skipped:" in res.output


def test_events_are_the_scenario_switch_and_the_payload(study):
    assert SP.events(study) == [(0.1, "q_d switches")]
    s = copy.deepcopy(study)
    s.scenario["robot"]["payload"] = {"mass": 1.0, "t_pick": 0.05, "t_release": 0.12}
    assert SP.events(s) == [(0.1, "q_d switches"), (0.05, "payload picked up"),
                            (0.12, "payload released")]
    # load window from tau_e: on (0.1, 0.15] -> samples 0.101 ... 0.15
    (a, b), = SP.load_spans(study)
    assert a == pytest.approx(0.101) and b == pytest.approx(0.15)


def test_estimates_figure_draws_the_true_rho_and_summarises_many_parameters(study):
    fig = SP._estimates(study, [], [])
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "true value" in labels
    true_line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "true value")
    assert np.allclose(true_line.get_ydata(), study["mrac"].meta["rho_true"][0])
    s = copy.deepcopy(study)
    r = s.results["mrac"]
    n = r.signals["t"].size
    rho = np.linspace(1.0, 2.0, 70)
    r.signals["rho_hat"] = np.outer(np.linspace(0, 1, n), rho)  # reaches rho at the end
    r.meta["rho_true"] = rho.tolist()
    s.results = {"mrac": r}
    fig = SP._estimates(s, [], [])
    assert len(fig.axes) == 1 and "the 70 parameter estimates: relative error" in fig._suptitle.get_text()
    y = fig.axes[0].get_lines()[0].get_ydata()
    # ||rho_hat - rho|| / ||rho|| = 1 - k/(n-1) exactly for this estimate
    assert y[0] == pytest.approx(1.0) and y[n // 2] == pytest.approx(1 - (n // 2) / (n - 1))
    P.pyplot().close("all")


def test_lyapunov_figure_says_which_v(study):
    fig = SP._lyapunov(study, [], [])
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "mrac: V of Theorem 1 (MRAC)" in labels
    assert "comparison: V of Remark 1 (law (4))" in labels
    assert "not comparable" in fig._suptitle.get_text()
    P.pyplot().close("all")


def test_titles_name_the_variant(study):
    s = copy.deepcopy(study)
    s.scenario["scenario"]["variant"] = "opposite sign"
    fig = SP._positions(s, [], [])
    assert fig._suptitle.get_text().startswith("figs (opposite sign):")
    P.pyplot().close("all")


def test_torque_prediction_error_is_the_inverse_dynamics_difference(study):
    """||Y(q, dq, dq, ddq)(rho_hat - rho)|| against M(q; rho) ddq + C(q, dq; rho) dq computed
    with each parameter vector (the 2R of the study, g = 0), ddq by central differences."""
    from tvic.models import Planar2R

    rs = {"mrac": study["mrac"]}
    truth, tau = SP.model_errors(study, rs, n_points=7)
    r = study["mrac"]
    plant = Planar2R.paper()
    np.testing.assert_allclose(truth["mrac"], np.broadcast_to(plant.parameters(),
                                                              r.signals["rho_hat"].shape))
    t_k, err = tau["mrac"]
    assert len(t_k) == 7
    for tk, e in zip(t_k, err):
        i = int(np.argmin(np.abs(r.t - tk)))
        q, dq = r.signals["q"][i], r.signals["dq"][i]
        ddq = (r.signals["dq"][i + 1] - r.signals["dq"][i - 1]) / (r.t[i + 1] - r.t[i - 1])

        def tau_of(rho):
            return plant.mass_matrix(q, rho) @ ddq + plant.coriolis(q, dq, rho) @ dq

        ref = np.linalg.norm(tau_of(r.signals["rho_hat"][i]) - tau_of(plant.parameters()))
        assert e == pytest.approx(ref, rel=1e-9, abs=1e-12)
