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

    from ..reproduce import reproduce_paper

    console = Console(quiet=quiet)
    with console.status("simulating the paper's scenario (first run compiles, ~30 s)"):
        summary = reproduce_paper(out)
    console.print(summary.table())
    console.print(f"wrote {out}/report.md, {out}/metrics.json and {len(summary.figures)} figures")
