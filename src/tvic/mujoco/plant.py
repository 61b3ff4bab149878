r"""The MuJoCo plant and the closed loop around it.

:class:`MujocoPlant` is the constant part (the MJCF text, its compiled ``MjModel``, the
tvic model of the same arm for the controller and the drawings); :func:`simulate_mujoco`
makes the mutable ``MjData`` of one run and steps it.

The time grid and the conventions (the same as tvic's sampled control, SPEC section 6):

- MuJoCo's step ``h`` (``timestep``) is the grid ``t_k = k h``; ``d.time`` is set to
  ``t_k`` before every step (never accumulated).
- Control ticks at ``t_k``, ``k`` a multiple of ``hold = T / h``: the compiled controller
  (:class:`tvic.simulation.ControlStepper`) sees MuJoCo's ``(qpos, qvel)`` at ``t_k`` and the
  task at ``t_k`` (a piecewise task is evaluated as written at that instant: ``t <= 6`` s
  is the first piece of (39)); its torque is held until the next tick (zero-order hold) and
  applied as ``qfrc_applied``.
- The external torque ``tau_e`` is held over each step at its value at mid-step
  ``t_k + h/2``: a load that switches at a breakpoint on the grid (the paper's 10 and 14 s)
  then acts over exactly the steps inside its interval. tvic's own RK4 evaluates it at the
  stage times ``t_k, t_k + h/2, t_k + h`` instead, so on the step that starts at a
  breakpoint the two plants see different impulses (the difference is 1/6 of the step's
  impulse, see docs/mujoco.md).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import _validate as V
from ..errors import NumericalError, ValidationError
from ._import import require_mujoco
from .mjcf import Push, planar2r_mjcf

__all__ = ["MujocoPlant", "simulate_mujoco", "INTEGRATORS", "CONTACT_FIELDS"]

#: tvic's names of MuJoCo's integrators.
INTEGRATORS = {"rk4": "RK4", "euler": "Euler", "implicit": "implicit",
               "implicitfast": "implicitfast"}

#: Contact signals a MuJoCo run adds to the log: (name, unit, description).
CONTACT_FIELDS = (
    ("f_contact", "N", "normal contact force on the arm, per wall (sum over its contacts; "
                       "from mj_contactForce)"),
    ("penetration", "m", "largest penetration of the tip into each wall (-dist; 0 without "
                         "contact)"),
    ("tau_contact", "Nm", "joint torque of the constraint forces (MuJoCo's qfrc_constraint)"),
    ("tau_push", "Nm", "joint torque of the pushes (J^T F at the push points)"),
    ("x_tip", "m", "tip position (MuJoCo's tip site, world frame)"),
)


class MujocoPlant:
    """An arm simulated by MuJoCo (constant: shared by every run).

    Parameters
    ----------
    xml : str
        MJCF (or URDF) text MuJoCo compiles.
    model : tvic ManipulatorModel
        The same arm in tvic (the controller's model, forward kinematics for drawings).
    walls : sequence of Wall
        The walls written into ``xml`` (body ``wall<i>``), in order.
    tip : str or None
        The site whose position is logged as ``x_tip`` (the 2R: ``"tip"``).
    tip_geom : str or None
        The geom whose contacts with the walls are measured.
    source : str
        Where the model came from (for the result's metadata).
    """

    def __init__(self, xml: str, model, *, walls=(), tip: str | None = None,
                 tip_geom: str | None = None, source: str = "mjcf"):
        self.xml = str(xml)
        self.model = model
        self.walls = tuple(walls)
        self.tip = tip
        self.tip_geom = tip_geom
        self.source = source
        mj = require_mujoco()
        try:
            self._m = mj.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            raise ValidationError("xml", "an MJCF/URDF text MuJoCo compiles", str(exc)) from None
        if self._m.nv != model.n_dof or self._m.nq != model.n_dof:
            raise ValidationError("model", f"{self._m.nv} joints (MuJoCo's model)",
                                  model.n_dof)
        self._wall_geoms = [mj.mj_name2id(self._m, mj.mjtObj.mjOBJ_GEOM, f"wall{i}")
                            for i in range(len(self.walls))]
        self._wall_mocap = [int(self._m.body_mocapid[mj.mj_name2id(
            self._m, mj.mjtObj.mjOBJ_BODY, f"wall{i}")]) for i in range(len(self.walls))]
        self._tip_geom = (mj.mj_name2id(self._m, mj.mjtObj.mjOBJ_GEOM, tip_geom)
                          if tip_geom else -1)
        self._tip_site = mj.mj_name2id(self._m, mj.mjtObj.mjOBJ_SITE, tip) if tip else -1

    # -- construction ----------------------------------------------------------------
    @classmethod
    def planar2r(cls, model=None, *, timestep: float = 1e-3, integrator: str = "rk4",
                 walls=(), tip_radius: float = 0.02) -> "MujocoPlant":
        """The paper's 2R (:func:`tvic.mujoco.planar2r_mjcf`), Table 1 by default."""
        from ..models import Planar2R

        model = Planar2R.paper() if model is None else model
        integ = _integrator(integrator)
        xml = planar2r_mjcf(model, timestep=timestep, integrator=integ, walls=walls,
                            tip_radius=tip_radius)
        return cls(xml, model, walls=walls, tip="tip", tip_geom="tip", source="planar2r MJCF")

    @classmethod
    def from_urdf(cls, urdf, model, *, timestep: float = 1e-3,
                  integrator: str = "rk4") -> "MujocoPlant":
        """An arm from its URDF, compiled by MuJoCo (visual and collision meshes dropped:
        the free-space dynamics only), its joints matched by name with ``model``'s (a
        :class:`tvic.models.PinocchioModel` of the same file, with the same locked joints).
        Joint damping, friction and armature are zeroed; gravity is the tvic model's."""
        import xml.etree.ElementTree as ET

        text = Path(urdf).read_text() if not str(urdf).lstrip().startswith("<") else str(urdf)
        root = ET.fromstring(text)
        for link in root.iter("link"):
            for tag in ("visual", "collision"):
                for el in link.findall(tag):
                    link.remove(el)
        locked = set()
        keep = set(model.joint_names)
        for j in root.findall("joint"):
            if j.get("type") in ("revolute", "continuous", "prismatic") and j.get("name") not in keep:
                j.set("type", "fixed")  # locked joints (at their neutral position, 0)
                locked.add(j.get("name"))
            for el in list(j):
                if el.tag in ("dynamics", "mimic", "safety_controller", "calibration"):
                    j.remove(el)
        mj = require_mujoco()
        try:
            m = mj.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
        except ValueError as exc:
            raise ValidationError("urdf", "a URDF MuJoCo compiles", str(exc)) from None
        m.opt.timestep = V.scalar("timestep", timestep, positive=True)
        m.opt.integrator = getattr(mj.mjtIntegrator, "mjINT_" + _integrator(integrator).upper())
        g = getattr(model, "gravity_vector", np.zeros(3))
        m.opt.gravity[:] = g() if callable(g) else g
        m.dof_damping[:] = 0.0
        m.dof_armature[:] = 0.0
        m.dof_frictionloss[:] = 0.0
        m.jnt_limited[:] = 0
        m.opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
        names = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
        if names != list(model.joint_names):
            raise ValidationError("model", f"joints {names} in MuJoCo's order",
                                  list(model.joint_names))
        plant = cls.__new__(cls)
        plant.xml, plant.model, plant.walls, plant.tip, plant.tip_geom = text, model, (), None, None
        plant.source = f"URDF {urdf if len(str(urdf)) < 200 else '(text)'} compiled by MuJoCo"
        plant._m, plant._wall_geoms, plant._wall_mocap = m, [], []
        plant._tip_geom = plant._tip_site = -1
        return plant

    # -- the constant model ------------------------------------------------------------
    @property
    def mj_model(self):
        """MuJoCo's ``MjModel`` (treat as constant; runs make their own ``MjData``)."""
        return self._m

    @property
    def timestep(self) -> float:
        return float(self._m.opt.timestep)

    @property
    def integrator(self) -> str:
        mj = require_mujoco()
        return mj.mjtIntegrator(self._m.opt.integrator).name.removeprefix("mjINT_")

    @property
    def n_dof(self) -> int:
        return int(self._m.nv)

    def new_data(self):
        return require_mujoco().MjData(self._m)

    def mass_matrix(self, q) -> np.ndarray:
        """MuJoCo's joint-space inertia at ``q`` (``mj_fullM``), shape (n, n) [kg m^2]."""
        mj = require_mujoco()
        d = self.new_data()
        d.qpos[:] = V.array("q", q, (self.n_dof,))
        mj.mj_forward(self._m, d)
        M = np.zeros((self.n_dof, self.n_dof))
        _full_inertia(mj, self._m, d, M)
        return M

    def bias(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """``(C(q, dq) dq, N(q))`` from MuJoCo: ``qfrc_bias`` at ``(q, dq)`` minus
        ``qfrc_bias`` at ``(q, 0)`` (the gravity term), shape (n,) each [Nm]."""
        mj = require_mujoco()
        d = self.new_data()
        d.qpos[:] = V.array("q", q, (self.n_dof,))
        mj.mj_forward(self._m, d)
        N = d.qfrc_bias.copy()
        d.qvel[:] = V.array("dq", dq, (self.n_dof,))
        mj.mj_forward(self._m, d)
        return d.qfrc_bias - N, N


def _full_inertia(mj, m, d, out):
    """``mj_fullM`` across MuJoCo's signatures (3.x: ``(m, dst, qM)``; 4.x: ``(m, d, dst)``)."""
    try:
        mj.mj_fullM(m, d, out)
    except TypeError:
        mj.mj_fullM(m, out, d.qM)


def _integrator(name):
    key = str(name).lower()
    if key not in INTEGRATORS:
        raise ValidationError("integrator", f"one of {list(INTEGRATORS)}", name)
    return INTEGRATORS[key]


def simulate_mujoco(plant: MujocoPlant, controller, task, load=None, *, horizon: float,
                    control_period: float | None = None, q0=None, dq0=None, rho0=None,
                    chain=None, pushes=(), log_every: int = 1, progress=None,
                    compiled: bool = True):
    r"""The closed loop on MuJoCo: the compiled controller at every control tick (zero-order
    hold), MuJoCo's integrator in between.

    Parameters
    ----------
    plant : MujocoPlant
    controller : tvic Controller
        Its model must have ``plant.n_dof`` joints (it need not be the true one).
    task : ImpedanceTask
    load : Profile, shape (n,), optional
        External joint torque tau_e(t) [Nm] (applied to MuJoCo and, for law (36), measured
        by the controller), held over each step at mid-step.
    horizon : float
        [s], a whole number of MuJoCo steps.
    control_period : float, optional
        T [s], a whole multiple of the timestep (default: the timestep).
    q0, dq0 : array (n,), optional
        Default ``q_d(0)``, 0.
    rho0 : array, optional
        Initial controller state.
    chain : tvic.simulation.Chain, optional
    pushes : sequence of Push
    log_every : int
    compiled : bool
        Without walls and pushes, run the loop compiled (:mod:`tvic.mujoco._loop`: the
        controller ticks and MuJoCo's ``mj_step`` in one compiled loop, the same trajectory
        as the Python loop); False forces the Python loop. Runs with walls or pushes always
        use the Python loop (contact measurement and ``mj_applyFT`` go through the bindings).

    Returns
    -------
    SimulationResult
        Signals ``t, q, dq, q_d, dq_d, e, de, tau_cmd, tau_a, tau_e, rho_hat, K`` on the
        grid ``t_k = k h log_every`` (``tau_a`` the held torque, ``tau_e`` the mid-step load
        of the step from ``t_k``), plus :data:`CONTACT_FIELDS`; ``meta`` states MuJoCo's
        integrator, timestep and version and the conventions.
    """
    from ..profiles import Constant, as_profile
    from ..simulation import ControlStepper, SimulationResult

    mj = require_mujoco()
    if not isinstance(plant, MujocoPlant):
        raise ValidationError("plant", "a tvic.mujoco.MujocoPlant", plant)
    n = plant.n_dof
    if controller.model.n_dof != n:
        raise ValidationError("controller.model", f"{n} joints (the MuJoCo plant's)",
                              controller.model.n_dof)
    if task.n_dof != n:
        raise ValidationError("task", f"{n} joints (the plant's)", task.n_dof)
    h = plant.timestep
    horizon = V.scalar("horizon", horizon, positive=True)
    n_steps = V.whole_steps(horizon, h)
    hold = 1
    if control_period is not None:
        cp = V.scalar("control_period", control_period, positive=True)
        hold = round(cp / h)
        if hold < 1 or abs(hold * h - cp) > 1e-9 * cp:
            raise ValidationError("control_period", f"a whole multiple of the timestep {h} s",
                                  control_period)
    log_every = V.positive_int("log_every", log_every)
    pushes = tuple(pushes)
    for p in pushes:
        if not isinstance(p, Push):
            raise ValidationError("pushes", "tvic.mujoco.Push items", p)
    push_bodies = [mj.mj_name2id(plant.mj_model, mj.mjtObj.mjOBJ_BODY, p.body) for p in pushes]
    for p, b in zip(pushes, push_bodies):
        if b < 0:
            raise ValidationError("push.body", "a body of the MuJoCo model", p.body)
    load_p = Constant(np.zeros(n)) if load is None else as_profile("load", load, (n,))
    ref0 = task.reference(0.0)
    q0 = ref0.qd.copy() if q0 is None else V.array("q0", q0, (n,))
    dq0 = np.zeros(n) if dq0 is None else V.array("dq0", dq0, (n,))
    stepper = ControlStepper(controller, task, hold * h, chain=chain, load=load_p, rho0=rho0)
    acc = bool(getattr(controller, "acc_feedback", False))

    m = plant.mj_model
    d = plant.new_data()
    d.qpos[:] = q0
    d.qvel[:] = dq0
    walls = plant.walls
    n_w = len(walls)
    contact = n_w > 0
    far = [w.center + np.array([0.0, 0.0, 100.0]) for w in walls]
    for i, w in enumerate(walls):
        d.mocap_pos[plant._wall_mocap[i]] = w.center if w.t_on == 0 else far[i]
    n_rows = n_steps // log_every + 1
    p = controller.n_state
    z = np.zeros
    L = {"t": np.arange(n_rows) * (h * log_every), "q": z((n_rows, n)), "dq": z((n_rows, n)),
         "q_d": z((n_rows, n)), "dq_d": z((n_rows, n)), "tau_cmd": z((n_rows, n)),
         "tau_a": z((n_rows, n)), "tau_e": z((n_rows, n)), "rho_hat": z((n_rows, p)),
         "K": z((n_rows, n, n)), "f_contact": z((n_rows, n_w)), "penetration": z((n_rows, n_w)),
         "tau_contact": z((n_rows, n)), "tau_push": z((n_rows, n)), "x_tip": z((n_rows, 3))}
    f6 = np.zeros(6)
    tau = np.zeros(n)
    tpush = np.zeros(n)
    status, message, kept = "ok", "", n_rows
    bound_q = 1e3
    wall_on = [w.t_on == 0 for w in walls]
    warn, bad = d.warning, int(mj.mjtWarning.mjWARN_BADQACC)
    # MuJoCo's warnings go to the result's message instead of MUJOCO_LOG.TXT in the
    # current folder (the hook is MuJoCo's global one; restored after the run)
    mj_warnings: list = []
    prev_hook = mj.get_mju_user_warning()
    mj.set_mju_user_warning(lambda msg: mj_warnings.append(str(msg).strip()))
    fast = not walls and not pushes and compiled
    try:
        if fast:
            status, message, kept = _run_compiled(
                plant, m, d, stepper, load_p, L, n_steps, hold, log_every, h, bound_q, acc,
                bad, progress)
        for k in range(n_steps + 1 if not fast else 0):
            t = k * h
            d.time = t
            for i, w in enumerate(walls):
                if not wall_on[i] and t >= w.t_on:
                    d.mocap_pos[plant._wall_mocap[i]] = w.center
                    wall_on[i] = True
            if k % hold == 0:
                try:
                    tau = stepper.tick(t, d.qpos, d.qvel, d.qacc if acc else None)
                except (NumericalError, ValidationError) as exc:
                    status, message, kept = "diverged", f"t = {t:.6g} s: {exc}", k // log_every
                    break
            tm = t + 0.5 * h
            te = load_p(tm)
            d.qfrc_applied[:] = tau + te
            tpush[:] = 0.0
            if pushes:
                d.xfrc_applied[:] = 0.0
                for p_, b in zip(pushes, push_bodies):
                    if p_.active(tm):
                        before = d.qfrc_applied.copy()
                        mj.mj_applyFT(m, d, p_.force, np.zeros(3),
                                      d.xpos[b] + d.xmat[b].reshape(3, 3) @ p_.point, b,
                                      d.qfrc_applied)
                        tpush += d.qfrc_applied - before
            if contact or k % log_every == 0:
                mj.mj_forward(m, d)  # contacts and sites at this state (and qacc for the log)
            if k % log_every == 0:
                r = k // log_every
                L["q"][r] = d.qpos
                L["dq"][r] = d.qvel
                ref = stepper.reference
                L["q_d"][r], L["dq_d"][r], L["K"][r] = ref.qd, ref.dqd, ref.K
                L["tau_cmd"][r] = stepper.torque_command
                L["tau_a"][r] = tau
                L["tau_e"][r] = te
                L["rho_hat"][r] = stepper.state
                L["tau_push"][r] = tpush
                if plant._tip_site >= 0:
                    L["x_tip"][r] = d.site_xpos[plant._tip_site]
                if contact:
                    L["tau_contact"][r] = d.qfrc_constraint
                    for c in range(d.ncon):
                        con = d.contact[c]
                        for i, g in enumerate(plant._wall_geoms):
                            if g in (con.geom1, con.geom2):
                                mj.mj_contactForce(m, d, c, f6)
                                L["f_contact"][r, i] += f6[0]
                                L["penetration"][r, i] = max(L["penetration"][r, i], -con.dist)
            if progress is not None and k % 1000 == 0:
                progress(k, n_steps)
            if k == n_steps:
                break
            mj.mj_step(m, d)
            # MuJoCo resets the state when its acceleration is not finite: its warning
            # counter, not the (reset) state, tells
            if (warn[bad].number > 0 or
                    not (math.isfinite(sum(d.qpos.tolist()))
                         and math.isfinite(sum(d.qvel.tolist()))
                         and max(abs(d.qpos).max(), 0.0) <= bound_q)):
                status = "diverged"
                message = (f"diverged at step {k + 1} (t = {(k + 1) * h:.6g} s): MuJoCo's "
                           "acceleration or state is not finite, or |q| > 1e3 rad")
                kept = k // log_every + 1
                break
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted; the computed part is kept"
        kept = max(1, k // log_every)
    finally:
        mj.set_mju_user_warning(prev_hook)
    if mj_warnings and status == "diverged":
        message += f" (MuJoCo: {mj_warnings[0]})"
    if fast and status == "ok":
        d.time = n_steps * h
    sig = {k_: v[:kept] for k_, v in L.items()}
    sig["e"] = sig["q"] - sig["q_d"]
    sig["de"] = sig["dq"] - sig["dq_d"]
    mjv = mj.__version__
    meta = {
        "plant": plant.model.name, "plant_engine": "mujoco", "mujoco_version": mjv,
        "mujoco_source": plant.source, "integrator": plant.integrator, "timestep": h,
        "controller": controller.name, "n_dof": n, "dt": h, "horizon": n_steps * h,
        "n_steps": n_steps, "control": "sampled", "control_period": hold * h,
        "log_every": log_every, "joint_names": list(plant.model.joint_names),
        "parameter_names": list(plant.model.parameter_names),
        "conventions": {
            "grid": "t_k = k * timestep; d.time set to t_k before each mj_step",
            "control": "ControlStepper.tick at t_k for k % hold == 0 on MuJoCo's (qpos, qvel);"
                       " zero-order hold; task evaluated at t_k as written",
            "load": "tau_e held over [t_k, t_k+1) at its value at t_k + timestep/2",
        },
        "walls": [{"name": w.name, "point": w.point.tolist(), "normal": w.normal.tolist(),
                   "t_on": w.t_on, "solref": list(w.solref), "solimp": list(w.solimp),
                   "friction": w.friction} for w in walls],
        "pushes": [{"body": p_.body, "force": p_.force.tolist(), "point": p_.point.tolist(),
                    "t_on": p_.t_on, "t_off": p_.t_off} for p_ in pushes],
        "chain_counters": stepper.counters,
        "mujoco_warnings": mj_warnings[:20],
        "loop": "compiled" if fast else "python",
    }
    return SimulationResult(sig, status, message, meta)


def _run_compiled(plant, m, d, stepper, load_p, L, n_steps, hold, log_every, h, bound_q, acc,
                  bad, progress):
    """The loop of :func:`simulate_mujoco` without walls or pushes, compiled
    (:mod:`tvic.mujoco._loop`), in chunks (progress and Ctrl-C between them). Returns
    ``(status, message, rows kept)``."""
    import time as _time

    from ..simulation import engine as E
    from ..simulation import failure_message
    from . import _loop

    step, forward, kinematics = _loop.mujoco_functions()
    T, g, Cm, ctl, S, cc, cs = stepper.compiled_records()
    n = plant.n_dof
    load = load_p.signal.arrays()
    te, d1, d2, tau, zero = (np.zeros(n) for _ in range(5))
    warn = d.warning.number
    site = d.site_xpos if plant._tip_site >= 0 else np.zeros((1, 3))
    args = (step, forward, kinematics, m._address, d._address, d.qpos, d.qvel, d.qacc, d.qfrc_applied,
            warn, bad, site, plant._tip_site, T, g, Cm, ctl, S, cc, cs, load, te, d1, d2)
    logs = (L["q"], L["dq"], L["q_d"], L["dq_d"], L["tau_cmd"], L["tau_a"], L["tau_e"],
            L["rho_hat"], L["K"], L["x_tip"])
    k, chunk, total = 0, 1000, n_steps + 1
    try:
        while k < total:
            k1 = min(total, k + chunk)
            t0 = _time.perf_counter()
            st, k_stop = _loop.run(*args, k, k1, n_steps, hold, log_every, h, stepper.period,
                                   bound_q, acc, zero, tau, *logs)
            el = _time.perf_counter() - t0
            if st != E.OK:
                break
            k = k1
            if progress is not None:
                progress(min(k, n_steps), n_steps)
            chunk = int(min(max(chunk * 0.1 / max(el, 1e-6), 256), 1 << 20))
    except KeyboardInterrupt:
        return "interrupted", "interrupted; the computed part is kept", max(1, (k - 1) // log_every + 1)
    if st == E.OK:
        return "ok", "", n_steps // log_every + 1
    if st in (_loop.DIVERGED_STATE, _loop.MUJOCO_WARNING):
        return ("diverged", f"diverged at step {k_stop} (t = {k_stop * h:.6g} s): MuJoCo's "
                "acceleration or state is not finite, or |q| > 1e3 rad",
                (k_stop - 1) // log_every + 1)
    # the controller or the chain stopped at the tick of step k_stop (rows before it kept)
    S.info[0], S.info[1] = st, 0
    msg = failure_message(S, 0.0, stepper.cl.plant, stepper.cl.controller)
    return "diverged", f"t = {k_stop * h:.6g} s: {msg}", (k_stop + log_every - 1) // log_every
