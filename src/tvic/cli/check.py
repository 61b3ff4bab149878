"""``tvic check``: the stability conditions of a scenario, before anything runs.

For every controller of the scenario, the conditions its stability argument needs are
checked with :mod:`tvic.certificates` over ``[0, horizon]`` and a box of configurations and
velocities (the range of the desired motion plus ``--q-margin``; speeds up to
``--dq-scale`` times the desired ones plus ``--dq-margin``):

- MRAC with gains from a fixed model (:func:`tvic.certificates.certify`): over the box, the
  closed-loop certificate (``V = |M e' + gamma e|^2/2 + mu |e|^2/2``) and Theorem 1's
  ``sym K_D > 0``, each as a sampled first pass (shown, not deciding) and a rigorous branch
  and bound (deciding as :func:`tvic.certificates.mrac_gates` says: the loop when the gains
  come from the plant, Theorem 1 when the controller adapts or the gains come from another
  model); along ``q_d``: Lambda and Gamma SPD (deciding), K_D and continuity (shown);
  Lemma 1's conditions as stated for (31)-(32) (shown only: Lemma 1 needs a symmetric D);
- law (4) with a constant target inertia H and the scenario's D(t): Lemma 1's conditions
  (3a)-(3c), symmetry and Omega, certified for the whole interval;
- law (4) with the exact model, H = M(q) and D(t) from (32): the closed-loop certificate of
  (31) (deciding) and Lemma 1 as stated (shown);
- anything else (gains from the estimate, law (4) with an inexact model): the row says why
  it was not checked, and the command does not report success for it.

Prints one table per certificate (a column says which rows decide), writes
``certificate.json`` and ``margins.png`` (one panel per condition) into ``--out``, and exits
0 only when every deciding row holds (1 if one fails or cannot be established, 2 for a bad
scenario). ``--suggest`` prints what would make the MRAC rows pass (range of gamma, largest
stiffness ratio, speed) and writes ``repaired.toml``; ``--map`` draws the region of constant
diagonal stiffness the certificates accept (``stiffness_map_<label>.png``, ``.json``).
"""
from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from . import app
from .simulate import EXIT_FAILED, EXIT_OK, consoles, load, user_errors

_PARTS = {"MRAC over the box": "over the box",
          "Theorem 1 along q_d (sampled)": "Theorem 1",
          "Lemma 1 as stated, for (31)-(32) (informational)": "loop (31)-(32)"}


def scenario_box(sc, q_margin=0.05, dq_margin=0.2, dq_scale=1.0):
    """The configuration box of the check (:meth:`ConfigurationBox.around` the desired motion)."""
    from ..certificates import ConfigurationBox

    return ConfigurationBox.around(sc.task, (0.0, float(sc.sim["horizon"])), q_margin=q_margin,
                                   dq_margin=dq_margin, dq_scale=dq_scale)


def controller_certificates(sc, n_samples: int = 400, box=None, max_boxes: int = 4000) -> dict:
    """``{name: certificate or reason}`` for every controller of the scenario.

    A certificate has ``passed`` (its deciding rows), ``rows`` (name, passed, margin,
    worst_time, status, certified, note, gate), ``series()`` and ``to_dict()``; a string says
    why no checker of :mod:`tvic.certificates` applies to that controller.
    """
    from .. import certificates as C
    from ..controllers import MRAC, ModelBased

    span = (0.0, float(sc.sim["horizon"]))
    if box is None:
        box = scenario_box(sc)
    out = {}
    for label, ctrl in sc.controllers.items():
        if isinstance(ctrl, MRAC):
            if ctrl.gain_rho is None:
                out[label] = ("gains from the estimate rho_hat: Theorem 1's K_D can only be "
                              "checked along a logged run (tvic.certificates.check_mrac)")
                continue
            rep = C.certify(ctrl, sc.task, t_span=span, box=box, plant=sc.plant,
                            max_boxes=max_boxes)
            for part, cert in rep.certificates:
                out[f"{label} ({_PARTS.get(part, part)})"] = cert
        elif isinstance(ctrl, ModelBased) and ctrl.H is not None and ctrl.damping_gamma is None:
            out[label] = C.check_schedule(ctrl.H, sc.task.stiffness, sc.task.damping,
                                          alpha=ctrl.alpha, t_span=span, n_samples=n_samples)
        elif isinstance(ctrl, ModelBased) and ctrl.H is None and ctrl.damping_gamma is not None \
                and np.array_equal(ctrl.model_rho, sc.plant.parameters()) \
                and np.array_equal(ctrl.damping_rho, sc.plant.parameters()):
            rep = C.certify(ctrl, sc.task, t_span=span, box=box, plant=sc.plant,
                            max_boxes=max_boxes)
            for part, cert in rep.certificates:
                out[f"{label} ({part})"] = cert
        elif isinstance(ctrl, ModelBased) and ctrl.H is None and ctrl.damping_gamma is not None:
            out[label] = ("law (4) with an inexact model (law_model/model not 'true'): the "
                          "closed loop is not the target impedance; no condition of "
                          "tvic.certificates applies")
        else:
            out[label] = ("law (4) with H = M(q) and a D(t) profile: tvic.certificates has no "
                          "checker for a configuration-dependent H with a given D(t)")
    return out


def _margins_figure(certs, path: Path):
    """One panel per condition (its own units), violations shaded, legends outside the axes."""
    from ..certificates import plot_margins

    items = [(label, c) for label, c in certs.items() if not isinstance(c, str)]
    return plot_margins([c for _, c in items], path, labels=[lb for lb, _ in items],
                        title="stability margins over time (> 0 holds)")


def _repaired_scenario(sc, fixes: dict, stiffness):
    """The resolved scenario with the suggested gamma per controller and the stiffness."""
    from ..scenario.tomlw import dumps

    res = copy.deepcopy(sc.resolved)
    for spec in res.get("controllers", []):
        lb = spec.get("label")
        if lb in fixes:
            spec["gamma"] = float(fixes[lb])
    if stiffness is not None:
        times, diag = stiffness
        res["stiffness"] = {"shape": "waypoints", "interpolation": "linear",
                            "times": [float(t) for t in times],
                            "values": [[float(x) for x in row] for row in diag]}
    return dumps(res, comment=f"tvic check --suggest: repaired scenario '{sc.name}'\n"
                              "Re-check with: tvic check <this file>")


@app.command()
def check(
    scenario: Path = typer.Argument(..., help="Scenario file (.toml, or .json).",
                                    show_default=False),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory for "
                                       "certificate.json and margins.png [default: "
                                       "results/(scenario name)/check].", show_default=False),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override scenario.seed."),
    horizon: Optional[float] = typer.Option(None, "--horizon", help="Override "
                                            "simulation.horizon [s] (the checked interval)."),
    set_: List[str] = typer.Option([], "--set", help="Override a key, KEY.PATH=VALUE "
                                   "(repeatable)."),
    samples: int = typer.Option(400, "--samples", min=2, max=100_000, help="Initial samples "
                                "per condition (the verdict covers the whole interval)."),
    q_margin: float = typer.Option(0.05, "--q-margin", min=0.0, help="Box: joint range of "
                                   "the desired motion widened by this [rad]."),
    dq_margin: float = typer.Option(0.2, "--dq-margin", min=0.0, help="Box: speed bound "
                                    "dq-scale x max |q_d'| + this [rad/s]."),
    dq_scale: float = typer.Option(1.0, "--dq-scale", min=0.0, help="Box: factor on the "
                                   "desired speeds."),
    max_boxes: int = typer.Option(4000, "--max-boxes", min=1, help="Budget of the rigorous "
                                  "branch and bound per condition (boxes)."),
    suggest: bool = typer.Option(False, "--suggest", help="Print what would make the MRAC "
                                 "conditions pass and write repaired.toml."),
    map_: bool = typer.Option(False, "--map", help="Draw the safe constant-stiffness map "
                              "(stiffness_map_LABEL.png and .json, LABEL the controller's) for each MRAC controller."),
    map_joints: str = typer.Option("1,2", "--map-joints", help="The two joints (1-based) of "
                                   "the map's slice."),
    map_verify: int = typer.Option(0, "--map-verify", min=0, help="Boundary points of the map "
                                   "to verify rigorously on either side."),
):
    """Check the stability conditions of every controller of a scenario over
    [0, horizon] before running it: a table (pass/fail, margin, worst time, which rows
    decide), certificate.json and a margins plot. Exit status 0 only when every deciding
    condition holds."""
    from rich.markup import escape
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
    from rich.table import Table

    con, err = consoles(quiet)
    with user_errors(err):
        sc = load(scenario, set_, seed, horizon)
        box = scenario_box(sc, q_margin, dq_margin, dq_scale)
        try:
            mj = tuple(int(x) - 1 for x in map_joints.split(","))
        except ValueError:
            mj = ()
        if len(mj) != 2 or not all(0 <= x < sc.n_dof for x in mj) or mj[0] == mj[1]:
            from ..errors import ValidationError

            raise ValidationError("--map-joints", f"two different joints in 1..{sc.n_dof}", map_joints)
        with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                      console=con, disable=quiet) as bar:
            bar.add_task(escape(f"{sc.name}: certifying the conditions"), total=None)
            certs = controller_certificates(sc, n_samples=samples, box=box, max_boxes=max_boxes)
    out_dir = out if out is not None else Path("results") / sc.name / "check"
    con.print(escape(f"{sc.name}: stability conditions over [0, {sc.sim['horizon']:g}] s; box "
                     f"q in [{np.round(box.q_lo, 3).tolist()}, {np.round(box.q_hi, 3).tolist()}] rad, "
                     f"|q'| <= {np.round(box.dq_hi, 3).tolist()} rad/s"), soft_wrap=True)
    tables, notes = [], []
    all_ok = True
    for label, c in certs.items():
        table = Table(title=escape(label), title_justify="left")
        table.add_column("condition", ratio=3)
        for col in ("result", "margin", "worst t [s]", "certified", "decides"):
            table.add_column(escape(col), no_wrap=True)
        if isinstance(c, str):
            all_ok = False
            table.add_row("stability conditions", "[yellow]not checked[/]", "-", "-", "-", "yes")
            notes.append(f"{label}: {c}")
            tables.append(table)
            continue
        all_ok &= bool(c.passed)
        for r in c.rows:
            res = "[green]pass[/]" if r.passed else (
                "[red]fail[/]" if r.status == "fail" else f"[yellow]{r.status}[/]")
            wt = "-" if not np.isfinite(r.worst_time) else f"{r.worst_time:.4g}"
            table.add_row(escape(r.name), res, f"{r.margin:.4g}", wt,
                          "yes" if r.certified else "sampled", "yes" if r.gate else "no")
            if not r.passed and r.note and r.gate:
                notes.append(f"{label}, {r.name}: {r.note}")
        for nt in getattr(c, "notes", ()):
            notes.append(f"{label}: {nt}")
        tables.append(table)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = {"scenario": sc.name, "t_span": [0.0, float(sc.sim["horizon"])], "passed": all_ok,
           "box": {"q_lo": box.q_lo.tolist(), "q_hi": box.q_hi.tolist(),
                   "dq_lo": box.dq_lo.tolist(), "dq_hi": box.dq_hi.tolist()},
           "controllers": {k: ({"not_checked": c} if isinstance(c, str) else c.to_dict())
                           for k, c in certs.items()}}
    extra = []
    with user_errors(err):
        if suggest:
            doc["suggestions"], lines, path = _suggest(sc, certs, box, out_dir, max_boxes)
            if path is not None:
                extra.append(path.name)
        if map_:
            doc["maps"], files = _maps(sc, box, mj, map_verify, out_dir, max_boxes)
            extra += files
    (out_dir / "certificate.json").write_text(json.dumps(_clean(doc), indent=2, allow_nan=False) + "\n")
    _margins_figure(certs, out_dir / "margins.png")
    for table in tables:
        con.print(table)
    for n in notes:
        con.print(escape(f"  - {n}"), soft_wrap=True)
    if suggest:
        con.print("[bold]what would make it pass[/]")
        for ln in lines:
            con.print(escape(f"  - {ln}"), soft_wrap=True)
    con.print(("[green]all deciding conditions hold[/]" if all_ok else
               "[red]not every deciding condition holds[/]") +
              escape(f"; wrote {out_dir}/certificate.json, margins.png"
                     + "".join(f", {x}" for x in extra)))
    raise typer.Exit(EXIT_OK if all_ok else EXIT_FAILED)


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    return x


def _suggest(sc, certs, box, out_dir: Path, max_boxes: int):
    from .. import certificates as C
    from ..controllers import MRAC

    span = (0.0, float(sc.sim["horizon"]))
    out, lines, fixes, stiff = {}, [], {}, None
    for label, ctrl in sc.controllers.items():
        if not isinstance(ctrl, MRAC) or ctrl.gain_rho is None:
            continue
        cert = certs.get(f"{label} (over the box)")
        gates = C.mrac_gates(ctrl, sc.plant)
        conds = tuple(k for k in ("loop", "kd") if gates[k])
        s = C.suggest_mrac(ctrl.model, sc.task.stiffness, ctrl.gamma, box, t_span=span,
                           lambda_dot=ctrl.include_lambda_dot, rho=ctrl.gain_rho,
                           conditions=conds, max_boxes=max_boxes)
        out[label] = s.to_dict()
        lines += [f"{label}: {ln}" for ln in s.lines]
        if cert is not None and cert.passed and s.repaired_gamma == ctrl.gamma:
            continue
        fixes[label] = s.repaired_gamma
        if s.repaired_diagonal is not None and stiff is None:
            stiff = (s.repaired_times, s.repaired_diagonal)
    path = None
    if fixes or stiff is not None:
        path = out_dir / "repaired.toml"
        path.write_text(_repaired_scenario(sc, fixes, stiff))
        lines.append(f"wrote {path} (gamma per controller"
                     + (", stiffness as linear waypoints" if stiff is not None else "") + ")")
    elif not out:
        lines.append("no MRAC controller with fixed-model gains: nothing to suggest")
    return out, lines, path


def _maps(sc, box, joints, verify, out_dir: Path, max_boxes: int):
    from .. import certificates as C
    from ..controllers import MRAC
    from ..profiles import Profile

    span = np.linspace(0.0, float(sc.sim["horizon"]), 401)
    Kp = sc.task.stiffness
    K = np.stack([np.diag(Kp(float(t)) if isinstance(Kp, Profile) else np.asarray(Kp))
                  for t in span])
    lo, hi = float(np.min(K)), float(np.max(K))
    k_range = (max(lo, 1e-6) / 10.0, hi * 10.0)
    fixed = np.exp(np.mean(np.log(np.maximum(K, 1e-12)), axis=0))
    maps, files = {}, []
    for label, ctrl in sc.controllers.items():
        if not isinstance(ctrl, MRAC) or ctrl.gain_rho is None:
            continue
        gates = C.mrac_gates(ctrl, sc.plant)
        conds = tuple(k for k in ("loop", "kd") if gates[k]) or ("loop", "kd")
        m = C.stiffness_map(ctrl.model, ctrl.gamma, box, joints=joints, k_range=k_range,
                            fixed=fixed, conditions=conds, lambda_dot=ctrl.include_lambda_dot,
                            rho=ctrl.gain_rho, verify=verify, max_boxes=max_boxes, n_grid=31)
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in label)
        png = out_dir / f"stiffness_map_{safe}.png"
        C.plot_stiffness_map(m, png, title=f"{sc.name}, {label}")
        (out_dir / f"stiffness_map_{safe}.json").write_text(json.dumps(_clean(m.to_dict()), indent=1) + "\n")
        maps[label] = {"png": png.name, "json": f"stiffness_map_{safe}.json"}
        files += [png.name, f"stiffness_map_{safe}.json"]
    return maps, files
