"""URDF robots through Pinocchio, against references.

- Slotine-Li regressor identity ``Y rho = M a + C(q, v) w + N`` on the Panda and the UR5
  (random states, <= 1e-10 relative), for the two-call fast path and SPEC's three-call form;
- C is the Christoffel matrix: ``C(q, v) w`` symmetric in (v, w), and ``M' = C + C^T``
  (central finite differences);
- forward dynamics (ABA) inverts ``M ddq + C dq + N``;
- the shipped planar 2R URDF equals the analytic :class:`Planar2R` (M, C, N, Y rho) to
  1e-12, horizontal and vertical;
- dynamics at arbitrary (non-physical) parameters agree with the regressor (linearity);
- clear typed errors for missing, malformed and unsupported URDFs, unknown names and a
  missing optional extra.
"""
import pickle
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import tvic
from tvic.errors import MissingDependencyError, ValidationError
from tvic.models import Planar2R
from tvic.models.pinocchio_model import PinocchioModel, URDFError
from tvic.models.robots import ROBOTS, known_robots, load_robot


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def arms(panda, ur5):
    return {"panda": panda, "ur5": ur5}


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


# ----------------------------------------------------------------------------- structure
def test_panda_and_ur5_dimensions(panda, ur5):
    assert (panda.n_dof, panda.n_params) == (7, 70)  # fingers locked: 7 bodies x 10
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert (ur5.n_dof, ur5.n_params) == (6, 60)
    np.testing.assert_array_equal(panda.gravity_vector, [0.0, 0.0, -9.81])
    assert len(panda.parameter_names) == 70 and panda.parameter_names[0] == "panda_joint1.m"


def test_load_robot_is_exported_lazily():
    assert tvic.load_robot is load_robot
    assert set(known_robots()) == {"planar2r", "panda", "ur5"}


def test_parameters_are_the_urdf_inertias(panda):
    # link 1 of the Panda URDF: <mass value="4.970684"/>, CoM (0.003875, 0.002081, -0.04762)
    pi = panda.body_parameters()[0]
    assert pi[0] == pytest.approx(4.970684, rel=1e-12)
    np.testing.assert_allclose(pi[1:4] / pi[0], [0.003875, 0.002081, -0.04762], rtol=1e-9)


# ----------------------------------------------------------------------------- identities
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_regressor_identity(arms, name, rng):
    """Y rho = M a + C(q, v) w + N to 1e-10 relative, both regressor forms."""
    m = arms[name]
    rho = m.parameters()
    worst = worst3 = 0.0
    for _ in range(200):
        q, v, w, a = m.random_state(rng, scale=2.0)
        rhs = m.mass_matrix(q) @ a + m.coriolis(q, v) @ w + m.gravity(q)
        worst = max(worst, _rel(m.regressor(q, v, w, a) @ rho, rhs))
        worst3 = max(worst3, _rel(m.regressor_three_call(q, v, w, a) @ rho, rhs))
    assert worst <= 1e-10 and worst3 <= 1e-10


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_regressor_with_w_equal_v_is_pinocchios_torque_regressor(arms, name, rng):
    m = arms[name]
    for _ in range(20):
        q, v, _, a = m.random_state(rng)
        np.testing.assert_allclose(m.regressor(q, v, v, a), m.torque_regressor(q, v, a),
                                   rtol=0, atol=1e-10 * np.abs(m.torque_regressor(q, v, a)).max())


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_coriolis_is_christoffel(arms, name, rng):
    """C(q, v) w = C(q, w) v and M' = C + C^T (central differences, error O(h^2))."""
    m = arms[name]
    h = 1e-5
    for _ in range(20):
        q, v, w, _ = m.random_state(rng)
        np.testing.assert_allclose(m.coriolis(q, v) @ w, m.coriolis(q, w) @ v, rtol=0,
                                   atol=1e-12 * (1 + np.abs(m.coriolis(q, v) @ w).max()))
        Mdot = (m.mass_matrix(q + h * v) - m.mass_matrix(q - h * v)) / (2 * h)
        C = m.coriolis(q, v)
        np.testing.assert_allclose(Mdot, C + C.T, rtol=0, atol=1e-7 * (1 + np.abs(Mdot).max()))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_mass_matrix_spd_and_forward_dynamics(arms, name, rng):
    m = arms[name]
    for _ in range(20):
        q, v, _, tau = m.random_state(rng)
        M = m.mass_matrix(q)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0
        ddq = m.forward_dynamics(q, v, tau)
        np.testing.assert_allclose(M @ ddq + m.coriolis(q, v) @ v + m.gravity(q), tau,
                                   rtol=0, atol=1e-9 * (1 + np.abs(tau).max()))


def test_gravity_is_the_static_regressor(panda, rng):
    """With q' = q'' = 0 the regressor gives N; switching gravity off removes it."""
    off = panda.with_gravity([0.0, 0.0, 0.0])
    for _ in range(10):
        q, *_ = panda.random_state(rng)
        z = np.zeros(7)
        np.testing.assert_allclose(panda.regressor(q, z, z, z) @ panda.parameters(), panda.gravity(q),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(off.gravity(q), 0.0, atol=1e-14)
        # twice the gravity, twice N
        np.testing.assert_allclose(panda.with_gravity([0, 0, -19.62]).gravity(q), 2 * panda.gravity(q),
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["zero", "random", "tiny"])
def test_dynamics_at_arbitrary_parameters(panda, rng, kind):
    """M, C, N at non-physical rho (zero or negative masses, e.g. an estimate) agree with
    the regressor, which does not depend on rho: M(rho) a + C(rho) w + N(rho) = Y rho."""
    for _ in range(20):
        q, v, w, a = panda.random_state(rng)
        rho = {"zero": np.zeros(70), "random": rng.normal(size=70),
               "tiny": 1e-9 * rng.normal(size=70)}[kind]
        lhs = panda.mass_matrix(q, rho) @ a + panda.coriolis(q, v, rho) @ w + panda.gravity(q, rho)
        rhs = panda.regressor(q, v, w, a) @ rho
        assert np.all(np.isfinite(lhs))
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * (1 + np.abs(rhs).max())
                                   + 1e-13 * np.abs(a).max())


def test_with_parameters_is_linear(panda, rng):
    q, v, *_ = panda.random_state(rng)
    rho = panda.parameters()
    twice = panda.with_parameters(2 * rho)
    np.testing.assert_allclose(twice.mass_matrix(q), 2 * panda.mass_matrix(q), rtol=1e-13)
    np.testing.assert_allclose(twice.coriolis(q, v), 2 * panda.coriolis(q, v), rtol=1e-12, atol=1e-14)
    assert twice.n_params == 70 and np.array_equal(panda.parameters(), rho)


def test_pickle_round_trip(panda, rng):
    q, v, w, a = panda.random_state(rng)
    other = pickle.loads(pickle.dumps(panda.with_parameters(1.1 * panda.parameters())))
    np.testing.assert_allclose(other.mass_matrix(q), 1.1 * panda.mass_matrix(q), rtol=1e-13)
    np.testing.assert_array_equal(other.regressor(q, v, w, a), panda.regressor(q, v, w, a))


# ----------------------------------------------------------------------------- the 2R
@pytest.mark.parametrize("gravity,g", [(None, 0.0), ((0.0, -9.81, 0.0), 9.81)])
def test_planar2r_urdf_equals_analytic(gravity, g, rng):
    """The shipped URDF (Table 1) against the analytic 2R (paper (37), (38)): M, C, N and
    Y rho to 1e-12. The URDF has 20 parameters, the analytic model 3 (or 5 with gravity),
    so the regressors are compared through Y rho."""
    opts = {} if gravity is None else {"gravity": gravity}
    pin2r = load_robot("planar2r", **opts)
    ana = Planar2R(g=g)
    assert pin2r.n_params == 20 and ana.n_params == (5 if g else 3)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        v, w, a = rng.normal(0, 2, 2), rng.normal(0, 2, 2), rng.normal(0, 5, 2)
        np.testing.assert_allclose(pin2r.mass_matrix(q), ana.mass_matrix(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin2r.coriolis(q, v), ana.coriolis(q, v), rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin2r.gravity(q), ana.gravity(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin2r.regressor(q, v, w, a) @ pin2r.parameters(),
                                   ana.regressor(q, v, w, a) @ ana.parameters(), rtol=0, atol=1e-12)


def test_planar2r_paper_parameters_from_urdf():
    """r1 = M11 - 2 r3 at q2 = pi/2 etc. recover rho = (1.5, 0.64, 0.4) from the URDF."""
    m = load_robot("planar2r")
    M0 = m.mass_matrix([0.0, 0.0])
    Mh = m.mass_matrix([0.0, np.pi / 2])
    r3 = M0[0, 1] - Mh[0, 1]
    np.testing.assert_allclose([Mh[0, 0], Mh[1, 1], r3], [1.5, 0.64, 0.4], rtol=1e-13)


# ----------------------------------------------------------------------------- locking
def test_locked_joints_of_the_panda():
    with pytest.raises(URDFError, match="panda_finger_joint2.*mimics"):
        load_robot("panda", locked_joints=())  # the second finger mimics the first
    full = load_robot("panda", locked_joints=["panda_finger_joint2"])
    assert full.n_dof == 8  # the first finger joint is free
    locked = load_robot("panda")
    # locking merges the fingers into the hand: same total mass
    np.testing.assert_allclose(full.body_parameters()[:, 0].sum(), locked.body_parameters()[:, 0].sum(),
                               rtol=1e-12)


def test_unknown_locked_joint():
    with pytest.raises(URDFError, match="locked_joints"):
        load_robot("panda", locked_joints=["no_such_joint"])


def test_locked_configuration_moves_the_payload():
    a = load_robot("panda", lock_configuration={"panda_finger_joint1": 0.0,
                                                "panda_finger_joint2": 0.0})
    b = load_robot("panda", lock_configuration={"panda_finger_joint1": 0.04,
                                                "panda_finger_joint2": 0.04})
    # opening the fingers symmetrically keeps the hand's mass, changes its inertia
    assert a.body_parameters()[6, 0] == pytest.approx(b.body_parameters()[6, 0], rel=1e-12)
    assert not np.allclose(a.body_parameters()[6, 4:], b.body_parameters()[6, 4:], rtol=1e-6)


# ----------------------------------------------------------------------------- errors
_JOINT = """<joint name="j1" type="{t}"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/>{extra}</joint>"""
_LINKS = """<link name="a"/><link name="b"><inertial><mass value="1"/>
<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>"""


def _urdf(tmp_path, jtype="revolute", extra="", body=None):
    text = body if body is not None else f'<robot name="r">{_LINKS}{_JOINT.format(t=jtype, extra=extra)}</robot>'
    p = tmp_path / "r.urdf"
    p.write_text(text)
    return p


def test_valid_minimal_urdf(tmp_path):
    m = load_robot(_urdf(tmp_path))
    assert m.n_dof == 1 and m.n_params == 10
    # a unit point... unit mass at the axis with izz = 1: M = 1
    np.testing.assert_allclose(m.mass_matrix([0.3]), [[1.0]], rtol=1e-14)


def test_missing_urdf(tmp_path):
    with pytest.raises(URDFError, match="an existing URDF file"):
        load_robot(tmp_path / "nope.urdf")
    assert issubclass(URDFError, ValidationError) and issubclass(URDFError, ValueError)


@pytest.mark.parametrize("text,match", [
    ("<robot name='r'><link name='a'/><joint", "well-formed XML"),
    ("", "well-formed XML"),
    ("<sdf version='1.6'/>", "root element <robot>"),
    (f"<robot name='r'>{_LINKS}{_JOINT.format(t='weird', extra='')}</robot>", "joint types"),
    ("<robot name='r'><link name='a'/></robot>", "at least one revolute or prismatic"),
])
def test_unparsable_urdf(tmp_path, text, match):
    with pytest.raises(URDFError, match=match):
        load_robot(_urdf(tmp_path, body=text))


@pytest.mark.parametrize("jtype,match", [
    ("floating", "free-flyer"), ("planar", "planar joint"), ("continuous", "continuous"),
])
def test_unsupported_joint_types(tmp_path, jtype, match):
    with pytest.raises(URDFError, match=match) as exc:
        load_robot(_urdf(tmp_path, jtype))
    assert "j1" in str(exc.value)


def test_continuous_joint_as_revolute(tmp_path):
    m = load_robot(_urdf(tmp_path, "continuous"), continuous="revolute")
    assert m.n_dof == 1
    np.testing.assert_allclose(m.mass_matrix([5.0]), [[1.0]], rtol=1e-14)


def test_unlocked_mimic_joint(tmp_path):
    body = (f'<robot name="r">{_LINKS}<link name="c"/>{_JOINT.format(t="revolute", extra="")}'
            '<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j1"/></joint></robot>')
    with pytest.raises(URDFError, match="mimic"):
        load_robot(_urdf(tmp_path, body=body))
    assert load_robot(_urdf(tmp_path, body=body), locked_joints=["j2"]).n_dof == 1


def test_root_joint_model_rejected():
    """A Pinocchio model with a spherical joint (not from a URDF) is refused by type."""
    import pinocchio as pin

    m = pin.Model()
    m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(URDFError, match="JointModelSpherical"):
        PinocchioModel(m)


def test_unknown_robot_name_lists_known_ones():
    with pytest.raises(ValidationError) as exc:
        load_robot("kuka")
    for name in ROBOTS:
        assert name in str(exc.value)


def test_unknown_option():
    with pytest.raises(ValidationError, match="keyword options"):
        load_robot("planar2r", gravty=(0, 0, 0))


def test_missing_extra_names_the_install_command(monkeypatch, tmp_path):
    """Without the example-robot-data models the error names `pip install tvic[robots]`."""
    import importlib.metadata as md

    def no_dist(name):
        raise md.PackageNotFoundError(name)

    monkeypatch.setattr(md, "distribution", no_dist)
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    monkeypatch.delenv("EXAMPLE_ROBOT_DATA_MODEL_DIR", raising=False)
    monkeypatch.setitem(sys.modules, "example_robot_data", None)
    monkeypatch.setitem(sys.modules, "example_robot_data.path", None)
    for name in ("panda", "ur5"):
        with pytest.raises(MissingDependencyError, match=r"pip install tvic\[robots\]"):
            load_robot(name)
    assert load_robot("planar2r").n_dof == 2  # shipped with tvic: still works


@settings(max_examples=40, deadline=None)
@given(st.text(min_size=1, max_size=12).filter(lambda s: s.strip().lower() not in ROBOTS
                                                and "/" not in s and "\\" not in s and "." not in s
                                                and "\x00" not in s))
def test_any_other_name_is_a_validation_error(name):
    with pytest.raises(ValidationError):
        load_robot(name)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=9))
def test_state_validation(q):
    m = load_robot("planar2r")
    arr = np.array(q, dtype=float)
    if arr.shape == (2,) and np.all(np.isfinite(arr)):
        assert m.mass_matrix(arr).shape == (2, 2)
    else:
        with pytest.raises(ValidationError):
            m.mass_matrix(arr)
