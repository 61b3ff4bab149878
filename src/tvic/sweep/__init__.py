r"""Gain sweeps and tuning at scale (issue 15).

>>> from tvic.sweep import load_sweep, run_sweep, Ledger     # doctest: +SKIP
>>> spec = load_sweep("examples/paper_gains.toml")            # validated, every run resolved
>>> run_sweep(spec, "results/sweeps/paper_gains", workers=2)  # resumes what is missing
>>> Ledger("results/sweeps/paper_gains").dataframe()          # one row per run

- :mod:`tvic.sweep.spec`: the sweep file (a base scenario, keys varied on a grid, a random
  or Latin-hypercube design, seeded Monte Carlo draws), validated strictly before anything
  runs; every run keyed by the SHA-256 of its resolved scenario.
- :mod:`tvic.sweep.batch`: runs in threads through the compiled engine (no GIL), metrics
  reduced in a compiled pass right after each run, signals kept on request.
- :mod:`tvic.sweep.ledger`: the SQLite ledger (one row per run, committed as it finishes;
  resume skips what is there), CSV and Parquet export.
- :mod:`tvic.sweep.runner`: :func:`run_sweep` on threads or Dask (a scheduler address, or a
  local cluster of processes).
- :mod:`tvic.sweep.analysis`: heatmaps over two keys, the divergence and Theorem 1 maps,
  the paper's gain claims checked on the grid.
- :mod:`tvic.sweep.tuning`: Pareto fronts, the gains recommended under a torque limit and a
  margin, their robustness over the Monte Carlo draws, their stability certificate.
- :mod:`tvic.sweep.report`: report.md with figures.
"""
from .batch import RunRecord, run_batch, run_one
from .ledger import LEDGER_NAME, Ledger
from .runner import BACKENDS, SweepRun, run_sweep
from .spec import DESIGNS, DISTRIBUTIONS, RunSpec, SweepSpec, load_sweep, parse_sweep, run_key

__all__ = ["load_sweep", "parse_sweep", "SweepSpec", "RunSpec", "run_key", "run_sweep",
           "SweepRun", "run_batch", "run_one", "RunRecord", "Ledger", "LEDGER_NAME",
           "BACKENDS", "DESIGNS", "DISTRIBUTIONS"]
