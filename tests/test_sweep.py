"""Sweeps (issue 15): specification, batched runs, metrics, ledger and resume, analysis,
tuning, the CLI. Short runs (0.3 s of the paper's 2R) of the already compiled MRAC loop."""
from __future__ import annotations

import copy
import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tvic.errors import ConfigError
from tvic.metrics import window_metrics
from tvic.sweep import Ledger, load_sweep, parse_sweep, run_batch, run_sweep
from tvic.sweep.analysis import GainGrid, paper_claims
from tvic.sweep.batch import build
from tvic.sweep.spec import get_key, set_key
from tvic.sweep.tuning import PointSummary, pareto_front, recommend, robustness

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
WINDOWS = [{"name": "early", "start": 0.0, "end": 0.1}, {"name": "late", "start": 0.1,
                                                         "end": 0.3}]


def small(gammas=(0.02, 0.04), Gammas=(10.0, 80.0), horizon=0.3, **extra):
    raw = {"sweep": {"name": "t", "base": "paper.toml", "controllers": ["mrac"], "batch": 2},
           "set": {"simulation.horizon": horizon, "metrics.windows": copy.deepcopy(WINDOWS)},
           "vary": [{"key": "controllers.mrac.gamma", "values": list(gammas)},
                    {"key": "controllers.mrac.Gamma", "values": list(Gammas)}]}
    for k, v in extra.items():
        raw[k] = v
    return raw


def spec_of(raw):
    return parse_sweep(copy.deepcopy(raw), base_dir=EXAMPLES)


def single(run, base_dir):
    """The run as one ordinary simulation (tvic.simulate on the scenario's objects)."""
    from tvic.simulation import simulate

    sc = build(run, base_dir)
    c = sc.controllers[run.controller]
    return sc, simulate(sc.plant, c, sc.task, sc.load, q0=sc.q0, dq0=sc.dq0,
                        rho0=sc.rho0.get(run.controller), plant_params=sc.plant_params,
                        **{k: v for k, v in sc.sim.items() if v is not None})


def strip(rows):
    return [{k: v for k, v in r.items() if k not in ("wall", "worker", "finished")}
            for r in rows]


# --- specification ---------------------------------------------------------------------

def test_grid_is_the_product_of_the_axes_in_order():
    s = spec_of(small(gammas=(0.01, 0.02, 0.04), Gammas=(10.0, 20.0)))
    assert s.n_runs == 6
    got = [(r.params["controllers.mrac.gamma"], r.params["controllers.mrac.Gamma"])
           for r in s.runs]
    assert got == [(g, G) for g in (0.01, 0.02, 0.04) for G in (10.0, 20.0)]
    # each run's scenario has exactly that controller with those gains
    for r in s.runs:
        sc = build(r, s.base_dir)
        assert list(sc.controllers) == ["mrac"]
        c = sc.controllers["mrac"]
        assert c.gamma == r.params["controllers.mrac.gamma"]
        np.testing.assert_array_equal(np.asarray(c.Gamma), r.params["controllers.mrac.Gamma"]
                                      * np.eye(3))
    assert len({r.key for r in s.runs}) == 6


def test_log_axis_is_geometric():
    raw = small()
    raw["vary"][1] = {"key": "controllers.mrac.Gamma", "min": 5.0, "max": 500.0, "num": 5,
                      "scale": "log"}
    s = spec_of(raw)
    vals = s.axes[1][1].astype(float)
    np.testing.assert_allclose(vals, [5.0, 5.0 * 10 ** 0.5, 50.0, 50.0 * 10 ** 0.5, 500.0],
                               rtol=1e-12)


def test_latin_hypercube_has_one_sample_per_stratum():
    raw = small()
    raw["sweep"].update(design="lhs", samples=7, seed=3)
    raw["vary"] = [{"key": "controllers.mrac.gamma", "min": 0.01, "max": 0.08, "scale": "log"},
                   {"key": "controllers.mrac.Gamma", "min": 10.0, "max": 80.0}]
    s = spec_of(raw)
    assert s.n_runs == 7
    g = np.array([r.params["controllers.mrac.gamma"] for r in s.runs])
    G = np.array([r.params["controllers.mrac.Gamma"] for r in s.runs])
    u_g = (np.log(g) - np.log(0.01)) / (np.log(0.08) - np.log(0.01))
    u_G = (G - 10.0) / 70.0
    for u in (u_g, u_G):
        assert sorted(np.floor(u * 7).astype(int).tolist()) == list(range(7))


def test_key_paths_address_controllers_by_label_and_lists_by_index():
    raw = {"controllers": [{"type": "mrac"}, {"type": "mrac"}, {"type": "comparison",
                                                               "label": "c"}],
           "chain": [{"type": "noise", "seed": 1}]}
    set_key(raw, "controllers.mrac-2.gamma", 0.1)
    set_key(raw, "controllers.c.gamma", 0.2)
    set_key(raw, "chain[0].seed", 5)
    assert raw["controllers"][1]["gamma"] == 0.1 and "gamma" not in raw["controllers"][0]
    assert raw["controllers"][2]["gamma"] == 0.2
    assert get_key(raw, "chain[0].seed") == 5
    with pytest.raises(KeyError, match="no controller labelled 'x'"):
        set_key(raw, "controllers.x.gamma", 1.0)
    with pytest.raises(KeyError, match="index 3"):
        set_key(raw, "chain[3].seed", 1)


def test_bad_specification_is_refused_with_every_problem_named(tmp_path):
    raw = small()
    raw["sweep"]["design"] = "spiral"
    raw["sweep"]["batchsize"] = 3
    raw["vary"].append({"key": "controllers.mrac.gamma", "values": [1.0]})
    raw["vary"].append({"key": "controllers.nope.gamma", "values": [1.0]})
    raw["vary"].append({"key": "robot.parameters.m2", "min": 3.0, "max": 1.0, "num": 2})
    raw["montecarlo"] = {"draws": 2, "vary": [{"key": "robot.parameters.m1", "dist": "beta"}]}
    raw["tuning"] = {"margin": 1.5}
    raw["extra"] = {}
    with pytest.raises(ConfigError) as ei:
        spec_of(raw)
    text = "\n".join(ei.value.errors)
    for part in ("sweep.design", "sweep.batchsize: unknown key (did you mean 'batch'?)",
                 "varied twice", "no controller labelled 'nope'", "expected max > min",
                 "montecarlo.vary[0].dist", "tuning.margin", "extra: unknown table"):
        assert part in text, part


def test_runs_the_scenario_loader_refuses_are_named_before_anything_runs(tmp_path):
    raw = small(gammas=(0.04, -1.0), Gammas=(80.0,))
    raw["set"]["simulation.horizon"] = 0.05   # the windows end at 0.3 s
    with pytest.raises(ConfigError) as ei:
        spec_of(raw)
    text = "\n".join(ei.value.errors)
    assert "gamma" in text and "controllers.mrac.gamma = -1.0" in text
    assert "metrics.windows[1].end" in text and "[in 2 run(s)" in text


_VALUES = st.one_of(st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=4), st.lists(st.integers(), max_size=2), st.booleans())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(table=st.sampled_from(["sweep", "vary0", "tuning", "keep"]),
       key=st.sampled_from(["design", "seed", "batch", "samples", "min", "max", "num", "scale",
                            "margin", "torque_limit", "every", "values", "base"]),
       value=_VALUES)
def test_fuzzed_specifications_raise_config_errors_only(table, key, value):
    raw = small(horizon=0.05)
    raw["set"]["metrics.windows"] = []
    tgt = raw["vary"][0] if table == "vary0" else raw.setdefault(table, {})
    assume(not (table == "vary0" and key in ("values",) and isinstance(value, list)))
    tgt[key] = value
    try:
        s = spec_of(raw)
    except ConfigError as exc:
        assert exc.errors and all(isinstance(e, str) and e for e in exc.errors)
        return
    assert s.n_runs >= 1   # accepted: a usable sweep


# --- Monte Carlo -----------------------------------------------------------------------

MC = {"draws": 5, "vary": [
    {"key": "robot.parameters.m2", "dist": "uniform", "low": 1.5, "high": 2.5},
    {"key": "robot.nominal.scale", "dist": "normal", "mean": 1.0, "std": 0.1},
    {"key": "scenario.seed", "dist": "seed"}]}


def test_monte_carlo_with_a_fixed_seed_repeats_exactly(tmp_path):
    raw = small(gammas=(0.04,), Gammas=(80.0,), horizon=0.1, montecarlo=copy.deepcopy(MC))
    raw["set"]["metrics.windows"] = []
    raw["set"]["controllers.mrac.gain_model"] = "nominal"
    a, b = spec_of(raw), spec_of(raw)
    assert [r.params for r in a.runs] == [r.params for r in b.runs]
    assert [r.key for r in a.runs] == [r.key for r in b.runs]
    m2 = [r.params["robot.parameters.m2"] for r in a.runs]
    assert len(set(m2)) == 5 and all(1.5 <= x <= 2.5 for x in m2)
    raw2 = copy.deepcopy(raw)
    raw2["sweep"]["seed"] = 1
    assert [r.params for r in spec_of(raw2).runs] != [r.params for r in a.runs]
    # the drawn plant is the one that runs: rho_1 = I1 + m1 Lc1^2 + m2 L1^2 + I2 + m2 Lc2^2
    r0 = a.runs[0]
    sc = build(r0, a.base_dir)
    x = r0.params["robot.parameters.m2"]
    rho1 = 0.18 + 2.0 * 0.3 ** 2 + x * 0.5 ** 2 + 0.32 + x * 0.4 ** 2
    assert abs(sc.plant.parameters()[0] - rho1) < 1e-12
    # and the whole sweep repeats to the same ledger
    ra, rb = run_sweep(a, tmp_path / "a", workers=2), run_sweep(b, tmp_path / "b", workers=1)
    assert ra.status == rb.status == "ok"
    with Ledger(tmp_path / "a") as la, Ledger(tmp_path / "b") as lb:
        assert strip(la.rows()) == strip(lb.rows())


# --- batched runs and their metrics ----------------------------------------------------

def test_batched_runs_equal_single_runs_and_reference_metrics():
    raw = small(gammas=(0.002, 0.04), Gammas=(10.0, 80.0))   # gamma 0.002 diverges at 1 kHz
    raw["keep"] = {"every": 1}
    s = spec_of(raw)
    recs = run_batch(s.runs, s.base_dir, threads=2)
    assert [r.index for r in recs] == list(range(s.n_runs))
    statuses = set()
    for rec, run in zip(recs, s.runs):
        sc, res = single(run, s.base_dir)
        statuses.add(res.status)
        assert rec.status == res.status and rec.message == res.message
        for k, v in res.signals.items():
            np.testing.assert_allclose(rec.signals[k], v, rtol=0, atol=1e-12, err_msg=k)
        for name, t0, t1 in sc.windows:
            ref = window_metrics(res, t0, t1)
            got = rec.metrics[name]
            assert got.keys() == ref.keys()
            for k in ref:
                a = np.asarray(ref[k], dtype=float)
                b = np.asarray(got[k], dtype=float)
                np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-15, err_msg=f"{name} {k}")
    assert statuses == {"ok", "diverged"}


def test_metrics_by_hand_on_the_logged_signals():
    s = spec_of(small(gammas=(0.04,), Gammas=(80.0,)))
    rec = run_batch(s.runs, s.base_dir)[0]
    _, res = single(s.runs[0], s.base_dir)
    t, e, tau = res.signals["t"], res.signals["e"], res.signals["tau_a"]
    w = (t >= 0.1 - 1e-12) & (t <= 0.3 + 1e-12)
    m = rec.metrics["late"]
    assert m["n_samples"] == 201 == int(w.sum())
    for j in range(2):
        assert math.isclose(m["rmse_e"][j], math.sqrt(sum(x * x for x in e[w, j]) / 201),
                            rel_tol=1e-12)
        assert m["peak_e"][j] == max(abs(x) for x in e[w, j])
        assert math.isclose(m["mean_tau"][j], sum(tau[w, j]) / 201, rel_tol=1e-10)


# --- ledger and resume -----------------------------------------------------------------

def test_interrupted_sweep_resumes_to_the_ledger_of_an_uninterrupted_one(tmp_path,
                                                                         monkeypatch):
    import tvic.sweep.batch as B

    s = spec_of(small(gammas=(0.01, 0.02, 0.04), Gammas=(10.0, 40.0, 80.0)))
    full = run_sweep(s, tmp_path / "full", workers=2)
    assert full.status == "ok" and full.written == 9
    seen = []

    def ctrl_c(done, total, rec):   # Ctrl-C in the main thread after 3 committed runs
        seen.append(rec.key)
        if len(seen) == 3:
            raise KeyboardInterrupt

    # the runs after the first four wait for the stop (a 0.3 s run takes about a
    # millisecond: without this the workers could finish all nine before the Ctrl-C);
    # then they start, and are interrupted at their first progress call
    stop, started, lock = threading.Event(), [0], threading.Lock()
    run_one = B.run_one

    def held(run, base_dir, stop_=None):
        with lock:
            started[0] += 1
            late = started[0] > 4
        if late:
            assert stop.wait(60)
        return run_one(run, base_dir, stop_)

    monkeypatch.setattr(B, "run_one", held)
    part = run_sweep(s, tmp_path / "res", workers=2, progress=ctrl_c, stop=stop)
    monkeypatch.setattr(B, "run_one", run_one)
    assert part.status == "interrupted"
    with Ledger(tmp_path / "res") as led:
        st1 = led.status()
        assert 3 <= st1["finished"] <= 4 and st1["missing"] == 9 - st1["finished"]
        assert set(seen) <= led.done_keys()
    again = run_sweep(s, tmp_path / "res", workers=2)
    assert again.status == "ok" and again.skipped == st1["finished"]
    assert again.written == 9 - st1["finished"]
    with Ledger(tmp_path / "res") as a, Ledger(tmp_path / "full") as b:
        assert strip(a.rows()) == strip(b.rows())
        assert set(a.count_by_key().values()) == {1}
        assert a.status()["missing"] == 0
    # a third run has nothing to do
    assert run_sweep(s, tmp_path / "res").written == 0


def test_stop_event_interrupts_running_runs_and_loses_no_finished_one(tmp_path):
    s = spec_of(small(gammas=(0.02, 0.04), Gammas=(10.0, 80.0), horizon=0.3))
    stop = threading.Event()
    got = []

    def on(done, total, rec):
        got.append(rec.key)
        stop.set()

    res = run_sweep(s, tmp_path, workers=2, progress=on, stop=stop)
    assert res.status == "interrupted"
    with Ledger(tmp_path) as led:
        rows = led.rows()
        assert {r["key"] for r in rows} == set(got) and all(r["status"] != "interrupted"
                                                             for r in rows)


def test_workers_commit_their_own_runs_before_the_caller_hears_of_them(tmp_path, monkeypatch):
    """Each row is written by the worker thread that ran it, and is in the database (seen
    through a second connection) when the progress callback hears of the run."""
    import tvic.sweep.ledger as LG

    writers = []
    write = LG.Ledger.write

    def recording(self, rec):
        writers.append(threading.current_thread().name)
        return write(self, rec)

    monkeypatch.setattr(LG.Ledger, "write", recording)
    seen = []
    s = spec_of(small())

    def progress(done, total, rec):
        with Ledger(tmp_path, create=False) as other:
            seen.append((done, rec.key in other.done_keys()))

    res = run_sweep(s, tmp_path, workers=2, progress=progress)
    assert res.status == "ok" and res.written == s.n_runs == 4
    assert len(writers) == 4 and all(w.startswith("sweep-") for w in writers)
    assert sorted(d for d, _ in seen) == [1, 2, 3, 4] and all(ok for _, ok in seen)


def test_a_ledger_that_cannot_be_written_is_an_output_error_naming_it(tmp_path):
    """SQLite's failures (here a file that is not a database; a full disk takes the same
    path) reach the user as an OutputError naming the ledger, not as sqlite3's error."""
    from tvic.errors import OutputError

    bad = tmp_path / "ledger.sqlite"
    bad.write_bytes(b"this is not a database " * 200)
    with pytest.raises(OutputError, match="cannot open the sweep ledger .*ledger.sqlite"):
        Ledger(tmp_path)
    with pytest.raises(OutputError, match="ledger"):
        run_sweep(spec_of(small(gammas=(0.04,), Gammas=(10.0,))), tmp_path, workers=1)


def test_export_csv_and_parquet(tmp_path):
    s = spec_of(small(gammas=(0.04,), Gammas=(10.0, 80.0), keep={"runs": [1]}))
    run_sweep(s, tmp_path, workers=1)
    import csv

    # the kept run's signals, and only its, are on disk; its metrics come from them
    files = sorted((tmp_path / "signals").glob("*.npz"))
    assert [f.name[:7] for f in files] == ["000001_"]
    e = np.load(files[0])["e"]
    assert e.shape == (301, 2)

    with Ledger(tmp_path) as led:
        rows = led.rows()
        led.to_csv(tmp_path / "m.csv")
        with open(tmp_path / "m.csv") as f:
            table = list(csv.DictReader(f))
        assert [float(r["late.rmse_e.1"]) for r in table] == [r["metrics"]["late"]["rmse_e"][1]
                                                             for r in rows]
        np.testing.assert_allclose(rows[1]["metrics"]["all"]["rmse_e"],
                                   np.sqrt(np.mean(e ** 2, axis=0)), rtol=1e-12)
        pq = pytest.importorskip("pyarrow.parquet")
        led.to_parquet(tmp_path / "m.parquet")
        t = pq.read_table(tmp_path / "m.parquet").to_pydict()
        assert t["controllers.mrac.Gamma"] == [10.0, 80.0]
        assert t["early.peak_e.0"] == [r["metrics"]["early"]["peak_e"][0] for r in rows]


# --- analysis and tuning on hand-made data ----------------------------------------------

def _grid(rm, pk, rt, x=None, y=None):
    x = np.geomspace(0.01, 0.16, rm.shape[1]) if x is None else x
    y = np.geomspace(10, 160, rm.shape[0]) if y is None else y
    z = np.zeros(rm.shape, bool)
    return GainGrid("g", "G", x, y, rm, pk, rt, rt, ~np.isfinite(rm), z, ~z, np.zeros(rm.shape))


def test_paper_claims_follow_the_data():
    y = np.geomspace(10, 160, 5)[:, None]
    x = np.geomspace(0.01, 0.16, 5)[None, :]
    rm = (np.log(x) - np.log(0.04)) ** 2 + 0.01 * np.log(y)    # U in gamma, rising in Gamma
    ok = paper_claims(_grid(rm, rm + 1.0, 10.0 / y + 0 * x))
    assert [c["passed"] for c in ok] == [True, True, True, True]
    rm2 = rm.copy()
    rm2[:, 0] = np.nan                                           # smallest gamma diverged
    assert paper_claims(_grid(rm2, rm2, 10.0 / y + 0 * x))[3]["passed"]
    bad = paper_claims(_grid(-np.log(x) - 0.01 * np.log(y) + 0 * y, rm, y + 0 * x))
    assert [c["passed"] for c in bad] == [False, True, False, False]


def test_pareto_front_against_a_sort_based_definition(rng):
    pts = [PointSummary(i, {}, True, float(a), float(b), float(c), 0.0)
           for i, (a, b, c) in enumerate(rng.random((60, 3)))]
    front = {p.point for p in pareto_front(pts, "rmse_tau")}
    # sorted by the first objective, a point is on the front iff its second objective is
    # below every earlier one's
    best, expect = np.inf, set()
    for p in sorted(pts, key=lambda p: p.rmse_e):
        if p.rmse_tau < best:
            expect.add(p.point)
            best = p.rmse_tau
    assert front == expect


def test_recommendation_respects_the_limit_margin_and_certificate():
    pts = [PointSummary(0, {"g": 0}, True, 0.01, 1.0, 9.5, 0.1),     # over the 8 Nm cap
           PointSummary(1, {"g": 1}, True, 0.02, 1.0, 7.0, 0.1),     # uncertified
           PointSummary(2, {"g": 2}, True, 0.03, 1.0, 7.9, 0.1),
           PointSummary(3, {"g": 3}, False, np.nan, np.nan, np.nan, np.nan),
           PointSummary(4, {"g": 4}, True, 0.05, 1.0, 1.0, 0.1)]
    cert = lambda p: (p.point != 1, 0.5)   # noqa: E731
    r = recommend(None, pts, torque_limit=10.0, margin=0.2, certify=cert)
    assert r.point.point == 2 and r.certified and r.candidates == 3
    r = recommend(None, pts, torque_limit=10.0, margin=0.2, certify=lambda p: (False, -1.0))
    assert r.point.point == 1 and not r.certified
    assert recommend(None, pts, torque_limit=0.5, certify=cert).point is None
    rows = [{"status": "ok", "metrics": {"all": {"rmse_e": [0.01, 0.03], "peak_tau": [3, 4]}}},
            {"status": "ok", "metrics": {"all": {"rmse_e": [0.05, 0.07], "peak_tau": [1, 2]}}},
            {"status": "diverged", "metrics": {}}]
    p = PointSummary(0, {}, False, 0, 0, 0, 0, rows)
    rob = robustness(p, torque_limit=5.0, rmse_target=0.03)
    assert rob.pop("worst_rmse_e") == pytest.approx((0.05 + 0.07) / 2, rel=1e-15)
    assert rob == {"runs": 3, "met": 1, "share": 1 / 3, "worst_peak_tau": 4.0, "failed": 1}


# --- the command -----------------------------------------------------------------------

def test_cli_runs_resumes_reports_and_shows_status(tmp_path):
    from typer.testing import CliRunner

    from tvic.cli import app

    raw = small(gammas=(0.01, 0.04, 0.16), Gammas=(10.0, 40.0, 160.0), horizon=0.2)
    raw["set"]["metrics.windows"] = []
    raw["sweep"]["base"] = str(EXAMPLES / "paper.toml")
    raw["tuning"] = {"torque_limit": 1e4, "margin": 0.1}
    from tvic.scenario.tomlw import dumps

    p = tmp_path / "s.toml"
    p.write_text(dumps(raw))
    out = tmp_path / "o"
    runner = CliRunner()
    r = runner.invoke(app, ["sweep", str(p), "-o", str(out), "-w", "2"])
    assert r.exit_code == 0, r.output
    assert "9 runs" in r.output
    for f in ("ledger.sqlite", "metrics.csv", "report.md", "analysis.json",
              "figures/heatmap_rmse_e.png", "figures/pareto_rmse_tau.png"):
        assert (out / f).exists(), f
    rep = (out / "report.md").read_text()
    assert "Larger Gamma: larger position RMSE" in rep and "Recommended gains" in rep
    an = json.loads((out / "analysis.json").read_text())
    assert len(an["claims"]) == 4 and an["recommendation"] is not None
    r = runner.invoke(app, ["sweep", str(p), "-o", str(out)])
    assert r.exit_code == 0 and "0 runs" in r.output and "9 already" in r.output
    r = runner.invoke(app, ["sweep", str(p), "-o", str(out), "--status"])
    assert r.exit_code == 0 and "9 of 9 runs" in r.output and "0 missing" in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nbase = "nope.toml"\ndesign = "x"\n')
    r = runner.invoke(app, ["sweep", str(bad)])
    assert r.exit_code == 2 and "sweep.design" in r.output and "sweep.base" in r.output
    assert "the sweep has 3 problems" in r.output


def test_examples_are_valid_sweeps():
    s = load_sweep(EXAMPLES / "paper_gains.toml", validate_runs=False)
    assert s.n_runs == 900 and s.keys == ["controllers.mrac.gamma", "controllers.mrac.Gamma"]
    m = load_sweep(EXAMPLES / "paper_montecarlo.toml")
    assert m.n_runs == 9 * 20 and m.draws == 20


def test_panda_batched_runs_equal_single_runs():
    raw = {"sweep": {"name": "p", "base": "panda.toml", "controllers": ["mrac"]},
           "set": {"simulation.horizon": 0.02, "metrics.windows": []},
           "vary": [{"key": "controllers.mrac.gamma", "values": [1.0, 2.0, 4.0]}]}
    s = spec_of(raw)
    recs = run_batch(s.runs, s.base_dir, threads=2)
    for rec, run in zip(recs, s.runs):
        sc, res = single(run, s.base_dir)
        assert rec.status == res.status == "ok"
        ref = window_metrics(res, 0.0, math.inf)
        for k in ("rmse_e", "peak_e", "rmse_tau", "peak_tau"):
            np.testing.assert_allclose(rec.metrics["all"][k], ref[k], rtol=1e-12, atol=1e-15)


def test_batches_run_with_one_blas_thread_and_restore_it():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas():
        return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    s = spec_of(small(gammas=(0.04,), Gammas=(10.0, 80.0)))
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas()
        during = []
        run_batch(s.runs, s.base_dir, threads=2, on_record=lambda rec: during.append(blas()))
        after = blas()
    assert before and all(n == 2 for n in before)   # the libraries numpy and scipy loaded
    assert len(during) == 2 and all(d == [1] * len(before) for d in during)
    assert after == before


def test_validation_builds_the_runs_with_one_blas_thread_and_restores_it(monkeypatch):
    """Validating the Panda sweep with OpenBLAS's threads left its worker spinning for
    about 0.1 s after the last call, on the cores the sweep's first runs then needed."""
    import tvic.scenario as SCN
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas():
        return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    during = []
    parse = SCN.parse_scenario

    def recording(*a, **k):
        during.append(blas())
        return parse(*a, **k)

    monkeypatch.setattr(SCN, "parse_scenario", recording)
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas()
        s = spec_of(small(gammas=(0.04,), Gammas=(10.0, 80.0)))
        after = blas()
    assert s.n_runs == 2 and len(during) >= 2
    assert before and all(n == 2 for n in before)
    assert all(d == [1] * len(before) for d in during[-2:])  # the two runs' builds
    assert after == before


def test_runs_use_the_scenarios_built_when_the_sweep_was_validated():
    import tvic.sweep.spec as SP

    SP._BUILT.clear()
    s = spec_of(small())
    assert all(SP.take_built(r.key, s.base_dir) is not None for r in s.runs[:1])
    s = spec_of(small())  # built again by the validation
    fresh = []
    for r in s.runs:
        kept = SP._BUILT.get((r.key, str(s.base_dir)))
        assert kept is not None
        # the one the validation built is the one the run uses, and it is used once
        assert build(r, s.base_dir) is kept
        assert (r.key, str(s.base_dir)) not in SP._BUILT
        fresh.append(build(r, s.base_dir))  # now built from the run's dict
        assert fresh[-1] is not kept and fresh[-1].resolved == kept.resolved
    # the same records either way
    s = spec_of(small())
    memo = run_batch(s.runs, s.base_dir)
    SP._BUILT.clear()
    again = run_batch(s.runs, s.base_dir)
    assert [(r.key, r.status, r.metrics, r.final_rho_hat) for r in memo] == \
        [(r.key, r.status, r.metrics, r.final_rho_hat) for r in again]
    # the memo is bounded: the first runs validated are kept (they run first)
    SP._BUILT.clear()
    for i in range(SP.MAX_BUILT + 3):
        SP._remember(f"k{i}", s.base_dir, i)
    assert len(SP._BUILT) == SP.MAX_BUILT and SP.take_built("k0", s.base_dir) == 0
    assert SP.take_built(f"k{SP.MAX_BUILT}", s.base_dir) is None
    SP._BUILT.clear()


def test_a_sweep_leaves_no_validated_scenario_behind(tmp_path):
    import tvic.sweep.spec as SP

    SP._BUILT.clear()
    s = spec_of(small())
    run_sweep(s, tmp_path, workers=1)
    assert not SP._BUILT
    # resumed: the validation builds every run again; the finished ones are dropped
    s = spec_of(small())
    assert len(SP._BUILT) == s.n_runs
    res = run_sweep(s, tmp_path, workers=1)
    assert res.skipped == s.n_runs and not SP._BUILT
    # interrupted before anything ran
    stop = threading.Event()
    stop.set()
    s = spec_of(small(gammas=(0.03,)))
    res = run_sweep(s, tmp_path / "b", workers=2, stop=stop)
    assert res.status == "interrupted" and not SP._BUILT
    # a refused sweep keeps none of the scenarios it did build
    raw = small(gammas=(0.03, -1.0))
    with pytest.raises(ConfigError):
        spec_of(raw)
    assert not SP._BUILT


def test_a_base_scenario_in_another_folder_is_validated_where_its_runs_are_built(tmp_path):
    # the base scenario reads its stiffness from a CSV file beside it; the sweep file is in
    # another folder, where no such file exists
    import tomllib

    scen = tmp_path / "scenarios"
    scen.mkdir()
    base = tomllib.loads((EXAMPLES / "paper.toml").read_text())
    base["stiffness"] = {"shape": "waypoints", "csv": "k.csv"}
    (scen / "k.csv").write_text("t,k1,k2\n0,5,5\n1,9,1\n")
    (scen / "base.json").write_text(json.dumps(base))
    sweeps = tmp_path / "sweeps"
    sweeps.mkdir()
    raw = small()
    raw["sweep"]["base"] = "../scenarios/base.json"
    s = parse_sweep(copy.deepcopy(raw), base_dir=sweeps)
    assert s.base_dir == scen.resolve()
    rec = run_batch(s.runs[:1], s.base_dir)[0]
    assert rec.status == "ok"
    # the key is that of the scenario built in the base's folder
    from tvic.scenario import parse_scenario
    from tvic.sweep.spec import run_key

    sc = parse_scenario(copy.deepcopy(s.runs[0].raw), base_dir=scen, default_name="sweep")
    assert s.runs[0].key == run_key(sc.resolved)
