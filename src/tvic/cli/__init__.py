"""The ``tvic`` command line. Printing happens here only.

Each subcommand lives in its own module and registers itself on :data:`app`.
Exit status: 0 success, 1 failed run, 2 bad input (never a traceback for a user error).
"""
from __future__ import annotations

import typer

app = typer.Typer(
    name="tvic",
    help="Adaptive time-varying impedance control (Liang et al. 2022): reproduce the paper, "
         "simulate, check stability certificates.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)

@app.callback(invoke_without_command=True)
def _root(
    ctx: typer.Context,
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True),
):
    """Adaptive time-varying impedance control (Liang et al. 2022)."""
    if version:
        from .. import __version__

        typer.echo(__version__)
        raise typer.Exit(0)
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


# subcommand modules register on import
from . import reproduce  # noqa: E402,F401
from . import simulate, check, plot, mujoco, sweep, faults  # noqa: E402,F401


def main():  # pragma: no cover - entry point
    app()
