r"""Studies: a scenario's controllers run on the same plant, trajectory and loads.

>>> from tvic.scenario import load_scenario                 # doctest: +SKIP
>>> study = load_scenario("examples/paper.toml").run()      # doctest: +SKIP
>>> study.metrics["controllers"]["mrac"]["windows"]["all"]["rmse_e"]   # doctest: +SKIP
>>> study.save("results/paper"); study.plot("results/paper/figures")   # doctest: +SKIP

Result files written by :meth:`StudyResult.save` (the standard layout):

- ``signals.npz``: every logged signal of every controller, time-first, keys
  ``"<controller>/<signal>"`` (e.g. ``"mrac/q"``, shape (n_samples, n_dof)), with
  ``__units__``, ``__descriptions__`` and ``__index__`` (JSON strings) inside;
- ``metrics.json``: the metrics per controller and window (deterministic: re-running the
  saved scenario reproduces this file byte for byte);
- ``scenario.toml``: the resolved scenario (every default explicit, CSV data inlined);
- ``runs.json``: status, message, metadata and wall time of each run;
- ``report.md`` with ``figures/*.png``: the controllers overlaid and one metric table.

Metrics: the one metric set of :mod:`tvic.metrics` (``rmse_e``, ``peak_e``, ``rmse_tau``,
``mean_tau``, ``peak_tau``, ``min_kd_eig``, ``max_V_rise``, ``n_samples``) per controller and
window.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics as M
from .metrics import METRIC_UNITS, window_metrics
from .simulation.result import DESCRIPTIONS, UNITS, SimulationResult

__all__ = ["run_study", "study_result", "StudyResult", "window_metrics", "METRIC_UNITS"]

_FORMAT_VERSION = 1


def study_status(results: dict, not_run: dict | None = None) -> str:
    """``"interrupted"`` when a run was interrupted (or not run because of it), else
    ``"ok"`` when every run is ok, else the status of the first run that is not."""
    statuses = [r.status for r in results.values()]
    if not_run or "interrupted" in statuses:
        return "interrupted"
    return next((s for s in statuses if s != "ok"), "ok")


def _compute_metrics(name, results, windows, not_run=None) -> dict:
    return {
        "format": _FORMAT_VERSION,
        "scenario": name,
        "status": study_status(results, not_run),
        "not_run": dict(not_run or {}),
        "units": METRIC_UNITS,
        "windows": {w: [t0, t1] for w, t0, t1 in windows},
        "controllers": {
            label: {
                "status": r.status,
                "message": r.message,
                "final_rho_hat": M.jsonable(r.signals["rho_hat"][-1]) if r.signals["rho_hat"].size
                else [],
                "windows": {w: window_metrics(r, t0, t1) for w, t0, t1 in windows},
            } for label, r in results.items()},
    }


def run_study(scenario, progress=None) -> "StudyResult":
    """Run every controller of ``scenario`` on the same plant, task, load and initial state.

    Parameters
    ----------
    scenario : tvic.scenario.Scenario
    progress : callable, optional
        Called as ``progress(event, label, index, total)`` with event ``"start"`` before
        and ``"done"`` after each run, and ``"step"`` along a run with a fractional
        ``index`` (the CLI's progress bar).

    Returns
    -------
    StudyResult
    """
    from .errors import ValidationError
    from .simulation import simulate

    engine = (getattr(scenario, "engine", None) or {}).get("plant", {}).get("engine", "tvic")
    if engine != "tvic":
        raise ValidationError("plant.engine", "'tvic' for tvic's own plant (run the MuJoCo "
                              "plant with `tvic mujoco FILE` or tvic.mujoco)", engine)
    results, walls, not_run = {}, {}, {}
    labels = list(scenario.controllers)
    total = len(labels)
    rng_state = np.random.get_state()
    interrupted = False
    try:
        for i, label in enumerate(labels):
            if interrupted:
                not_run[label] = "not run: the study was interrupted before it"
                continue
            try:
                ctrl = scenario.controllers[label]
                if progress is not None:
                    progress("start", label, i, total)
                np.random.seed(scenario.seed)
                t0 = time.perf_counter()
                res = simulate(scenario.plant, ctrl, scenario.task, scenario.load,
                               q0=scenario.q0, dq0=scenario.dq0, rho0=scenario.rho0.get(label),
                               plant_params=scenario.plant_params,
                               progress=None if progress is None else
                               (lambda k, n, i=i, label=label:
                                progress("step", label, i + k / max(n, 1), total)),
                               **{k: v for k, v in scenario.sim.items() if v is not None})
                walls[label] = time.perf_counter() - t0
                res.meta["label"] = label
                results[label] = res
                if res.status == "interrupted":
                    interrupted = True
                if progress is not None:
                    progress("done", label, i, total)
            except KeyboardInterrupt:
                # an engine that cannot return its partial result loses this run only; the
                # finished runs are kept
                interrupted = True
                if label not in results:
                    not_run[label] = "interrupted before it finished (no partial result)"
    finally:
        np.random.set_state(rng_state)
    return study_result(scenario, results, walls, not_run)


def study_result(scenario, results: dict, walls: dict | None = None,
                 not_run: dict | None = None) -> "StudyResult":
    """The :class:`StudyResult` of ``scenario`` from runs made elsewhere (a sweep's threads):
    ``results`` maps controller labels to :class:`SimulationResult`, ``walls`` to seconds."""
    not_run = dict(not_run or {})
    metrics = _compute_metrics(scenario.name, results, scenario.windows, not_run)
    return StudyResult(name=scenario.name, description=scenario.description, results=results,
                       metrics=metrics, scenario=scenario.resolved,
                       log_signals=tuple(scenario.log_signals), log_every=scenario.log_every,
                       wall_time=dict(walls or {}), not_run=not_run,
                       warnings=list(getattr(scenario, "warnings", ()) or ()))


@dataclass
class StudyResult:
    """The runs of one scenario.

    Attributes
    ----------
    name, description : str
    results : dict of str to SimulationResult
        One run per controller label (full-resolution arrays, or what the result file
        kept after :meth:`load`).
    metrics : dict
        The content of metrics.json.
    scenario : dict
        The resolved scenario (re-runs to the same metrics).
    log_signals : tuple of str
        Signals written by :meth:`save`.
    log_every : int
        Decimation of the written signals.
    wall_time : dict of str to float
        Seconds per run (not part of metrics.json).
    not_run : dict of str to str
        Controllers without a result and why (an interrupted study).
    warnings : list of str
        Warnings of the loader and the pre-run checks (kept in runs.json and report.md).
    figure_notes : list of str
        Figures that could not be drawn by the last :meth:`save` or :meth:`plot`, and why.
    """

    name: str
    description: str
    results: dict
    metrics: dict
    scenario: dict
    log_signals: tuple = tuple(UNITS)
    log_every: int = 1
    wall_time: dict = field(default_factory=dict)
    not_run: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    figure_notes: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """All runs finished without diverging (and none was interrupted)."""
        return not self.not_run and all(r.ok for r in self.results.values())

    @property
    def status(self) -> str:
        """``"ok"``, ``"interrupted"``, or the status of the first run that is not ok."""
        return study_status(self.results, self.not_run)

    @property
    def interrupted(self) -> bool:
        return self.status == "interrupted"

    def estimated_bytes(self) -> int:
        """Upper bound of the bytes :meth:`save` writes (uncompressed signals, figures)."""
        n = sum(int(np.asarray(v).nbytes) for r in self.results.values()
                for k, v in r.signals.items() if k in self.log_signals)
        return n // max(self.log_every, 1) + 4_000_000

    @property
    def labels(self) -> list:
        return list(self.results)

    def __getitem__(self, label) -> SimulationResult:
        return self.results[label]

    def metric_rows(self):
        """``(controller, window, status, {metric: per-joint list})`` for tables."""
        rows = []
        for label, c in self.metrics["controllers"].items():
            for w, m in c["windows"].items():
                rows.append((label, w, c["status"], m))
        return rows

    # -- files -----------------------------------------------------------------------
    def save(self, directory=None, figures: bool = True, *, overwrite: bool = False,
             target=None) -> Path:
        """Write the standard result files (module docstring) into ``directory``, atomically.

        The files are written into a staging folder beside ``directory``, listed with their
        sizes and checksums in ``manifest.json``, and the folder is renamed into place: a
        reader sees the whole result or nothing. An existing folder that is not empty is
        refused (:class:`tvic.errors.OutputError`) unless ``overwrite`` is true; then the old
        result is removed entirely once the new one is in place. A second process writing the
        same folder is refused (:class:`tvic.errors.ResultLockedError`). ``target`` is a
        destination already checked and locked (the CLI prepares it before the run).

        A figure that cannot be drawn is skipped; :attr:`figure_notes` says which and why.
        """
        from . import _io

        if target is None:
            if directory is None:
                raise TypeError("StudyResult.save: give a directory")
            with _io.prepare(directory, "directory", overwrite=overwrite,
                             need_bytes=self.estimated_bytes()) as t:
                return self.save(figures=figures, target=t)
        return _io.publish(target, lambda d: self.write_files(d, figures))

    def write_files(self, d: Path, figures: bool = True) -> dict:
        """Write the result files into the existing folder ``d`` as they are (no staging;
        for a caller that publishes an enclosing folder atomically, as ``tvic reproduce``
        does) and return the entries of its manifest."""
        from . import __version__
        from ._io import atomic_write, json_default
        from .scenario.tomlw import dumps

        arrays, index = {}, {}
        for label, r in self.results.items():
            names = [s for s in self.log_signals if s in r.signals]
            index[label] = names
            for s in names:
                arrays[f"{label}/{s}"] = np.ascontiguousarray(r.signals[s][:: self.log_every])
        used = sorted({s for v in index.values() for s in v})
        atomic_write(d / "signals.npz", lambda f: np.savez_compressed(
            f,
            __units__=np.array(json.dumps({s: UNITS.get(s, "") for s in used})),
            __descriptions__=np.array(json.dumps({s: DESCRIPTIONS.get(s, "") for s in used})),
            __index__=np.array(json.dumps({"controllers": index, "every": self.log_every,
                                           "layout": "time-first: (n_samples, ...)"})),
            **arrays))
        atomic_write(d / "metrics.json", json.dumps(self.metrics, indent=2) + "\n")
        atomic_write(d / "scenario.toml", dumps(self.scenario, comment=(
            f"Resolved tvic scenario '{self.name}' (every default explicit, CSV data inlined).\n"
            "Re-run with: tvic simulate scenario.toml")))
        runs = {label: {"status": r.status, "message": r.message, "meta": r.meta,
                        "wall_time_s": self.wall_time.get(label)}
                for label, r in self.results.items()}
        runs.update({label: {"status": "interrupted", "message": why, "meta": {},
                             "wall_time_s": None} for label, why in self.not_run.items()})
        doc = {"__study__": {"status": self.status, "warnings": list(self.warnings)}} | runs
        atomic_write(d / "runs.json", json.dumps(doc, indent=2, default=json_default) + "\n")
        figs = self.plot(d / "figures") if figures else []
        atomic_write(d / "report.md", self.report(figs, d))
        return {"tool": f"tvic {__version__}", "kind": "study", "scenario": self.name,
                "status": self.status, "figure_notes": list(self.figure_notes)}

    @classmethod
    def load(cls, directory) -> "StudyResult":
        """Read what :meth:`save` wrote (the arrays as saved: logged signals, decimated).

        Raises :class:`tvic.errors.ResultFileError` when the folder is incomplete or corrupt
        (a file missing, unreadable, or not the one its manifest recorded).
        """
        import tomllib
        import zipfile

        from ._io import verify
        from .errors import ResultFileError

        d = Path(directory)
        verify(d)
        try:
            metrics = json.loads((d / "metrics.json").read_text())
            runs = json.loads((d / "runs.json").read_text())
            scenario = tomllib.loads((d / "scenario.toml").read_text())
            results = {}
            with np.load(d / "signals.npz", allow_pickle=False) as z:
                index = json.loads(str(z["__index__"]))
                for label, names in index["controllers"].items():
                    info = runs.get(label, {})
                    sig = {s: z[f"{label}/{s}"] for s in names}
                    results[label] = SimulationResult(sig, info.get("status", "ok"),
                                                      info.get("message", ""),
                                                      info.get("meta", {}))
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
                tomllib.TOMLDecodeError) as exc:
            raise ResultFileError(f"{d}: not a readable tvic result ({type(exc).__name__}: "
                                  f"{exc})") from None
        study = runs.pop("__study__", {})
        not_run = {k: v.get("message", "") for k, v in runs.items() if k not in results}
        log = scenario.get("log", {})
        signals = tuple(dict.fromkeys(s for v in index["controllers"].values() for s in v))
        return cls(name=metrics.get("scenario", d.name),
                   description=scenario.get("scenario", {}).get("description", ""),
                   results=results, metrics=metrics, scenario=scenario, log_signals=signals,
                   log_every=int(index.get("every", log.get("every", 1))),
                   wall_time={k: v.get("wall_time_s") for k, v in runs.items()},
                   not_run=not_run, warnings=list(study.get("warnings", [])))

    # -- figures and report ------------------------------------------------------------
    def plot(self, out_dir=None, fmt: str = "png") -> list:
        """Figures with the controllers overlaid: positions vs desired, errors, torques,
        parameter estimates, K(t), Lyapunov functions. Returns the written paths when
        ``out_dir`` is given, else the matplotlib figures."""
        from ._study_plots import study_figures

        figs, self.figure_notes = study_figures(self, out_dir, fmt)
        return figs

    def report(self, figures=(), directory=None) -> str:
        """report.md: scenario, runs, one metric table, figures."""
        lines = [f"# {self.name}", ""]
        if self.description:
            lines += [self.description.strip(), ""]
        rob = self.scenario.get("robot", {})
        sim = self.scenario.get("simulation", {})
        lines += ["## Set-up", "",
                  f"- robot: {rob.get('name') or rob.get('urdf')}",
                  f"- horizon {sim.get('horizon')} s, dt {sim.get('dt')} s, control "
                  f"{sim.get('control')}, method {sim.get('method')}",
                  "- controllers (same plant, trajectory, loads and initial state):"]
        for c in self.scenario.get("controllers", []):
            opts = ", ".join(f"{k} = {json.dumps(v)}" for k, v in c.items()
                             if k not in ("label", "type"))
            lines.append(f"  - **{c['label']}** ({c['type']}): {opts}")
        lines += ["", "Resolved scenario: `scenario.toml` (re-run: `tvic simulate scenario.toml`)."
                  , "", "## Runs", ""]
        for label, c in self.metrics["controllers"].items():
            wt = self.wall_time.get(label)
            extra = f", {wt:.2f} s wall time" if wt is not None else ""
            lines.append(f"- {label}: {c['status']}{extra}"
                         + (f" ({c['message']})" if c["message"] else ""))
        for label, why in self.not_run.items():
            lines.append(f"- {label}: interrupted ({why})")
        if self.warnings:
            lines += ["", "## Warnings", ""] + [f"- {w}" for w in self.warnings]
        lines += ["", "## Metrics", "", metric_table_markdown(self.metrics), ""]
        if self.figure_notes:
            lines += ["## Figures not drawn", ""] + [f"- {n}" for n in self.figure_notes] + [""]
        if figures:
            lines += ["## Figures", ""]
            for f in figures:
                p = Path(f)
                rel = p.relative_to(directory) if directory is not None and \
                    p.is_relative_to(directory) else p
                lines += [f"![{p.stem}]({rel.as_posix()})", ""]
        return "\n".join(lines) + "\n"


def _fmt_vec(v, digits=4):
    if v is None:
        return "-"
    if isinstance(v, list):
        return "(" + ", ".join("-" if x is None else f"{x:.{digits}g}" for x in v) + ")"
    return f"{v:.{digits}g}"


def metric_table_markdown(metrics: dict) -> str:
    """One markdown table: a row per (controller, window), per-joint metrics in columns."""
    cols = ["rmse_e", "peak_e", "rmse_tau", "mean_tau", "peak_tau", "min_kd_eig", "max_V_rise"]
    head = "| controller | window [s] | status | " + " | ".join(
        f"{c} [{METRIC_UNITS[c]}]" for c in cols) + " |"
    sep = "|" + "---|" * (len(cols) + 3)
    rows = [head, sep]
    for label, c in metrics["controllers"].items():
        for w, m in c["windows"].items():
            t0, t1 = metrics["windows"][w]
            rows.append(f"| {label} | {w} [{t0:g}, {t1:g}] | {c['status']} | "
                        + " | ".join(_fmt_vec(m.get(k)) for k in cols) + " |")
    return "\n".join(rows)

