"""``tvic simulate``: run a scenario file, write the standard result files, print metrics.

Also holds the helpers the scenario commands share (error reporting with exit status 2,
progress bars, metric tables).
"""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import List, Optional

import typer

from . import app

#: Exit statuses of every tvic command.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def consoles(quiet: bool):
    """``(stdout console, stderr console)``; quiet silences stdout only."""
    from rich.console import Console

    return Console(quiet=quiet, highlight=False), Console(stderr=True, highlight=False)


@contextlib.contextmanager
def user_errors(err):
    """Turn every error a user can cause into a message on stderr and exit status 2
    (a run that fails numerically: status 1). Bugs still raise."""
    from rich.markup import escape

    from ..errors import ConfigError, NumericalError, TvicError

    try:
        yield
    except ConfigError as exc:
        n = len(exc.errors)
        err.print(f"[bold red]error:[/] the scenario has {n} problem{'s' if n != 1 else ''}:",
                  soft_wrap=True)
        for e in exc.errors:
            err.print(f"  - {escape(e)}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    except NumericalError as exc:
        err.print(f"[bold red]failed run:[/] {escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_FAILED)
    except (TvicError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        err.print(f"[bold red]error:[/] {escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)


def load(path: Path, overrides, seed, horizon=None):
    from ..scenario import load_scenario

    ov = list(overrides or [])
    if horizon is not None:
        ov.append(f"simulation.horizon={horizon!r}")
    return load_scenario(path, overrides=ov, seed=seed)


def run_with_progress(scenario, out, quiet: bool):
    """Run the study behind a rich progress bar (one step per controller)."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, SpinnerColumn,
                               TextColumn, TimeElapsedColumn)

    first = _first_compiled_call(scenario)
    with Progress(SpinnerColumn(), TextColumn("[progress.description]{task.description}"),
                  BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=out,
                  disable=quiet, transient=False) as bar:
        task = bar.add_task(f"{scenario.name}", total=len(scenario.controllers))

        def progress(event, label, i, total):
            if event == "start":
                note = " (first run compiles, ~30 s)" if first and i == 0 else ""
                bar.update(task, description=f"{scenario.name}: {label}{note}")
            elif event == "step":
                bar.update(task, completed=i)
            else:
                bar.update(task, completed=i + 1)

        result = scenario.run(progress=progress)
        bar.update(task, description=f"{scenario.name}: done")
    return result


def _first_compiled_call(scenario) -> bool:
    """Whether this run may pay numba's first compilation (no on-disk cache yet)."""
    if scenario.plant.kernels is None or scenario.sim.get("backend") == "python":
        return False
    from .. import simulation

    d = Path(simulation.__file__).parent / "__pycache__"
    return not any(d.glob("_compiled.run-*.nbi")) if d.is_dir() else True


def metric_table(study, title=None):
    """A rich table: one row per (controller, window), per-joint values."""
    from rich.markup import escape
    from rich.table import Table

    from ..study import METRIC_UNITS

    cols = ["rmse_e", "peak_e", "rmse_tau", "mean_tau"]
    t = Table(title=escape(title or f"{study.name}: metrics (per joint)"),
              caption=escape("windows [s]: " + ", ".join(
                  f"{w} [{a:g}, {b:g}]" for w, (a, b) in study.metrics["windows"].items())))
    t.add_column("controller", no_wrap=True)
    t.add_column("window", no_wrap=True)
    t.add_column("status", no_wrap=True)
    for c in cols:
        t.add_column(escape(f"{c} [{METRIC_UNITS[c]}]"))
    for label, win, status, m in study.metric_rows():
        t.add_row(escape(label), escape(win), status if status == "ok" else f"[red]{status}[/]",
                  *[_vec(m.get(c)) for c in cols])
    return t


def _vec(v):
    if v is None:
        return "-"
    if isinstance(v, list):
        return " ".join("-" if x is None else f"{x:.4g}" for x in v)
    return f"{v:.4g}"


def theorem1_warnings(sc) -> list:
    """Pre-run check of Theorem 1 for each MRAC controller with fixed-model gains
    (:func:`tvic.certificates.warn_theorem1` along the desired motion); the messages."""
    import warnings

    from ..certificates import StabilityWarning, warn_theorem1
    from ..controllers import MRAC

    out = []
    horizon = float(sc.sim["horizon"])
    for label, ctrl in sc.controllers.items():
        if not isinstance(ctrl, MRAC) or ctrl.gain_rho is None:
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", StabilityWarning)
            warn_theorem1(ctrl.model, sc.task, ctrl.gamma, ctrl.Gamma, ctrl.gain_rho,
                          t_span=(0.0, horizon))
        out += [f"{label}: {w.message}" for w in caught if issubclass(w.category, StabilityWarning)]
    return out


@app.command()
def simulate(
    scenario: Path = typer.Argument(..., help="Scenario file (.toml, or .json).",
                                    show_default=False),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory "
                                       "[default: results/<scenario name>]."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override scenario.seed (seeds every "
                                       "random choice)."),
    horizon: Optional[float] = typer.Option(None, "--horizon", help="Override "
                                            "simulation.horizon [s]."),
    set_: List[str] = typer.Option([], "--set", help="Override a key before validation, "
                                   "KEY.PATH=VALUE in TOML syntax (repeatable), e.g. "
                                   "--set controllers.0.gamma=0.1"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write figures and "
                                 "embed them in report.md."),
    precheck: bool = typer.Option(True, "--precheck/--no-precheck", help="Before running, warn "
                                  "when an MRAC controller's gains (27) violate Theorem 1 "
                                  "(K_D > 0) along the desired motion (tvic check does the full "
                                  "set of conditions)."),
):
    """Run every controller of a scenario on the same plant, trajectory and loads.

    Writes signals.npz (every logged signal, time-first, names and units inside),
    metrics.json, the resolved scenario.toml (re-runs to the same metrics), runs.json,
    report.md and figures/ into --out, and prints the metric table. Exit status: 0 when
    every run finished, 1 when a run diverged, 2 for a bad scenario file.
    """
    from rich.markup import escape

    con, err = consoles(quiet)
    with user_errors(err):
        sc = load(scenario, set_, seed, horizon)
        out_dir = out if out is not None else Path("results") / sc.name
        if precheck:
            for msg in theorem1_warnings(sc):
                err.print(f"[bold yellow]warning:[/] {escape(msg)}", soft_wrap=True)
        study = run_with_progress(sc, con, quiet)
        study.save(out_dir, figures=figures)
    con.print(metric_table(study))
    con.print(f"wrote {escape(str(out_dir))}/: signals.npz, metrics.json, scenario.toml, runs.json, report.md"
              + (", figures/" if figures else ""))
    if not study.ok:
        for label, r in study.results.items():
            if not r.ok:
                err.print(f"[bold red]run failed:[/] {escape(label)}: {escape(r.message)}",
                          soft_wrap=True)
        raise typer.Exit(EXIT_FAILED)
