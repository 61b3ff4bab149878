"""``tvic sweep``: a gain sweep or Monte Carlo study into a resumable ledger, then its
report."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from . import app
from .simulate import RESULTS, Signals, consoles, user_errors

SWEEPS = RESULTS / "sweeps"


@app.command()
def sweep(
    spec: Path = typer.Argument(..., help="The sweep file (TOML, see docs/sweeps.md)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", show_default=False,
                                       help="The sweep's folder (ledger, report) [default: "
                                       "results/sweeps/NAME]. Running again resumes there."),
    workers: int = typer.Option(2, "--workers", "-w", min=1, help="Threads (threads backend) "
                                "or local worker processes (dask backend)."),
    processes: int = typer.Option(1, "--processes", "-p", min=1, help="More than 1: a local "
                                  "Dask cluster of that many worker processes (one thread "
                                  "each)."),
    backend: str = typer.Option("threads", "--backend", help="'threads' (this process) or "
                                "'dask' (a local cluster of --workers processes, or "
                                "--scheduler)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="A Dask scheduler "
                                            "address (tcp://host:8786); implies --backend dask."),
    status: bool = typer.Option(False, "--status", help="Show the progress of the sweep in "
                                "its folder (any state) and exit."),
    no_report: bool = typer.Option(False, "--no-report", help="Run only; no report."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print errors only."),
):
    """Run a sweep: a base scenario with keys varied on a grid, a random or Latin-hypercube
    design, or Monte Carlo draws. Every run is validated before anything runs, then committed
    to `ledger.sqlite` in the sweep's folder as it finishes; Ctrl-C stops it (exit 130) and the
    same command resumes with what is missing. When all runs are in, writes report.md
    (heatmaps, the paper's gain claims, Pareto fronts, recommended gains), analysis.json,
    metrics.csv and (with pyarrow) metrics.parquet."""
    from rich.markup import escape
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    from ..sweep import Ledger, load_sweep, run_sweep

    if processes > 1:
        backend, workers = "dask", processes
    con, err = consoles(quiet)
    with user_errors(err, "the sweep"):
        sp = load_sweep(spec, validate_runs=not status)
        folder = out if out is not None else SWEEPS / sp.name
        if status:
            with Ledger(folder, create=False) as led:
                s = led.status()
            last = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(s["last_commit"])) \
                if s["last_commit"] else "never"
            con.print(escape(f"sweep {s['name']} ({s['path']}): {s['finished']} of "
                             f"{s['planned']} runs in the ledger "
                             f"({', '.join(f'{k} {v}' for k, v in sorted(s['by_status'].items())) or 'none'}), "
                             f"{s['missing']} missing; last commit {last}; "
                             f"{s['run_seconds']:.1f} s of runs"), soft_wrap=True)
            raise typer.Exit(0)
    with Signals() as sigs:
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                      console=con, disable=quiet) as bar:
            task = bar.add_task(escape(f"{sp.name}: {sp.n_runs} runs"), total=sp.n_runs)
            t0 = time.perf_counter()
            try:
                with user_errors(err):
                    res = run_sweep(sp, folder, backend=backend, workers=workers,
                                    scheduler=scheduler,
                                    progress=lambda done, total, rec: bar.update(
                                        task, completed=done))
            except KeyboardInterrupt:  # a second Ctrl-C while stopping
                res = None
        if res is None or res.status == "interrupted":
            err.print(f"interrupted ({sigs.name}): the finished runs are in "
                      f"{escape(str(folder))}/ledger.sqlite; run the same command to resume")
            raise typer.Exit(sigs.exit_code if sigs.received else 130)
        wall = time.perf_counter() - t0
        con.print(escape(f"{res.written} runs in {wall:.1f} s ({res.skipped} already in the "
                         f"ledger); {res.scenario_steps / max(wall, 1e-9):,.0f} scenario-steps/s"),
                  soft_wrap=True)
        with sigs.deferred(), user_errors(err):
            with Ledger(folder) as led:
                led.to_csv(folder / "metrics.csv")
                wrote = ["metrics.csv"]
                try:
                    led.to_parquet(folder / "metrics.parquet")
                    wrote.append("metrics.parquet")
                except ImportError:
                    pass
                if not no_report:
                    from ..sweep.report import write_report

                    write_report(sp, led, folder, run_info={"written": res.written,
                                                            "seconds": wall})
                    wrote += ["report.md", "analysis.json", "figures/"]
        con.print(escape(f"wrote {folder}/: {', '.join(wrote)}"), soft_wrap=True)
