"""Window metrics accumulated along the run (issue 15, deliverable 2): a run that keeps no
signals (its log one row, each row folded by the engine's loop) gives the metrics of the full log,
checked against a brute-force computation over the full log written here."""
from __future__ import annotations

import math

import numpy as np
import pytest

import tvic.simulation as SIM
from tvic.errors import ArgumentTypeError, ValidationError
from tvic.metrics import window_metrics
from tvic.paper import paper_scenario
from tvic.simulation import Chain
from tvic.simulation.chain import Delay, GaussianNoise
from tvic.simulation import WindowAccumulator

WINDOWS = [("all", 0.0, math.inf), ("load", 10.0, 14.0), ("mid", 3.0005, 7.2),
           ("late", 12.5, 13.0), ("point", 2.0, 2.0), ("beyond", 14.0, 15.0)]


def brute(res, t0, t1):
    """The metric set over the closed window by plain loops over the full log."""
    sig = res.signals
    h = res.meta["dt"] * res.meta["log_every"]
    idx = [k for k in range(sig["t"].shape[0]) if t0 - 1e-9 * h <= k * h <= t1 + 1e-9 * h]
    out = {"n_samples": len(idx)}
    e, tau, te, V, kd = (sig[k] for k in ("e", "tau_a", "tau_e", "V", "kd_min_eig"))
    n = e.shape[1]
    out["rmse_e"] = [math.sqrt(sum(e[k, j] ** 2 for k in idx) / len(idx)) for j in range(n)]
    out["peak_e"] = [max(abs(e[k, j]) for k in idx) for j in range(n)]
    out["rmse_tau"] = [math.sqrt(sum(tau[k, j] ** 2 for k in idx) / len(idx)) for j in range(n)]
    out["mean_tau"] = [sum(tau[k, j] for k in idx) / len(idx) for j in range(n)]
    out["peak_tau"] = [max(abs(tau[k, j]) for k in idx) for j in range(n)]
    out["min_kd_eig"] = min(kd[k] for k in idx)
    rises = []
    for a, b in zip(idx[:-1], idx[1:]):
        quiet = not np.any(te[a] != 0) and not np.any(te[b] != 0) and not any(
            a * h <= bp + 1e-12 and b * h >= bp - 1e-12 for bp in res.meta["breakpoints"])
        if quiet:
            rises.append(V[b] - V[a])
    out["max_V_rise"] = max(rises) if rises else None
    return out


def close(got, ref):
    assert got.keys() == ref.keys()
    for k in ref:
        if ref[k] is None:
            assert got[k] is None, k
        else:
            np.testing.assert_allclose(np.asarray(got[k], float), np.asarray(ref[k], float),
                                       rtol=1e-12, atol=1e-14, err_msg=k)


@pytest.fixture(scope="module")
def paper():
    return paper_scenario()


@pytest.mark.parametrize("log_every", [1, 3])
def test_streamed_metrics_equal_brute_force_over_the_full_log(paper, monkeypatch, log_every):
    ctrl = paper.mrac()
    full = paper.run(ctrl, horizon=13.5, log_every=log_every, windows=WINDOWS)
    # a first chunk of 7 steps: the run is cut elsewhere
    monkeypatch.setattr(SIM, "FIRST_CHUNK", 7)
    lean = paper.run(ctrl, horizon=13.5, log_every=log_every, windows=WINDOWS,
                     keep_signals=False)
    assert full.ok and lean.ok
    # the same sums in the same order: identical, however the run was cut
    assert lean.meta["window_metrics"] == full.meta["window_metrics"]
    # and the same as folding the whole log afterwards, in one block
    block = WindowAccumulator(WINDOWS, 2, paper.dt, log_every, full.meta["breakpoints"])
    block.update(full.signals)
    assert block.result() == full.meta["window_metrics"]
    for name, t0, t1 in WINDOWS[:4]:
        close(full.meta["window_metrics"][name], brute(full, t0, t1))
        # and the library's numpy implementation (tvic.metrics.window_metrics)
        close(full.meta["window_metrics"][name], window_metrics(full, t0, t1))
    assert full.meta["window_metrics"]["point"]["n_samples"] == (1 if log_every == 1 else 0)
    assert full.meta["window_metrics"]["late"]["n_samples"] == (501 if log_every == 1
                                                                 else 167)
    # a window past the horizon has no samples
    assert lean.meta["window_metrics"]["beyond"] == {
        "n_samples": 0, "rmse_e": [None, None], "peak_e": [None, None],
        "rmse_tau": [None, None], "mean_tau": [None, None], "peak_tau": [None, None],
        "min_kd_eig": None, "max_V_rise": None}
    # the lean run keeps its last sample only, equal to the full run's
    assert lean.meta["signals_kept"] == "last"
    for k, v in full.signals.items():
        assert lean.signals[k].shape == (1,) + v.shape[1:], k
        np.testing.assert_array_equal(lean.signals[k][0], v[-1], err_msg=k)


def test_streamed_metrics_of_a_sampled_run_with_a_chain_and_of_a_diverging_run(paper,
                                                                               monkeypatch):
    monkeypatch.setattr(SIM, "FIRST_CHUNK", 64)
    ctrl = paper.mrac()
    chain = Chain((GaussianNoise(1e-4, 1e-3, seed=3), Delay(2)))
    kw = dict(horizon=2.0, control="sampled", control_period=2e-3, chain=chain,
              windows=WINDOWS[:3])
    full = paper.run(ctrl, **kw)
    lean = paper.run(ctrl, keep_signals=False, **kw)
    assert lean.meta["window_metrics"] == full.meta["window_metrics"]
    close(full.meta["window_metrics"]["all"], brute(full, 0.0, math.inf))
    # gamma = 0.002 leaves the bounds at 1 kHz: the metrics cover the samples computed
    bad = paper.mrac(gamma=0.002)
    fd = paper.run(bad, horizon=3.0, windows=WINDOWS[:1])
    ld = paper.run(bad, horizon=3.0, windows=WINDOWS[:1], keep_signals=False)
    assert fd.status == ld.status == "diverged" and ld.message == fd.message
    assert ld.meta["window_metrics"] == fd.meta["window_metrics"]
    assert fd.meta["window_metrics"]["all"]["n_samples"] == fd.signals["t"].shape[0] < 3001
    np.testing.assert_array_equal(ld.signals["q"][0], fd.signals["q"][-1])


@pytest.mark.parametrize("windows,where", [
    ("all", "windows"), ([("a", 0.0)], "windows[0]"), ([(1, 0.0, 1.0)], "windows[0]"),
    ([("a", -1.0, 1.0)], "windows[0].t0"), ([("a", 2.0, 1.0)], "windows[0]"),
    ([("a", 0.0, float("nan"))], "windows[0].t1"),
    ([("a", 0.0, 1.0), ("a", 1.0, 2.0)], "windows")])
def test_bad_windows_are_refused_by_name(paper, windows, where):
    with pytest.raises((ValidationError, ArgumentTypeError)) as ei:
        paper.run(paper.mrac(), horizon=0.01, windows=windows)
    assert ei.value.name == where


def test_keep_signals_must_be_a_bool(paper):
    with pytest.raises(ValidationError, match="keep_signals"):
        paper.run(paper.mrac(), horizon=0.01, keep_signals="no")


def test_last_sample_survives_a_final_chunk_that_logs_nothing(paper):
    # 2.5 s logged every 1.5 s: rows at 0 and 1.5 s from the first chunk (2048 steps with
    # a progress callback); the second chunk (2048 .. 2500) logs no row, so the kept
    # sample is the carried one
    ctrl = paper.mrac()
    seen = []
    full = paper.run(ctrl, horizon=2.5, log_every=1500)
    lean = paper.run(ctrl, horizon=2.5, log_every=1500, keep_signals=False,
                     progress=lambda k, n: seen.append(k))
    assert seen == [0, 2048, 2500]
    assert full.signals["t"].tolist() == [0.0, 1.5]
    assert lean.signals["t"].tolist() == [1.5]
    for k, v in full.signals.items():
        np.testing.assert_array_equal(lean.signals[k][0], v[-1], err_msg=k)
