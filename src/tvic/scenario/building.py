"""Building a scenario: the validated specs become the library's objects (plant, profiles,
controllers, task), and the resolved scenario (every default explicit) is recorded.

The :class:`Builder` collects every problem in ``errors`` (one report for the whole file);
a part that cannot be built raises :class:`Skip` after recording its error, so that the
other parts are still checked.
"""
from __future__ import annotations

import contextlib
import csv
import io
import math
from pathlib import Path

import numpy as np

from .. import _validate as V
from ..errors import ConfigError, MissingDependencyError, TvicError
from ..profiles import Profile
from . import schema as S
from .messages import got, library_error, short
from .reading import read_text

__all__ = ["Builder", "Skip", "MAX_LOG_BYTES", "MAX_DOF", "ScaledProfile", "PROFILE_BUILDERS",
           "CONTROLLER_BUILDERS"]

#: Largest total memory of the logged signals of one scenario run (all controllers) [bytes].
MAX_LOG_BYTES = 2_000_000_000
#: Largest dimension of a robot a scenario may build (sanity bound for hostile URDFs).
MAX_DOF = 64


class Skip(Exception):
    """A section cannot be built (its error is already recorded)."""


def dump(spec) -> dict:
    return spec.model_dump(mode="python", exclude_none=True)


class Builder:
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

    @contextlib.contextmanager
    def library(self, key):
        """Build a library object: its :class:`tvic.errors.ValidationError` (which names
        the argument) becomes an error at the key path ``key.<argument>`` and :class:`Skip`.
        The rules are the library's; the loader does not check them a second time."""
        try:
            yield
        except TvicError as exc:
            self.err(library_error(key, exc))
            raise Skip from None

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
        try:
            full = (self.base / p).resolve()
        except (OSError, ValueError, RuntimeError) as exc:  # NUL byte, symlink loop
            self.err(f"{key}: cannot use {text!r}: {exc}")
            return None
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
            raise Skip
        if positive and not np.all(a > 0):
            self.err(f"{key}: expected numbers > 0, got {got(value)}")
            raise Skip
        if nonneg and not np.all(a >= 0):
            self.err(f"{key}: expected numbers >= 0, got {got(value)}")
            raise Skip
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
            raise Skip
        if spd:
            try:
                a = V.spd(key, a, n)
            except TvicError as exc:
                self.err(f"{key}: expected a symmetric positive-definite {what}, got "
                         f"{mat(a)} ({exc.expected})")
                raise Skip
        return a

    # -- profiles --------------------------------------------------------------------
    def profile(self, key, spec, kind, depth=0):
        """(Profile, resolved dict) of a profile spec, by the builder of its shape
        (:data:`PROFILE_BUILDERS`); kind is 'vector', 'stiffness', 'damping' or 'load'."""
        if depth > S.MAX_DEPTH:
            self.err(f"{key}: expected piecewise profiles nested at most {S.MAX_DEPTH} deep")
            raise Skip
        return PROFILE_BUILDERS[spec.shape](self, key, spec, kind, depth)

    def check_spd(self, key, value, kind):
        if kind not in ("stiffness", "damping"):
            return
        try:
            V.spd(key, value, self.n)
        except TvicError as exc:
            self.err(f"{key}: expected a symmetric positive-definite {kind} matrix, got "
                     f"{mat(value)} ({exc.expected})")
            raise Skip

    def waypoints(self, key, spec, kind, d):
        from .. import profiles as P

        n = self.n
        inline = spec.times is not None or spec.values is not None
        if inline == (spec.csv is not None):
            self.err(f"{key}: expected either 'times' and 'values' or 'csv', got "
                     + ("both" if inline else "neither"))
            raise Skip
        if inline:
            if spec.times is None or spec.values is None:
                self.err(f"{key}: expected both 'times' [s] and 'values'")
                raise Skip
            times = np.asarray(spec.times, dtype=float)
            values = np.asarray(spec.values, dtype=float)
            src = f"{key}.values"
        else:
            path = self.relative_path(f"{key}.csv", spec.csv, allow_absolute=False)
            if path is None:
                raise Skip
            times, values = self.read_csv(f"{key}.csv", path)
            src = f"{key}.csv ({spec.csv})"
        m = times.size
        if m < 1:
            self.err(f"{key}.times: expected at least one waypoint")
            raise Skip
        if np.any(np.diff(times) <= 0):
            i = int(np.argmax(np.diff(times) <= 0))
            self.err(f"{key}.times: expected strictly increasing times [s], got "
                     f"{times[i]} then {times[i + 1]}")
            raise Skip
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
            raise Skip
        if kind in ("stiffness", "damping"):
            for i in range(m):
                M = np.diag(values[i]) if values.ndim == 2 else values[i]
                self.check_spd(f"{src} at t = {times[i]} s", M, kind)
        cls = P.MinimumJerk if spec.interpolation == "minimum_jerk" else P.PiecewiseLinear
        with self.library(key):  # finite rates between waypoints: the library's rule
            prof = cls(times, values) if values.ndim == 3 or kind not in ("stiffness",
                                                                          "damping") \
                else P.Diagonal(cls(times, values))
        d = {k: v for k, v in d.items() if k != "csv"}
        d["times"] = times.tolist()
        d["values"] = values.tolist()
        return prof, d

    def read_csv(self, key, path):
        try:
            text = read_text(path, key)
        except ConfigError as exc:  # recorded with the other problems of the file
            self.errors.extend(exc.errors)
            raise Skip from None
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
        if rows and not numeric_row(rows[0]):
            rows = rows[1:]
        if not rows:
            self.err(f"{key}: expected at least one data row, got none ({str(path)!r})")
            raise Skip
        if len(rows) > S.MAX_ARRAY:
            self.err(f"{key}: expected at most {S.MAX_ARRAY} rows, got {len(rows)}")
            raise Skip
        width = len(rows[0])
        data = []
        for i, r in enumerate(rows):
            if len(r) != width:
                self.err(f"{key}: expected {width} columns on every row, got {len(r)} on data "
                         f"row {i + 1}")
                raise Skip
            try:
                vals = [float(c) for c in r]
            except ValueError:
                self.err(f"{key}: expected numbers, got {short(repr(r))} on data row {i + 1}")
                raise Skip
            if not all(math.isfinite(v) and abs(v) <= S.MAX_MAGNITUDE for v in vals):
                self.err(f"{key}: expected finite numbers of magnitude <= 1e12, got "
                         f"{short(repr(r))} on data row {i + 1}")
                raise Skip
            data.append(vals)
        if width < 2:
            self.err(f"{key}: expected a time column and at least one value column, got "
                     f"{width} column")
            raise Skip
        a = np.array(data)
        return a[:, 0].copy(), a[:, 1:].copy()

    # -- robot -----------------------------------------------------------------------
    def robot(self):
        spec = self.p["robot"]
        if spec is None:
            raise Skip
        d = dump(spec)
        if (spec.name is None) == (spec.urdf is None):
            self.err("robot: expected exactly one of 'name' (a known robot) and 'urdf' (a file), "
                     "got " + ("both" if spec.name is not None else "neither"))
            raise Skip
        from .robots import build_robot

        try:
            plant, extra = build_robot(spec, self)
        except Skip:
            raise
        except MissingDependencyError as exc:
            self.err(f"robot: {exc}")
            raise Skip
        except (TvicError, ValueError, TypeError, OSError) as exc:
            self.err(f"robot: {exc}")
            raise Skip
        if not (1 <= plant.n_dof <= MAX_DOF):
            self.err(f"robot: expected 1 to {MAX_DOF} joints, got {plant.n_dof}")
            raise Skip
        d.update(extra)
        self.resolved["robot"] = d
        return plant

    def nominal(self, plant):
        spec = self.p["robot"].nominal
        from .robots import nominal_parameters

        return nominal_parameters(plant, self.p["robot"], spec, self)

    # -- controllers -----------------------------------------------------------------
    def controllers(self, plant, nominal_rho, has_damping):
        """The controllers by label, each built by the builder of its type
        (:data:`CONTROLLER_BUILDERS`), and their initial estimates."""
        specs = self.p["controllers"]
        if specs is None:
            raise Skip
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
            d = dump(s) | {"label": label}
            try:
                c, rho0 = CONTROLLER_BUILDERS[s.type](self, key, s, label, plant, pick,
                                                      has_damping)
            except Skip:
                continue
            except TvicError as exc:
                self.err(library_error(key, exc))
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
        name = info.name or safe_name(self.default_name)
        self.resolved["scenario"] = dump(info) | {"name": name, "seed": seed}
        try:
            plant = self.robot()
        except Skip:
            self.check_without_robot()  # what can be checked without the robot's dimensions
            return None
        self.n = n = plant.n_dof
        try:
            nominal_rho, plant_params = self.nominal(plant)
        except Skip:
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
                        prof = scaled(prof, self.sign)
                    d = {"sign": self.sign} | d
                built[sec] = prof
                self.resolved[sec] = d
            except Skip:
                built[sec] = None
        ctrls, rho0s = {}, {}
        try:
            ctrls, rho0s = self.controllers(plant, nominal_rho, p["damping"] is not None)
        except Skip:
            pass
        q0 = dq0 = None
        ini = p["initial"]
        if ini is not None:
            try:
                if not isinstance(ini.q, str):
                    q0 = self.vector("initial.q", ini.q, n)
            except Skip:
                pass
            try:
                dq0 = self.vector("initial.dq", ini.dq, n)
            except Skip:
                pass
            self.resolved["initial"] = dump(ini)
        self.acc_feedback = any(getattr(c, "acc_feedback", False) for c in ctrls.values())
        sim = self.simulation(plant, len(ctrls) or 1)
        windows = self.windows(sim)
        log = p["log"] or S.LogSpec()
        signals = S.SIGNALS if log.signals == "all" else tuple(dict.fromkeys(("t",) +
                                                                             tuple(log.signals)))
        self.resolved["log"] = dump(log)
        engine = self.engine(plant, sim)
        if self.errors:
            return None
        try:
            task = ImpedanceTask(built["trajectory"], built["stiffness"], built.get("damping"))
        except TvicError as exc:
            self.err(f"trajectory/stiffness: {exc}")
            return None
        load = built.get("load") or Constant(np.zeros(n))
        order = ["scenario", "robot", "controllers", "trajectory", "stiffness", "damping", "load",
                 "initial", "simulation", "chain", "plant_effects", "actuation", "log",
                 "metrics", "plant", "contact"]
        resolved = {k: self.resolved[k] for k in order if k in self.resolved}
        return dict(name=name, description=info.description, seed=seed, resolved=resolved,
                    plant=plant, task=task, load=load, controllers=ctrls, rho0=rho0s,
                    nominal_rho=nominal_rho, q0=q0, dq0=dq0, plant_params=plant_params,
                    sim=sim, windows=windows, log_signals=signals, log_every=log.every,
                    base_dir=self.base, source=source, engine=engine)

    def engine(self, plant, sim):
        """The [plant] table and the [[contact]] tables, resolved (``tvic mujoco`` builds
        the MuJoCo plant from them; tvic's own plant ignores them only when engine =
        'tvic' and there is no contact)."""
        pl = self.p.get("plant") or S.PlantSpec()
        contacts = self.p.get("contact") or []
        d = dump(pl)
        if pl != S.PlantSpec():
            self.resolved["plant"] = d
        if contacts:
            self.resolved["contact"] = [dump(c) for c in contacts]
        if pl.engine == "tvic" and (contacts or "timestep" in d):
            self.err("plant.engine: expected 'mujoco' with [[contact]] tables or a timestep "
                     "(tvic's own plant has neither), got 'tvic'")
        if pl.engine == "mujoco" and getattr(plant, "name", "") != "planar2r":
            self.err("plant.engine: 'mujoco' is available for robot.name = 'planar2r' in "
                     "scenario files (tvic.mujoco.MujocoPlant.from_urdf from Python for URDF "
                     f"arms), got robot {getattr(plant, 'name', plant)!r}")
        if pl.engine == "mujoco" and sim and sim.get("control") != "sampled":
            self.err("simulation.control: expected 'sampled' with plant.engine = 'mujoco' (the "
                     "controller runs once per control period, zero-order hold), got "
                     f"{sim.get('control')!r}")
        for i, c in enumerate(contacts):
            need = ("normal",) if c.type == "wall" else ("body", "force", "t_off")
            for k in need:
                if getattr(c, k) is None:
                    self.err(f"contact[{i}].{k}: required for type = {c.type!r}")
            wrong = ("body", "force", "t_off") if c.type == "wall" else ("normal",)
            for k in wrong:
                if getattr(c, k) is not None:
                    self.err(f"contact[{i}].{k}: not a key of type = {c.type!r}")
        return {"plant": d, "contact": [dump(c) for c in contacts]}

    def chain(self, s):
        """The ``[[chain]]`` tables as a :class:`tvic.simulation.Chain` (errors by key)."""
        from ..simulation.chain import Chain

        specs = self.p.get("chain") or []
        if not specs:
            return None
        self.resolved["chain"] = [dict(x) for x in specs]
        try:
            chain = Chain.from_specs(specs)
        except TvicError as exc:
            self.err(str(exc) if str(getattr(exc, "name", "")).startswith("chain")
                     else f"chain: {exc}")
            return None
        if chain.needs_ticks and s.control != "sampled":
            self.err("simulation.control: expected 'sampled' with chain elements other than "
                     f"saturation, got {s.control!r}")
        return chain

    def actuation_limits(self, plant, chain, s):
        """The robot's effort limits as a saturation element, by default, when the chain
        has none (``[actuation] effort_limits = false`` switches it off)."""
        from ..simulation.chain import Chain, Saturation

        act = self.p.get("actuation") or S.ActuationSpec()
        self.resolved["actuation"] = dump(act)
        if not act.effort_limits or (chain is not None and chain.get("saturation")):
            return chain
        if s.control == "continuous" and getattr(self, "acc_feedback", False):
            # an acceleration-feedback law's algebraic loop cannot be clipped (simulate
            # refuses it): the limits are then not applied (the run's meta lists its chain)
            return chain
        f = getattr(plant, "effort_limits", None)
        try:
            lim = np.asarray(f() if callable(f) else f, dtype=float) if f is not None else None
        except Exception:  # noqa: BLE001 - a model without limits
            lim = None
        if lim is None or lim.shape != (plant.n_dof,) or not np.all(np.isfinite(lim) & (lim > 0)):
            return chain
        els = tuple(chain.elements) if chain is not None else ()
        return Chain(els + (Saturation(lim),))

    def plant_effects(self, plant):
        """The ``[plant_effects]`` table as a :class:`tvic.simulation.PlantEffects`."""
        from ..simulation.effects import PlantEffects

        spec = self.p.get("plant_effects")
        if spec is None:
            return None
        n = plant.n_dof
        d = dump(spec)
        try:
            fc = self.vector("plant_effects.coulomb", spec.coulomb, n, nonneg=True)
            fv = self.vector("plant_effects.viscous", spec.viscous, n, nonneg=True)
            dist = None
            if spec.disturbance is not None:
                dist, dd = self.profile("plant_effects.disturbance", spec.disturbance, "vector")
                d["disturbance"] = dd
        except Skip:
            return None
        self.resolved["plant_effects"] = d
        try:
            return PlantEffects(coulomb=fc, viscous=fv, coulomb_velocity=spec.coulomb_velocity,
                                disturbance=dist)
        except TvicError as exc:
            self.err(f"plant_effects: {exc}")
            return None

    def simulation(self, plant, n_ctrl):
        s = self.p["simulation"]
        if s is None:
            return {}
        if "simulation" in self.lenient:  # its errors are reported; the horizon is known
            return {"horizon": s.horizon}
        self.resolved["simulation"] = dump(s)
        try:
            n_steps = V.whole_steps(s.horizon, s.dt)
        except TvicError as exc:
            self.err(f"simulation.horizon: expected a whole number of steps dt = {s.dt} s, "
                     f"got horizon = {s.horizon} s ({exc.expected})")
            return {}
        if s.control == "continuous" and s.control_period is not None:
            self.err("simulation.control_period: expected no control_period with "
                     f"control = 'continuous' (use control = 'sampled'), got {s.control_period}")
        if s.control_period is not None and not s.control_period <= s.horizon:
            self.err(f"simulation.control_period: expected a period <= horizon = {s.horizon} "
                     f"[s], got {s.control_period}")
        elif s.control_period is not None:
            k = round(s.control_period / s.dt)
            if k < 1 or abs(k * s.dt - s.control_period) > 1e-9 * s.control_period:
                self.err(f"simulation.control_period: expected a whole multiple of dt = {s.dt} "
                         f"s, got {s.control_period}")
        if s.method == "scipy" and s.control != "continuous":
            self.err("simulation.method: expected 'rk4' with control = 'sampled', got 'scipy'")
        n, p = plant.n_dof, plant.n_params
        per_sample = 8 * (8 * n + p + 3 + 2 * n * n)
        total = (n_steps + 1) * per_sample * n_ctrl
        if total > MAX_LOG_BYTES:
            self.err(f"simulation.horizon: {n_steps} steps of dt = {s.dt} s would log "
                     f"{total / 1e9:.3g} GB for {n_ctrl} controller(s); expected at most "
                     f"{MAX_LOG_BYTES / 1e9:.3g} GB (shorten the horizon or enlarge dt)")
        sim = {"horizon": s.horizon, "dt": s.dt, "control": s.control,
               "control_period": s.control_period, "method": s.method}
        chain = self.chain(s)
        chain = self.actuation_limits(plant, chain, s)
        if chain is not None and not chain.empty:
            sim["chain"] = chain
        effects = self.plant_effects(plant)
        if effects is not None:
            sim["effects"] = effects
        if s.method == "scipy":
            sim.update(rtol=s.rtol, atol=s.atol)
        if s.specialize:
            sim["specialize"] = True
        return sim

    def check_without_robot(self):
        """The checks that need no robot dimensions, so that a file with a broken [robot] still
        gets one report: the metric windows against the horizon, the switching times of step
        loads and profiles, and the CSV files of waypoints."""
        from .. import profiles as P

        s = self.p["simulation"]
        if s is not None:
            self.windows({"horizon": s.horizon})

        def scan(key, spec, depth=0):
            if spec is None or depth > S.MAX_DEPTH:
                return
            try:
                if spec.shape == "step":
                    with self.library(key):
                        P.Step([0.0], spec.t_on, np.inf if spec.t_off is None else spec.t_off)
                elif spec.shape == "waypoints" and spec.csv is not None:
                    path = self.relative_path(f"{key}.csv", spec.csv, allow_absolute=False)
                    if path is not None:
                        self.read_csv(f"{key}.csv", path)
                elif spec.shape == "piecewise":
                    for i, piece in enumerate(spec.pieces):
                        scan(f"{key}.pieces[{i}]", piece, depth + 1)
            except Skip:
                pass

        for sec in ("trajectory", "stiffness", "damping", "load"):
            scan(sec, self.p[sec])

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
        self.resolved["metrics"] = dump(m)
        return out



# --- one builder per profile spec (the shape registry) ----------------------------------

def _is_matrix(kind) -> bool:
    return kind in ("stiffness", "damping")


def build_paper(b, key, spec, kind, depth):
    """shape = "paper": K(t) of Table 2, q_d(t) of (39), tau_e(t) of (40) with the load sign."""
    from .. import paper

    if b.n != 2:
        b.err(f"{key}: shape 'paper' needs a 2-joint robot, got {b.n} joints")
        raise Skip
    table = {"stiffness": paper.paper_stiffness, "vector": paper.paper_trajectory,
             "load": lambda: paper.paper_load(float(b.sign))}
    if kind not in table:
        b.err(f"{key}: shape 'paper' is defined for stiffness, trajectory and load only (the "
              f"paper's damping is (32), set by the controller)")
        raise Skip
    return table[kind](), dump(spec)


def build_constant(b, key, spec, kind, depth):
    from .. import profiles as P

    v = b.matrix(key + ".value", spec.value, b.n, spd=False) if _is_matrix(kind) else \
        b.vector(key + ".value", spec.value, b.n)
    b.check_spd(key + ".value", v, kind)
    with b.library(key):
        return P.Constant(v), dump(spec)


def build_sinusoid(b, key, spec, kind, depth):
    from .. import profiles as P

    n = b.n
    if (spec.omega is None) == (spec.frequency is None):
        b.err(f"{key}: expected exactly one of 'omega' [rad/s] and 'frequency' [Hz]")
        raise Skip
    off = b.vector(key + ".offset", spec.offset, n)
    amp = b.vector(key + ".amplitude", spec.amplitude, n)
    om = b.vector(key + ".omega", spec.omega, n) if spec.omega is not None else \
        2.0 * np.pi * b.vector(key + ".frequency", spec.frequency, n)
    ph = b.vector(key + ".phase", spec.phase, n)
    if _is_matrix(kind):
        low = off - np.abs(amp)
        if not np.all(low > 0):
            j = int(np.argmin(low))
            b.err(f"{key}: expected offset - |amplitude| > 0 on every diagonal entry ({kind} "
                  f"positive definite at all t), got {low[j]:.6g} on entry {j}")
            raise Skip
    with b.library(key):
        prof = P.Sinusoid(off, amp, om, ph)
        return (P.Diagonal(prof) if _is_matrix(kind) else prof), dump(spec)


def build_step(b, key, spec, kind, depth):
    from .. import profiles as P

    v = b.vector(key + ".value", spec.value, b.n)
    if _is_matrix(kind):
        b.err(f"{key}: shape 'step' is zero outside its window, and {kind} must be positive "
              f"definite at all t (use 'piecewise' of constants)")
        raise Skip
    with b.library(key):  # t_off > t_on is the library's rule
        return P.Step(v, spec.t_on, np.inf if spec.t_off is None else spec.t_off), dump(spec)


def build_waypoints(b, key, spec, kind, depth):
    return b.waypoints(key, spec, kind, dump(spec))


def build_piecewise(b, key, spec, kind, depth):
    from .. import profiles as P

    built, dumps, ok = [], [], True
    for i, piece in enumerate(spec.pieces):
        try:
            pr, pd = b.profile(f"{key}.pieces[{i}]", piece, kind, depth + 1)
            built.append(pr)
            dumps.append(pd)
        except Skip:
            ok = False
    if not ok:
        raise Skip
    with b.library(key):  # ends increasing, one fewer than pieces: the library's rules
        return P.Piecewise(tuple(spec.ends), tuple(built)), dump(spec) | {"pieces": dumps}


#: The builder of each profile shape of :data:`tvic.scenario.schema.PROFILE_SPECS`.
PROFILE_BUILDERS = {"paper": build_paper, "constant": build_constant,
                    "sinusoid": build_sinusoid, "step": build_step,
                    "waypoints": build_waypoints, "piecewise": build_piecewise}


# --- one builder per controller spec (the type registry) --------------------------------
# Each returns (controller, rho_hat(0) or None); ``pick`` maps "true", "nominal" and "zero"
# to parameter vectors. The constructors validate their arguments; their ValidationErrors
# are mapped to the controller's key path by the caller.

def build_mrac(b, key, s, label, plant, pick, has_damping):
    from ..controllers import MRAC

    p = plant.n_params
    G = float(s.Gamma) if np.ndim(s.Gamma) == 0 else \
        b.matrix(f"{key}.Gamma", s.Gamma, p, what="Gamma matrix")
    if s.adaptation.projection == "physical" and np.ndim(G) == 0 and p % 10 == 0:
        from ..controllers import Adaptation

        G = Adaptation.physical_gamma(plant, G)   # a number c: blockdiag(c G)
    if isinstance(s.rho0, str):
        rho0 = None if s.rho0 == "zero" else pick[s.rho0].copy()
    else:
        rho0 = b.vector(f"{key}.rho0", s.rho0, p)
    gain = {"true": pick["true"], "nominal": pick["nominal"], "estimate": None}[s.gain_model]
    ad = adaptation_from_spec(b, f"{key}.adaptation", s.adaptation, p, pick)
    return MRAC(plant, gamma=s.gamma, Gamma=G, gain_rho=gain,
                include_lambda_dot=s.include_lambda_dot,
                force_compensation=s.force_compensation, adapt=s.adapt,
                mass_floor=s.mass_floor, adaptation=ad, soft_start=s.soft_start,
                name=label), rho0


def adaptation_from_spec(b, key, a, p, pick):
    """The :class:`tvic.controllers.Adaptation` of an ``[controllers.adaptation]`` table."""
    from ..controllers import Adaptation

    lo = b.vector(f"{key}.lower", a.lower, p) if a.lower is not None else None
    hi = b.vector(f"{key}.upper", a.upper, p) if a.upper is not None else None
    if isinstance(a.center, str):
        center = None if a.center == "zero" else pick[a.center].copy()
    else:
        center = b.vector(f"{key}.center", a.center, p)
    if a.projection == "box" and (lo is None or hi is None):
        b.err(f"{key}: expected lower and upper with projection = 'box'")
        raise Skip
    try:
        return Adaptation(projection=a.projection, lower=lo, upper=hi, sigma=a.sigma,
                          e_mod=a.e_mod, dead_zone=a.dead_zone, center=center, step=a.step,
                          eps=a.eps)
    except TvicError as exc:
        b.err(f"{key}: {exc}")
        raise Skip from None


def build_comparison(b, key, s, label, plant, pick, has_damping):
    from ..controllers import comparison_controller

    c = comparison_controller(plant, gamma=s.gamma, damping_rho=pick[s.damping_model],
                              model_rho=pick[s.law_model], alpha=s.alpha)
    return renamed(c, label), None


def build_model_based(b, key, s, label, plant, pick, has_damping):
    from ..controllers import ModelBased

    if s.damping_gamma is None and not has_damping:
        b.err(f"{key}: a model_based controller needs a [damping] profile D(t) or "
              f"damping_gamma")
        raise Skip
    H = None if isinstance(s.H, str) else b.matrix(f"{key}.H", s.H, b.n,
                                                   what="target inertia H")
    return ModelBased(plant, model_rho=pick[s.model], H=H, damping_gamma=s.damping_gamma,
                      damping_rho=pick[s.model] if s.damping_gamma is not None else None,
                      alpha=s.alpha, name=label), None


#: The builder of each controller type of :data:`tvic.scenario.schema.CONTROLLER_SPECS`.
CONTROLLER_BUILDERS = {"mrac": build_mrac, "comparison": build_comparison,
                       "model_based": build_model_based}

def numeric_row(row) -> bool:
    try:
        [float(c) for c in row]
        return True
    except ValueError:
        return False


def safe_name(stem: str) -> str:
    import re

    s = re.sub(r"[^A-Za-z0-9_.-]", "_", stem)[:40]
    return s if s and s[0].isalpha() else ("s" + s)[:40]


def mat(a) -> str:
    a = np.asarray(a)
    if a.size <= 9:
        return np.array2string(a, precision=4, separator=", ").replace("\n", "")
    return f"a matrix of shape {a.shape}"


def renamed(ctrl, label):
    import dataclasses

    return dataclasses.replace(ctrl, name=label)


def scaled(prof, factor):
    """``factor * prof`` (a load sign) as a Profile with the scaled signal."""
    return ScaledProfile(prof, float(factor))


class ScaledProfile(Profile):
    """``factor * base`` for a profile ``base`` (exact: the signal's coefficients scaled)."""

    def __init__(self, base, factor: float):
        self.base, self.factor = base, float(factor)

    def _build_signal(self):
        s = self.base.signal
        sins = s.sins.copy()
        sins[..., 0] *= self.factor
        return type(s)(s.breaks, s.origins, np.ascontiguousarray(s.poly * self.factor),
                       np.ascontiguousarray(sins), s.shape)
