r"""Sweep specifications: a base scenario, keys varied over a design, Monte Carlo draws.

A sweep file (TOML) names a base scenario file and the keys of it that change from run to
run. Every problem of the file is collected and reported at once (:class:`tvic.errors.
ConfigError`) before anything runs: unknown tables and keys, wrong types, keys that do not
exist in the base scenario, and every scenario of the sweep that the scenario loader refuses
(each is resolved and validated up front).

.. code-block:: toml

    [sweep]
    name = "paper_gains"
    base = "paper.toml"              # relative to this file
    controllers = ["mrac"]           # base controllers that run (default: all)
    design = "grid"                  # "grid" (product), "random" or "lhs" (Latin hypercube)
    samples = 0                      # points of a random or lhs design
    seed = 0                         # seed of the design and of the Monte Carlo draws
    batch = 16                       # runs per batch (a thread pool's or a Dask task's unit)

    [set]                            # fixed changes to the base scenario
    "simulation.horizon" = 2.0

    [[vary]]                         # one table per varied key
    key = "controllers.mrac.gamma"   # a dotted path; controllers by label, lists by [i]
    min = 0.002
    max = 0.5
    num = 30                         # grid: points; random/lhs: ignored
    scale = "log"                    # "log" or "linear"
    # values = [0.01, 0.04]          # grid only: explicit values instead of min/max/num

    [montecarlo]                     # every design point runs on the same draws
    draws = 20
    [[montecarlo.vary]]
    key = "robot.parameters.m2"
    dist = "uniform"                 # uniform (low, high), normal (mean, std), lognormal
    low = 1.6                        # (mean, std of the log), choice (values), seed (a
    high = 2.4                       # fresh 32-bit integer per draw)

    [keep]                           # signals kept besides the metrics (default none)
    every = 0                        # every k-th run (0: none)
    runs = []                        # and these run indices

    [tuning]                         # the tuning aid (:mod:`tvic.sweep.tuning`)
    torque_limit = 10.0              # [Nm], on max |tau_a| over the run and the joints
    margin = 0.2                     # required margin below the limit (fraction)
    rmse_target = 0.05               # [rad], for the Monte Carlo robustness (optional)

A *run* is one (design point, draw, controller) triple; its identity is the SHA-256 of its
resolved scenario (the scenario loader's ``resolved`` dict, which holds every default and the
controller) so that the ledger recognises a run whatever the order of the sweep.
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["SweepSpec", "RunSpec", "load_sweep", "parse_sweep", "DESIGNS", "DISTRIBUTIONS",
           "set_key", "get_key", "run_key"]

#: Designs of the varied keys.
DESIGNS = ("grid", "random", "lhs")
#: Monte Carlo distributions and their parameters.
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"),
                 "lognormal": ("mean", "std"), "choice": ("values",), "seed": ()}
#: Largest number of runs a sweep may have.
MAX_RUNS = 1_000_000

_SWEEP_KEYS = {"name": str, "base": str, "controllers": list, "design": str, "samples": int,
               "seed": int, "batch": int, "description": str}
_VARY_KEYS = {"key": str, "values": list, "min": float, "max": float, "num": int, "scale": str}
_MC_KEYS = {"draws": int, "vary": list}
_MC_VARY_KEYS = {"key": str, "dist": str, "low": float, "high": float, "mean": float,
                 "std": float, "values": list}
_KEEP_KEYS = {"every": int, "runs": list}
_TUNING_KEYS = {"torque_limit": float, "margin": float, "rmse_target": float}
_TABLES = ("sweep", "set", "vary", "montecarlo", "keep", "tuning")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a resolved scenario with one controller.

    Attributes
    ----------
    index : int
        Position in the sweep (design point major, then draw, then controller).
    key : str
        SHA-256 (hex) of the resolved scenario (:func:`run_key`).
    point, draw : int
        Design point and Monte Carlo draw (-1 without Monte Carlo).
    controller : str
        The controller's label.
    params : dict
        The varied and drawn values of this run, by key.
    raw : dict
        The scenario (parsed TOML) with only this controller; :func:`tvic.scenario.
        parse_scenario` builds it.
    keep : bool
        Keep its signals.
    """

    index: int
    key: str
    point: int
    draw: int
    controller: str
    params: dict
    raw: dict
    keep: bool = False


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module docstring).

    Attributes
    ----------
    name, description : str
    path : Path or None
        The sweep file.
    base_path : Path
        The base scenario file.
    base_dir : Path
        Folder the scenarios' relative paths are resolved against.
    design : str
    axes : list of (key, ndarray)
        Grid axes (the values of each varied key; for random and lhs designs the sampled
        values in design order).
    runs : list of RunSpec
    seed, batch : int
    tuning : dict
    controllers : list of str
    """

    name: str
    description: str
    path: Path | None
    base_path: Path
    base_dir: Path
    design: str
    axes: list
    runs: list
    seed: int
    batch: int
    tuning: dict = field(default_factory=dict)
    controllers: list = field(default_factory=list)
    draws: int = 0

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def keys(self) -> list:
        return [k for k, _ in self.axes]


# --- key paths -------------------------------------------------------------------------

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")


def _split(key: str) -> list:
    """``"controllers.mrac.gamma"`` -> ``["controllers", "mrac", "gamma"]``;
    ``"chain[0].seed"`` -> ``["chain", 0, "seed"]``."""
    if not isinstance(key, str) or not key:
        raise KeyError(f"expected a dotted key path, got {key!r}")
    out = []
    for part in key.split("."):
        m = _PART.match(part)
        if m is None:
            raise KeyError(f"'{part}' is not a key name (letters, digits, _ and -, then "
                           "optional [i] indices)")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def _descend(raw, parts, key, create_last: bool):
    node = raw
    for i, p in enumerate(parts[:-1]):
        if isinstance(node, list) and isinstance(p, str) and parts[0] == "controllers" \
                and i == 1:
            labels = _labels(node)
            if p not in labels:
                raise KeyError(f"{key}: no controller labelled '{p}' in the base scenario "
                               f"(labels: {', '.join(labels)})")
            node = node[labels.index(p)]
        elif isinstance(node, list) and isinstance(p, int):
            if p >= len(node):
                raise KeyError(f"{key}: index {p} beyond the {len(node)} entries")
            node = node[p]
        elif isinstance(node, dict) and isinstance(p, str):
            if p not in node:
                nxt = parts[i + 1]
                node[p] = [] if isinstance(nxt, int) else {}
            node = node[p]
        else:
            raise KeyError(f"{key}: '{p}' does not address a table here")
    last = parts[-1]
    if isinstance(node, dict) and isinstance(last, str):
        return node, last
    if isinstance(node, list) and isinstance(last, int) and last < len(node):
        return node, last
    raise KeyError(f"{key}: '{last}' does not address a value here")


def _labels(ctrls: list) -> list:
    """The labels the scenario loader gives (an explicit label, else the type made unique)."""
    out, seen = [], {}
    for c in ctrls:
        if isinstance(c, dict) and c.get("label"):
            lab = str(c["label"])
        else:
            t = str(c.get("type", "controller")) if isinstance(c, dict) else "controller"
            seen[t] = seen.get(t, 0) + 1
            lab = t if seen[t] == 1 else f"{t}-{seen[t]}"
        out.append(lab)
    return out


def set_key(raw: dict, key: str, value) -> None:
    """Set the dotted ``key`` of the scenario dict ``raw`` to ``value`` (in place)."""
    node, last = _descend(raw, _split(key), key, True)
    node[last] = value


def get_key(raw: dict, key: str):
    """The value at the dotted ``key`` of ``raw`` (KeyError when absent)."""
    node, last = _descend(copy.deepcopy(raw), _split(key), key, False)
    if isinstance(node, dict) and last not in node:
        raise KeyError(f"{key}: not set in the base scenario")
    return node[last]


def _canon(x):
    if isinstance(x, dict):
        return {str(k): _canon(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    if isinstance(x, np.ndarray):
        return _canon(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else repr(float(x))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, Path):
        return str(x)
    return x


def run_key(resolved: dict) -> str:
    """SHA-256 (hex) of a resolved scenario (canonical JSON, sorted keys, exact floats)."""
    text = json.dumps(_canon(resolved), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


# --- reading ---------------------------------------------------------------------------

def load_sweep(path, *, validate_runs: bool = True) -> SweepSpec:
    """Read and validate a sweep file (TOML); see the module docstring.

    Raises
    ------
    ConfigError
        With every problem found (the file's and every refused scenario's).
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError([f"sweep file: {p} does not exist or is not a file"])
    try:
        raw = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError([f"sweep file: {p} is not valid TOML: {exc}"]) from None
    return parse_sweep(raw, base_dir=p.resolve().parent, path=p, validate_runs=validate_runs)


def _typed(errors, where, table, allowed):
    if not isinstance(table, dict):
        errors.append(f"{where}: expected a table, got {type(table).__name__}")
        return {}
    out = {}
    for k, v in table.items():
        if k not in allowed:
            hint = difflib.get_close_matches(str(k), list(allowed), n=1)
            errors.append(f"{where}.{k}: unknown key" + (f" (did you mean '{hint[0]}'?)" if hint
                                                         else "")
                          + f"; allowed: {', '.join(allowed)}")
            continue
        want = allowed[k]
        ok = (isinstance(v, want) and not isinstance(v, bool)) if want is not float else (
            isinstance(v, (int, float)) and not isinstance(v, bool))
        if want is float and ok and not math.isfinite(float(v)):
            errors.append(f"{where}.{k}: expected a finite number, got {v}")
            continue
        if not ok:
            errors.append(f"{where}.{k}: expected {want.__name__ if want is not float else 'a number'}"
                          f", got {type(v).__name__} ({v!r})")
            continue
        out[k] = float(v) if want is float else v
    return out


def _axis(errors, where, v, design) -> np.ndarray | None:
    """The grid values of one varied key, or (random/lhs) the (min, max, scale) it spans."""
    scale = v.get("scale", "linear")
    if scale not in ("linear", "log"):
        errors.append(f"{where}.scale: expected 'linear' or 'log', got {scale!r}")
        return None
    if "values" in v:
        if design != "grid":
            errors.append(f"{where}.values: explicit values need design = 'grid' (a {design} "
                          "design samples between min and max)")
            return None
        if any(k in v for k in ("min", "max", "num")):
            errors.append(f"{where}: give either values or min/max/num, not both")
            return None
        vals = v["values"]
        if not vals:
            errors.append(f"{where}.values: expected at least one value, got an empty list")
            return None
        return np.array(vals, dtype=object)
    miss = [k for k in ("min", "max") + (("num",) if design == "grid" else ()) if k not in v]
    if miss:
        errors.append(f"{where}: missing {', '.join(miss)} (or give values)")
        return None
    lo, hi = v["min"], v["max"]
    if not hi > lo:
        errors.append(f"{where}: expected max > min, got min = {lo}, max = {hi}")
        return None
    if scale == "log" and lo <= 0:
        errors.append(f"{where}.min: expected > 0 with scale = 'log', got {lo}")
        return None
    if design != "grid":
        return np.array([lo, hi, scale], dtype=object)
    num = v["num"]
    if not 1 <= num <= 100_000:
        errors.append(f"{where}.num: expected 1 <= num <= 100000, got {num}")
        return None
    vals = np.geomspace(lo, hi, num) if scale == "log" else np.linspace(lo, hi, num)
    return vals.astype(object)


def _plain(x):
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _design_points(design, axes_in, samples, rng) -> tuple[list, list]:
    """``(points, axes)``: each point a tuple of values, one per varied key."""
    if design == "grid":
        grids = [a for _, a in axes_in]
        idx = np.indices([len(g) for g in grids]).reshape(len(grids), -1).T
        pts = [tuple(_plain(g[i]) for g, i in zip(grids, row)) for row in idx]
        return pts, [(k, np.array([_plain(x) for x in a])) for k, a in axes_in]
    d = len(axes_in)
    if design == "random":
        u = rng.random((samples, d))
    else:  # Latin hypercube: one sample in each of `samples` strata per key, shuffled
        u = (np.argsort(rng.random((samples, d)), axis=0) + rng.random((samples, d))) / samples
    cols = []
    for j, (_, (lo, hi, scale)) in enumerate(axes_in):
        lo, hi = float(lo), float(hi)
        cols.append(np.exp(np.log(lo) + u[:, j] * (np.log(hi) - np.log(lo))) if scale == "log"
                    else lo + u[:, j] * (hi - lo))
    pts = [tuple(float(c[i]) for c in cols) for i in range(samples)]
    return pts, [(k, c) for (k, _), c in zip(axes_in, cols)]


def _draws(errors, mc, rng) -> tuple[list, int]:
    """The Monte Carlo draws: a list of ``{key: value}``, one per draw."""
    n = mc.get("draws", 0)
    if not 1 <= n <= 100_000:
        errors.append(f"montecarlo.draws: expected 1 <= draws <= 100000, got {n}")
        return [], 0
    specs = []
    for i, v in enumerate(mc.get("vary", [])):
        where = f"montecarlo.vary[{i}]"
        v = _typed(errors, where, v, _MC_VARY_KEYS)
        if "key" not in v:
            errors.append(f"{where}.key: required")
            continue
        dist = v.get("dist")
        if dist not in DISTRIBUTIONS:
            errors.append(f"{where}.dist: expected one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
            continue
        need = DISTRIBUTIONS[dist]
        miss = [k for k in need if k not in v]
        extra = [k for k in v if k not in ("key", "dist") + need]
        if miss:
            errors.append(f"{where}: dist = '{dist}' needs {', '.join(miss)}")
            continue
        if extra:
            errors.append(f"{where}: dist = '{dist}' takes no {', '.join(extra)} (it takes "
                          f"{', '.join(need) or 'nothing'})")
            continue
        if dist == "uniform" and not v["high"] > v["low"]:
            errors.append(f"{where}: expected high > low, got low = {v['low']}, high = {v['high']}")
            continue
        if dist in ("normal", "lognormal") and not v["std"] >= 0:
            errors.append(f"{where}.std: expected >= 0, got {v['std']}")
            continue
        if dist == "choice" and not v["values"]:
            errors.append(f"{where}.values: expected at least one value")
            continue
        specs.append(v)
    if not specs:
        errors.append("montecarlo.vary: expected at least one [[montecarlo.vary]] table")
    out = []
    for _ in range(n):
        d = {}
        for v in specs:  # in file order, one stream: draws repeat exactly with the seed
            dist = v["dist"]
            if dist == "uniform":
                d[v["key"]] = float(rng.uniform(v["low"], v["high"]))
            elif dist == "normal":
                d[v["key"]] = float(rng.normal(v["mean"], v["std"]))
            elif dist == "lognormal":
                d[v["key"]] = float(rng.lognormal(v["mean"], v["std"]))
            elif dist == "choice":
                d[v["key"]] = copy.deepcopy(v["values"][int(rng.integers(len(v["values"])))])
            else:
                d[v["key"]] = int(rng.integers(0, 2**32 - 1))
        out.append(d)
    return out, n


def parse_sweep(raw: dict, *, base_dir, path=None, validate_runs: bool = True) -> SweepSpec:
    """Validate a parsed sweep file and resolve its runs (see :func:`load_sweep`)."""
    from ..scenario import parse_scenario
    from ..scenario.reading import parse_text, read_text

    errors: list[str] = []
    base_dir = Path(base_dir)
    if not isinstance(raw, dict):
        raise ConfigError([f"sweep: expected a table at the top level, got {type(raw).__name__}"])
    for k in raw:
        if k not in _TABLES:
            hint = difflib.get_close_matches(str(k), list(_TABLES), n=1)
            errors.append(f"{k}: unknown table" + (f" (did you mean [{hint[0]}]?)" if hint else "")
                          + f"; allowed: {', '.join(_TABLES)}")
    sw = _typed(errors, "sweep", raw.get("sweep", {}), _SWEEP_KEYS)
    if "sweep" not in raw:
        errors.append("sweep: required table missing ([sweep] with at least base = ...)")
    design = sw.get("design", "grid")
    if design not in DESIGNS:
        errors.append(f"sweep.design: expected one of {', '.join(DESIGNS)}, got {design!r}")
        design = "grid"
    samples = sw.get("samples", 0)
    if design != "grid" and not 1 <= samples <= MAX_RUNS:
        errors.append(f"sweep.samples: expected 1 <= samples <= {MAX_RUNS} with design = "
                      f"'{design}', got {samples}")
    if design == "grid" and "samples" in sw:
        errors.append("sweep.samples: only for design = 'random' or 'lhs' (a grid's size is "
                      "the product of the axes)")
    seed = sw.get("seed", 0)
    if not 0 <= seed < 2**32:
        errors.append(f"sweep.seed: expected 0 <= seed < 2**32, got {seed}")
        seed = 0
    batch = sw.get("batch", 16)
    if not 1 <= batch <= 100_000:
        errors.append(f"sweep.batch: expected 1 <= batch <= 100000, got {batch}")
        batch = 16
    base_raw, base_path = None, None
    if "base" not in sw:
        if "sweep" in raw:
            errors.append("sweep.base: required (the base scenario file)")
    else:
        base_path = (base_dir / sw["base"]).resolve()
        try:
            text = read_text(base_path, "sweep.base")
            base_raw = parse_text(text, "json" if base_path.suffix.lower() == ".json" else "toml")
        except Exception as exc:  # noqa: BLE001 - reported with the others
            errors.append(f"sweep.base: {exc}")
    # [set]
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        errors.append(f"set: expected a table of 'key.path' = value, got {type(sets).__name__}")
        sets = {}
    # [[vary]]
    vary = raw.get("vary", [])
    if not isinstance(vary, list):
        errors.append("vary: expected [[vary]] tables (an array of tables)")
        vary = []
    axes_in = []
    for i, v in enumerate(vary):
        where = f"vary[{i}]"
        v = _typed(errors, where, v, _VARY_KEYS)
        if "key" not in v:
            errors.append(f"{where}.key: required")
            continue
        if v["key"] in [k for k, _ in axes_in]:
            errors.append(f"{where}.key: '{v['key']}' is varied twice")
            continue
        a = _axis(errors, f"{where} ({v['key']})", v, design)
        if a is not None:
            axes_in.append((v["key"], a))
    if not axes_in and "montecarlo" not in raw:
        errors.append("vary: nothing varies (give [[vary]] tables or a [montecarlo] table)")
    keep = _typed(errors, "keep", raw.get("keep", {}), _KEEP_KEYS)
    tuning = _typed(errors, "tuning", raw.get("tuning", {}), _TUNING_KEYS)
    for k in ("torque_limit", "rmse_target"):
        if k in tuning and not tuning[k] > 0:
            errors.append(f"tuning.{k}: expected > 0, got {tuning[k]}")
    if "margin" in tuning and not 0 <= tuning["margin"] < 1:
        errors.append(f"tuning.margin: expected 0 <= margin < 1, got {tuning['margin']}")
    rng = np.random.default_rng(seed)
    draws, n_draws = [{}], 0
    if "montecarlo" in raw:
        mc = _typed(errors, "montecarlo", raw["montecarlo"], _MC_KEYS)
        draws, n_draws = _draws(errors, mc, np.random.default_rng([seed, 1]))
        if not draws:
            draws = [{}]
    points, axes = ([()], [])
    if axes_in and design == "grid":
        size = math.prod(len(a) for _, a in axes_in)
        if size * max(n_draws, 1) > MAX_RUNS:
            errors.append(f"vary: {size} points x {max(n_draws, 1)} draws exceed "
                          f"{MAX_RUNS} runs")
            axes_in = []
    if axes_in and not (design != "grid" and not 1 <= samples <= MAX_RUNS):
        points, axes = _design_points(design, axes_in, samples, rng)
    # the base scenario, its controllers, every key
    labels = []
    if base_raw is not None:
        base_raw = copy.deepcopy(base_raw)
        ctrls = base_raw.get("controllers")
        labels = _labels(ctrls) if isinstance(ctrls, list) else []
        for k, value in sets.items():
            try:
                set_key(base_raw, k, value)
            except KeyError as exc:
                errors.append(f"set.{k}: {exc.args[0]}")
        for k, _ in axes:
            _check_key(errors, base_raw, k, "vary")
        for k in (draws[0] if draws else {}):
            _check_key(errors, base_raw, k, "montecarlo.vary")
    chosen = sw.get("controllers", labels)
    bad = [c for c in chosen if c not in labels] if base_raw is not None else []
    if bad:
        errors.append(f"sweep.controllers: {', '.join(map(str, bad))} not among the base "
                      f"scenario's controllers ({', '.join(labels)})")
    if errors:
        raise ConfigError(errors)
    keep_every = keep.get("every", 0)
    keep_runs = set(int(i) for i in keep.get("runs", []))
    runs, problems = [], []
    index = 0
    keys = [k for k, _ in axes]
    for ip, pt in enumerate(points):
        for idraw, dr in enumerate(draws):
            for lab in chosen:
                r = copy.deepcopy(base_raw)
                params = {}
                for k, v in zip(keys, pt):
                    set_key(r, k, v)
                    params[k] = v
                for k, v in dr.items():
                    set_key(r, k, copy.deepcopy(v))
                    params[k] = v
                ctrls = r["controllers"]
                r["controllers"] = [c for c, ll in zip(ctrls, _labels(ctrls)) if ll == lab]
                r["controllers"][0]["label"] = lab
                kept = (keep_every > 0 and index % keep_every == 0) or index in keep_runs
                runs.append(RunSpec(index, "", ip, idraw if n_draws else -1, lab, params, r,
                                    kept))
                index += 1
    if validate_runs:
        # the folder the runs are built in (SweepSpec.base_dir): the base scenario's, so
        # that its relative paths (a URDF, a data file) mean the same here
        runs = _resolve(runs, base_path.parent if base_path is not None else base_dir,
                        parse_scenario, problems)
        if problems:
            raise ConfigError(_grouped(problems))
    return SweepSpec(name=sw.get("name", Path(path).stem if path else "sweep"),
                     description=sw.get("description", ""), path=Path(path) if path else None,
                     base_path=base_path, base_dir=base_path.parent, design=design, axes=axes,
                     runs=runs, seed=seed, batch=batch, tuning=tuning, controllers=list(chosen),
                     draws=n_draws)


def _check_key(errors, base_raw, key, where):
    try:
        probe = copy.deepcopy(base_raw)
        set_key(probe, key, 0)
    except KeyError as exc:
        errors.append(f"{where} ({key}): {exc.args[0]}")


#: Scenarios built while a sweep was validated, by (run key, base folder), for the runs in
#: this process to use instead of building them again (:func:`take_built`; about 2 ms of a
#: 2R run's 12 ms here). Each is taken once, and :func:`tvic.sweep.run_sweep` drops those of
#: the runs it skips or leaves. The first :data:`MAX_BUILT` runs validated are kept (they
#: run first); a scenario is about 17 kB for the paper's 2R and 0.3 MB for the Panda.
_BUILT: dict = {}
MAX_BUILT = 512


def take_built(key: str, base_dir):
    """The scenario the validation built for the run of ``key`` under ``base_dir``, removed
    from the memo, or None. It is the object ``parse_scenario`` returned for the same
    dict (scenarios are not changed by running them)."""
    return _BUILT.pop((key, str(base_dir)), None)


def _remember(key: str, base_dir, sc) -> None:
    if len(_BUILT) < MAX_BUILT:
        _BUILT[(key, str(base_dir))] = sc


def _resolve(runs, base_dir, parse_scenario, problems):
    """Every run's scenario validated; its key from the resolved scenario. Runs whose
    scenario differs only in keys the loader ignores get the same key (counted once)."""
    from .batch import one_blas_thread

    with one_blas_thread():
        return _resolve_all(runs, base_dir, parse_scenario, problems)


def _resolve_all(runs, base_dir, parse_scenario, problems):
    out = []
    for r in runs:
        try:
            sc = parse_scenario(copy.deepcopy(r.raw), base_dir=base_dir, default_name="sweep")
        except ConfigError as exc:
            problems.extend((r, e) for e in exc.errors)
            continue
        except (ValueError, TypeError) as exc:
            problems.append((r, str(exc)))
            continue
        key = run_key(sc.resolved)
        _remember(key, base_dir, sc)
        out.append(RunSpec(r.index, key, r.point, r.draw, r.controller, r.params, r.raw,
                           r.keep))
    if problems:  # the sweep is refused: none of its runs will take its scenario
        for r in out:
            take_built(r.key, base_dir)
    return out


def _grouped(problems) -> list:
    """One line per distinct problem, naming the runs it hit (the first few with values)."""
    by = {}
    for r, msg in problems:
        by.setdefault(msg, []).append(r)
    out = []
    for msg, rs in by.items():
        shown = "; ".join(f"run {r.index} ({_describe(r.params)})" for r in rs[:3])
        more = f" and {len(rs) - 3} more" if len(rs) > 3 else ""
        out.append(f"{msg} [in {len(rs)} run(s): {shown}{more}]")
    return out


def _describe(params: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in params.items()) or "base"
