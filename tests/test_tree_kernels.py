"""The compiled rigid-body kernels (tvic.models._tree_kernels) against Pinocchio.

Pinocchio is the reference: on the Panda, the UR5, the shipped 2R URDF (horizontal and
vertical) and hypothesis-generated random chains and trees (1 to 8 joints, random axes,
aligned or not, revolute and prismatic, random placements and physical inertias), every
compiled kernel equals Pinocchio's result to 1e-12 relative (max-abs error over the max-abs
of Pinocchio's result; for a result that vanishes, such as C of bodies turning about the
base or N of a horizontal arm, over its natural scale, max|M| for torques and max|M| max|dq|
for C):

- M (``pin.crba``), C (``pin.computeCoriolisMatrix``), N
  (``pin.computeGeneralizedGravity``), the bias (``pin.nonLinearEffects``), RNEA
  (``pin.rnea``), forward dynamics (``pin.aba``), at the model's parameters and at a
  random non-physical parameter vector (Pinocchio through the model's linearity route);
- the regressor against Pinocchio's joint-torque regressor polarised (the Python path)
  and, for w = dq, against ``pin.computeJointTorqueRegressor`` itself;
- frame poses and Jacobians against ``pin.updateFramePlacements`` and
  ``pin.getFrameJacobian`` (LOCAL_WORLD_ALIGNED and LOCAL).

Identities on the compiled kernels alone: ``Y rho = M a + C w + N`` and ``M' = C + C^T``
(central finite differences of the compiled M along dq, tolerance from the difference's
truncation and rounding error).
"""
import pickle

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from compiled_calls import Compiled
from tvic.models.pinocchio_model import PinocchioModel
from tvic.models.robots import load_robot
from tvic.models import _tree_kernels as tk

TOL = 1e-12


def _rel(x, ref, floor=1e-300):
    """max|x - ref| / max(max|ref|, floor)."""
    x, ref = np.asarray(x), np.asarray(ref)
    return float(np.max(np.abs(x - ref), initial=0.0) / max(np.max(np.abs(ref), initial=0.0), floor))


@pytest.fixture(scope="module")
def robots():
    return {
        "panda": load_robot("panda"),
        "ur5": load_robot("ur5"),
        "planar2r": load_robot("planar2r"),
        "planar2r-vertical": load_robot("planar2r", gravity=[0.0, -9.81, 0.0]),
    }




def _check_against_pinocchio(model, rng, n_states=4):
    c = Compiled(model)
    n = model.n_dof
    rho = model.parameters()
    m = model._model
    d = m.createData()
    worst = {}

    def rec(k, x, ref):
        worst[k] = max(worst.get(k, 0.0), _rel(x, ref, floor.get(k.split("(")[0], 1e-300)))

    for _ in range(n_states):
        q, v, w, a = model.random_state(rng)
        # a quantity that vanishes (C of bodies on the base, N of a horizontal arm) is
        # compared on its natural scale: |M| for torques per unit acceleration, |M||v| for C
        sM = np.abs(model._mass(q, rho)).max()
        floor = {"C": sM * np.abs(v).max(), "N": sM, "h": sM, "rnea": sM}
        rec("M", c.M(q, rho), model._mass(q, rho))
        rec("C", c.C(q, v, rho), pin.computeCoriolisMatrix(m, d, q, v))
        rec("N", c.N(q, rho), pin.computeGeneralizedGravity(m, d, q))
        rec("h", c.h(q, v, rho), pin.nonLinearEffects(m, d, q, v))
        tau = np.zeros(n)
        tk.rnea(c.cm.data, c.w, q, v, a, rho, tau)
        rec("rnea", tau, pin.rnea(m, d, q, v, a))
        ddq = np.zeros(n)
        assert tk.forward_dynamics(c.cm.data, c.w, q, v, tau + 0.3, rho, ddq)
        rec("fd", ddq, pin.aba(m, d, q, v, tau + 0.3))
        rec("Y", c.Y(q, v, w, a), model._regressor(q, v, w, a))
        rec("Y(w=dq)", c.Y(q, v, v, a), model.torque_regressor(q, v, a))
        # a random parameter vector (not physical): Pinocchio by linearity
        rr = rho * (1.0 + 0.5 * rng.standard_normal(rho.size)) + 0.01 * rng.standard_normal(rho.size)
        rec("M(rho')", c.M(q, rr), model._mass(q, rr))
        rec("C(rho')", c.C(q, v, rr), model._coriolis(q, v, rr))
        rec("N(rho')", c.N(q, rr), model._gravity(q, rr))
    return worst


@pytest.mark.parametrize("name", ["panda", "ur5", "planar2r", "planar2r-vertical"])
def test_kernels_equal_pinocchio_on_the_robots(robots, name):
    worst = _check_against_pinocchio(robots[name], np.random.default_rng(11), n_states=6)
    # forward dynamics solves with M: its error is the others' times cond(M)
    fd = worst.pop("fd")
    assert fd <= 1e-10, fd
    assert all(v <= TOL for v in worst.values()), {k: v for k, v in worst.items() if v > TOL}


def _identities(model, rng, n_states=4):
    c = Compiled(model)
    rho = model.parameters()
    for _ in range(n_states):
        q, v, w, a = model.random_state(rng)
        M, C, N = c.M(q, rho), c.C(q, v, rho), c.N(q, rho)
        lhs = c.Y(q, v, w, a) @ rho
        rhs = M @ a + C @ w + N
        assert _rel(lhs, rhs) <= 1e-12
        # bias = C dq + N
        assert _rel(c.h(q, v, rho), C @ v + N) <= 1e-12
        # M' = C + C^T by central differences along dq (error ~ h^2 M''' + eps M / h)
        hstep = 1e-5
        dM = (c.M(q + hstep * v, rho) - c.M(q - hstep * v, rho)) / (2 * hstep)
        scale = np.abs(M).max() * (1 + np.abs(v).max()) ** 3
        np.testing.assert_allclose(dM, C + C.T, rtol=0, atol=1e-7 * scale)
        # C(q, v) w symmetric bilinear in (v, w)
        np.testing.assert_allclose(C @ w, c.C(q, w, rho) @ v, rtol=0,
                                   atol=1e-12 * (1 + np.abs(C @ w).max()))


@pytest.mark.parametrize("name", ["panda", "ur5", "planar2r", "planar2r-vertical"])
def test_identities_on_the_robots(robots, name):
    _identities(robots[name], np.random.default_rng(5))


# ----------------------------------------------------------------------------- random chains
unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def random_chains(draw, min_joints=2, max_joints=8, tree=False):
    """A Pinocchio model of 2..8 joints: random axes (aligned or not), some prismatic,
    random placements and physical inertias; parents random (tree) or the previous body."""
    n = draw(st.integers(min_joints, max_joints))
    model = pin.Model()
    model.gravity = pin.Motion(np.array([draw(unit), draw(unit), -9.81 + draw(unit)]), np.zeros(3))
    for i in range(n):
        if tree:  # depth-first order: the parent is the previous joint or an ancestor of it
            path = [0]
            a = i
            while a > 0:
                path.append(a)
                a = model.parents[a]
            parent = draw(st.sampled_from(sorted(path)))
        else:
            parent = i
        prismatic = draw(st.booleans()) and draw(st.booleans())  # about 1 in 4
        kind = draw(st.sampled_from(["X", "Y", "Z", "U"]))
        if kind == "U":
            ax = np.array([draw(unit), draw(unit), draw(unit)])
            assume(np.linalg.norm(ax) > 0.2)
            ax /= np.linalg.norm(ax)
            jm = pin.JointModelPrismaticUnaligned(ax) if prismatic else pin.JointModelRevoluteUnaligned(ax)
        else:
            jm = getattr(pin, f"JointModel{'P' if prismatic else 'R'}{kind}")()
        quat = np.array([draw(unit) for _ in range(4)])
        assume(np.linalg.norm(quat) > 0.2)
        quat /= np.linalg.norm(quat)
        R = pin.Quaternion(quat[0], quat[1], quat[2], quat[3]).toRotationMatrix()
        placement = pin.SE3(R, 0.4 * np.array([draw(unit), draw(unit), draw(unit)]))
        jid = model.addJoint(parent, jm, placement, f"j{i + 1}")
        mass = draw(st.floats(0.1, 5.0))
        com = 0.3 * np.array([draw(unit), draw(unit), draw(unit)])
        # principal moments obeying the triangle inequality: a box of random sides
        sides = np.array([draw(st.floats(0.02, 0.5)) for _ in range(3)])
        Ip = mass / 12.0 * np.array([sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2,
                                     sides[0] ** 2 + sides[1] ** 2])
        qi = np.array([draw(unit) for _ in range(4)])
        assume(np.linalg.norm(qi) > 0.2)
        qi /= np.linalg.norm(qi)
        Ri = pin.Quaternion(qi[0], qi[1], qi[2], qi[3]).toRotationMatrix()
        model.appendBodyToJoint(jid, pin.Inertia(mass, com, Ri @ np.diag(Ip) @ Ri.T), pin.SE3.Identity())
        fx = pin.SE3(R.T, 0.2 * np.array([draw(unit), draw(unit), draw(unit)]))
        model.addFrame(pin.Frame(f"link{i + 1}", jid, fx, pin.FrameType.BODY))
    return model


def _chain_model(pm):
    return PinocchioModel(pm, name="random", source="hypothesis")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_chains(), st.integers(0, 2**32 - 1))
def test_random_chains_equal_pinocchio(pm, seed):
    model = _chain_model(pm)
    worst = _check_against_pinocchio(model, np.random.default_rng(seed), n_states=2)
    fd = worst.pop("fd")
    assert fd <= 1e-9, worst
    assert all(v <= TOL for v in worst.values()), {k: v for k, v in worst.items() if v > TOL}
    _identities(model, np.random.default_rng(seed), n_states=1)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_chains(tree=True), st.integers(0, 2**32 - 1))
def test_random_trees_equal_pinocchio(pm, seed):
    model = _chain_model(pm)
    worst = _check_against_pinocchio(model, np.random.default_rng(seed), n_states=2)
    worst.pop("fd")
    assert all(v <= TOL for v in worst.values()), {k: v for k, v in worst.items() if v > TOL}


def _frame_reference(model, frame, q):
    m = model._model
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    fid = m.getFrameId(frame)
    J = lambda ref: np.array(pin.getFrameJacobian(m, d, fid, ref)).reshape(6, m.nv)  # 1 DOF: (6,)
    return d.oMf[fid], J(pin.LOCAL_WORLD_ALIGNED), J(pin.LOCAL)


@pytest.mark.parametrize("name,frame", [("panda", "panda_hand_tcp"), ("panda", "panda_link4"),
                                        ("ur5", "tool0"), ("planar2r", "tip")])
def test_frame_kinematics_equal_pinocchio(robots, name, frame):
    model = robots[name]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = model.random_state(rng)[0]
        X, Jw, Jl = _frame_reference(model, frame, q)
        R, p = model.frame_pose(frame, q)
        assert _rel(R, X.rotation) <= TOL and _rel(p, X.translation) <= TOL
        assert _rel(model.frame_jacobian(frame, q), Jw) <= TOL
        assert _rel(model.frame_jacobian(frame, q, reference="local"), Jl) <= TOL


@settings(max_examples=15, deadline=None)
@given(random_chains(min_joints=1), st.integers(0, 2**32 - 1))
def test_random_chain_frames_equal_pinocchio(pm, seed):
    model = _chain_model(pm)
    rng = np.random.default_rng(seed)
    frame = f"link{rng.integers(1, model.n_dof + 1)}"
    q = model.random_state(rng)[0]
    X, Jw, Jl = _frame_reference(model, frame, q)
    R, p = model.frame_pose(frame, q)
    assert _rel(R, X.rotation) <= TOL and _rel(p, X.translation) <= TOL
    assert _rel(model.frame_jacobian(frame, q), Jw) <= TOL
    assert _rel(model.frame_jacobian(frame, q, reference="local"), Jl) <= TOL


def test_frame_jacobian_rejects_unknown_reference(robots):
    from tvic.errors import ValidationError

    with pytest.raises(ValidationError, match="reference"):
        robots["panda"].frame_jacobian("panda_hand_tcp", np.zeros(7), reference="world")
    with pytest.raises(ValidationError, match="frame"):
        robots["panda"].frame_pose("no_such_frame", np.zeros(7))


# ----------------------------------------------------------------------------- 1-DOF, pickling
ONE_DOF = """<robot name="one"><link name="base"/>
<joint name="j1" type="{jtype}"><parent link="base"/><child link="l1"/>
<origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><axis xyz="0 1 0"/>
<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<link name="l1"><inertial><origin xyz="0.2 0.05 0"/><mass value="1.5"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link></robot>"""


@pytest.mark.parametrize("jtype", ["revolute", "prismatic"])
def test_one_dof_arm(jtype):
    model = PinocchioModel.from_urdf_string(ONE_DOF.format(jtype=jtype))
    assert model.n_dof == 1
    rng = np.random.default_rng(2)
    worst = _check_against_pinocchio(model, rng)
    worst.pop("fd")
    assert all(v <= TOL for v in worst.values()), {k: v for k, v in worst.items() if v > TOL}
    _identities(model, rng)
    q, v, w, a = model.random_state(rng)
    # the Python (Pinocchio) path works for 1 DOF too
    Y = model.regressor(q, v, w, a)
    assert Y.shape == (1, 10)
    np.testing.assert_allclose(Y @ model.parameters(), model.mass_matrix(q) @ a
                               + model.coriolis(q, v) @ w + model.gravity(q), rtol=1e-12)


def test_compiled_is_cached_and_not_pickled(robots):
    panda = robots["panda"]
    cm = panda.compiled()
    assert panda.compiled() is cm
    other = pickle.loads(pickle.dumps(panda))
    assert other._compiled is None
    q = np.linspace(-0.5, 0.5, 7)
    c1, c2 = Compiled(panda), Compiled(other)
    np.testing.assert_array_equal(c1.M(q, panda.parameters()), c2.M(q, other.parameters()))


def test_models_sharing_a_structure_share_the_functions(robots):
    panda = robots["panda"]
    assert panda.with_parameters(1.1 * panda.parameters()).compiled().fns is panda.compiled().fns


def test_two_threads_share_the_compiled_model(robots):
    """The constant parts (functions, tree) are shared; each thread has its own work record.
    Two threads running a GIL-free compiled loop over different states get exactly the
    single-thread results."""
    import threading

    import numba as nb

    @nb.njit(nogil=True)
    def masses(f, d, w, Q, rho, out):
        for i in range(Q.shape[0]):
            f[0](d, w, Q[i], rho, out[i])

    panda = robots["panda"]
    cm = panda.compiled()
    rho = panda.parameters()
    rng = np.random.default_rng(8)
    Qs = [np.ascontiguousarray(rng.uniform(-2, 2, (400, 7))) for _ in range(2)]
    ref = []
    for Q in Qs:
        out = np.zeros((len(Q), 7, 7))
        masses(cm.fns.mass, cm.data, cm.make_work(), Q, rho, out)
        ref.append(out)
    outs = [np.zeros((len(Q), 7, 7)) for Q in Qs]
    threads = [threading.Thread(target=masses, args=(cm.fns.mass, cm.data, cm.make_work(), Q, rho, o))
               for Q, o in zip(Qs, outs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for o, r in zip(outs, ref):
        np.testing.assert_array_equal(o, r)
    # and they are Pinocchio's
    assert _rel(ref[0][17], panda._mass(Qs[0][17], rho)) <= TOL
