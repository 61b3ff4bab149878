"""The MRAC closed-loop certificate, Theorem 1 over a box, the box enclosures of M(q), the
suggestions and the safe-stiffness map (issue 12).

References: the loop's ODE integrated by RK4 (for the Lyapunov derivative), the 2R's
inertia matrix written out from SPEC section 1 (hand cases), dense brute-force samples (for
the enclosures and the lower bounds), and the closed forms of docs/certificates.md section 10.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic.certificates import (ConfigurationBox, EnclosureError, check_closed_loop, loop_matrices,
                               mass_enclosure, stiffness_map, suggest_mrac)
from tvic.certificates.enclosure import MassEnclosure, cos_interval, sin_interval
from tvic.cli import app
from tvic.controllers.laws import theorem2_damping
from tvic.models import Planar2R
from tvic.profiles import Diagonal, Sinusoid

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
R1, R2, R3 = 1.5, 0.64, 0.4          # SPEC section 1, Table 1
PAPER_K = Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], np.pi, [0.0, -np.pi / 2]))


def M_hand(q2):
    c = np.cos(q2)
    return np.array([[R1 + 2 * R3 * c, R2 + R3 * c], [R2 + R3 * c, R2]])


def Mdot_hand(q2, dq2):
    """M' of SPEC's 2R: d/dt of cos q2 is -sin q2 q2'."""
    s = np.sin(q2)
    return -R3 * s * dq2 * np.array([[2.0, 1.0], [1.0, 0.0]])


def sym(A):
    return 0.5 * (A + A.T)


@pytest.fixture(scope="module")
def arm():
    return Planar2R.paper()


# ---------------------------------------------------------------------------- derivation
@pytest.mark.parametrize("c", [0, 1])
def test_lyapunov_derivative_along_the_loop_matches_rk4(arm, c):
    """V = |M e' + gamma e|^2/2 + mu |e|^2/2 along the loop (c = 1: (31)-(32) with D from
    the law kernel; c = 0: the exact loop M s' + K M s/gamma = 0): the central difference of
    V over an RK4 integration equals -z^T Q z (section 10), and S = K/gamma - X is the Schur
    complement of Q."""
    g, mu = 0.7, 0.3
    qbar = np.array([0.3, -0.9])
    K0 = np.diag([6.0, 2.5])

    def K(t):
        return K0 + np.diag([2.0, 1.0]) * np.sin(3 * t)

    def rhs(t, x):
        e, de = x[:2], x[2:]
        q = qbar + e
        M = arm.mass_matrix(q)
        C = arm.coriolis(q, de)
        Md = C + C.T
        D = np.empty((2, 2))
        theorem2_damping(g, np.ascontiguousarray(K(t)), M, D)
        stiff = K(t) - (0.0 if c else g * Md @ np.linalg.inv(M))
        return np.concatenate([de, np.linalg.solve(M, -D @ de - stiff @ e)])

    def V(x):
        e, de = x[:2], x[2:]
        p = arm.mass_matrix(qbar + e) @ de + g * e
        return 0.5 * p @ p + 0.5 * mu * e @ e

    def rk4(t, x, h):
        k1 = rhs(t, x); k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2); k4 = rhs(t + h, x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    rng = np.random.default_rng(7)
    for _ in range(4):
        x0 = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-2, 2, 2)])
        t0 = float(rng.uniform(0, 2))
        h = 1e-4
        dV = (V(rk4(t0, x0, h)) - V(rk4(t0, x0, -h))) / (2 * h)
        e, de = x0[:2], x0[2:]
        q = qbar + e
        M = arm.mass_matrix(q)
        G = np.linalg.inv(M)
        C = arm.coriolis(q, de)
        Md = C + C.T
        p = M @ de + g * e
        A = mu * g * G
        N = G @ (mu * np.eye(2) - c * g * Md)
        B = K(t0) / g - sym(Md @ G)
        assert dV == pytest.approx(-(e @ A @ e - e @ N @ p + p @ B @ p), rel=1e-6, abs=1e-9)
        dM = np.stack([(lambda Cl: Cl + Cl.T)(arm.coriolis(q, np.eye(2)[l])) for l in range(2)])
        S, _ = loop_matrices(K(t0), M, dM, de[None], g, c, mu)
        schur = B - 0.25 * N.T @ np.linalg.inv(A) @ N
        np.testing.assert_allclose(S[0], schur, rtol=1e-10, atol=1e-10)


# ---------------------------------------------------------------------------- hand cases
def _point_box(q, v):
    q, v = np.asarray(q, float), np.asarray(v, float)
    return ConfigurationBox(q, q, v, v)


def test_loop_hand_pass_and_fail(arm):
    """A single configuration and velocity: the margin is lambda_min(K/gamma - X) with X from
    SPEC's M and M' (c = 1, the paper's (31)), for a slow arm (pass) and a fast one (fail)."""
    g, mu = 0.5, 0.2
    K = np.diag([3.0, 2.0])
    q = np.array([0.2, -1.1])
    M = M_hand(q[1]); G = np.linalg.inv(M)
    for dq2, expect in ((0.3, "pass"), (25.0, "fail")):
        Md = Mdot_hand(q[1], dq2)
        X = 0.5 * sym(Md @ G) + mu / (4 * g) * G + g / (4 * mu) * sym(Md @ G @ Md)
        hand = np.linalg.eigvalsh(K / g - X)[0]
        assert (hand > 0) == (expect == "pass")
        cert = check_closed_loop(arm, K, g, _point_box(q, [0.0, dq2]), t_span=(0, 1),
                                 lambda_dot=False, mu=mu, conditions=("loop",))
        row = cert.condition("loop")
        assert row.status == expect and row.gate and row.certified
        assert row.margin == pytest.approx(hand, rel=1e-10)
        assert not cert.condition("loop-sampled").gate


def test_theorem1_hand_ratio_threshold(arm):
    """At rest sym(K M) > 0 iff k1 k2/(k1 + k2)^2 > m12^2/(4 m11 m22) (2 x 2 determinant):
    at q2 = -pi/4 the threshold is 0.1610, k = (2, 1) gives 0.222 (pass), (5, 1) 0.139
    (fail); the margin is lambda_min(sym(K M))/gamma."""
    q = np.array([np.pi / 4, -np.pi / 4])
    M = M_hand(q[1])
    thr = M[0, 1] ** 2 / (4 * M[0, 0] * M[1, 1])
    assert thr == pytest.approx(0.1610, abs=1e-4)
    for k, expect in (((2.0, 1.0), "pass"), ((5.0, 1.0), "fail")):
        r = k[0] * k[1] / (k[0] + k[1]) ** 2
        assert (r > thr) == (expect == "pass")
        K = np.diag(k)
        cert = check_closed_loop(arm, K, 0.04, _point_box(q, [0.0, 0.0]), t_span=(0, 1),
                                 conditions=("kd",))
        assert cert.condition("kd").status == expect
        assert cert.condition("kd").margin == pytest.approx(
            np.linalg.eigvalsh(sym(K @ M))[0] / 0.04, rel=1e-10)


def test_theorem1_fails_only_between_samples(arm):
    """phi(q2) = m12^2/(4 m11 m22) is largest at q2 = 0. With a stiffness ratio whose
    k1 k2/(k1 + k2)^2 lies between phi(0.5) and phi(0), the grid q2 = +-0.5 sees sym(K M) > 0,
    the branch and bound finds the violation at q2 = 0 (the centre of the box)."""
    def phi(q2):
        M = M_hand(q2)
        return M[0, 1] ** 2 / (4 * M[0, 0] * M[1, 1])

    r = 0.5 * (phi(0.5) + phi(0.0))
    # k1/(k1 + 1)^2 = r  ->  r k1^2 + (2 r - 1) k1 + r = 0, larger root
    k1 = ((1 - 2 * r) + np.sqrt((1 - 2 * r) ** 2 - 4 * r * r)) / (2 * r)
    K = np.diag([k1, 1.0])
    box = ConfigurationBox([0.3, -0.5], [0.3, 0.5], [0.0, 0.0], [0.0, 0.0], n_q=2)
    cert = check_closed_loop(arm, K, 0.04, box, t_span=(0, 1), conditions=("kd",))
    assert cert.condition("kd-sampled").status == "pass"
    row = cert.condition("kd")
    assert row.status == "fail" and row.certified
    assert row.where["q"][1] == pytest.approx(0.0, abs=1e-12)
    assert row.margin == pytest.approx(np.linalg.eigvalsh(sym(K @ M_hand(0.0)))[0] / 0.04, rel=1e-10)
    assert row.margin < 0


def test_paper_schedule_loop_certified_theorem1_not(arm):
    """The paper's K(t), gamma = 0.04 over the box of its motion: the closed loop is
    certified (margin about 22 1/s, every rate of K), Theorem 1's K_D fails (-13.6)."""
    box = ConfigurationBox([0.2, -1.5], [1.4, 0.0], [-4, -4], [4, 4])
    cert = check_closed_loop(arm, PAPER_K, 0.04, box, t_span=(0, 2))
    loop, kd = cert.condition("loop"), cert.condition("kd")
    assert loop.status == "pass" and loop.certified and 0 < loop.lower_bound <= loop.margin
    assert kd.status == "fail" and kd.margin < -10
    assert not cert.passed


# ---------------------------------------------------------------------------- enclosures
def test_interval_functions_contain_dense_samples(rng):
    for _ in range(200):
        a = rng.uniform(-10, 10)
        b = a + rng.uniform(0, 7)
        x = np.linspace(a, b, 2001)
        lo, hi = cos_interval(a, b)
        assert lo <= np.cos(x).min() + 1e-15 and np.cos(x).max() <= hi + 1e-15
        lo, hi = sin_interval(a, b)
        assert lo <= np.sin(x).min() + 1e-15 and np.sin(x).max() <= hi + 1e-15


def _check_enclosure(model, enc, lo, hi, rng, n=400):
    bb = enc.box(lo, hi)
    E = np.eye(model.n_dof)
    Q = lo + (hi - lo) * rng.random((n, lo.size))
    Q = np.vstack([Q, lo, hi])
    for q in Q:
        M = model.mass_matrix(q)
        assert np.all(bb.M_lo <= M) and np.all(M <= bb.M_hi)
        for l in range(model.n_dof):
            C = model.coriolis(q, E[l])
            dM = C + C.T
            assert np.all(bb.dM_lo[l] <= dM) and np.all(dM <= bb.dM_hi[l])
    return bb


def test_box_bounds_never_below_brute_force_2r(arm, rng):
    enc = mass_enclosure(arm)
    assert enc.residual < 1e-12
    for _ in range(20):
        c = rng.uniform(-3, 3, 2)
        r = rng.uniform(0, 1.5, 2)
        _check_enclosure(arm, enc, c - r, c + r, rng)


def test_box_bounds_never_below_brute_force_panda(rng):
    pytest.importorskip("pinocchio")
    from tvic.models.robots import load_robot

    try:
        panda = load_robot("panda")
    except Exception as exc:  # example-robot-data missing
        pytest.skip(f"Panda not available: {exc}")
    enc = mass_enclosure(panda)
    for r in (0.3, 0.05, 0.005):
        c = rng.uniform(-1.5, 1.5, 7)
        _check_enclosure(panda, enc, c - r, c + r, rng, n=100)


def test_enclosure_refuses_models_without_a_degree(arm):
    class Other(Planar2R):
        pass

    from tvic.certificates import enclosure as enc_mod

    class NotRegistered:
        n_dof = 2

    with pytest.raises(EnclosureError):
        MassEnclosure(NotRegistered())
    # a wrong degree claim is caught by the self-check
    enc_mod.register_trig_degrees(Other, lambda m: (0, 0))
    try:
        with pytest.raises(EnclosureError):
            MassEnclosure(Other())
    finally:
        enc_mod._DEGREES.pop(Other)


def test_rigorous_lower_bounds_below_dense_brute_force(arm):
    """Certified lower bounds never exceed the minimum over a dense grid of (t, q2) at every
    velocity vertex (q1 does not enter M)."""
    K = Diagonal(Sinusoid([5.0, 4.0], [1.0, 1.0], np.pi, [0.0, -np.pi / 2]))
    box = ConfigurationBox([0.5, -1.2], [0.5, -0.2], [-2, -2], [2, 2])
    g = 0.04
    cert = check_closed_loop(arm, K, g, box, t_span=(0, 2))
    kd, loop = cert.condition("kd"), cert.condition("loop")
    assert kd.status == "pass" and loop.status == "pass"
    t = np.linspace(0, 2, 201)
    q2 = np.linspace(-1.2, -0.2, 201)
    W = box.velocity_vertices()
    Kt = np.stack([K(tt) for tt in t])
    low_kd, low_loop = np.inf, np.inf
    for qq in q2:
        M = M_hand(qq)
        G = np.linalg.inv(M)
        for v in W:
            Md = Mdot_hand(qq, v[1])
            A = (Kt @ M + M @ Kt) / (2 * g) - 0.5 * Md
            low_kd = min(low_kd, np.linalg.eigvalsh(A)[:, 0].min())
            X = sym(Md @ G) + loop_mu(cert) / (4 * g) * G
            low_loop = min(low_loop, np.linalg.eigvalsh(Kt / g - X)[:, 0].min())
    # both the dense minimum and the reported margin are values at points of the box: upper
    # bounds of the infimum; the certified lower bound lies below both
    assert kd.lower_bound <= min(low_kd, kd.margin)
    assert 0 < loop.lower_bound <= min(low_loop, loop.margin)
    assert abs(low_kd - kd.margin) < 0.02 * abs(kd.margin)
    assert abs(low_loop - loop.margin) < 0.02 * abs(loop.margin)


def loop_mu(cert):
    return cert.mu


# ---------------------------------------------------------------------------- suggestions
def test_suggestion_applied_passes_and_gamma_limit_is_sharp(arm):
    box = ConfigurationBox([0.2, -1.5], [1.4, 0.0], [-4, -4], [4, 4])
    s = suggest_mrac(arm, PAPER_K, 0.04, box, t_span=(0, 2))
    assert s.gamma_max["kd"] == 0.0                  # sym(K M) indefinite: no gamma helps
    assert 0 < s.theta_max < 1 and s.repaired_stiffness is not None
    assert s.check is not None and s.check.passed    # the repaired schedule, rigorously
    assert s.check.condition("kd").status == "pass" and s.check.condition("loop").status == "pass"
    # the gamma limit of the loop at the samples: just above fails, just below passes
    gmax = s.gamma_max["loop"]
    mup = check_closed_loop(arm, PAPER_K, 0.04, box, t_span=(0, 2), conditions=("loop",),
                            max_boxes=1).mu / 0.04
    for f, expect in ((1.03, "fail"), (0.97, "pass")):
        g = f * gmax
        c = check_closed_loop(arm, PAPER_K, g, box, t_span=(0, 2), conditions=("loop",),
                              mu=mup * g, max_boxes=1)
        assert c.condition("loop-sampled").status == expect


# ---------------------------------------------------------------------------- map
def test_map_boundary_points_pass_inside_fail_outside(arm):
    box = ConfigurationBox([0.2, -1.5], [1.4, 0.0], [-1, -1], [1, 1])
    m = stiffness_map(arm, 0.5, box, k_range=(0.2, 50.0), n_grid=15, verify=3)
    assert m.boundary["kd"].size and m.boundary["loop"].size
    assert len(m.verified) == 6
    for v in m.verified:
        assert v["inside_status"] == "pass", v
        assert v["outside_status"] == "fail", v
    # at the isotropic ray sym(K M) = k M > 0: Theorem 1 accepts large isotropic stiffness
    i = len(m.k_i) - 1
    assert m.margins["kd"][i, i] > 0


# ---------------------------------------------------------------------------- CLI
runner = CliRunner()


def _run(*args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def test_cli_2r_scenario_passes_and_the_paper_stiffness_fails(tmp_path):
    res = _run("check", EXAMPLES / "check_2r.toml", "-o", tmp_path / "a", "-q")
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "a" / "certificate.json").read_text())
    gates = [(c["key"], c["status"]) for c in doc["controllers"]["mrac (over the box)"]["conditions"]
             if c["gate"]]
    assert gates == [("loop", "pass"), ("kd", "pass")]
    res = _run("check", EXAMPLES / "check_2r.toml", "-o", tmp_path / "b", "-q", "--suggest",
               "--set", "stiffness.offset=[5.0,5.0]", "--set", "stiffness.amplitude=[4.0,4.0]")
    assert res.exit_code == 1
    rep = tmp_path / "b" / "repaired.toml"
    assert rep.is_file()
    res = _run("check", rep, "-o", tmp_path / "c", "-q")
    assert res.exit_code == 0, res.output


def test_cli_map_writes_a_figure(tmp_path):
    res = _run("check", EXAMPLES / "check_2r.toml", "-o", tmp_path / "m", "-q", "--map")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "m" / "stiffness_map_mrac.png").is_file()
    m = json.loads((tmp_path / "m" / "stiffness_map_mrac.json").read_text())
    assert len(m["k_i"]) == 31


def test_cli_help_shows_the_default_folder():
    import re

    res = _run("check", "--help")
    text = re.sub(r"[\u2502\s]+", " ", res.output)       # rich's box border and wrapping
    assert "results/(scenario name)/check" in text.replace("/ ", "/")
    assert "results//check" not in text


def test_cli_panda_scenario_passes_and_fails(tmp_path):
    pytest.importorskip("pinocchio")
    from tvic.models.robots import load_robot

    try:
        load_robot("panda")
    except Exception as exc:
        pytest.skip(f"Panda not available: {exc}")
    args = ("check", EXAMPLES / "check_panda.toml", "-q", "--q-margin", "0.01", "--dq-margin", "0.1")
    res = _run(*args, "-o", tmp_path / "p")
    assert res.exit_code == 0, res.output
    res = _run(*args, "-o", tmp_path / "f", "--set", "controllers.0.gamma=300.0")
    assert res.exit_code == 1
    doc = json.loads((tmp_path / "f" / "certificate.json").read_text())
    loop = [c for c in doc["controllers"]["mrac (over the box)"]["conditions"] if c["key"] == "loop"][0]
    assert loop["status"] == "fail" and loop["certified"]


# ---------------------------------------------------------------------------- validation
from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tvic.errors import ValidationError  # noqa: E402

_BOX = ConfigurationBox([0.2, -1.0], [0.4, -0.5], [-1, -1], [1, 1])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(gamma=st.floats(allow_nan=True, allow_infinity=True, width=64),
       t1=st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_hypothesis_check_closed_loop_validates(arm, gamma, t1):
    assume(not (np.isfinite(gamma) and gamma > 0 and np.isfinite(t1) and t1 > 0))
    with pytest.raises(ValidationError):
        check_closed_loop(arm, np.eye(2), gamma, _BOX, t_span=(0.0, t1), max_boxes=1)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(i=st.integers(-3, 4), j=st.integers(-3, 4), lo=st.floats(-10, 10), hi=st.floats(-10, 10))
def test_hypothesis_stiffness_map_validates(arm, i, j, lo, hi):
    assume(not (0 <= i < 2 and 0 <= j < 2 and i != j and 0 < lo < hi))
    with pytest.raises(ValidationError):
        stiffness_map(arm, 1.0, _BOX, joints=(i, j), k_range=(lo, hi), n_grid=3)


def test_box_and_conditions_are_validated(arm):
    with pytest.raises(ValidationError):
        check_closed_loop(arm, np.eye(2), 1.0, "box", t_span=(0, 1))
    with pytest.raises(ValidationError):
        check_closed_loop(arm, np.eye(2), 1.0, _BOX, t_span=(0, 1), conditions=("3a",))
    with pytest.raises(ValidationError):
        check_closed_loop(arm, np.eye(3), 1.0, _BOX, t_span=(0, 1))
    with pytest.raises(ValidationError):
        ConfigurationBox([0.0], [1.0], [-1.0], [1.0]).around(None, (0, 1))
    with pytest.raises(ValidationError):
        suggest_mrac(arm, np.eye(2), 1.0, _BOX, t_span=(0, 1), safety=1.5)
