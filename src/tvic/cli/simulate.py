"""``tvic simulate``: run a scenario file, write the standard result files, print metrics.

Also holds the helpers the scenario commands share (error reporting with exit status 2,
progress bars, metric tables).
"""
from __future__ import annotations

import contextlib
import warnings
from pathlib import Path
from typing import List, Optional

import typer

from . import app

#: Exit statuses of every tvic command (an interrupted command: 128 + the signal number).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: Exit status of a command stopped by SIGINT (Ctrl-C) and by SIGTERM.
EXIT_SIGINT, EXIT_SIGTERM = 130, 143
#: Default base folder of the results: simulate writes results/runs/SCENARIO/NNN (never inside
#: results/paper, where `make demo` puts the reproduction), reproduce results/reproduce/NNN.
RESULTS = Path("results")
RUNS = RESULTS / "runs"


def consoles(quiet: bool):
    """``(stdout console, stderr console)``; quiet silences stdout only."""
    from rich.console import Console

    return Console(quiet=quiet, highlight=False), Console(stderr=True, highlight=False)


@contextlib.contextmanager
def user_errors(err, what: str = "the scenario"):
    """Turn every error a user can cause into a message on stderr and exit status 2
    (a run that fails numerically: status 1). Bugs still raise. ``what`` names the file
    whose problems a ConfigError lists."""
    from rich.markup import escape

    from ..errors import ConfigError, NumericalError, TvicError

    try:
        yield
    except ConfigError as exc:
        n = len(exc.errors)
        err.print(f"[bold red]error:[/] {what} has {n} problem{'s' if n != 1 else ''}:",
                  soft_wrap=True)
        for e in exc.errors:
            err.print(f"  - {escape(e)}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    except NumericalError as exc:
        err.print(f"[bold red]failed run:[/] {escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_FAILED)
    except (TvicError, OSError) as exc:
        # OSError: a path the user gave (missing, a folder, permissions, a loop, NUL byte)
        err.print(f"[bold red]error:[/] {escape(str(exc))}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)


class Signals:
    """SIGINT and SIGTERM as :class:`KeyboardInterrupt` for the duration of a command, with
    the signal remembered (exit 130 or 143); :meth:`deferred` holds them back while results
    are written (they take effect once the files are in place)."""

    def __init__(self):
        self.received = None
        self._defer = False
        self._pending = False
        self._old = {}

    def _handler(self, signum, frame):
        if self.received is None:
            self.received = signum
        if self._defer:
            self._pending = True
            return
        raise KeyboardInterrupt

    def __enter__(self):
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: leave the handlers alone
                pass
        return self

    def __exit__(self, *exc):
        import signal

        for sig, h in self._old.items():
            signal.signal(sig, h)
        return False

    @contextlib.contextmanager
    def deferred(self):
        self._defer = True
        try:
            yield
        finally:
            self._defer = False

    @property
    def name(self) -> str:
        import signal

        return signal.Signals(self.received).name if self.received else "SIGINT"

    @property
    def exit_code(self) -> int:
        import signal

        return EXIT_SIGTERM if self.received == signal.SIGTERM else EXIT_SIGINT


def prepare_output(out, name: str, overwrite: bool, need_bytes: int):
    """The checked and locked destination of a result: ``out`` itself, or a new run folder
    ``results/runs/<name>/NNN`` (with ``latest``) when ``out`` is None."""
    from .. import _io

    if out is None:
        return _io.next_run_folder(RUNS / name, "--out", need_bytes=need_bytes)
    return _io.prepare(out, "--out", overwrite=overwrite, need_bytes=need_bytes)


def estimated_bytes(sc) -> int:
    """Upper bound of a scenario's result files [bytes]: its logged signals uncompressed,
    plus 4 MB of figures and text."""
    n_steps = round(float(sc.sim.get("horizon", 0.0)) / float(sc.sim.get("dt", 1.0) or 1.0))
    n, p = sc.plant.n_dof, sc.plant.n_params
    per = 8 * (8 * n + p + 3 + 2 * n * n)
    return (n_steps // max(sc.log_every, 1) + 1) * per * max(len(sc.controllers), 1) + 4_000_000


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
                note = " (the first run of a controller type on a robot compiles, ~1 min)" if first and i == 0 else ""
                bar.update(task, description=f"{scenario.name}: {label}{note}")
            elif event == "step":
                bar.update(task, completed=i)
            else:
                bar.update(task, completed=i + 1)

        result = scenario.run(progress=progress)
        bar.update(task, description=f"{scenario.name}: done")
    return result


def _first_compiled_call(scenario) -> bool:
    """Whether this run may pay numba's first compilation (no on-disk cache of the engine's
    loop yet; each controller type and model family compiles once per machine)."""
    from .. import simulation

    d = Path(simulation.__file__).parent / "__pycache__"
    return not any(d.glob("engine.run-*.nbi")) if d.is_dir() else True


def metric_table(study, title=None):
    """A rich table: one row per (controller, window). Per-joint values are labelled by
    joint (``j1 0.416  j2 0.494``); for robots with more than 3 joints a cell shows the
    largest value over the joints and which joint it is (metrics.json has them all)."""
    from rich.markup import escape
    from rich.table import Table

    from ..study import METRIC_UNITS

    cols = ["rmse_e", "peak_e", "rmse_tau", "mean_tau"]
    n = max((len(m.get("rmse_e") or []) for _, _, _, m in study.metric_rows()
             if isinstance(m.get("rmse_e"), list)), default=0)
    wide = n > 3
    caption = "windows [s]: " + ", ".join(f"{w} [{a:g}, {b:g}]" for w, (a, b) in
                                           study.metrics["windows"].items())
    if wide:
        caption += "; per cell: the largest |value| over the joints (jK: joint K)"
    from rich import box

    rows = study.metric_rows()
    show_status = any(status != "ok" for _, _, status, _ in rows) or bool(
        getattr(study, "not_run", {}))
    t = Table(title=escape(title or f"{study.name}: metrics per joint"), caption=escape(caption),
              box=box.SIMPLE_HEAD)
    t.add_column("controller", no_wrap=True, overflow="ellipsis")
    t.add_column("window", no_wrap=True, overflow="ellipsis")
    if show_status:
        t.add_column("status", no_wrap=True)
    for c in cols:
        t.add_column(escape(f"{c}\n[{METRIC_UNITS[c]}]"), no_wrap=True)
    for label, win, status, m in rows:
        st = [status if status == "ok" else f"[red]{status}[/]"] if show_status else []
        t.add_row(escape(label), escape(win), *st, *[_vec(m.get(c), wide) for c in cols])
    for label, why in getattr(study, "not_run", {}).items():
        t.add_row(escape(label), "-", "[red]interrupted[/]", *(["-"] * len(cols)))
    return t


def _vec(v, worst=False):
    if v is None:
        return "-"
    if not isinstance(v, list):
        return f"{v:.4g}"
    vals = [(j, x) for j, x in enumerate(v, 1) if x is not None]
    if not vals:
        return "-"
    if worst:
        j, x = max(vals, key=lambda jx: abs(jx[1]))
        return f"{x:.3g} (j{j})"
    return "\n".join(f"j{j} {x:.4g}" for j, x in vals)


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
    out: Optional[Path] = typer.Option(None, "--out", "-o", show_default=False,
                                       help="Result folder [default: a new run folder "
                                       "results/runs/SCENARIO/NNN, with results/runs/SCENARIO/latest "
                                       "pointing at it]."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the result in an "
                                   "existing --out folder (every old file is removed)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print errors only (warnings go "
                               "into the result's report.md and runs.json)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override scenario.seed (seeds every "
                                       "random choice).", show_default=False),
    horizon: Optional[float] = typer.Option(None, "--horizon", help="Override "
                                            "simulation.horizon [s].", show_default=False),
    set_: List[str] = typer.Option([], "--set", help="Override a key before validation, "
                                   "KEY.PATH=VALUE in TOML syntax (repeatable), e.g. "
                                   "--set controllers.0.gamma=0.1", show_default=False),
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
    report.md, figures/ and manifest.json into a new folder, all at once (the folder appears
    complete or not at all), and prints the metric table. Nothing is overwritten without
    --overwrite. Ctrl-C or SIGTERM stops the run and saves what was computed (status
    interrupted). Exit status: 0 when every run finished, 1 when a run diverged or failed,
    2 for a bad scenario file or output folder, 130 / 143 when interrupted by SIGINT /
    SIGTERM.
    """
    from rich.markup import escape

    con, err = consoles(quiet)
    with Signals() as sigs:
        try:
            with user_errors(err):
                sc = load(scenario, set_, seed, horizon)
                target = prepare_output(out, sc.name, overwrite, estimated_bytes(sc))
        except KeyboardInterrupt:
            err.print(f"interrupted ({sigs.name}) before the run: nothing was written")
            raise typer.Exit(sigs.exit_code)
        with target:
            try:
                warns = list(getattr(sc, "warnings", ()) or ())
                if precheck:
                    with user_errors(err):
                        warns += theorem1_warnings(sc)
                if not quiet:
                    for msg in warns:
                        err.print(f"[bold yellow]warning:[/] {escape(msg)}", soft_wrap=True)
                from ..errors import TvicWarning

                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", TvicWarning)
                    warnings.simplefilter("always", RuntimeWarning)
                    study = run_with_progress(sc, con, quiet)
                ours = (TvicWarning, RuntimeWarning)
                if not quiet:  # another library's warning: shown as Python would show it
                    for w in caught:
                        if not issubclass(w.category, ours):
                            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
                during = [f"{w.category.__name__}: {w.message}" for w in caught
                          if issubclass(w.category, ours)]
                warns += list(dict.fromkeys(during))
                if not quiet:
                    for msg in dict.fromkeys(during):
                        err.print(f"[bold yellow]warning:[/] {escape(msg)}", soft_wrap=True)
            except KeyboardInterrupt:
                err.print(f"interrupted ({sigs.name}) before the first run started: nothing "
                          "was written")
                raise typer.Exit(sigs.exit_code)
            study.warnings = warns
            with sigs.deferred():
                saved, save_error = None, None
                try:
                    saved = study.save(target=target, figures=figures)
                except OSError as exc:  # OutputError is not an OSError: a real I/O failure
                    save_error = str(exc)
                except Exception as exc:  # noqa: BLE001 - OutputError and friends
                    from ..errors import TvicError

                    if not isinstance(exc, TvicError):
                        raise
                    save_error = str(exc)
        with sigs.deferred():  # a Ctrl-C while printing: exit 130 after the last line
            finish(con, err, study, saved, save_error, sigs, figures)


def finish(con, err, study, saved, save_error, sigs, figures=True):
    """Print the table, the runs' own messages and where the result is; exit with the status
    of the command (0, 1, 2 for a failed write, 130 / 143 when interrupted)."""
    from rich.markup import escape

    con.print(metric_table(study))
    for note in study.figure_notes:
        err.print(f"[bold yellow]figure skipped:[/] {escape(note)}", soft_wrap=True)
    for label, r in study.results.items():
        if r.status not in ("ok", "interrupted"):
            err.print(f"[bold red]run failed:[/] {escape(label)}: {escape(r.message)}",
                      soft_wrap=True)
    if save_error is not None:
        err.print(f"[bold red]error:[/] {escape(save_error)}", soft_wrap=True)
        raise typer.Exit(EXIT_BAD_INPUT)
    if study.interrupted or sigs.received is not None:
        when = "" if study.interrupted else " after the results were complete"
        err.print(f"interrupted ({sigs.name}){when}: saved what was computed in "
                  f"{escape(str(saved))} (status {study.status})", soft_wrap=True)
        raise typer.Exit(sigs.exit_code)
    con.print(f"wrote {escape(str(saved))}/: signals.npz, metrics.json, scenario.toml, "
              "runs.json, report.md, manifest.json" + (", figures/" if figures else ""))
    if not study.ok:
        raise typer.Exit(EXIT_FAILED)
