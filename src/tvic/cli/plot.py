"""``tvic plot``: figures (and report.md) again from a saved result directory."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from . import app
from .simulate import EXIT_BAD_INPUT, consoles, metric_table

FORMATS = ("png", "pdf", "svg")


@app.command()
def plot(
    results: Path = typer.Argument(..., help="A directory written by `tvic simulate`.",
                                   show_default=False),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Where to write the figures "
                                       "[default: RESULTS/figures]."),
    fmt: str = typer.Option("png", "--format", "-f", help="Figure format: png, pdf or svg."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
    report: bool = typer.Option(True, "--report/--no-report", help="Rewrite RESULTS/report.md "
                                "with the new figures (png only)."),
):
    """Draw the study's figures (controllers overlaid) from its saved signals.npz and
    metrics.json, print its metric table, and rewrite report.md. Exit status 2 when the
    directory is not a tvic result."""
    from rich.markup import escape

    con, err = consoles(quiet)
    if fmt not in FORMATS:
        err.print(f"[bold red]error:[/] --format: expected one of {', '.join(FORMATS)}, got "
                  f"{escape(repr(fmt))}")
        raise typer.Exit(EXIT_BAD_INPUT)
    need = ("signals.npz", "metrics.json", "scenario.toml", "runs.json")
    try:
        missing = [f for f in need if not (results / f).is_file()]
    except (OSError, ValueError) as exc:  # a NUL byte, a name too long
        err.print(f"[bold red]error:[/] RESULTS: cannot use {escape(repr(str(results)))}: "
                  f"{escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    if missing and (results / "manifest.json").is_file():
        import json

        try:
            parts = json.loads((results / "manifest.json").read_text()).get("parts", [])
        except (OSError, ValueError):
            parts = []
        if parts:
            err.print(f"[bold red]error:[/] {escape(str(results))!r} is a reproduction; plot one "
                      f"of its studies: {', '.join(escape(str(results / p)) for p in parts)}",
                      soft_wrap=True)
            raise typer.Exit(EXIT_BAD_INPUT)
    if missing:
        err.print(f"[bold red]error:[/] {escape(str(results))!r} is not a tvic result directory "
                  f"(missing {', '.join(missing)}; write one with `tvic simulate`)", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    from ..errors import TvicError
    from ..study import StudyResult

    try:
        study = StudyResult.load(results)
    except (OSError, TvicError) as exc:
        err.print(f"[bold red]error:[/] cannot read the results in {escape(str(results))!r}: "
                  f"{escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    out_dir = out if out is not None else results / "figures"
    from .. import _io

    try:
        with _io.prepare(results, "RESULTS", overwrite=True):  # no other writer meanwhile
            with Progress(SpinnerColumn(), TextColumn("{task.description}"),
                          TimeElapsedColumn(), console=con, disable=quiet) as bar:
                bar.add_task(escape(f"drawing figures into {out_dir}"), total=None)
                paths = study.plot(out_dir, fmt=fmt)
            if report and fmt == "png":
                _io.atomic_write(results / "report.md", study.report(paths, results))
            _io.refresh_manifest(results)
    except (OSError, TvicError, ValueError) as exc:  # ValueError: a NUL byte in --out
        msg = str(exc) if isinstance(exc, TvicError) else f"--out: {exc}"
        err.print(f"[bold red]error:[/] {escape(msg)}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    con.print(metric_table(study))
    for note in study.figure_notes:
        err.print(f"[bold yellow]figure skipped:[/] {escape(note)}", soft_wrap=True)
    con.print(f"wrote {len(paths)} figures to {escape(str(out_dir))}/")
