"""``tvic reproduce``: the paper's section 4 as studies over its scenario file, the claims
checked on them, figures, report and metrics."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from . import app
from .simulate import RESULTS, Signals, consoles, user_errors


@app.command()
def reproduce(
    out: Optional[Path] = typer.Option(None, "--out", "-o", show_default=False,
                                       help="Result folder [default: a new run folder "
                                       "results/reproduce/NNN, with results/reproduce/latest "
                                       "pointing at it]."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the reproduction in an "
                                   "existing --out folder (every old file is removed)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print errors only."),
):
    """Reproduce the paper's 2R simulation: studies over examples/paper.toml (both load-sign
    readings with the MRAC and comparison controllers, the Gamma and gamma sweeps, the
    sensitivity to unstated details), each saved as a result folder that `tvic plot` reads;
    the paper's claims checked on them; PNG figures 1-8 and V(t), report.md with the paper's
    numbers beside ours, and metrics.json. Written all at once (the folder appears complete
    or not at all); Ctrl-C or SIGTERM stops it after the current run and saves the finished
    studies with status interrupted (exit 130 / 143)."""
    from rich.markup import escape
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .. import _io
    from ..reproduce import N_RUNS, reproduce_paper

    con, err = consoles(quiet)
    with Signals() as sigs:
        with user_errors(err):
            if out is None:
                target = _io.next_run_folder(RESULTS / "reproduce", "--out",
                                             need_bytes=60_000_000)
            else:
                target = _io.prepare(out, "--out", overwrite=overwrite, need_bytes=60_000_000)
        with target:
            try:
                with Progress(TextColumn("{task.description}"), BarColumn(),
                              MofNCompleteColumn(), TimeElapsedColumn(), console=con,
                              disable=quiet) as bar:
                    task = bar.add_task("paper scenario (the first run compiles, ~30 s)",
                                        total=N_RUNS)
                    with user_errors(err):
                        summary = reproduce_paper(
                            target=target, hold=sigs.deferred,
                            progress=lambda label: bar.update(task, advance=1,
                                                              description=escape(label)))
            except KeyboardInterrupt:
                err.print(f"interrupted ({sigs.name}): the reproduction was not finished; "
                          f"nothing was written to {escape(str(target.folder))}")
                raise typer.Exit(sigs.exit_code)
        with sigs.deferred():  # a Ctrl-C while printing: exit 130 after the last line
            if summary.status == "interrupted":
                err.print(f"interrupted ({sigs.name}): saved the finished studies "
                          f"({', '.join(summary.studies) or 'none'}) in "
                          f"{escape(str(summary.out))} (status interrupted)", soft_wrap=True)
                raise typer.Exit(sigs.exit_code)
            con.print(summary.table())
            con.print(escape(f"wrote {summary.out}/: report.md, metrics.json, manifest.json, "
                             f"{len(summary.figures)} figures, and the study folders "
                             f"{', '.join(summary.studies)}"), soft_wrap=True)
            if sigs.received is not None:
                err.print(f"interrupted ({sigs.name}) after the reproduction was complete")
                raise typer.Exit(sigs.exit_code)
