"""``tvic check``: the stability conditions of a scenario, before anything runs.

For every controller of the scenario, the conditions its stability argument needs are
checked with :mod:`tvic.certificates` over ``[0, horizon]``:

- law (4) with a constant target inertia H and the scenario's D(t): Lemma 1's conditions
  (3a)-(3c), symmetry and Omega (:func:`tvic.certificates.check_schedule`, certified for the
  whole interval, not only at samples);
- MRAC with the Theorem 2 gains from a fixed model: Theorem 1's assumptions (K_D > 0,
  Lambda and Gamma SPD, continuity; :func:`tvic.certificates.check_mrac_controller`) and
  Lemma 1's conditions for the closed loop (31)-(32)
  (:func:`tvic.certificates.check_theorem2_loop`), along the desired trajectory;
- law (4) with the exact model, H = M(q) and D(t) from (32): the same loop conditions;
- anything else (gains from the estimate, law (4) with an inexact model such as the
  comparison controller's zero model, H = M(q) with a D(t) profile): the row says why it
  was not checked, and the command does not report success for it.

Prints one table, writes ``certificate.json`` and ``margins.png`` (margins over time) into
``--out``, and exits 0 only when every condition holds (1 if one fails or cannot be
established, 2 for a bad scenario).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from . import app
from .simulate import EXIT_FAILED, EXIT_OK, consoles, load, user_errors


def controller_certificates(sc, n_samples: int = 400) -> dict:
    """``{name: certificate or reason}`` for every controller of the scenario.

    A certificate has ``passed``, ``rows`` (name, passed, margin, worst_time, status,
    certified, note), ``series()`` and ``to_dict()``; a string says why no checker of
    :mod:`tvic.certificates` applies to that controller.
    """
    from .. import certificates as C
    from ..controllers import MRAC, ModelBased

    span = (0.0, float(sc.sim["horizon"]))
    out = {}
    for label, ctrl in sc.controllers.items():
        if isinstance(ctrl, MRAC):
            if ctrl.gain_rho is None:
                out[label] = ("gains from the estimate rho_hat: Theorem 1's K_D can only be "
                              "checked along a logged run (tvic.certificates.check_mrac)")
                continue
            out[f"{label} (Theorem 1)"] = C.check_mrac_controller(ctrl, sc.task, along="desired",
                                                                  t_span=span)
            out[f"{label} (loop (31)-(32))"] = C.check_theorem2_loop(
                sc.plant, sc.task, ctrl.gamma, along="desired", t_span=span, rho=ctrl.gain_rho)
        elif isinstance(ctrl, ModelBased) and ctrl.H is not None and ctrl.damping_gamma is None:
            out[label] = C.check_schedule(ctrl.H, sc.task.stiffness, sc.task.damping,
                                          alpha=ctrl.alpha, t_span=span, n_samples=n_samples)
        elif isinstance(ctrl, ModelBased) and ctrl.H is None and ctrl.damping_gamma is not None \
                and np.array_equal(ctrl.model_rho, sc.plant.parameters()):
            # exact model, H = M(q), D from (32): the closed loop (31)-(32) with rho~ = 0
            out[label] = C.check_theorem2_loop(sc.plant, sc.task, ctrl.damping_gamma,
                                               along="desired", t_span=span,
                                               rho=ctrl.damping_rho)
        elif isinstance(ctrl, ModelBased) and ctrl.H is None and ctrl.damping_gamma is not None:
            out[label] = ("law (4) with an inexact model (law_model/model not 'true'): the "
                          "closed loop is not the target impedance; no condition of "
                          "tvic.certificates applies")
        else:
            out[label] = ("law (4) with H = M(q) and a D(t) profile: tvic.certificates has no "
                          "checker for a configuration-dependent H with a given D(t)")
    return out


def _margins_figure(certs, path: Path):
    from .._study_plots import _plt

    plt = _plt()
    series = [(label, name, np.asarray(t), np.asarray(v)) for label, c in certs.items()
              if not isinstance(c, str) for name, t, v in c.series() if np.size(t)]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for label, name, t, v in series:
        ax.plot(t, v, lw=1.0, label=f"{label}: {name}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("margin (smallest eigenvalue)")
    ax.set_title("stability margins over time (> 0 holds)")
    ax.grid(alpha=0.3)
    if series:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no time-dependent condition was checked", ha="center",
                transform=ax.transAxes)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@app.command()
def check(
    scenario: Path = typer.Argument(..., help="Scenario file (.toml, or .json).",
                                    show_default=False),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory for "
                                       "certificate.json and margins.png [default: "
                                       "results/<scenario name>/check]."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override scenario.seed."),
    horizon: Optional[float] = typer.Option(None, "--horizon", help="Override "
                                            "simulation.horizon [s] (the checked interval)."),
    set_: List[str] = typer.Option([], "--set", help="Override a key, KEY.PATH=VALUE "
                                   "(repeatable)."),
    samples: int = typer.Option(400, "--samples", min=2, max=100_000, help="Initial samples "
                                "per condition (the verdict covers the whole interval)."),
):
    """Check the stability conditions of every controller of a scenario over
    [0, horizon] before running it: a table (pass/fail, margin, worst time), certificate.json
    and a margins plot. Exit status 0 only when every condition holds."""
    from rich.markup import escape
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
    from rich.table import Table

    con, err = consoles(quiet)
    with user_errors(err):
        sc = load(scenario, set_, seed, horizon)
        with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                      console=con, disable=quiet) as bar:
            bar.add_task(escape(f"{sc.name}: certifying the conditions"), total=None)
            certs = controller_certificates(sc, n_samples=samples)
    out_dir = out if out is not None else Path("results") / sc.name / "check"
    con.print(escape(f"{sc.name}: stability conditions over [0, {sc.sim['horizon']:g}] s"))
    tables, notes = [], []
    all_ok = True
    for label, c in certs.items():
        table = Table(title=escape(label), title_justify="left")
        table.add_column("condition", ratio=3)
        for col in ("result", "margin", "worst t [s]", "certified"):
            table.add_column(escape(col), no_wrap=True)
        if isinstance(c, str):
            all_ok = False
            table.add_row("stability conditions", "[yellow]not checked[/]", "-", "-", "-")
            notes.append(f"{label}: {c}")
            tables.append(table)
            continue
        all_ok &= bool(c.passed)
        for r in c.rows:
            res = "[green]pass[/]" if r.passed else (
                "[red]fail[/]" if r.status == "fail" else f"[yellow]{r.status}[/]")
            wt = "-" if not np.isfinite(r.worst_time) else f"{r.worst_time:.4g}"
            table.add_row(escape(r.name), res, f"{r.margin:.4g}", wt,
                          "yes" if r.certified else "sampled")
            if not r.passed and r.note:
                notes.append(f"{label}, {r.name}: {r.note}")
        tables.append(table)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": sc.name, "t_span": [0.0, float(sc.sim["horizon"])], "passed": all_ok,
           "controllers": {k: ({"not_checked": c} if isinstance(c, str) else c.to_dict())
                           for k, c in certs.items()}}
    (out_dir / "certificate.json").write_text(json.dumps(doc, indent=2) + "\n")
    _margins_figure(certs, out_dir / "margins.png")
    for table in tables:
        con.print(table)
    for n in notes:
        con.print(escape(f"  - {n}"), soft_wrap=True)
    con.print(("[green]all conditions hold[/]" if all_ok else
               "[red]not every condition holds[/]") +
              escape(f"; wrote {out_dir}/certificate.json and margins.png"))
    raise typer.Exit(EXIT_OK if all_ok else EXIT_FAILED)
