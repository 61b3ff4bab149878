"""Speed of a sweep: batched compiled runs in threads (no GIL) against the same runs serially.

Runs, over the same scenarios (a log grid of (gamma, Gamma) of the MRAC controller on the
paper's 2R, 20 s each, 20,000 RK4 steps at 1 kHz, controller at every stage):

1. serial: the runs one after the other in one thread, through the same public path
   (:func:`tvic.sweep.run_one`: scenario loader, :func:`tvic.simulation.simulate`, the
   metrics);
2. the sweep: :func:`tvic.sweep.run_sweep` with ``--workers`` threads into a fresh SQLite
   ledger (each run committed as it finishes), the command ``tvic sweep`` runs.

Both sides run the 2R's loop compiled for the sweep's configuration
(``simulation.specialize = true``; ``--generic`` for the generic loop).

Then the same for the Panda (examples/panda.toml, 7 DOF, its MRAC controller, 4 s): the
ratio of the threaded sweep to the serial rate.

A scenario-step is one RK4 step of one run. Both sides do the same work: the metrics of
every run from every sample, each run on the scenario its sweep's validation built (the
validation itself is not timed on either side); only the ledger writes are extra on the
sweep's side.

Each side is measured in ``--rounds`` rounds (serial, then the sweep), so that the two sides
of each ratio meet the same host speed (it drifts here by up to 2x within an hour).

Usage: python benchmarks/bench_sweep.py [--grid N] [--workers W] [--panda-runs P] [--rounds K]
Last line: scenario_steps_per_s=<N> ratio_vs_serial=<R>, the medians over the rounds
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def make_spec(base: str, controller: str, axes: list, horizon: float | None = None,
              specialize: bool = False):
    from tvic.sweep import parse_sweep

    raw = {"sweep": {"name": "bench", "base": base, "controllers": [controller], "batch": 8},
           "vary": [{"key": k, "values": list(v)} for k, v in axes]}
    if horizon is not None:
        raw["set"] = {"simulation.horizon": horizon, "metrics.windows": []}
    if specialize:
        raw.setdefault("set", {})["simulation.specialize"] = True
    return parse_sweep(raw, base_dir=ROOT / "examples")


def measure(make, workers: int, label: str, rounds: int = 3) -> tuple[float, float]:
    """``rounds`` rounds of (serial, sweep) one after the other, so that both sides of a
    ratio meet the same host speed; returns the medians of the sweep's rate and of the
    rounds' ratios. ``make()`` parses (validates) the sweep; each side gets a fresh one, so
    both run the scenarios built by the validation (``tvic.sweep.spec.take_built``), as
    ``tvic sweep`` does."""
    import statistics

    from tvic.sweep import run_one, run_sweep

    spec = make()
    run_one(spec.runs[0], spec.base_dir)  # compile / load the loop before timing
    rates, ratios = [], []
    for i in range(rounds):
        spec = make()
        t0 = time.perf_counter()
        steps = 0
        for r in spec.runs:
            rec = run_one(r, spec.base_dir)
            steps += rec.n_steps
        serial = steps / (time.perf_counter() - t0)
        spec = make()
        d = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            c0 = os.times()
            t0 = time.perf_counter()
            res = run_sweep(spec, d, workers=workers)
            wall = time.perf_counter() - t0
            c1 = os.times()
        finally:
            shutil.rmtree(d, ignore_errors=True)
        assert res.written == spec.n_runs, res
        swept = res.scenario_steps / wall
        rates.append(swept)
        ratios.append(swept / serial)
        print(f"{label}, round {i + 1}: {spec.n_runs} runs x {steps // spec.n_runs} steps; "
              f"serial {serial:,.0f} scenario-steps/s, sweep ({workers} threads, ledger) "
              f"{swept:,.0f} scenario-steps/s, ratio {swept / serial:.2f}; the sweep's CPU "
              f"time / wall time {(c1.user + c1.system - c0.user - c0.system) / wall:.2f} "
              "(the cores it got)")
    rate, ratio = statistics.median(rates), statistics.median(ratios)
    print(f"{label}: median of {rounds} rounds: sweep {rate:,.0f} scenario-steps/s, "
          f"ratio {ratio:.2f}")
    return rate, ratio


def main():
    import numpy as np

    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=8, help="N x N (gamma, Gamma) points")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--panda-runs", type=int, default=4, help="0 skips the Panda")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of (serial, sweep); the "
                    "last line gives the medians")
    ap.add_argument("--generic", action="store_true",
                    help="the 2R sweep on the generic loop (default: simulation.specialize = "
                    "true, the loop compiled for the sweep's configuration)")
    a = ap.parse_args()
    print(f"cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (the machine may be "
          "shared)")
    if a.panda_runs:
        g = np.geomspace(1.0, 4.0, a.panda_runs)
        measure(lambda: make_spec("panda.toml", "mrac", [("controllers.mrac.gamma",
                                                           g.tolist())]),
                a.workers, "panda", a.rounds)
    gam = np.geomspace(0.01, 0.2, a.grid)
    Gam = np.geomspace(10.0, 500.0, a.grid)
    rate, ratio = measure(lambda: make_spec("paper.toml", "mrac",
                                            [("controllers.mrac.gamma", gam.tolist()),
                                             ("controllers.mrac.Gamma", Gam.tolist())],
                                            specialize=not a.generic),
                          a.workers, "paper 2R" + (" (generic loop)" if a.generic else
                                                   " (specialised loop)"), a.rounds)
    print(f"scenario_steps_per_s={rate:.0f} ratio_vs_serial={ratio:.2f}")


if __name__ == "__main__":
    main()
