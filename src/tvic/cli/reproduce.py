"""``tvic reproduce``: the paper's section 4 study, figures, report and metrics."""
from __future__ import annotations

from pathlib import Path

import typer

from . import app


@app.command()
def reproduce(
    out: Path = typer.Option(Path("results/paper"), "--out", "-o",
                             help="Output directory for figures, report.md and metrics.json."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
):
    """Reproduce the paper's 2R simulation (both load-sign readings, MRAC and comparison
    controllers): PNG figures 1-8 and V(t), report.md with the paper's numbers beside ours,
    and metrics.json."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..reproduce import N_RUNS, reproduce_paper

    console = Console(quiet=quiet)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, disable=quiet) as bar:
        task = bar.add_task("paper scenario (the first run compiles, ~30 s)", total=N_RUNS)
        summary = reproduce_paper(out, progress=lambda label: bar.update(
            task, advance=1, description=label))
    console.print(summary.table())
    console.print(f"wrote {out}/report.md, {out}/metrics.json and {len(summary.figures)} figures")
