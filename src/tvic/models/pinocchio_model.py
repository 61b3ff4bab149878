r"""Any fixed-base serial (or tree) manipulator from a URDF, with Pinocchio's dynamics.

The model is the plant (1), :math:`M(q)\ddot q + C(q,\dot q)\dot q + N(q) - \tau_e = \tau_a`,
with

- :math:`M` by the composite rigid-body algorithm (``pin.crba``; Pinocchio fills the upper
  triangle, the lower one is copied from it here),
- :math:`C` by ``pin.computeCoriolisMatrix``, which is the Christoffel-consistent Coriolis
  matrix (:math:`C(q,v)w` is a symmetric bilinear form in :math:`(v,w)` and
  :math:`\dot M = C + C^T`; both checked in the tests),
- :math:`N` by ``pin.computeGeneralizedGravity`` with the model's gravity vector,
- forward dynamics by the articulated-body algorithm (``pin.aba``).

Parameters. :math:`\rho` stacks the 10 inertial parameters of every body in Pinocchio's
``Inertia.toDynamicParameters`` order,
:math:`\pi_i = (m, m c_x, m c_y, m c_z, I_{xx}, I_{xy}, I_{yy}, I_{xz}, I_{yz}, I_{zz})`,
the inertia taken about the joint frame's origin, in the joint frame. A body is everything
rigidly attached to one joint (links joined by fixed or locked joints are merged), so a
7-joint Panda has 70 parameters.

Slotine-Li regressor. Pinocchio's joint-torque regressor :math:`R(q, v, a)` satisfies
:math:`R\rho = M a + C(q,v)v + N`; the Slotine-Li regressor
:math:`Y(q,v,w,a)\rho = M a + C(q,v)w + N` follows from it exactly because
:math:`C(q,v)w = \Gamma(v,w)` is symmetric bilinear (polarisation). SPEC section 1 writes it
with three calls,

.. math::

    Y = \tfrac14\left[R(q, v+w, 2a) - R(q, v-w, -2a)\right] + R(q, 0, 0).

Gravity enters :math:`R` through the base acceleration, linearly, so with
:math:`R_0` the regressor of the same model without gravity the same quantity takes two
calls:

.. math::

    Y(q,v,w,a) = R\!\left(q, \tfrac{v+w}{2}, a\right) - R_0\!\left(q, \tfrac{v-w}{2}, 0\right),

since :math:`\Gamma(\tfrac{v+w}{2},\tfrac{v+w}{2}) - \Gamma(\tfrac{v-w}{2},\tfrac{v-w}{2})
= \Gamma(v,w)`. This is the fast path; :meth:`PinocchioModel.regressor_three_call` is the
SPEC form, and the tests check both against :math:`M a + C w + N`.

Dynamics at any :math:`\rho` (true, nominal, estimate): a copy of the Pinocchio model with
its inertias set from :math:`\rho` (``pin.Inertia.FromDynamicParameters``), cached per
:math:`\rho` (a small LRU keyed by the bytes of :math:`\rho`). Pinocchio stores a body as
(mass, centre of mass, inertia at the centre of mass), which an arbitrary estimate (zero or
tiny mass with a first moment, e.g. :math:`\hat\rho(0)=0`) cannot be written as; for such a
:math:`\rho` the dynamics are evaluated by linearity,
:math:`f(\rho) = f(\rho + \delta) - f(\delta)`, with :math:`\delta` point masses that make
both arguments well conditioned.

Workspaces (Pinocchio ``Data``) are owned by the model and reused: a model is not safe to
share between threads (processes are fine; it pickles).

Compiled dynamics. The methods above are Pinocchio's (the reference path). Every model also
builds, at construction, the compiled description of its kinematic tree
(:mod:`tvic.models._tree`; a joint it cannot represent is refused there, named) and
:meth:`PinocchioModel.compiled` returns numba kernels over it
(:mod:`tvic.models._tree_kernels`: M, C, N, bias and the Slotine-Li regressor at a runtime
:math:`\rho`, with forward dynamics and frame kinematics beside them), which the compiled
engine runs, one scratch record per run and thread. :meth:`frame_pose` and
:meth:`frame_jacobian` use them from Python.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import OrderedDict
from functools import partial
from pathlib import Path

import numpy as np

from .. import _validate as V
from ..errors import MissingDependencyError, ValidationError
from . import _pinocchio_kernels as _k
from . import _tree
from .base import CompiledModel, ManipulatorModel

__all__ = ["PinocchioModel", "URDFError", "SUPPORTED_JOINTS", "PARAMETER_FIELDS"]

#: Pinocchio joint models the controller handles: one coordinate, one velocity.
SUPPORTED_JOINTS = frozenset({
    "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
    "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned",
})

#: The 10 inertial parameters of one body, Pinocchio's ``toDynamicParameters`` order.
PARAMETER_FIELDS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
PARAMETER_UNITS = ("kg", "kg m", "kg m", "kg m") + ("kg m^2",) * 6

#: URDF joint types and what tvic does with them.
_URDF_JOINT_TYPES = {
    "revolute": "ok", "prismatic": "ok", "fixed": "ok",
    "continuous": "Pinocchio represents it by (cos q, sin q): two coordinates for one velocity",
    "floating": "a free-flyer (6 DOF, 7 coordinates)",
    "planar": "a planar joint (3 DOF, 4 coordinates)",
}

_CACHE_SIZE = 8

#: Axes of a frame Jacobian (:meth:`PinocchioModel.frame_jacobian`): True for the frame's own.
_JACOBIAN_REFERENCES = {"local_world_aligned": False, "local": True}


class URDFError(ValidationError):
    """A URDF that does not exist, does not parse, or describes a robot tvic cannot control.

    The message keeps the whole detail (file path, joint name and type) untruncated."""

    def __init__(self, name: str, expected: str, got: object, *, joint: str | None = None,
                 link: str | None = None):
        super().__init__(name, expected, got)
        self.args = (f"{name}: expected {expected}, got {got}",)
        #: the joint (and link) at fault, when the error is about one
        self.joint = joint
        self.link = link


def _pin():
    try:
        import pinocchio as pin
    except ImportError as exc:  # pragma: no cover - pin is a core dependency
        raise MissingDependencyError(
            "URDF robots need Pinocchio: pip install pin") from exc
    return pin


# --------------------------------------------------------------------------- URDF reading
def _read_urdf_text(urdf) -> tuple[str, str]:
    """``(xml_text, source)`` from a path; typed errors for missing/unreadable files."""
    if isinstance(urdf, (bytes, bytearray)):
        urdf = urdf.decode()
    if not isinstance(urdf, (str, Path)):
        raise URDFError("urdf", "a path to a URDF file", urdf)
    path = Path(urdf).expanduser()
    if not path.is_file():
        raise URDFError("urdf", "an existing URDF file", str(path))
    try:
        return path.read_text(encoding="utf-8"), str(path.resolve())
    except (OSError, UnicodeDecodeError) as exc:
        raise URDFError("urdf", "a readable UTF-8 URDF file", f"{path} ({exc})") from None


def _check_urdf_xml(xml: str, source: str, locked: set, continuous: str) -> str:
    """Parse the URDF ourselves (clear errors before Pinocchio's), check joint types and
    mimic joints; return the XML to build (continuous joints rewritten if asked)."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise URDFError("urdf", "well-formed XML", f"{source}: {exc}") from None
    if root.tag != "robot":
        raise URDFError("urdf", "a URDF document (root element <robot>)",
                        f"{source}: root element <{root.tag}>")
    joints = root.findall("joint")
    names = [j.get("name") for j in joints]
    _check_tree_xml(root, joints, source)
    _check_inertials_xml(root, joints, source)
    unknown = sorted(set(locked) - set(names))
    if unknown:
        raise URDFError("locked_joints", f"joint names of this URDF ({names})", unknown)
    changed = False
    for j in joints:
        name, jtype = j.get("name"), j.get("type")
        if jtype not in _URDF_JOINT_TYPES:
            raise URDFError("urdf", f"joint types in {sorted(_URDF_JOINT_TYPES)}",
                            f"{source}: joint {name!r} has type {jtype!r}", joint=name)
        if name in locked:
            continue
        why = _URDF_JOINT_TYPES[jtype]
        if jtype == "continuous" and continuous == "revolute":
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit")
                lim.set("effort", "0")
                lim.set("velocity", "0")
            lim.set("lower", "-1e6")
            lim.set("upper", "1e6")
            changed = True
        elif why != "ok":
            hint = (" (pass continuous='revolute' to treat it as a revolute joint with one "
                    "unbounded angle, or lock it)" if jtype == "continuous" else " (lock it)")
            raise URDFError(
                "urdf", "revolute, prismatic or fixed joints (one coordinate per joint)",
                f"{source}: joint {name!r} of type {jtype!r}: {why}{hint}", joint=name)
        if j.find("mimic") is not None:
            raise URDFError(
                "urdf", "independent joints (mimic joints are not supported)",
                f"{source}: joint {name!r} mimics {j.find('mimic').get('joint')!r}; "
                "lock it with locked_joints=[...]", joint=name)
    if not any(j.get("type") in ("revolute", "prismatic", "continuous") and j.get("name") not in locked
               for j in joints):
        raise URDFError("urdf", "at least one revolute or prismatic joint that is not locked",
                        source)
    return ET.tostring(root, encoding="unicode") if changed else xml


def _check_tree_xml(root, joints, source: str):
    """A URDF must describe a tree: every link the child of at most one joint, one root
    link, no joint between unknown links (a closed chain is refused, naming its joint)."""
    links = [ln.get("name") for ln in root.findall("link")]
    known = set(links)
    child_of = {}
    for j in joints:
        name = j.get("name")
        par = j.find("parent")
        ch = j.find("child")
        pl = par.get("link") if par is not None else None
        cl = ch.get("link") if ch is not None else None
        for role, ln in (("parent", pl), ("child", cl)):
            if ln not in known:
                raise URDFError("urdf", f"a {role} link defined in the URDF",
                                f"{source}: joint {name!r} has {role} link {ln!r}", joint=name)
        if cl in child_of:
            raise URDFError(
                "urdf", "a kinematic tree (each link the child of one joint; closed chains are "
                "not supported)",
                f"{source}: joint {name!r} closes a loop: link {cl!r} is already the child of "
                f"joint {child_of[cl]!r}", joint=name, link=cl)
        child_of[cl] = name
    roots = [ln for ln in links if ln not in child_of]
    if len(roots) != 1:
        some = joints[0].get("name") if joints else None
        raise URDFError("urdf", "a kinematic tree with one root link",
                        f"{source}: root links {roots}" + (" (the joints form a closed chain)"
                                                           if not roots else ""), joint=some)


def _inertia_problem(mass: float, Ic) -> str | None:
    """Why ``(mass [kg], inertia about the centre of mass [kg m^2] (3, 3))`` is not a
    physical body, or None: the mass must be finite and >= 0, the inertia finite,
    symmetric, positive semidefinite and its principal moments must satisfy the triangle
    inequality ``I_a + I_b >= I_c`` (up to rounding, 1e-9 of the trace)."""
    Ic = np.asarray(Ic, dtype=float)
    if not math.isfinite(mass):
        return f"mass {mass}"
    if mass < 0.0:
        return f"negative mass {mass}"
    if not np.all(np.isfinite(Ic)):
        return f"inertia {Ic.tolist()} (not finite)"
    tr = float(np.trace(Ic))
    tol = 1e-9 * max(abs(tr), np.abs(Ic).max(), 1e-300)
    if np.abs(Ic - Ic.T).max() > tol:
        return f"inertia {Ic.tolist()} (not symmetric)"
    lam = np.linalg.eigvalsh(0.5 * (Ic + Ic.T))
    if lam[0] < -tol:
        return f"inertia with a negative principal moment {lam.tolist()}"
    if lam[0] + lam[1] < lam[2] - tol:
        return (f"inertia whose principal moments {lam.tolist()} violate the triangle "
                "inequality I1 + I2 >= I3")
    return None


def _check_inertials_xml(root, joints, source: str):
    """Every link's ``<inertial>`` must be a physical body (:func:`_inertia_problem`);
    refused naming the link and the joint that carries it."""
    parent_joint = {}
    for j in joints:
        ch = j.find("child")
        if ch is not None:
            parent_joint[ch.get("link")] = j.get("name")
    for ln in root.findall("link"):
        inert = ln.find("inertial")
        if inert is None:
            continue
        lname = ln.get("name")
        jname = parent_joint.get(lname)
        where = f"{source}: link {lname!r}" + (f" (joint {jname!r})" if jname else " (root link)")
        me, ie = inert.find("mass"), inert.find("inertia")
        try:
            mass = float(me.get("value")) if me is not None else 0.0
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            v = {k: float(ie.get(k, "0")) for k in keys} if ie is not None else dict.fromkeys(keys, 0.0)
        except (TypeError, ValueError):
            raise URDFError("urdf", "numeric mass and inertia values",
                            f"{where}: <mass>/<inertia> not a number", joint=jname,
                            link=lname) from None
        Ic = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                       [v["ixz"], v["iyz"], v["izz"]]])
        why = _inertia_problem(mass, Ic)
        if why is not None:
            raise URDFError("urdf", "physical link inertias (finite mass >= 0, inertia positive "
                            "semidefinite with the triangle inequality)", f"{where}: {why}",
                            joint=jname, link=lname)


def _check_body_inertias(model, source: str):
    """The bodies of a Pinocchio model (links merged) must be physical (see
    :func:`_inertia_problem`); refused naming the joint."""
    for i in range(1, model.njoints):
        Y = model.inertias[i]
        why = _inertia_problem(float(Y.mass), np.array(Y.inertia))
        if why is None and not np.all(np.isfinite(np.array(Y.lever))):
            why = f"centre of mass {np.array(Y.lever).tolist()}"
        if why is not None:
            raise URDFError("pin_model", "physical body inertias",
                            f"{source}: body of joint {model.names[i]!r}: {why}",
                            joint=model.names[i])


def _check_joints(model, source: str):
    for i in range(1, model.njoints):
        jm = model.joints[i]
        kind = jm.shortname()
        if kind not in SUPPORTED_JOINTS or jm.nq != 1 or jm.nv != 1:
            raise URDFError(
                "urdf", "revolute or prismatic 1-DOF joints only",
                f"{source}: joint {model.names[i]!r} is {kind} (nq={jm.nq}, nv={jm.nv})",
                joint=model.names[i])


# --------------------------------------------------------------------------- the model
class PinocchioModel(ManipulatorModel):
    """A fixed-base manipulator from a URDF, dynamics by Pinocchio.

    Build it with :meth:`from_urdf` (or :func:`tvic.load_robot`). Instances are constant:
    the structure, gravity and parameter vector never change; :meth:`with_parameters`
    returns a new model sharing the structure (a nominal model, a payload, ...).

    Parameters
    ----------
    pin_model : pinocchio.Model
        Fixed-base model with revolute/prismatic joints only (copied).
    name : str
        Human-readable name.
    rho : array, shape (10 * n_bodies,), optional
        Parameters; default the model's own inertias.
    source : str
        Where the model came from (URDF path), for messages and metadata.
    tool_frame : str, optional
        Name of the frame where a payload is attached by default (:mod:`tvic.models.mismatch`).
    """

    def __init__(self, pin_model, *, name: str = "urdf", rho=None, source: str = "",
                 tool_frame: str | None = None):
        pin = _pin()
        if not isinstance(pin_model, pin.Model):
            raise ValidationError("pin_model", "a pinocchio.Model", pin_model)
        _check_joints(pin_model, source or name)
        if pin_model.nq != pin_model.nv:
            raise URDFError("urdf", "one coordinate per joint", f"nq={pin_model.nq}, nv={pin_model.nv}")
        _check_body_inertias(pin_model, source or name)
        self._pin = pin
        self._model = pin.Model(pin_model)
        # the compiled description (checks every joint; refuses what it cannot represent)
        self._tree = _tree.tree_from_pinocchio(self._model, source or name)
        self._compiled = None
        self.name = str(name)
        self._source = str(source)
        nb = self._model.njoints - 1
        own = np.concatenate([self._model.inertias[i].toDynamicParameters() for i in range(1, nb + 1)])
        self._params = own if rho is None else V.array("rho", rho, (10 * nb,))
        self._params.setflags(write=False)
        if tool_frame is not None and not self._model.existFrame(tool_frame):
            raise ValidationError("tool_frame", "a frame of the model", tool_frame)
        self._tool_frame = tool_frame
        self._init_workspaces()

    def _init_workspaces(self):
        pin = self._pin
        m = self._model
        # regressor workspaces: independent of rho; R with gravity, R0 without
        self._m_reg = m
        self._d_reg = m.createData()
        g = m.gravity.linear
        if np.any(g != 0.0):
            self._m_reg0 = pin.Model(m)
            self._m_reg0.gravity = pin.Motion.Zero()
        else:
            self._m_reg0 = m
        self._d_reg0 = self._m_reg0.createData()
        self._zero = np.zeros(m.nv)
        self._joint_names = tuple(m.names)[1:]
        self._param_names = tuple(f"{j}.{f}" for j in self._joint_names for f in PARAMETER_FIELDS)
        self._x1 = np.empty(m.nv)
        self._jtr = pin.computeJointTorqueRegressor
        self._x2 = np.empty(m.nv)
        self._il = np.tril_indices(m.nv, -1)
        self._crba_full = _crba_returns_full(pin, m)
        self._last_key = None
        self._last_ws = None
        self._cache: OrderedDict = OrderedDict()
        self._params_key = self._params.tobytes()

    # pickling: the Pinocchio model pickles; the caches are rebuilt
    def __getstate__(self):
        return {"model": self._model, "name": self.name, "rho": np.array(self._params),
                "source": self._source, "tool_frame": self._tool_frame}

    def __setstate__(self, st):
        self.__init__(st["model"], name=st["name"], rho=st["rho"], source=st["source"],
                      tool_frame=st["tool_frame"])

    def __repr__(self):
        return (f"PinocchioModel(name={self.name!r}, n_dof={self.n_dof}, n_params={self.n_params}, "
                f"gravity={self.gravity_vector.tolist()})")

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf(cls, urdf, *, locked_joints=(), lock_configuration=None, gravity=None,
                  name: str | None = None, continuous: str = "error",
                  tool_frame: str | None = None) -> "PinocchioModel":
        """Build a model from a URDF file.

        Parameters
        ----------
        urdf : str or Path
            Path to the URDF. Meshes are not needed (dynamics only).
        locked_joints : sequence of str
            Joints held fixed (e.g. a gripper's fingers); their bodies are merged into
            their parents at ``lock_configuration``.
        lock_configuration : dict of str to float, optional
            Position of each locked joint [rad or m]; default 0 (clipped to the joint's
            limits).
        gravity : array, shape (3,), optional
            Gravity vector in the base frame [m/s^2]; default ``(0, 0, -9.81)``;
            ``(0, 0, 0)`` switches it off.
        name : str, optional
            Name of the model (default the URDF's robot name).
        continuous : {"error", "revolute"}
            What to do with continuous joints: refuse them (Pinocchio gives them two
            coordinates) or treat them as revolute joints with one unbounded angle.
        tool_frame : str, optional
            Frame where payloads attach by default (default: the last frame of the last
            joint).

        Raises
        ------
        URDFError
            Missing or unreadable file, malformed XML, not a URDF, an unknown locked joint,
            or a joint tvic cannot control (floating, planar, continuous, mimic).
        """
        if continuous not in ("error", "revolute"):
            raise ValidationError("continuous", "'error' or 'revolute'", continuous)
        if isinstance(locked_joints, str):
            locked_joints = (locked_joints,)
        locked = [str(j) for j in locked_joints]
        xml, source = _read_urdf_text(urdf)
        xml = _check_urdf_xml(xml, source, set(locked), continuous)
        return cls.from_urdf_string(xml, locked_joints=locked, lock_configuration=lock_configuration,
                                    gravity=gravity, name=name, source=source,
                                    tool_frame=tool_frame, _checked=True)

    @classmethod
    def from_urdf_string(cls, xml: str, *, locked_joints=(), lock_configuration=None,
                         gravity=None, name: str | None = None, source: str = "<string>",
                         tool_frame: str | None = None, continuous: str = "error",
                         _checked: bool = False) -> "PinocchioModel":
        """Build a model from URDF text (same options as :meth:`from_urdf`)."""
        pin = _pin()
        locked = [str(j) for j in ((locked_joints,) if isinstance(locked_joints, str) else locked_joints)]
        if not isinstance(xml, str):
            raise URDFError("urdf", "URDF text", xml)
        if not _checked:
            xml = _check_urdf_xml(xml, source, set(locked), continuous)
        try:
            full = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as exc:
            raise URDFError("urdf", "a URDF Pinocchio can read", f"{source}: {exc}") from None
        if locked:
            q_ref = pin.neutral(full)
            cfg = dict(lock_configuration or {})
            bad = sorted(set(cfg) - set(locked))
            if bad:
                raise ValidationError("lock_configuration", f"positions of locked joints {locked}", bad)
            ids = []
            for jn in locked:
                jid = full.getJointId(jn)
                if jid >= full.njoints:  # a fixed joint: nothing to lock
                    continue
                ids.append(jid)
                jm = full.joints[jid]
                if jn in cfg:
                    val = V.scalar(f"lock_configuration[{jn!r}]", cfg[jn])
                    if jm.nq != 1:
                        raise ValidationError(f"lock_configuration[{jn!r}]", "a 1-DOF joint", jn)
                    q_ref[jm.idx_q] = val
                elif jm.nq == 1:
                    lo, hi = full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q]
                    q_ref[jm.idx_q] = min(max(0.0, lo), hi)
            model = pin.buildReducedModel(full, ids, q_ref) if ids else full
        else:
            model = full
        if gravity is not None:
            g = V.array("gravity", gravity, (3,))
            model.gravity = pin.Motion(g, np.zeros(3))
        return cls(model, name=name or model.name or "urdf", source=source, tool_frame=tool_frame)

    def with_parameters(self, rho, name: str | None = None) -> "PinocchioModel":
        """Same structure and gravity, parameters ``rho`` (shape (n_params,))."""
        rho = V.array("rho", rho, (self.n_params,))
        return PinocchioModel(self._model, name=name or self.name, rho=rho, source=self._source,
                              tool_frame=self._tool_frame)

    def with_gravity(self, gravity, name: str | None = None) -> "PinocchioModel":
        """Same structure and parameters, gravity vector ``gravity`` [m/s^2], shape (3,)."""
        g = V.array("gravity", gravity, (3,))
        m = self._pin.Model(self._model)
        m.gravity = self._pin.Motion(g, np.zeros(3))
        return PinocchioModel(m, name=name or self.name, rho=self._params, source=self._source,
                              tool_frame=self._tool_frame)

    # ----------------------------------------------------------------- description
    @property
    def n_dof(self) -> int:
        return int(self._model.nv)

    @property
    def n_bodies(self) -> int:
        """Number of moving bodies (one per joint)."""
        return int(self._model.njoints - 1)

    @property
    def n_params(self) -> int:
        return 10 * self.n_bodies

    def parameters(self) -> np.ndarray:
        return np.array(self._params)

    @property
    def joint_names(self) -> list[str]:
        return list(self._joint_names)

    @property
    def parameter_names(self) -> list[str]:
        """``"<joint>.<field>"`` with the fields of :data:`PARAMETER_FIELDS`."""
        return list(self._param_names)

    @property
    def parameter_units(self) -> list[str]:
        return list(PARAMETER_UNITS) * self.n_bodies

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravity in the base frame [m/s^2], shape (3,)."""
        return np.array(self._model.gravity.linear)

    @property
    def source(self) -> str:
        return self._source

    @property
    def tool_frame(self) -> str:
        """Frame where payloads attach by default: the one given at construction, else the
        last frame whose parent is the last joint."""
        if self._tool_frame is not None:
            return self._tool_frame
        last = self._model.njoints - 1
        frames = [f for f in self._model.frames if _frame_parent(f) == last]
        return frames[-1].name

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` joint limits from the URDF [rad or m], shape (n_dof,) each."""
        return np.array(self._model.lowerPositionLimit), np.array(self._model.upperPositionLimit)

    @property
    def effort_limits(self) -> np.ndarray:
        return np.array(self._model.effortLimit)

    @property
    def pinocchio_model(self):
        """A copy of the Pinocchio model with the inertias of ``parameters()``."""
        return self._pin.Model(self._workspace(self._params, self._params_key)[0])

    def body_parameters(self, rho=None) -> np.ndarray:
        """``rho`` reshaped per body, shape (n_bodies, 10)."""
        return self._rho_arg(rho).reshape(self.n_bodies, 10)

    def _rho_arg(self, rho):
        return np.array(self._params) if rho is None else V.array("rho", rho, (self.n_params,))

    def random_state(self, rng, scale: float = 1.0):
        """A random ``(q, v, w, a)`` (q uniform within the finite limits, else in
        [-pi, pi]; v, w, a standard normal times ``scale``)."""
        lo, hi = self.position_limits
        lo = np.where(np.isfinite(lo) & (lo > -1e5), lo, -np.pi)
        hi = np.where(np.isfinite(hi) & (hi < 1e5), hi, np.pi)
        q = rng.uniform(lo, hi)
        v, w, a = (scale * rng.standard_normal(self.n_dof) for _ in range(3))
        return q, v, w, a

    # ----------------------------------------------------------------- workspaces
    def _workspace(self, rho, key=None):
        """(Model, Data, offset) evaluating the dynamics at ``rho``; offset is None, or a
        (Model, Data) pair at delta for the linearity route (see module docstring)."""
        if key is None:
            key = rho.tobytes()
        if key == self._last_key:
            return self._last_ws
        ws = self._cache.get(key)
        if ws is not None:
            self._cache.move_to_end(key)
        else:
            ws = self._build_workspace(rho)
            self._cache[key] = ws
            if len(self._cache) > _CACHE_SIZE:
                self._cache.popitem(last=False)
        self._last_key, self._last_ws = key, ws
        return ws

    def _build_workspace(self, rho):
        pin = self._pin
        P = rho.reshape(self.n_bodies, 10)
        delta = None
        if not all(_representable(p) for p in P):
            delta = np.zeros_like(P)
            for i, p in enumerate(P):
                D = _offset_mass(p)
                delta[i, 0] = D
                delta[i, 4] = delta[i, 6] = delta[i, 9] = D  # D kg at the origin, radius 1 m
            P = P + delta
        m = pin.Model(self._model)
        for i, p in enumerate(P):
            m.inertias[i + 1] = pin.Inertia.FromDynamicParameters(np.ascontiguousarray(p))
        if delta is None:
            return m, m.createData(), None
        md = pin.Model(self._model)
        for i, p in enumerate(delta):
            md.inertias[i + 1] = pin.Inertia.FromDynamicParameters(np.ascontiguousarray(p))
        return m, m.createData(), (md, md.createData())

    # ----------------------------------------------------------------- algorithms
    def _mass(self, q, rho):
        key = rho.tobytes()
        m, d, off = self._last_ws if key == self._last_key else self._workspace(rho, key)
        M = self._pin.crba(m, d, q)
        if off is not None:
            M = M - self._pin.crba(off[0], off[1], q)
        if not self._crba_full:
            M[self._il] = M.T[self._il]  # CRBA fills the upper triangle
        return M

    def _coriolis(self, q, dq, rho):
        key = rho.tobytes()
        m, d, off = self._last_ws if key == self._last_key else self._workspace(rho, key)
        C = self._pin.computeCoriolisMatrix(m, d, q, dq)
        if off is not None:
            C = C - self._pin.computeCoriolisMatrix(off[0], off[1], q, dq)
        return C

    def _gravity(self, q, rho):
        key = rho.tobytes()
        m, d, off = self._last_ws if key == self._last_key else self._workspace(rho, key)
        N = self._pin.computeGeneralizedGravity(m, d, q)
        if off is not None:
            N = N - self._pin.computeGeneralizedGravity(off[0], off[1], q)
        return N

    def _forward_dynamics(self, q, dq, tau, rho):
        key = rho.tobytes()
        m, d, off = self._last_ws if key == self._last_key else self._workspace(rho, key)
        if off is None:
            return self._pin.aba(m, d, q, dq, tau)
        return np.linalg.solve(self._mass(q, rho), tau - self._coriolis(q, dq, rho) @ dq
                               - self._gravity(q, rho))


    def _regressor(self, q, dq, w, a):
        # Y = R(q, (v+w)/2, a) - R0(q, (v-w)/2, 0): two Pinocchio calls (module docstring)
        jtr = self._jtr
        x1, x2 = self._x1, self._x2  # Pinocchio copies its inputs: buffers can be reused
        _k.polarisation_args(dq, w, x1, x2)
        Y = jtr(self._m_reg, self._d_reg, q, x1, a)
        Y0 = jtr(self._m_reg0, self._d_reg0, q, x2, self._zero)
        if Y.ndim == 1:  # Pinocchio returns a 1-DOF arm's (1, 10) regressor as a vector
            Y, Y0 = Y.reshape(1, -1), Y0.reshape(1, -1)
        _k.subtract_inplace(Y, Y0)
        return Y

    def torque_regressor(self, q, dq, ddq) -> np.ndarray:
        """Pinocchio's joint-torque regressor R(q, dq, ddq), ``R rho = M ddq + C dq + N``,
        shape (n_dof, n_params)."""
        q, dq, ddq = self._q("q", q), self._q("dq", dq), self._q("ddq", ddq)
        R = np.array(self._pin.computeJointTorqueRegressor(self._m_reg, self._d_reg, q, dq, ddq))
        return R.reshape(self.n_dof, self.n_params)

    def regressor_three_call(self, q, dq, dqr, ddqr) -> np.ndarray:
        """The Slotine-Li regressor by SPEC section 1's three-call identity,
        ``1/4 [R(q, v+w, 2a) - R(q, v-w, -2a)] + R(q, 0, 0)`` (reference for the fast path)."""
        q, v, w, a = (self._q(n, x) for n, x in (("q", q), ("dq", dq), ("dqr", dqr), ("ddqr", ddqr)))
        R = lambda x, b: np.array(self._pin.computeJointTorqueRegressor(
            self._m_reg, self._d_reg, q, x, b)).reshape(self.n_dof, self.n_params)
        z = np.zeros(self.n_dof)
        return 0.25 * (R(v + w, 2 * a) - R(v - w, -2 * a)) + R(z, z)

    # ----------------------------------------------------------------- compiled dynamics
    @property
    def tree(self) -> "_tree.TreeData":
        """The compiled description of the kinematic tree (:mod:`tvic.models._tree`)."""
        return self._tree

    def compiled(self) -> CompiledModel:
        """The compiled dynamics over the kinematic tree (:mod:`tvic.models._tree_kernels`):
        ``fns`` (M, C, N, bias, regressor at a runtime ``rho``), ``data`` (the tree, shared,
        read only) and ``make_work`` (a new scratch record per run and thread). Built once
        per model (compiled or loaded from numba's disk cache once per process)."""
        if self._compiled is None:
            fns = _tree.tree_functions("full", self._tree, _tree.make_work(self.n_dof))
            self._compiled = CompiledModel(fns, self._tree, partial(_tree.make_work, self.n_dof))
        return self._compiled

    def _frame_args(self, frame):
        m = self._model
        if not isinstance(frame, str) or not m.existFrame(frame):
            raise ValidationError("frame", f"a frame of the model (e.g. {self.tool_frame!r})", frame)
        fr = m.frames[m.getFrameId(frame)]
        j = _frame_parent(fr) - 1
        if j < 0:
            raise ValidationError("frame", "a frame attached to a moving body", frame)
        return (j, np.ascontiguousarray(fr.placement.rotation, dtype=float),
                np.ascontiguousarray(fr.placement.translation, dtype=float))

    def frame_pose(self, frame: str, q):
        """``(R, p)``: world rotation (3, 3) and position (3,) [m] of ``frame`` at ``q``, by
        the compiled kinematics (:func:`~tvic.models._tree_kernels.frame_pose`)."""
        from . import _tree_kernels as tk

        j, Rf, pf = self._frame_args(frame)
        q = self._q("q", q)
        R, p = np.empty((3, 3)), np.empty(3)
        tk.frame_pose(self._tree, _tree.make_work(self.n_dof), q, j, Rf, pf, R, p)
        return R, p

    def frame_jacobian(self, frame: str, q, reference: str = "local_world_aligned") -> np.ndarray:
        """Jacobian of ``frame`` at ``q``, shape (6, n_dof): rows the linear velocity of the
        frame's origin [m/s] then the angular velocity [rad/s] per unit joint velocity,
        Pinocchio's ordering, by the compiled kinematics.

        Parameters
        ----------
        reference : {"local_world_aligned", "local"}
            Axes of the velocities: the world's (Pinocchio's ``LOCAL_WORLD_ALIGNED``) or
            the frame's own (``LOCAL``).
        """
        from . import _tree_kernels as tk

        if reference not in _JACOBIAN_REFERENCES:
            raise ValidationError("reference", f"one of {sorted(_JACOBIAN_REFERENCES)}", reference)
        j, Rf, pf = self._frame_args(frame)
        q = self._q("q", q)
        J = np.empty((6, self.n_dof))
        tk.frame_jacobian(self._tree, _tree.make_work(self.n_dof), q, j, Rf, pf,
                          _JACOBIAN_REFERENCES[reference], J)
        return J

    def frame_placement(self, frame: str, q=None):
        """``(R, p)``: rotation (3, 3) and position (3,) [m] of a frame in its parent joint's
        frame (``q=None``) or in the base frame at configuration ``q``."""
        m = self._model
        if not isinstance(frame, str) or not m.existFrame(frame):
            raise ValidationError("frame", f"a frame of the model (e.g. {self.tool_frame!r})", frame)
        fr = m.frames[m.getFrameId(frame)]
        if q is None:
            return np.array(fr.placement.rotation), np.array(fr.placement.translation)
        q = self._q("q", q)
        d = m.createData()
        self._pin.framesForwardKinematics(m, d, q)
        X = d.oMf[m.getFrameId(frame)]
        return np.array(X.rotation), np.array(X.translation)

    def frame_parent_joint(self, frame: str) -> int:
        """Index (0-based, into ``joint_names``) of the joint that carries ``frame``."""
        self.frame_placement(frame)
        j = _frame_parent(self._model.frames[self._model.getFrameId(frame)])
        if j < 1:
            raise ValidationError("frame", "a frame attached to a moving body", frame)
        return j - 1


def _crba_returns_full(pin, model) -> bool:
    """Whether this Pinocchio's Python ``crba`` returns the full symmetric matrix (recent
    bindings copy the upper triangle down) rather than the upper triangle only."""
    if model.nv < 2:
        return True
    q = pin.neutral(model) + 0.3
    M = np.array(pin.crba(model, model.createData(), q))
    il = np.tril_indices(model.nv, -1)
    return bool(np.array_equal(M, M.T) and np.any(M[il] != 0.0))


def _frame_parent(frame) -> int:
    # Pinocchio >= 3 names it parentJoint; 2.x named it parent
    return int(frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent)


def _representable(p) -> bool:
    """Can Pinocchio's (mass, CoM, inertia-at-CoM) form hold these 10 parameters without a
    loss of precision? Needs a positive mass (the composite-inertia sums of CRBA divide by
    subtree masses, which a negative mass can bring near zero) and a first moment that the
    mass can carry: every physical body passes (there ``m |c|^2 <= tr(I_o) / 2``)."""
    m = p[0]
    if not m > 1e-12:
        return False
    mc2 = p[1] ** 2 + p[2] ** 2 + p[3] ** 2
    tr = abs(p[4] + p[6] + p[9])
    return mc2 / m <= 1e3 * max(tr, 1e-12)


def _offset_mass(p) -> float:
    """Point mass D [kg] (power of two) such that both ``p + delta`` and ``delta`` are
    representable (``delta``: D kg at the origin with inertia D diag(1,1,1))."""
    big = max(1.0, 2.0 * abs(p[0]), math.sqrt(p[1] ** 2 + p[2] ** 2 + p[3] ** 2),
              abs(p[4]) + abs(p[6]) + abs(p[9]))
    return float(2.0 ** math.ceil(math.log2(big)))
