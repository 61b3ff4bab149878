r"""The compiled description of a kinematic tree, built from a Pinocchio model.

:func:`tree_from_pinocchio` reads a ``pinocchio.Model`` (after locking joints, merging
fixed links, adding frames: whatever the model is) into :class:`TreeData`, a namedtuple of
C-contiguous float64/int64 arrays that the kernels of :mod:`tvic.models._tree_kernels`
take as their constant ``data`` record:

- ``parent`` (n,) int64: parent body of each body, ``-1`` for the fixed base, always
  ``parent[k] < k``;
- ``jtype`` (n,) int64: ``0`` revolute, ``1`` prismatic;
- ``axis`` (n, 3): unit joint axis in the joint frame;
- ``Rp`` (n, 3, 3), ``pp`` (n, 3): joint placement in the parent joint's frame
  (Pinocchio's ``jointPlacements``) [-, m];
- ``gravity`` (3,): gravity in the base frame [m/s^2].

Body inertias are not in the description: they come from the parameter vector ``rho``
(10 per body, Pinocchio's ``toDynamicParameters`` order) at every call.

Every joint is checked when the description is built: it must be a one-coordinate
revolute or prismatic joint (Pinocchio's ``RX, RY, RZ, RevoluteUnaligned, PX, PY, PZ,
PrismaticUnaligned``) whose motion subspace and placement at a test angle equal what the
kernels compute; anything else raises :class:`~tvic.models.pinocchio_model.URDFError`
naming the joint, so a model is never run wrongly.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Pinocchio joint models the compiled tree represents, and their kind (0 revolute, 1 prismatic).
JOINT_KINDS = {
    "JointModelRX": 0, "JointModelRY": 0, "JointModelRZ": 0, "JointModelRevoluteUnaligned": 0,
    "JointModelPX": 1, "JointModelPY": 1, "JointModelPZ": 1, "JointModelPrismaticUnaligned": 1,
}


class TreeData(NamedTuple):
    """Constant description of a tree of 1-DOF joints (module docstring)."""

    parent: np.ndarray
    jtype: np.ndarray
    axis: np.ndarray
    Rp: np.ndarray
    pp: np.ndarray
    gravity: np.ndarray


class TreeBaseData(NamedTuple):
    """:class:`TreeData` plus the base-parameter indices ``base`` (r,) int64 into the full
    parameter vector (the base-parameter kernels put ``rho_b`` there, zeros elsewhere)."""

    parent: np.ndarray
    jtype: np.ndarray
    axis: np.ndarray
    Rp: np.ndarray
    pp: np.ndarray
    gravity: np.ndarray
    base: np.ndarray


class TreeWork(NamedTuple):
    """Scratch of the tree kernels, one per run and thread (:func:`make_work`)."""

    R: np.ndarray    # (n, 3, 3) world rotations of the bodies
    P: np.ndarray    # (n, 3) world positions
    Rl: np.ndarray   # (n, 3, 3) placements in the parent
    pl: np.ndarray   # (n, 3)
    S: np.ndarray    # (n, 6) world joint axes
    V: np.ndarray    # (n, 6) body velocities
    W: np.ndarray    # (n, 6) body velocities of the second velocity argument
    Sd: np.ndarray   # (n, 6) axis derivatives v x S
    A: np.ndarray    # (n, 6) accelerations
    Fb: np.ndarray   # (n, 6) body forces
    I: np.ndarray    # (n, 10) world inertias
    Ic: np.ndarray   # (n, 10) composite inertias
    Id: np.ndarray   # (n, 10) inertia rates I', then composites
    Hm: np.ndarray   # (n, 6) momenta I v, then composites
    F: np.ndarray    # (3, 6)
    Lm: np.ndarray   # (5, 6) local motions
    G: np.ndarray    # (6, 10)
    H: np.ndarray    # (6, 10)
    Rf: np.ndarray   # (3, 3)
    pf: np.ndarray   # (3,)
    M: np.ndarray    # (n, n)
    h: np.ndarray    # (n,)
    Lc: np.ndarray   # (n, n) Cholesky factor
    rho: np.ndarray  # (p,) full parameters (base models)
    Yf: np.ndarray   # (n, p) full regressor (base models)


def make_work(n: int) -> TreeWork:
    """A new scratch record for a tree of ``n`` bodies."""
    z = np.zeros
    p = 10 * n
    return TreeWork(z((n, 3, 3)), z((n, 3)), z((n, 3, 3)), z((n, 3)), z((n, 6)), z((n, 6)),
                    z((n, 6)), z((n, 6)), z((n, 6)), z((n, 6)), z((n, 10)), z((n, 10)),
                    z((n, 10)), z((n, 6)), z((3, 6)), z((5, 6)), z((6, 10)),
                    z((6, 10)), z((3, 3)), z(3), z((n, n)), z(n), z((n, n)), z(p), z((n, p)))


def _joint_error(source, name, expected, got):
    from .pinocchio_model import URDFError

    return URDFError("urdf", expected, f"{source}: joint {name!r}: {got}", joint=name)


def tree_from_pinocchio(model, source: str = "") -> TreeData:
    """The :class:`TreeData` of a fixed-base ``pinocchio.Model`` of 1-DOF joints.

    Raises
    ------
    URDFError
        A joint the description cannot represent (type, coordinates, ordering), or whose
        motion at a test configuration differs from the description's (named).
    """
    import pinocchio as pin

    n = model.njoints - 1
    parent = np.empty(n, dtype=np.int64)
    jtype = np.empty(n, dtype=np.int64)
    axis = np.zeros((n, 3))
    Rp = np.zeros((n, 3, 3))
    pp = np.zeros((n, 3))
    for i in range(1, model.njoints):
        jm = model.joints[i]
        name = model.names[i]
        kind = jm.shortname()
        if kind not in JOINT_KINDS:
            raise _joint_error(source, name, "a revolute or prismatic joint with one coordinate",
                               f"Pinocchio joint {kind}")
        if jm.nq != 1 or jm.nv != 1 or jm.idx_q != i - 1 or jm.idx_v != i - 1:
            raise _joint_error(source, name, "one coordinate and one velocity, in joint order",
                               f"nq={jm.nq}, nv={jm.nv}, idx_q={jm.idx_q}, idx_v={jm.idx_v}")
        par = int(model.parents[i]) - 1
        if not par < i - 1:
            raise _joint_error(source, name, "a parent joint before the joint", f"parent {par + 1}")
        k = i - 1
        # depth-first order (every subtree a contiguous range of joints), which Pinocchio's
        # own algorithms assume: the parent must be the previous joint or one of its ancestors
        a = k - 1
        while a >= 0 and a != par:
            a = parent[a]
        if a != par:
            raise _joint_error(source, name, "joints in depth-first order (each subtree a "
                               "contiguous range of joints, as Pinocchio's algorithms assume)",
                               f"parent {model.names[par + 1]!r} is not on the path of the "
                               f"previous joint {model.names[k]!r}")
        parent[k] = par
        jtype[k] = JOINT_KINDS[kind]
        jd = jm.createData()
        qfull = np.zeros(model.nq)  # calc reads the joint's own entry of a full q
        jm.calc(jd, qfull)
        Sm = np.array(jd.S).reshape(6)  # Pinocchio: (linear, angular)
        ax = Sm[3:] if jtype[k] == 0 else Sm[:3]
        other = Sm[:3] if jtype[k] == 0 else Sm[3:]
        nrm = np.linalg.norm(ax)
        if not (abs(nrm - 1.0) < 1e-12 and np.all(other == 0.0)):
            raise _joint_error(source, name, "a unit joint axis", f"motion subspace {Sm.tolist()}")
        axis[k] = ax
        X = model.jointPlacements[i]
        Rp[k] = np.array(X.rotation)
        pp[k] = np.array(X.translation)
        # the joint's motion at a test coordinate must be the description's
        qt = 0.7
        qfull[k] = qt
        jm.calc(jd, qfull)
        Mj = jd.M
        if jtype[k] == 0:
            Rexp = np.array(pin.exp3(ax * qt))
            pexp = np.zeros(3)
        else:
            Rexp = np.eye(3)
            pexp = ax * qt
        if (np.max(np.abs(np.array(Mj.rotation) - Rexp)) > 1e-12
                or np.max(np.abs(np.array(Mj.translation) - pexp)) > 1e-12):
            raise _joint_error(source, name, "a joint moving as a revolute or prismatic joint about "
                               "its axis", f"{kind} with placement {Mj} at q={qt}")
    g = np.array(model.gravity.linear, dtype=float)
    if np.any(np.array(model.gravity.angular) != 0.0):
        raise _joint_error(source, "<gravity>", "a gravity field without angular part",
                           model.gravity)
    return TreeData(parent, jtype, np.ascontiguousarray(axis), Rp, pp, np.ascontiguousarray(g))


def with_base(tree: TreeData, base_idx) -> TreeBaseData:
    """``tree`` with the base-parameter indices ``base_idx`` (int, shape (r,))."""
    return TreeBaseData(*tree, np.ascontiguousarray(base_idx, dtype=np.int64))


_FNS: dict = {}


def tree_functions(kind: str, data, work):
    """The compiled :class:`~tvic.models.base.ModelFns` of the tree kernels for the record
    types of ``data`` and ``work`` (``kind`` "full" or "base"); compiled (or loaded from
    numba's disk cache) once per process and record type."""
    import numba as nb

    from .._nb import compile_model_functions
    from . import _tree_kernels as k

    key = (kind, nb.typeof(data), nb.typeof(work))
    fns = _FNS.get(key)
    if fns is None:
        if kind == "full":
            f = (k.cm_mass, k.cm_coriolis, k.cm_gravity, k.cm_bias, k.cm_regressor)
        else:
            f = (k.cmb_mass, k.cmb_coriolis, k.cmb_gravity, k.cmb_bias, k.cmb_regressor)
        fns = compile_model_functions(*f, data, work)
        _FNS[key] = fns
    return fns
