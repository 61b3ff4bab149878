"""The physically consistent projection inside the compiled MRAC step (issue 13).

References, none of them the code under test: numpy.linalg.eigh for the 4 x 4 Jacobi
eigensolver; Pinocchio's PseudoInertia (the map pi -> J and back) with numpy's eigenvalue
clip for the Frobenius-nearest point, and the variational inequality of a projection onto
a convex set; the engine's forward-Euler and RK4 combinations written out here for the
invariance of the set; eigenvalues of every logged estimate's pseudo-inertias and mass
matrix (Pinocchio's CRBA at the estimate) for a closed-loop run.
"""
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tvic._nb import sym_eig4_into
from tvic.controllers import MRAC, Adaptation, ImpedanceTask
from tvic.controllers import adaptation as AD
from tvic.errors import ValidationError
from tvic.models.planar2r import Planar2R
from tvic.models.robots import load_robot
from tvic.profiles import Constant, Diagonal, Sinusoid
from tvic.simulation import simulate

num = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
EPS = 1e-3


def _J(pi):
    """Pinocchio's pseudo-inertia of ten parameters (the reference map)."""
    return pin.PseudoInertia.FromDynamicParameters(np.asarray(pi, float)).toMatrix()


def _pi(J):
    return pin.PseudoInertia.FromMatrix(0.5 * (J + J.T)).toDynamicParameters()


def _ref_project(pi, eps):
    """Frobenius-nearest J >= eps I by numpy's eigh, mapped back by Pinocchio."""
    lam, Q = np.linalg.eigh(_J(pi))
    return _pi((Q * np.maximum(lam, eps)) @ Q.T)


def _arrays(nb, eps=EPS):
    return Adaptation(projection="physical", eps=eps).physical_arrays(10 * nb)


def _project(x, nb, eps=EPS):
    _, jmap, jinv, e = _arrays(nb, eps)
    out = np.empty_like(x)
    AD.project_bodies_into(x, nb, jmap, jinv, e, out, np.zeros((7, 4, 4)))
    return out


def _update(x, g, nb, h, eps=EPS):
    _, jmap, jinv, e = _arrays(nb, eps)
    out = np.array(g, float)
    AD.physical_update(nb, jmap, jinv, e, h, np.asarray(x, float), out, np.zeros((7, 4, 4)))
    return out


def _min_eig(x, nb):
    return min(np.linalg.eigvalsh(_J(x[10 * b:10 * b + 10]))[0] for b in range(nb))


def _tol(x):
    return 1e-11 * (1.0 + np.abs(x).max())


# --- the 4 x 4 eigensolver ---------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.lists(num, min_size=10, max_size=10), st.sampled_from([1e-8, 1.0, 1e6]),
       st.integers(0, 3))
def test_jacobi_eig4_equals_numpy(entries, scale, repeat):
    A = np.zeros((4, 4))
    A[np.triu_indices(4)] = entries
    A = scale * (A + np.triu(A, 1).T)
    if repeat:  # repeated eigenvalues: rebuild A with `repeat + 1` equal ones
        lam, Q = np.linalg.eigh(A)
        lam[:repeat + 1] = lam[0]
        A = (Q * lam) @ Q.T
        A = 0.5 * (A + A.T)
    lam, Q, S = np.empty(4), np.empty((4, 4)), np.empty((4, 4))
    sym_eig4_into(A, lam, Q, S)
    ref = np.linalg.eigvalsh(A)
    big = np.abs(A).max() + 1e-300
    np.testing.assert_allclose(lam, ref, rtol=0, atol=1e-13 * big)
    assert np.all(np.diff(lam) >= 0)
    np.testing.assert_allclose(Q.T @ Q, np.eye(4), rtol=0, atol=1e-13)
    np.testing.assert_allclose((Q * lam) @ Q.T, A, rtol=0, atol=1e-13 * big)


# --- the projection ----------------------------------------------------------------------

def test_pseudo_inertia_map_and_gram_against_pinocchio(rng):
    A, B = AD.pseudo_inertia_map()
    for _ in range(20):
        pi = rng.standard_normal(10)
        np.testing.assert_allclose(A @ pi, _J(pi).ravel(), rtol=0, atol=1e-14)
        np.testing.assert_allclose(B @ _J(pi).ravel(), pi, rtol=0, atol=1e-13)
        a, b = rng.standard_normal(10), rng.standard_normal(10)
        np.testing.assert_allclose(a @ AD.physical_gram() @ b, np.sum(_J(a) * _J(b)),
                                   rtol=1e-13, atol=1e-13)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3), st.data())
def test_compiled_projection_is_the_frobenius_nearest_point(nb, data):
    x = np.array(data.draw(st.lists(num, min_size=10 * nb, max_size=10 * nb)))
    p = _project(x, nb)
    assert _min_eig(p, nb) >= EPS - _tol(x)
    for b in range(nb):
        sl = slice(10 * b, 10 * b + 10)
        np.testing.assert_allclose(p[sl], _ref_project(x[sl], EPS), rtol=0, atol=_tol(x))
        # variational inequality of the projection onto a convex set (in the Frobenius
        # metric of J): <J(x) - J(p), J(z) - J(p)> <= 0 for every z of the set
        for _ in range(5):
            z = _ref_project(np.array(data.draw(st.lists(num, min_size=10, max_size=10))),
                             EPS)
            d = np.sum((_J(x[sl]) - _J(p[sl])) * (_J(z) - _J(p[sl])))
            assert d <= 1e-9 * (1 + np.abs(x).max()) ** 2
    # an estimate inside the set is returned unchanged; the projection is idempotent
    if _min_eig(x, nb) > EPS * (1 + 1e-9):
        np.testing.assert_array_equal(p, x)
    np.testing.assert_allclose(_project(p, nb), p, rtol=0, atol=_tol(x))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 2), st.data())
def test_update_keeps_the_integrator_state_in_the_set(nb, data):
    """Forward Euler over any step <= h and RK4 (stage derivatives arbitrary, each projected
    at its own stage state) keep every pseudo-inertia >= eps when the state starts there."""
    p = 10 * nb
    # a start in the set (clipped slightly above eps, so that rounding keeps it inside)
    x = _project(np.array(data.draw(st.lists(num, min_size=p, max_size=p))), nb,
                 EPS * (1 + 1e-6))
    assert _min_eig(x, nb) >= EPS
    h = data.draw(st.floats(1e-4, 1.0))
    frac = data.draw(st.floats(0.0, 1.0))
    big = data.draw(st.sampled_from([1.0, 1e3]))
    raw = [big * np.array(data.draw(st.lists(num, min_size=p, max_size=p))) for _ in range(4)]
    dt = frac * h
    xe = x + dt * _update(x, raw[0], nb, h)
    assert _min_eig(xe, nb) >= EPS - _tol(xe)
    k1 = _update(x, raw[0], nb, h)
    k2 = _update(x + 0.5 * dt * k1, raw[1], nb, h)
    k3 = _update(x + 0.5 * dt * k2, raw[2], nb, h)
    k4 = _update(x + dt * k3, raw[3], nb, h)
    xr = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert _min_eig(xr, nb) >= EPS - _tol(xr)


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_tangent_projection_keeps_theorem1_inequality(data):
    """At a boundary point, the continuous-time projection (h = 0) never decreases an
    eigenvalue at the floor, and for any true parameters in the set
    ``rho~^T Gamma (Proj(g) - g) <= 0`` with ``Gamma = c G`` (Ioannou and Sun 8.5.3)."""
    x = _project(np.array(data.draw(st.lists(num, min_size=10, max_size=10))), 1)
    lam, Q = np.linalg.eigh(_J(x))
    assume(lam[0] <= EPS * (1 + 1e-9))
    g = np.array(data.draw(st.lists(num, min_size=10, max_size=10)))
    gp = _update(x, g, 1, 0.0)
    D = _J(gp)
    for k in range(4):
        if lam[k] <= EPS * (1 + 1e-9):
            assert Q[:, k] @ D @ Q[:, k] >= -1e-10 * (1 + np.abs(g).max())
    rho = _ref_project(np.array(data.draw(st.lists(num, min_size=10, max_size=10))), EPS)
    G = AD.physical_gram()
    assert (x - rho) @ G @ (gp - g) <= 1e-9 * (1 + np.abs(g).max()) * (1 + np.abs(x).max())
    # a move into the interior is left alone
    np.testing.assert_allclose(_update(x, _pi(np.eye(4)), 1, 0.0), _pi(np.eye(4)), atol=1e-12)


# --- Gamma's structure and the boundary checks -------------------------------------------

@pytest.fixture(scope="module")
def urdf2r():
    return load_robot("planar2r")


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(1e-3, 1e3), min_size=2, max_size=2))
def test_physical_gamma_accepted_and_recovered(c):
    Gam = Adaptation.physical_gamma(2, np.array(c))
    np.testing.assert_allclose(AD.check_physical_gamma(Gam, 2), c, rtol=1e-12)
    # the Gram structure: pi^T Gamma_i pi = c_i |J(pi)|_F^2
    pi = np.arange(1.0, 11.0)
    assert np.isclose(pi @ Gam[:10, :10] @ pi, c[0] * np.sum(_J(pi) ** 2), rtol=1e-12)


def test_wrong_gamma_is_refused_naming_gamma(urdf2r):
    ad = Adaptation(projection="physical", step=1e-3)
    good = Adaptation.physical_gamma(urdf2r, 0.5)
    MRAC(urdf2r, 1.0, good, adaptation=ad)  # accepted
    coupled = good.copy()
    coupled[0, 10] = coupled[10, 0] = 0.1
    wrong = [1.0, np.eye(20), coupled, Adaptation.physical_gamma(urdf2r, [0.5, 1.0]) +
             np.diag(np.r_[np.zeros(19), 0.3])]
    for G in wrong:
        with pytest.raises(ValidationError) as ei:
            MRAC(urdf2r, 1.0, G, adaptation=ad)
        assert ei.value.name == "Gamma"
    with pytest.raises(ValidationError) as ei:
        Adaptation.physical_gamma(urdf2r, [1.0, -1.0])
    assert ei.value.name == "c"


def test_physical_projection_refused_without_bodies(urdf2r):
    with pytest.raises(ValidationError) as ei:
        MRAC(Planar2R(), 1.0, 1.0, adaptation=Adaptation(projection="physical"))
    assert ei.value.name == "adaptation.projection"
    from tvic.models.base_params import BaseParameterModel

    bm = BaseParameterModel(urdf2r)
    with pytest.raises(ValidationError) as ei:
        MRAC(bm, 1.0, 1.0, adaptation=Adaptation(projection="physical"))
    assert ei.value.name == "model"
    with pytest.raises(ValidationError) as ei:
        Adaptation(projection="physical", eps=0.0)
    assert ei.value.name == "adaptation.eps"


def test_initial_state_is_projected(urdf2r):
    eps = 1e-5  # below the URDF 2R's own smallest pseudo-inertia eigenvalue (5e-4)
    c = MRAC(urdf2r, 1.0, Adaptation.physical_gamma(urdf2r, 1.0),
             adaptation=Adaptation(projection="physical", eps=eps))
    x0 = c.initial_state()   # zeros: J = 0, projected to eps I
    assert _min_eig(x0, 2) >= eps - 1e-15
    np.testing.assert_allclose(_J(x0[:10]), eps * np.eye(4), atol=1e-15)
    rho = urdf2r.parameters()
    assert _min_eig(rho, 2) >= eps
    np.testing.assert_allclose(c.initial_state(rho), rho, atol=1e-14)


# --- a closed-loop run -------------------------------------------------------------------

def _mass_min_eig(model, q, pi):
    """lambda_min of M(q; pi) by Pinocchio's joint-torque regressor (M is linear in pi,
    column j = (R(q, 0, e_j) - R(q, 0, 0)) pi; valid for any pi, m = 0 included)."""
    m = model.pinocchio_model
    d = m.createData()
    n = m.nv
    z = np.zeros(n)
    R0 = pin.computeJointTorqueRegressor(m, d, q, z, z).copy()
    M = np.column_stack([(pin.computeJointTorqueRegressor(m, d, q, z, np.eye(n)[j]) - R0) @ pi
                         for j in range(n)])
    return np.linalg.eigvalsh(0.5 * (M + M.T))[0]


def test_closed_loop_estimate_stays_physical_and_mass_matrix_positive(urdf2r):
    """URDF 2R, gains from the true model (the paper's setting), rho_hat(0) = 0, Gamma =
    physical_gamma(model, 0.1), 2 s: the plain law's estimate leaves the
    consistent set (a negative pseudo-inertia eigenvalue and an indefinite M(q; rho_hat));
    with the physical projection every logged estimate's pseudo-inertias are >= eps and
    M(q; rho_hat) is positive definite at every logged q."""
    task = ImpedanceTask(Sinusoid(np.array([0.3, 0.5]), 0.5, 2 * np.pi * 0.5),
                         Diagonal(Constant(np.array([50.0, 50.0]))))
    G = Adaptation.physical_gamma(urdf2r, 0.1)
    runs = {}
    for proj in ("none", "physical"):
        ad = Adaptation(projection=proj, eps=EPS, step=1e-3) if proj == "physical" \
            else Adaptation()
        r = simulate(urdf2r, MRAC(urdf2r, 1.0, G, gain_rho=urdf2r.parameters(),
                                  adaptation=ad), task, horizon=2.0, log_every=10)
        assert r.ok, r.message
        runs[proj] = r
    x, q = runs["physical"].rho_hat, runs["physical"].q
    for k in range(len(x)):
        assert _min_eig(x[k], 2) >= EPS - _tol(x[k])
        assert _mass_min_eig(urdf2r, q[k], x[k]) > 0
    xp, qp = runs["none"].rho_hat, runs["none"].q
    assert min(_min_eig(xp[k], 2) for k in range(len(xp))) < 0
    assert min(_mass_min_eig(urdf2r, qp[k], xp[k]) for k in range(len(xp))) < 0


def test_base_parameter_estimate_of_the_shadow_is_consistent(urdf2r, rng):
    """The shadow scheme of docs/robustness.md: the full regressor is Y_b E (so MRAC on the
    full model is the shadow law), and beta_hat = E pi_hat of a projected pi_hat gives the
    base model the mass matrix of pi_hat (Pinocchio's CRBA), positive definite."""
    from tvic.models.base_params import BaseParameterModel

    bm = BaseParameterModel(urdf2r)
    E = bm.base.projection
    assert E.shape[0] < urdf2r.n_params   # the full set is not identifiable
    for _ in range(10):
        q, dq, w, a = urdf2r.random_state(rng)
        Y = urdf2r.regressor(q, dq, w, a)
        np.testing.assert_allclose(bm.regressor(q, dq, w, a) @ E, Y, rtol=0,
                                   atol=1e-9 * (1 + np.abs(Y).max()))
        pi_hat = _project(3.0 * rng.standard_normal(20), 2)
        beta_hat = E @ pi_hat
        m = urdf2r.pinocchio_model.copy()
        for j in range(1, m.njoints):
            m.inertias[j] = pin.Inertia.FromDynamicParameters(pi_hat[10 * (j - 1):10 * j])
        Mref = pin.crba(m, m.createData(), q)
        Mref = np.triu(Mref) + np.triu(Mref, 1).T
        np.testing.assert_allclose(bm.mass_matrix(q, beta_hat), Mref, rtol=0,
                                   atol=1e-10 * (1 + np.abs(Mref).max()))
        assert np.linalg.eigvalsh(Mref)[0] > 0


# --- the scenario keys and the fault suite's physical law --------------------------------

def _panda_text(adaptation: str, base: bool = False) -> str:
    from pathlib import Path

    t = (Path(__file__).parents[1] / "examples" / "panda.toml").read_text()
    t = t.replace('rho0 = "nominal"\n\n[[controllers]]',
                  f'rho0 = "nominal"\nadaptation = {adaptation}\n\n[[controllers]]', 1)
    if base:
        t = t.replace('[robot]\n', '[robot]\nbase_parameters = true\n', 1)
    return t


def test_scenario_physical_projection_keys(tmp_path):
    from tvic.errors import ConfigError
    from tvic.scenario import load_scenario

    f = tmp_path / "p.toml"
    f.write_text(_panda_text('{ projection = "physical", step = 0.001, eps = 1e-5 }'))
    c = load_scenario(f).controllers["mrac"]
    assert c.adaptation.projection == "physical" and c.adaptation.eps == 1e-5
    # Gamma = 5.0 is the c of blockdiag(c G), G the Gram matrix of pi -> J (Pinocchio's map)
    pi = np.linspace(-1.0, 1.0, 10)
    assert np.isclose(pi @ c.Gamma[:10, :10] @ pi, 5.0 * np.sum(_J(pi) ** 2), rtol=1e-12)
    assert np.count_nonzero(c.Gamma[:10, 10:]) == 0
    f.write_text(_panda_text('{ projection = "physical", eps = 0.0 }'))
    with pytest.raises(ConfigError, match="eps"):
        load_scenario(f)
    f.write_text(_panda_text('{ projection = "physical" }', base=True))
    with pytest.raises(ConfigError, match="full model"):
        load_scenario(f)
    f.write_text(_panda_text('{ projection = "none" }', base=True))
    assert load_scenario(f).plant.n_params < 70   # base_parameters = true loads


def test_fault_suite_physical_law_in_set_figure(urdf2r):
    from tvic.faults import FaultBase, _faults, _figures, run_one

    task = ImpedanceTask(Sinusoid(np.array([0.3, 0.5]), 0.5, 2 * np.pi * 0.5),
                         Diagonal(Constant(np.array([50.0, 50.0]))))
    base = FaultBase("urdf 2r", urdf2r, task, None,
                     MRAC(urdf2r, 1.0, 0.1, gain_rho=urdf2r.parameters()), eps=EPS)
    assert base.laws == ("plain", "sigma", "box", "physical")
    law = base.law("physical")
    # tr(Gamma) kept: c = tr(0.1 I) / (2 tr G)
    assert np.isclose(np.trace(law.Gamma), 0.1 * 20)
    fault = next(f for f in _faults(2) if f.name == "none")
    res = run_one(base, fault, "physical", 1.0)
    fig = _figures(base, "physical", res, None)
    x = res.signals["rho_hat"]
    mine = min(_min_eig(x[k], 2) for k in range(len(x)))
    assert fig["in_set"] == bool(mine >= EPS * (1 - 1e-9) - 1e-12 * np.abs(x).max())
    assert fig["in_set"] and fig["finite"]
    with pytest.raises(ValidationError):
        FaultBase("2r", Planar2R(), task, None, MRAC(Planar2R(), 1.0, 0.1)).law("physical")


@settings(max_examples=50, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3),
                 st.none()))
def test_adaptation_eps_validated(eps):
    """eps must be a finite number > 0; anything else is refused naming adaptation.eps (a
    ValidationError for a bad number, an ArgumentTypeError for a non-number)."""
    ok = isinstance(eps, float) and np.isfinite(eps) and eps > 0
    assume(not ok)
    from tvic.errors import ArgumentTypeError

    with pytest.raises((ValidationError, ArgumentTypeError)) as ei:
        Adaptation(projection="physical", eps=eps)
    assert ei.value.name == "adaptation.eps"


def test_theorem1_lyapunov_decreases_with_the_physical_projection(urdf2r):
    """Theorem 1 with the projection lemma: with the true parameters in the set
    (lambda_min J_i(rho) = 5e-4 >= eps = 1e-5), Gamma = physical_gamma and tau_e = 0,
    V = (s^T M s + rho~^T Gamma rho~) / 2 does not increase, although the projection acts
    (rho_hat(0) = 0 is projected, and the plain law's estimate leaves the set). V is computed
    here from the logged q, dq, q_d, dq_d, rho_hat with Pinocchio's CRBA (the true model
    gives the gains, so Lambda = gamma M^-1). Without the discrete cap (step = 0) the
    integrator's state leaves the set by about one update step (docs/robustness.md)."""
    eps = 1e-5
    rho = urdf2r.parameters()
    assert _min_eig(rho, 2) >= eps
    task = ImpedanceTask(Sinusoid(np.array([0.3, 0.5]), 0.5, 2 * np.pi * 0.5),
                         Diagonal(Constant(np.array([50.0, 50.0]))))
    G = Adaptation.physical_gamma(urdf2r, 0.1)
    pm = urdf2r.pinocchio_model
    pd = pm.createData()
    mins = {}
    for step in (1e-3, 0.0):
        ad = Adaptation(projection="physical", eps=eps, step=step)
        r = simulate(urdf2r, MRAC(urdf2r, 1.0, G, gain_rho=rho, adaptation=ad), task,
                     horizon=2.0, log_every=5)
        assert r.ok, r.message
        s = r.signals
        mins[step] = min(_min_eig(x, 2) for x in s["rho_hat"])
        if step == 0.0:
            continue
        V = np.empty(len(s["t"]))
        for k in range(len(V)):
            M = pin.crba(pm, pd, s["q"][k])
            M = np.triu(M) + np.triu(M, 1).T
            e, de = s["q"][k] - s["q_d"][k], s["dq"][k] - s["dq_d"][k]
            sk = de + 1.0 * np.linalg.solve(M, e)
            rt = s["rho_hat"][k] - rho
            V[k] = 0.5 * (sk @ M @ sk + rt @ G @ rt)
        assert V[-1] < 0.2 * V[0]
        assert np.diff(V).max() <= 1e-9 * V[0]
    assert mins[1e-3] >= eps - 1e-15
    assert mins[0.0] < eps   # the continuous-time projection alone leaves the set
