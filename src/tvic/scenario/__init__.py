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

import copy
import csv
import difflib
import io
import json
import math
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, TypeAdapter
from pydantic import ValidationError as PydanticValidationError

from .. import _validate as V
from ..errors import ConfigError, MissingDependencyError, TvicError
from . import schema as S
from .tomlw import dumps as toml_dumps

__all__ = ["Scenario", "load_scenario", "parse_scenario", "apply_overrides", "MAX_FILE_BYTES",
           "MAX_LOG_BYTES"]

#: Largest scenario (or CSV) file read, in bytes.
MAX_FILE_BYTES = 5_000_000
#: Largest total memory of the logged signals of one scenario run (all controllers) [bytes].
MAX_LOG_BYTES = 2_000_000_000
#: Largest dimension of a robot a scenario may build (sanity bound for hostile URDFs).
MAX_DOF = 64

def _section_type(f):
    """The field's type with its constraints and discriminator (the FieldInfo as metadata)."""
    from pydantic import Field

    kw = {}
    if f.discriminator is not None:
        kw["discriminator"] = f.discriminator
    return typing.Annotated[(f.annotation, *f.metadata, Field(**kw))] if (f.metadata or kw) \
        else f.annotation


_SECTIONS = {name: (_section_type(f), f.is_required())
             for name, f in S.ScenarioSpec.model_fields.items()}
_ADAPTERS = {name: TypeAdapter(ann) for name, (ann, _) in _SECTIONS.items()}
_SIGN = TypeAdapter(S.LoadSign)
_TAGS = set(S.PROFILE_SPECS) | set(S.CONTROLLER_SPECS)


# --- error formatting -------------------------------------------------------------------

def _unwrap(tp):
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin is typing.Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
            else:
                return tp
        else:
            return tp


def _walk(tp, loc):
    """(type at loc, FieldInfo of the last field) following ``loc`` through the schema."""
    info = None
    for el in loc:
        tp = _unwrap(tp)
        origin = typing.get_origin(tp)
        if isinstance(el, int):
            if origin is list:
                tp = typing.get_args(tp)[0]
                continue
            return None, info
        if origin is typing.Union:
            members = [_unwrap(a) for a in typing.get_args(tp)]
            match = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)
                     and el in _tag_values(m)]
            if match:
                tp = match[0]
                continue
            return None, info
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            f = tp.model_fields.get(el)
            if f is None:
                return None, info
            info = f
            tp = f.annotation
            continue
        return None, info
    return _unwrap(tp), info


def _tag_values(model) -> set:
    for key in ("shape", "type"):
        f = model.model_fields.get(key)
        if f is not None and typing.get_origin(f.annotation) is typing.Literal:
            return set(typing.get_args(f.annotation))
    return set()


def _path(loc) -> str:
    out = ""
    for el in loc:
        if isinstance(el, int):
            out += f"[{el}]"
        else:
            out += ("." if out else "") + str(el)
    return out


def _got(x) -> str:
    if isinstance(x, dict):
        keys = ", ".join(list(map(str, x))[:8])
        return f"a table with keys [{keys}]" if x else "an empty table"
    if isinstance(x, list):
        return f"a list of {len(x)} items" if len(x) > 6 else _short(repr(x))
    if isinstance(x, bool):
        return "true" if x else "false"
    return _short(repr(x))


def _short(r: str) -> str:
    return r if len(r) <= 80 else r[:77] + "..."


def _unit(info) -> str:
    if info is None or not info.description:
        return ""
    import re

    m = re.search(r"\[([^\]]+)\]", info.description)
    return f" [{m.group(1)}]" if m else ""


_EXPECT = {
    "greater_than": lambda c: f"a number > {c['gt']}",
    "greater_than_equal": lambda c: f"a number >= {c['ge']}",
    "less_than": lambda c: f"a number < {c['lt']}",
    "less_than_equal": lambda c: f"a number <= {c['le']}",
    "finite_number": lambda c: "a finite number (no nan or inf)",
    "float_type": lambda c: "a number",
    "int_type": lambda c: "an integer",
    "bool_type": lambda c: "true or false",
    "string_type": lambda c: "a string",
    "list_type": lambda c: "a list",
    "literal_error": lambda c: f"one of {c['expected']}",
    "too_long": lambda c: f"at most {c['max_length']} items",
    "too_short": lambda c: f"at least {c['min_length']} items",
    "string_too_long": lambda c: f"a string of at most {c['max_length']} characters",
    "union_tag_invalid": lambda c: f"{c['discriminator']} one of {c['expected_tags']}",
    "union_tag_not_found": lambda c: f"a table with a {c['discriminator']} key",
    "model_attributes_type": lambda c: "a table",
    "model_type": lambda c: "a table",
    "dict_type": lambda c: "a table",
}


def _format(err: dict, section: str, root_tp) -> str:
    loc_full = (section,) + tuple(err["loc"])
    loc = tuple(x for x in loc_full if not (isinstance(x, str) and x in _TAGS))
    path = _path(loc)
    typ = err["type"]
    ctx = err.get("ctx") or {}
    given = err.get("input")
    if typ == "missing":
        return f"{path}: required key missing"
    if typ == "extra_forbidden":
        parent, _ = _walk(root_tp, err["loc"][:-1])
        allowed = sorted(parent.model_fields) if isinstance(parent, type) and \
            issubclass(parent, BaseModel) else []
        key = str(err["loc"][-1])
        hint = difflib.get_close_matches(key, allowed, n=1)
        msg = f"{path}: unknown key"
        if hint:
            msg += f" (did you mean '{hint[0]}'?)"
        if allowed:
            msg += f"; allowed keys: {', '.join(allowed)}"
        return msg
    if typ == "union_tag_invalid":
        tag, options = str(ctx.get("tag")), _tag_options(ctx.get("expected_tags", ""))
        hint = difflib.get_close_matches(tag, options, n=1, cutoff=0.5)
        return (f"{path}.{ctx.get('discriminator', 'type').strip(chr(39))}: expected one of "
                f"{', '.join(map(repr, options))}, got {tag!r}"
                + (f" (did you mean {hint[0]!r}?)" if hint else ""))
    _, info = _walk(root_tp, err["loc"])
    unit = _unit(info)
    if typ in _EXPECT:
        try:
            expected = _EXPECT[typ](ctx)
        except KeyError:
            expected = err["msg"]
    else:
        msg = err["msg"]
        expected = msg[len("expected "):] if msg.startswith("expected ") else \
            msg.replace("Input should be ", "")
    return f"{path}: expected {expected}{unit}, got {_got(given)}"


def _tag_options(expected: str) -> list:
    """The tags of a pydantic ``expected_tags`` string ("'a', 'b', 'c'")."""
    return [t.strip().strip("'\"") for t in str(expected).split(",") if t.strip()]


def _validate_section(name, value, errors):
    try:
        return _ADAPTERS[name].validate_python(value)
    except PydanticValidationError as exc:
        for err in exc.errors():
            errors.append(_format(err, name, _SECTIONS[name][0]))
        return None


#: Keys without which a section cannot stand in for the rest of the checks.
_ESSENTIAL = {"robot": {"name", "urdf"}, "simulation": {"horizon"}}


def _lenient(name, value):
    """The section validated without its offending keys (already reported), so that the
    checks needing it (the robot's dimensions, the horizon) can still run; None if that
    fails too."""
    try:
        _ADAPTERS[name].validate_python(value)
    except PydanticValidationError as exc:
        bad = {e["loc"][0] for e in exc.errors() if e["loc"]}
    else:  # pragma: no cover - only called after a failure
        return None
    if bad & _ESSENTIAL.get(name, set()) or not bad:
        return None
    try:
        return _ADAPTERS[name].validate_python({k: v for k, v in value.items() if k not in bad})
    except PydanticValidationError:
        return None


def _depth(x, d=0) -> int:
    if d > 64:
        return d
    if isinstance(x, dict):
        return max([_depth(v, d + 1) for v in x.values()], default=d + 1)
    if isinstance(x, list):
        return max([_depth(v, d + 1) for v in x], default=d + 1)
    return d


# --- reading ----------------------------------------------------------------------------

def _read_text(path: Path, what: str) -> str:
    try:
        st = path.stat()
    except OSError as exc:
        raise ConfigError([f"{what}: cannot read {str(path)!r}: {exc.strerror or exc}"]) from None
    if not path.is_file():
        raise ConfigError([f"{what}: {str(path)!r} is not a file"])
    if st.st_size > MAX_FILE_BYTES:
        raise ConfigError([f"{what}: expected a file of at most {MAX_FILE_BYTES} bytes, got "
                           f"{st.st_size} bytes ({str(path)!r})"])
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{what}: expected UTF-8 text, got an undecodable byte at offset "
                           f"{exc.start} ({str(path)!r})"]) from None
    except OSError as exc:
        raise ConfigError([f"{what}: cannot read {str(path)!r}: {exc}"]) from None


def parse_text(text: str, fmt: str = "toml", what: str = "scenario") -> dict:
    """Parse TOML (or JSON) text to a dict; syntax errors become a ConfigError."""
    try:
        if fmt == "json":
            data = json.loads(text, parse_constant=lambda c: float(c))
        else:
            data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{what}: not valid TOML: {exc}"]) from None
    except json.JSONDecodeError as exc:
        raise ConfigError([f"{what}: not valid JSON: {exc}"]) from None
    except RecursionError:
        raise ConfigError([f"{what}: nested too deeply"]) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{what}: expected a table at the top level, got {_got(data)}"])
    return data


def apply_overrides(raw: dict, overrides) -> dict:
    """Apply ``"key.path=value"`` overrides (value in TOML syntax; a bare word is a string).

    List items are addressed by index: ``controllers.0.gamma=0.1``.
    """
    data = copy.deepcopy(raw)
    errors = []
    for item in overrides or ():
        if "=" not in item:
            errors.append(f"override {item!r}: expected KEY.PATH=VALUE")
            continue
        key, text = item.split("=", 1)
        keys = [k.strip() for k in key.strip().split(".")]
        if not all(keys):
            errors.append(f"override {item!r}: empty key in {key!r}")
            continue
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        node = data
        try:
            for k in keys[:-1]:
                if isinstance(node, list):
                    node = node[int(k)]
                else:
                    node = node.setdefault(k, {})
            last = keys[-1]
            if isinstance(node, list):
                node[int(last)] = value
            elif isinstance(node, dict):
                node[last] = value
            else:
                raise TypeError
        except (ValueError, IndexError, TypeError, AttributeError):
            errors.append(f"override {item!r}: {key!r} does not address a key of the scenario")
    if errors:
        raise ConfigError(errors)
    return data


# --- the scenario object ----------------------------------------------------------------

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
    text = _read_text(p, "scenario")
    raw = parse_text(text, "json" if p.suffix.lower() == ".json" else "toml")
    raw = apply_overrides(raw, overrides)
    return parse_scenario(raw, base_dir=p.resolve().parent, default_name=p.stem, seed=seed,
                          source=str(p))


def parse_scenario(raw: dict, base_dir=None, default_name: str = "scenario",
                   seed: int | None = None, source: str = "") -> Scenario:
    """Validate and build a scenario from its parsed dict (see :func:`load_scenario`)."""
    errors: list[str] = []
    if not isinstance(raw, dict):
        raise ConfigError([f"scenario: expected a table at the top level, got {_got(raw)}"])
    if _depth(raw) > 12 + 3 * S.MAX_DEPTH:
        raise ConfigError(["scenario: nested too deeply"])
    raw = dict(raw)
    for key in raw:
        if key not in _SECTIONS:
            hint = difflib.get_close_matches(str(key), list(_SECTIONS), n=1)
            errors.append(f"{key}: unknown section" + (f" (did you mean [{hint[0]}]?)" if hint
                                                        else "")
                          + f"; allowed sections: {', '.join(_SECTIONS)}")
    parts = {}
    lenient = set()
    sign = 1
    for name, (_, required) in _SECTIONS.items():
        if name not in raw:
            if required:
                errors.append(f"{name}: required section missing"
                              + (" (at least one [[controllers]] table)" if name == "controllers"
                                 else f" ([{name}])"))
                parts[name] = None
            else:
                parts[name] = _ADAPTERS[name].validate_python(
                    S.ScenarioSpec.model_fields[name].get_default(call_default_factory=True))
            continue
        value = raw[name]
        if name == "load" and isinstance(value, dict) and "sign" in value:
            value = dict(value)
            try:
                sign = _SIGN.validate_python(value.pop("sign"))
            except PydanticValidationError as exc:
                errors.append(_format(exc.errors()[0] | {"loc": ("sign",)}, "load", S.LoadSign))
        if name == "controllers" and isinstance(value, list) and 0 < len(value) <= S.MAX_CONTROLLERS:
            # item by item, so that one bad controller does not hide the others' problems
            items = []
            for i, item in enumerate(value):
                sub = []
                v = _validate_section("controllers", [item], sub)
                errors.extend(e.replace("controllers[0]", f"controllers[{i}]", 1) for e in sub)
                items.extend(v or [])
            parts[name] = items if len(items) == len(value) else (items or None)
            continue
        parts[name] = _validate_section(name, value, errors)
        if parts[name] is None and name in _ESSENTIAL and isinstance(value, dict):
            parts[name] = _lenient(name, value)
            if parts[name] is not None:
                lenient.add(name)
    b = _Builder(parts, sign, Path(base_dir) if base_dir is not None else None, errors,
                 default_name, seed)
    b.lenient = lenient
    sc = b.build(source)
    if errors:
        raise ConfigError(errors)
    return sc


# --- building ---------------------------------------------------------------------------

class _Skip(Exception):
    """A section cannot be built (its error is already recorded)."""


def _dump(spec) -> dict:
    return spec.model_dump(mode="python", exclude_none=True)


class _Builder:
    def __init__(self, parts, sign, base_dir, errors, default_name, seed):
        self.p = parts
        self.sign = sign
        self.base = base_dir
        self.errors = errors
        self.default_name = default_name
        self.seed_override = seed
        self.resolved = {}
        self.lenient = set()

    def err(self, msg):
        self.errors.append(msg)

    # -- paths -----------------------------------------------------------------------
    def relative_path(self, key, text, allow_absolute: bool) -> Path | None:
        p = Path(text)
        if p.is_absolute():
            if allow_absolute:
                return p
            self.err(f"{key}: expected a path relative to the scenario's folder, got the "
                     f"absolute path {text!r}")
            return None
        if self.base is None:
            self.err(f"{key}: a relative path needs a scenario file (no folder to resolve "
                     f"{text!r} against)")
            return None
        full = (self.base / p).resolve()
        try:
            full.relative_to(self.base.resolve())
        except ValueError:
            self.err(f"{key}: expected a path inside the scenario's folder "
                     f"{str(self.base)!r}, got {text!r} (it resolves outside)")
            return None
        return full

    # -- arrays ----------------------------------------------------------------------
    def vector(self, key, value, n, *, positive=False, nonneg=False):
        a = np.asarray(value, dtype=float)
        if a.ndim == 0:
            a = np.full(n, float(a))
        if a.shape != (n,):
            self.err(f"{key}: expected a number or {n} numbers (one per "
                     f"{'joint' if n == self.n else 'entry'}), got shape {a.shape}")
            raise _Skip
        if positive and not np.all(a > 0):
            self.err(f"{key}: expected numbers > 0, got {_got(value)}")
            raise _Skip
        if nonneg and not np.all(a >= 0):
            self.err(f"{key}: expected numbers >= 0, got {_got(value)}")
            raise _Skip
        return a

    def matrix(self, key, value, n, *, spd=True, what="matrix"):
        """Number (times I), diagonal vector, or n x n matrix; SPD if asked."""
        a = np.asarray(value, dtype=float)
        if a.ndim == 0:
            a = float(a) * np.eye(n)
        elif a.ndim == 1 and a.shape == (n,):
            a = np.diag(a)
        elif a.shape != (n, n):
            self.err(f"{key}: expected a number, {n} numbers (a diagonal) or a {n} x {n} "
                     f"matrix, got shape {a.shape}")
            raise _Skip
        if spd:
            try:
                a = V.spd(key, a, n)
            except TvicError as exc:
                self.err(f"{key}: expected a symmetric positive-definite {what}, got "
                         f"{_mat(a)} ({exc.expected})")
                raise _Skip
        return a

    # -- profiles --------------------------------------------------------------------
    def profile(self, key, spec, kind, depth=0):
        """(Profile, resolved dict); kind is 'vector', 'stiffness', 'damping' or 'load'."""
        from .. import paper
        from .. import profiles as P

        n = self.n
        matrix = kind in ("stiffness", "damping")
        d = _dump(spec)
        if depth > S.MAX_DEPTH:
            self.err(f"{key}: expected piecewise profiles nested at most {S.MAX_DEPTH} deep")
            raise _Skip
        shape = spec.shape
        if shape == "paper":
            if n != 2:
                self.err(f"{key}: shape 'paper' needs a 2-joint robot, got {n} joints")
                raise _Skip
            table = {"stiffness": paper.paper_stiffness, "vector": paper.paper_trajectory,
                     "load": lambda: paper.paper_load(float(self.sign))}
            if kind not in table:
                self.err(f"{key}: shape 'paper' is defined for stiffness, trajectory and load "
                         f"only (the paper's damping is (32), set by the controller)")
                raise _Skip
            return table[kind](), d
        if shape == "constant":
            v = self.matrix(key + ".value", spec.value, n, spd=False) if matrix else \
                self.vector(key + ".value", spec.value, n)
            self.check_spd(key + ".value", v, kind)
            return P.Constant(v), d
        if shape == "sinusoid":
            if (spec.omega is None) == (spec.frequency is None):
                self.err(f"{key}: expected exactly one of 'omega' [rad/s] and 'frequency' [Hz]")
                raise _Skip
            off = self.vector(key + ".offset", spec.offset, n)
            amp = self.vector(key + ".amplitude", spec.amplitude, n)
            if spec.omega is not None:
                om = self.vector(key + ".omega", spec.omega, n)
            else:
                om = 2.0 * np.pi * self.vector(key + ".frequency", spec.frequency, n)
            ph = self.vector(key + ".phase", spec.phase, n)
            if matrix:
                low = off - np.abs(amp)
                if not np.all(low > 0):
                    j = int(np.argmin(low))
                    self.err(f"{key}: expected offset - |amplitude| > 0 on every diagonal entry "
                             f"({kind} positive definite at all t), got {low[j]:.6g} on entry {j}")
                    raise _Skip
                return P.Diagonal(P.Sinusoid(off, amp, om, ph)), d
            return P.Sinusoid(off, amp, om, ph), d
        if shape == "step":
            v = self.vector(key + ".value", spec.value, n)
            if matrix:
                self.err(f"{key}: shape 'step' is zero outside its window, and {kind} must be "
                         f"positive definite at all t (use 'piecewise' of constants)")
                raise _Skip
            if spec.t_off is not None and not spec.t_off > spec.t_on:
                self.err(f"{key}.t_off: expected a time > t_on = {spec.t_on} [s], got "
                         f"{spec.t_off}")
                raise _Skip
            return P.Step(v, spec.t_on, np.inf if spec.t_off is None else spec.t_off), d
        if shape == "waypoints":
            return self.waypoints(key, spec, kind, d)
        if shape == "piecewise":
            if len(spec.ends) != len(spec.pieces) - 1:
                self.err(f"{key}.ends: expected {len(spec.pieces) - 1} times (one fewer than "
                         f"pieces), got {len(spec.ends)}")
                raise _Skip
            if any(b <= a for a, b in zip(spec.ends, spec.ends[1:])):
                self.err(f"{key}.ends: expected strictly increasing times [s], got {spec.ends}")
                raise _Skip
            built, dumps, ok = [], [], True
            for i, piece in enumerate(spec.pieces):
                try:
                    pr, pd = self.profile(f"{key}.pieces[{i}]", piece, kind, depth + 1)
                    built.append(pr)
                    dumps.append(pd)
                except _Skip:
                    ok = False
            if not ok:
                raise _Skip
            return P.Piecewise(tuple(spec.ends), tuple(built)), d | {"pieces": dumps}
        raise AssertionError(shape)  # pragma: no cover - the schema lists every shape

    def check_spd(self, key, value, kind):
        if kind not in ("stiffness", "damping"):
            return
        try:
            V.spd(key, value, self.n)
        except TvicError as exc:
            self.err(f"{key}: expected a symmetric positive-definite {kind} matrix, got "
                     f"{_mat(value)} ({exc.expected})")
            raise _Skip

    def waypoints(self, key, spec, kind, d):
        from .. import profiles as P

        n = self.n
        inline = spec.times is not None or spec.values is not None
        if inline == (spec.csv is not None):
            self.err(f"{key}: expected either 'times' and 'values' or 'csv', got "
                     + ("both" if inline else "neither"))
            raise _Skip
        if inline:
            if spec.times is None or spec.values is None:
                self.err(f"{key}: expected both 'times' [s] and 'values'")
                raise _Skip
            times = np.asarray(spec.times, dtype=float)
            values = np.asarray(spec.values, dtype=float)
            src = f"{key}.values"
        else:
            path = self.relative_path(f"{key}.csv", spec.csv, allow_absolute=False)
            if path is None:
                raise _Skip
            times, values = self.read_csv(f"{key}.csv", path)
            src = f"{key}.csv ({spec.csv})"
        m = times.size
        if m < 1:
            self.err(f"{key}.times: expected at least one waypoint")
            raise _Skip
        if np.any(np.diff(times) <= 0):
            i = int(np.argmax(np.diff(times) <= 0))
            self.err(f"{key}.times: expected strictly increasing times [s], got "
                     f"{times[i]} then {times[i + 1]}")
            raise _Skip
        if values.ndim == 1 and values.shape[0] == m:
            values = values[:, None] * np.ones(n)
        if values.ndim == 2 and values.shape[0] == m and values.shape[1] == n * n and \
                kind in ("stiffness", "damping") and n > 1:
            values = values.reshape(m, n, n)
        ok_shapes = [(m, n)] + ([(m, n, n)] if kind in ("stiffness", "damping") else [])
        if values.shape not in ok_shapes:
            self.err(f"{src}: expected {m} rows (one per time) of {n} values"
                     + (f" (a diagonal) or {n * n} values (a matrix)" if len(ok_shapes) > 1 else "")
                     + f", got shape {values.shape}")
            raise _Skip
        if kind in ("stiffness", "damping"):
            for i in range(m):
                M = np.diag(values[i]) if values.ndim == 2 else values[i]
                self.check_spd(f"{src} at t = {times[i]} s", M, kind)
        cls = P.MinimumJerk if spec.interpolation == "minimum_jerk" else P.PiecewiseLinear
        prof = cls(times, values) if values.ndim == 3 or kind not in ("stiffness", "damping") \
            else P.Diagonal(cls(times, values))
        d = {k: v for k, v in d.items() if k != "csv"}
        d["times"] = times.tolist()
        d["values"] = values.tolist()
        return prof, d

    def read_csv(self, key, path):
        try:
            text = _read_text(path, key)
        except ConfigError as exc:  # recorded with the other problems of the file
            self.errors.extend(exc.errors)
            raise _Skip from None
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
        if rows and not _numeric_row(rows[0]):
            rows = rows[1:]
        if not rows:
            self.err(f"{key}: expected at least one data row, got none ({str(path)!r})")
            raise _Skip
        if len(rows) > S.MAX_ARRAY:
            self.err(f"{key}: expected at most {S.MAX_ARRAY} rows, got {len(rows)}")
            raise _Skip
        width = len(rows[0])
        data = []
        for i, r in enumerate(rows):
            if len(r) != width:
                self.err(f"{key}: expected {width} columns on every row, got {len(r)} on data "
                         f"row {i + 1}")
                raise _Skip
            try:
                vals = [float(c) for c in r]
            except ValueError:
                self.err(f"{key}: expected numbers, got {_short(repr(r))} on data row {i + 1}")
                raise _Skip
            if not all(math.isfinite(v) and abs(v) <= S.MAX_MAGNITUDE for v in vals):
                self.err(f"{key}: expected finite numbers of magnitude <= 1e12, got "
                         f"{_short(repr(r))} on data row {i + 1}")
                raise _Skip
            data.append(vals)
        if width < 2:
            self.err(f"{key}: expected a time column and at least one value column, got "
                     f"{width} column")
            raise _Skip
        a = np.array(data)
        return a[:, 0].copy(), a[:, 1:].copy()

    # -- robot -----------------------------------------------------------------------
    def robot(self):
        spec = self.p["robot"]
        if spec is None:
            raise _Skip
        d = _dump(spec)
        if (spec.name is None) == (spec.urdf is None):
            self.err("robot: expected exactly one of 'name' (a known robot) and 'urdf' (a file), "
                     "got " + ("both" if spec.name is not None else "neither"))
            raise _Skip
        from .robots import build_robot

        try:
            plant, extra = build_robot(spec, self)
        except _Skip:
            raise
        except MissingDependencyError as exc:
            self.err(f"robot: {exc}")
            raise _Skip
        except (TvicError, ValueError, TypeError, OSError) as exc:
            self.err(f"robot: {exc}")
            raise _Skip
        if not (1 <= plant.n_dof <= MAX_DOF):
            self.err(f"robot: expected 1 to {MAX_DOF} joints, got {plant.n_dof}")
            raise _Skip
        d.update(extra)
        self.resolved["robot"] = d
        return plant

    def nominal(self, plant):
        spec = self.p["robot"].nominal
        from .robots import nominal_parameters

        return nominal_parameters(plant, self.p["robot"], spec, self)

    # -- controllers -----------------------------------------------------------------
    def controllers(self, plant, nominal_rho, has_damping):
        from ..controllers import CONTROLLERS

        specs = self.p["controllers"]
        if specs is None:
            raise _Skip
        rho_true = plant.parameters()
        p = plant.n_params
        pick = {"true": rho_true, "nominal": nominal_rho, "zero": np.zeros(p)}
        labels, out, rho0s, dumps = [], {}, {}, []
        given = [s.label for s in specs if s.label is not None]
        for i, s in enumerate(specs):
            key = f"controllers[{i}]"
            label = s.label
            if label is None:
                label, k = s.type, 2
                while label in labels or label in given:
                    label, k = f"{s.type}-{k}", k + 1
            elif label in labels:
                self.err(f"{key}.label: expected a unique label, got {label!r} twice")
                continue
            labels.append(label)
            d = _dump(s) | {"label": label}
            try:
                ctor = CONTROLLERS[s.type]
                if s.type == "mrac":
                    G = s.Gamma
                    if np.ndim(G) == 0:
                        G = float(G)
                        if not G > 0:
                            self.err(f"{key}.Gamma: expected a number > 0, got {G}")
                            continue
                    else:
                        G = self.matrix(f"{key}.Gamma", G, p, what="Gamma matrix")
                    if isinstance(s.rho0, str):
                        rho0 = None if s.rho0 == "zero" else pick[s.rho0].copy()
                    else:
                        rho0 = self.vector(f"{key}.rho0", s.rho0, p)
                    gain = {"true": rho_true, "nominal": nominal_rho, "estimate": None}[s.gain_model]
                    c = ctor(plant, gamma=s.gamma, Gamma=G, gain_rho=gain,
                             include_lambda_dot=s.include_lambda_dot,
                             force_compensation=s.force_compensation, adapt=s.adapt,
                             mass_floor=s.mass_floor, name=label)
                elif s.type == "comparison":
                    rho0 = None
                    c = ctor(plant, gamma=s.gamma, damping_rho=pick[s.damping_model],
                             model_rho=pick[s.law_model], alpha=s.alpha)
                    c = _renamed(c, label)
                else:
                    rho0 = None
                    if s.damping_gamma is None and not has_damping:
                        self.err(f"{key}: a model_based controller needs a [damping] profile "
                                 f"D(t) or damping_gamma")
                        continue
                    H = None if isinstance(s.H, str) else self.matrix(f"{key}.H", s.H, self.n,
                                                                      what="target inertia H")
                    c = ctor(plant, model_rho=pick[s.model], H=H, damping_gamma=s.damping_gamma,
                             damping_rho=pick[s.model] if s.damping_gamma is not None else None,
                             alpha=s.alpha, name=label)
            except _Skip:
                continue
            except TvicError as exc:
                self.err(f"{key}: {exc}")
                continue
            out[label] = c
            rho0s[label] = rho0
            dumps.append(d)
        self.resolved["controllers"] = dumps
        return out, rho0s

    # -- the whole scenario ----------------------------------------------------------
    def build(self, source):
        from ..controllers import ImpedanceTask
        from ..profiles import Constant

        p = self.p
        info = p["scenario"] or S.ScenarioInfo()
        seed = info.seed if self.seed_override is None else self.seed_override
        if not (isinstance(seed, int) and 0 <= seed <= 2**32 - 1) or isinstance(seed, bool):
            self.err(f"seed: expected an integer in [0, 2^32 - 1], got {seed!r}")
            seed = 0
        self.seed = seed
        name = info.name or _safe_name(self.default_name)
        self.resolved["scenario"] = _dump(info) | {"name": name, "seed": seed}
        try:
            plant = self.robot()
        except _Skip:
            return None  # nothing else can be checked without the robot's dimensions
        self.n = n = plant.n_dof
        try:
            nominal_rho, plant_params = self.nominal(plant)
        except _Skip:
            nominal_rho, plant_params = plant.parameters(), None
        built = {}
        for sec, kind in (("trajectory", "vector"), ("stiffness", "stiffness"),
                          ("damping", "damping"), ("load", "load")):
            spec = p[sec]
            if spec is None:
                continue
            try:
                prof, d = self.profile(sec, spec, kind)
                if sec == "load":
                    if self.sign != 1 and spec.shape != "paper":
                        prof = _scaled(prof, self.sign)
                    d = {"sign": self.sign} | d
                built[sec] = prof
                self.resolved[sec] = d
            except _Skip:
                built[sec] = None
        ctrls, rho0s = {}, {}
        try:
            ctrls, rho0s = self.controllers(plant, nominal_rho, p["damping"] is not None)
        except _Skip:
            pass
        q0 = dq0 = None
        ini = p["initial"]
        if ini is not None:
            try:
                if not isinstance(ini.q, str):
                    q0 = self.vector("initial.q", ini.q, n)
            except _Skip:
                pass
            try:
                dq0 = self.vector("initial.dq", ini.dq, n)
            except _Skip:
                pass
            self.resolved["initial"] = _dump(ini)
        sim = self.simulation(plant, len(ctrls) or 1)
        windows = self.windows(sim)
        log = p["log"] or S.LogSpec()
        signals = S.SIGNALS if log.signals == "all" else tuple(dict.fromkeys(("t",) +
                                                                             tuple(log.signals)))
        self.resolved["log"] = _dump(log)
        if self.errors:
            return None
        try:
            task = ImpedanceTask(built["trajectory"], built["stiffness"], built.get("damping"))
        except TvicError as exc:
            self.err(f"trajectory/stiffness: {exc}")
            return None
        load = built.get("load") or Constant(np.zeros(n))
        order = ["scenario", "robot", "controllers", "trajectory", "stiffness", "damping", "load",
                 "initial", "simulation", "log", "metrics"]
        resolved = {k: self.resolved[k] for k in order if k in self.resolved}
        return Scenario(name=name, description=info.description, seed=seed, resolved=resolved,
                        plant=plant, task=task, load=load, controllers=ctrls, rho0=rho0s,
                        nominal_rho=nominal_rho, q0=q0, dq0=dq0, plant_params=plant_params,
                        sim=sim, windows=windows, log_signals=signals, log_every=log.every,
                        base_dir=self.base, source=source)

    def simulation(self, plant, n_ctrl):
        s = self.p["simulation"]
        if s is None:
            return {}
        if "simulation" in self.lenient:  # its errors are reported; the horizon is known
            return {"horizon": s.horizon}
        self.resolved["simulation"] = _dump(s)
        try:
            n_steps = V.whole_steps(s.horizon, s.dt)
        except TvicError as exc:
            self.err(f"simulation.horizon: expected a whole number of steps dt = {s.dt} s, "
                     f"got horizon = {s.horizon} s ({exc.expected})")
            return {}
        if s.control == "continuous" and s.control_period is not None:
            self.err("simulation.control_period: expected no control_period with "
                     f"control = 'continuous' (use control = 'sampled'), got {s.control_period}")
        if s.control_period is not None:
            k = round(s.control_period / s.dt)
            if k < 1 or abs(k * s.dt - s.control_period) > 1e-9 * s.control_period:
                self.err(f"simulation.control_period: expected a whole multiple of dt = {s.dt} "
                         f"s, got {s.control_period}")
        if s.method == "scipy" and s.control != "continuous":
            self.err("simulation.method: expected 'rk4' with control = 'sampled', got 'scipy'")
        if s.backend == "compiled" and plant.kernels is None:
            self.err(f"simulation.backend: expected 'auto' or 'python' for robot "
                     f"'{plant.name}' (no compiled kernels), got 'compiled'")
        n, p = plant.n_dof, plant.n_params
        per_sample = 8 * (8 * n + p + 3 + 2 * n * n)
        total = (n_steps + 1) * per_sample * n_ctrl
        if total > MAX_LOG_BYTES:
            self.err(f"simulation.horizon: {n_steps} steps of dt = {s.dt} s would log "
                     f"{total / 1e9:.3g} GB for {n_ctrl} controller(s); expected at most "
                     f"{MAX_LOG_BYTES / 1e9:.3g} GB (shorten the horizon or enlarge dt)")
        sim = {"horizon": s.horizon, "dt": s.dt, "control": s.control,
               "control_period": s.control_period, "method": s.method, "backend": s.backend}
        if s.method == "scipy":
            sim.update(rtol=s.rtol, atol=s.atol)
        return sim

    def windows(self, sim):
        m = self.p["metrics"] or S.MetricsSpec()
        T = sim.get("horizon")
        out = [("all", 0.0, T if T is not None else math.inf)]
        names = {"all"}
        for i, w in enumerate(m.windows):
            key = f"metrics.windows[{i}]"
            if w.name in names:
                self.err(f"{key}.name: expected a unique name other than 'all', got {w.name!r}")
                continue
            names.add(w.name)
            if not w.end > w.start:
                self.err(f"{key}.end: expected a time > start = {w.start} [s], got {w.end}")
                continue
            if T is not None and w.end > T * (1 + 1e-12):
                self.err(f"{key}.end: expected a time <= horizon = {T} [s], got {w.end}")
                continue
            out.append((w.name, w.start, w.end))
        self.resolved["metrics"] = _dump(m)
        return out


def _numeric_row(row) -> bool:
    try:
        [float(c) for c in row]
        return True
    except ValueError:
        return False


def _safe_name(stem: str) -> str:
    import re

    s = re.sub(r"[^A-Za-z0-9_.-]", "_", stem)[:40]
    return s if s and s[0].isalpha() else ("s" + s)[:40]


def _mat(a) -> str:
    a = np.asarray(a)
    if a.size <= 9:
        return np.array2string(a, precision=4, separator=", ").replace("\n", "")
    return f"a matrix of shape {a.shape}"


def _renamed(ctrl, label):
    import dataclasses

    return dataclasses.replace(ctrl, name=label)


def _scaled(prof, factor):
    """``factor * prof`` (a load sign) as a Profile with the scaled signal."""
    return ScaledProfile(prof, float(factor))


from ..profiles import Profile as _Profile  # noqa: E402


class ScaledProfile(_Profile):
    """``factor * base`` for a profile ``base`` (exact: the signal's coefficients scaled)."""

    def __init__(self, base, factor: float):
        self.base, self.factor = base, float(factor)

    def _build_signal(self):
        s = self.base.signal
        sins = s.sins.copy()
        sins[..., 0] *= self.factor
        return type(s)(s.breaks, s.origins, np.ascontiguousarray(s.poly * self.factor),
                       np.ascontiguousarray(sins), s.shape)
