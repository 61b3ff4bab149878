"""URDFs (and Pinocchio models) the compiled tree cannot represent are refused with a typed
error (URDFError, a ValueError) naming the joint, never run wrongly: a closed chain, a
floating base, a mimic joint, unsupported joint types, links whose inertia is not physical
(NaN or negative mass, a negative principal moment, the triangle inequality violated), and
Pinocchio models with joints out of depth-first order or non-physical bodies."""
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings, strategies as st

from tvic.models.pinocchio_model import PinocchioModel, URDFError

LINK = """<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/>
<inertia ixx="{ixx}" ixy="{ixy}" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>"""


def joint(name, parent, child, jtype="revolute", extra=""):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>{extra}</joint>')


def link(name, mass="1.0", ixx="0.01", ixy="0", iyy="0.01", izz="0.01"):
    return LINK.format(name=name, mass=mass, ixx=ixx, ixy=ixy, iyy=iyy, izz=izz)


def robot(*parts):
    return '<robot name="r"><link name="base"/>' + "".join(parts) + "</robot>"


def test_a_valid_two_link_urdf_builds():
    m = PinocchioModel.from_urdf_string(robot(joint("j1", "base", "a"), link("a"),
                                              joint("j2", "a", "b"), link("b")))
    assert m.n_dof == 2 and m.compiled() is not None


def test_closed_chain_is_refused_naming_the_joint():
    xml = robot(joint("j1", "base", "a"), link("a"), joint("j2", "a", "b"), link("b"),
                joint("j3", "base", "b"))
    with pytest.raises(URDFError, match="j3.*closes a loop.*'b'.*'j2'") as e:
        PinocchioModel.from_urdf_string(xml)
    assert e.value.joint == "j3"


def test_a_cycle_without_root_is_refused():
    xml = ('<robot name="r">' + link("a") + link("b") + joint("j1", "a", "b") + joint("j2", "b", "a")
           + "</robot>")
    with pytest.raises(URDFError, match="closed chain|one root"):
        PinocchioModel.from_urdf_string(xml)


def test_joint_to_an_undefined_link_is_refused():
    with pytest.raises(URDFError, match="j1.*child link 'nowhere'") as e:
        PinocchioModel.from_urdf_string(robot(joint("j1", "base", "nowhere")))
    assert e.value.joint == "j1"


@pytest.mark.parametrize("jtype", ["floating", "planar", "spherical", "screw"])
def test_unsupported_joint_types_name_the_joint(jtype):
    xml = robot(joint("j1", "base", "a"), link("a"), joint("jx", "a", "b", jtype=jtype), link("b"))
    with pytest.raises(URDFError, match="'jx'") as e:
        PinocchioModel.from_urdf_string(xml)
    assert e.value.joint == "jx"


def test_mimic_joint_names_the_joint():
    xml = robot(joint("j1", "base", "a"), link("a"),
                joint("j2", "a", "b", extra='<mimic joint="j1" multiplier="1"/>'), link("b"))
    with pytest.raises(URDFError, match="'j2' mimics 'j1'") as e:
        PinocchioModel.from_urdf_string(xml)
    assert e.value.joint == "j2"


@pytest.mark.parametrize("kw,match", [
    (dict(mass="nan"), "mass nan"),
    (dict(mass="-1"), "negative mass"),
    (dict(mass="inf"), "mass inf"),
    (dict(ixx="nan"), "not finite"),
    (dict(ixx="-0.01"), "negative principal moment"),
    # principal moments 0.01, 0.01, 0.05: 0.01 + 0.01 < 0.05
    (dict(izz="0.05"), "triangle inequality"),
    (dict(ixx="0.02", iyy="0.02", ixy="0.03"), "negative principal moment"),
    (dict(mass="heavy"), "not a number"),
])
def test_non_physical_link_inertia_is_refused(kw, match):
    xml = robot(joint("j1", "base", "a"), link("a"), joint("j2", "a", "b"), link("b", **kw))
    with pytest.raises(URDFError, match=f"link 'b' \\(joint 'j2'\\).*{match}") as e:
        PinocchioModel.from_urdf_string(xml)
    assert e.value.joint == "j2" and e.value.link == "b"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3))
def test_triangle_inequality_boundary(moments):
    """Principal moments (a, b, c): accepted exactly when each is at most the sum of the
    other two (beyond rounding)."""
    a, b, c = sorted(moments)
    assume(abs(a + b - c) > 1e-6)
    xml = robot(joint("j1", "base", "a"),
                link("a", ixx=repr(a), iyy=repr(b), izz=repr(c)))
    if a + b >= c:
        assert PinocchioModel.from_urdf_string(xml).n_dof == 1
    else:
        with pytest.raises(URDFError, match="triangle"):
            PinocchioModel.from_urdf_string(xml)


def _pin_model(parents, inertia=None):
    m = pin.Model()
    for i, par in enumerate(parents):
        m.addJoint(par, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.2])), f"j{i + 1}")
        Y = pin.Inertia(1.0, np.array([0.1, 0.0, 0.0]), 0.01 * np.eye(3)) if inertia is None or i != 1 else inertia
        m.appendBodyToJoint(i + 1, Y, pin.SE3.Identity())
    return m


def test_pinocchio_model_out_of_depth_first_order_is_refused():
    # j3 hangs from j1 but comes after j2 (also on the base): j1's subtree is not contiguous
    with pytest.raises(URDFError, match="depth-first.*j3") as e:
        PinocchioModel(_pin_model([0, 0, 1]))
    assert e.value.joint == "j3"
    assert PinocchioModel(_pin_model([0, 1, 0])).n_dof == 3  # depth-first: fine


def test_pinocchio_model_with_negative_mass_is_refused():
    bad = pin.Inertia(-1.0, np.zeros(3), 0.01 * np.eye(3))
    with pytest.raises(URDFError, match="j2.*negative mass") as e:
        PinocchioModel(_pin_model([0, 1], inertia=bad))
    assert e.value.joint == "j2"


def test_pinocchio_continuous_joint_is_refused():
    m = pin.Model()
    m.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "wheel")
    m.appendBodyToJoint(1, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(URDFError, match="'wheel'") as e:
        PinocchioModel(m)
    assert e.value.joint == "wheel"


def test_shipped_and_example_robots_pass_the_checks():
    from tvic.models.robots import load_robot

    for name in ("panda", "ur5", "planar2r"):
        assert load_robot(name).compiled() is not None
