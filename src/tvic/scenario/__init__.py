r"""Scenario files: a study as a versioned, validated TOML file.

>>> from tvic.scenario import load_scenario          # doctest: +SKIP
>>> sc = load_scenario("examples/paper.toml")        # doctest: +SKIP
>>> result = sc.run()                                # doctest: +SKIP

A scenario names a robot, one or more controllers, the target impedance K(t) (and D(t)),
the desired trajectory, the external load, the initial state, the time grid, what to log
and the metric windows. :func:`load_scenario` reads and validates the whole file before
anything runs, and raises one :class:`tvic.errors.ConfigError` listing every problem
(key path, what is allowed, what was given). The result is a :class:`Scenario`: the
resolved data (every default filled in, CSV waypoints inlined, paths made absolute; see
:meth:`Scenario.dump`) plus the constructed library objects (plant, task, load,
controllers) that :mod:`tvic.study` runs.

The format is described key by key in docs/scenario.md (generated from
:mod:`tvic.scenario.schema`).
"""
from __future__ import annotations

import difflib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError as PydanticValidationError

from ..errors import ConfigError
from . import schema as S
from .building import MAX_DOF, MAX_LOG_BYTES, Builder
from .messages import ADAPTERS, ESSENTIAL, SECTIONS, SIGN, depth, format_error, got, \
    lenient, validate_section
from .reading import MAX_FILE_BYTES, apply_overrides, parse_text, read_text
from .tomlw import dumps as toml_dumps

__all__ = ["Scenario", "load_scenario", "parse_scenario", "apply_overrides", "parse_text",
           "MAX_FILE_BYTES", "MAX_LOG_BYTES", "MAX_DOF"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: resolved data plus the objects a study runs.

    Attributes
    ----------
    name, description : str
        From the [scenario] table (name defaults to the file name).
    seed : int
        Seed of every random choice.
    resolved : dict
        The scenario with every default filled in, CSV waypoints inlined and paths made
        absolute: :meth:`dump` writes it, and it re-runs to the same numbers.
    plant : ManipulatorModel
        The true plant (its ``parameters()`` are the true rho).
    task : ImpedanceTask
        q_d(t), K(t) and optional D(t).
    load : Profile
        tau_e(t) [Nm], shape (n,).
    controllers : dict of str to controller
        By label, in file order.
    rho0 : dict of str to ndarray or None
        Initial estimate per controller label.
    nominal_rho : ndarray
        The nominal parameter vector.
    q0, dq0 : ndarray or None
        Initial state (None: the simulator's default q_d(0), 0).
    plant_params : Profile or None
        True parameters over time when a payload is picked up.
    sim : dict
        Keyword arguments of :func:`tvic.simulation.simulate` (horizon, dt, control, ...).
    windows : list of (name, t0, t1)
        Metric windows [s], "all" first.
    log_signals : tuple of str
        Signals written to the result file.
    log_every : int
        Decimation of the written signals.
    base_dir : Path or None
        Folder relative paths were resolved against.
    source : str
        The file read.
    engine : dict or None
        The resolved [plant] table (``engine``, ``timestep``, ``integrator``, ...) and
        ``contact``, the resolved [[contact]] tables (see :mod:`tvic.mujoco`).
    """

    name: str
    description: str
    seed: int
    resolved: dict
    plant: object
    task: object
    load: object
    controllers: dict
    rho0: dict
    nominal_rho: np.ndarray
    q0: object
    dq0: object
    plant_params: object
    sim: dict
    windows: list
    log_signals: tuple
    log_every: int
    base_dir: Path | None = None
    source: str = ""
    engine: dict | None = None

    def dumps(self) -> str:
        """The resolved scenario as TOML text."""
        return toml_dumps(self.resolved, comment=(
            f"Resolved tvic scenario '{self.name}' (every default explicit, CSV data inlined).\n"
            f"Re-run with: tvic simulate <this file>"))

    def dump(self, path) -> Path:
        """Write the resolved scenario to ``path`` (TOML; ``.json`` writes JSON)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".json":
            p.write_text(json.dumps(self.resolved, indent=2))
        else:
            p.write_text(self.dumps())
        return p

    @property
    def n_dof(self) -> int:
        return self.plant.n_dof

    def run(self, progress=None):
        """Run every controller (see :func:`tvic.study.run_study`)."""
        from ..study import run_study

        return run_study(self, progress=progress)


def load_scenario(path, overrides=None, seed: int | None = None) -> Scenario:
    """Read, validate and build a scenario file (``.toml``, or ``.json``).

    Parameters
    ----------
    path : str or Path
        The scenario file; relative paths inside it are relative to its folder.
    overrides : list of str, optional
        ``"key.path=value"`` items applied before validation (see :func:`apply_overrides`).
    seed : int, optional
        Overrides ``scenario.seed``.

    Raises
    ------
    ConfigError
        With every problem found in the file.
    """
    p = Path(path)
    text = read_text(p, "scenario")
    raw = parse_text(text, "json" if p.suffix.lower() == ".json" else "toml")
    raw = apply_overrides(raw, overrides)
    return parse_scenario(raw, base_dir=p.resolve().parent, default_name=p.stem, seed=seed,
                          source=str(p))


def parse_scenario(raw: dict, base_dir=None, default_name: str = "scenario",
                   seed: int | None = None, source: str = "") -> Scenario:
    """Validate and build a scenario from its parsed dict (see :func:`load_scenario`)."""
    errors: list[str] = []
    if not isinstance(raw, dict):
        raise ConfigError([f"scenario: expected a table at the top level, got {got(raw)}"])
    if depth(raw) > 12 + 3 * S.MAX_DEPTH:
        raise ConfigError(["scenario: nested too deeply"])
    raw = dict(raw)
    for key in raw:
        if key not in SECTIONS:
            hint = difflib.get_close_matches(str(key), list(SECTIONS), n=1)
            errors.append(f"{key}: unknown section" + (f" (did you mean [{hint[0]}]?)" if hint
                                                        else "")
                          + f"; allowed sections: {', '.join(SECTIONS)}")
    parts = {}
    partial = set()  # sections standing in without their offending keys
    sign = 1
    for name, (_, required) in SECTIONS.items():
        if name not in raw:
            if required:
                errors.append(f"{name}: required section missing"
                              + (" (at least one [[controllers]] table)" if name == "controllers"
                                 else f" ([{name}])"))
                parts[name] = None
            else:
                parts[name] = ADAPTERS[name].validate_python(
                    S.ScenarioSpec.model_fields[name].get_default(call_default_factory=True))
            continue
        value = raw[name]
        if name == "load" and isinstance(value, dict) and "sign" in value:
            value = dict(value)
            try:
                sign = SIGN.validate_python(value.pop("sign"))
            except PydanticValidationError as exc:
                errors.append(format_error(exc.errors()[0] | {"loc": ("sign",)}, "load",
                                           S.LoadSign))
        if name == "controllers" and isinstance(value, list) and 0 < len(value) <= S.MAX_CONTROLLERS:
            # item by item, so that one bad controller does not hide the others' problems
            items = []
            for i, item in enumerate(value):
                sub = []
                v = validate_section("controllers", [item], sub)
                errors.extend(e.replace("controllers[0]", f"controllers[{i}]", 1) for e in sub)
                items.extend(v or [])
            parts[name] = items if len(items) == len(value) else (items or None)
            continue
        parts[name] = validate_section(name, value, errors)
        if parts[name] is None and name in ESSENTIAL and isinstance(value, dict):
            parts[name] = lenient(name, value)
            if parts[name] is not None:
                partial.add(name)
    b = Builder(parts, sign, Path(base_dir) if base_dir is not None else None, errors,
                default_name, seed)
    b.lenient = partial
    fields = b.build(source)
    if errors:
        raise ConfigError(errors)
    return Scenario(**fields)
