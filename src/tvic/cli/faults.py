"""``tvic faults [SCENARIO]``: the fault suite (:mod:`tvic.faults`) with a report.

Runs every fault with the plain, sigma-modified and box-projected MRAC laws (by default
600 s each at dt = 1 ms) on the paper's 2R (no SCENARIO) or on the plant, task and first
MRAC controller of a scenario file; writes ``report.md`` (the table of pass figures),
``faults.json`` and ``drift.png`` into ``--out``; on the paper base, also the table of the
safe start (soft start durations, with and without a 50 Nm saturation) on the paper's run. Exit 0 when every pass figure holds,
1 when one fails, 2 for bad input.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from . import app
from .simulate import EXIT_FAILED, EXIT_OK, consoles, load, user_errors


@app.command("faults")
def faults(
    scenario: Optional[Path] = typer.Argument(None, help="Scenario file (default: the paper's 2R)."),
    horizon: float = typer.Option(600.0, "--horizon", help="Length of every run [s]."),
    out: Path = typer.Option(Path("results/faults"), "--out", help="Folder of the report."),
    only: Optional[List[str]] = typer.Option(None, "--fault", help="Run only these faults "
                                             "(repeatable)."),
    gamma_adapt: float = typer.Option(0.1, "--Gamma", help="Adaptation weight Gamma (times I) "
                                      "of the paper base."),
    no_safe_start: bool = typer.Option(False, "--no-safe-start", help="Skip the table of the "
                                       "safe start on the paper's run."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing on stdout."),
):
    """Run the fault suite and write its report (markdown table of pass figures, figure)."""
    from .. import _validate as V
    from ..faults import paper_base, run_faults, safe_start_study, scenario_base, write_report

    con, err = consoles(quiet)
    with user_errors(err):
        horizon = V.scalar("--horizon", horizon, positive=True)
        if scenario is None:
            base = paper_base(gamma_adapt)
        else:
            base = scenario_base(load(scenario, [], None))

        def progress(f, law, fig):
            con.print(f"{f:>13} {law:>6}: {fig['status']:<9} drift {fig['drift']:.3g}  "
                      f"RMSE {fig['rmse']:.4g} rad")

        suite = run_faults(base, horizon=horizon, faults=only or None, progress=progress)
        if scenario is None and not no_safe_start:
            suite["safe_start"] = safe_start_study()
        folder = write_report(suite, out)
    con.print(f"{suite['n_passed']} of {suite['n_checks']} pass figures hold; report: "
              f"{folder / 'report.md'}")
    raise typer.Exit(EXIT_OK if suite["passed"] else EXIT_FAILED)
