"""Base parameters and the mismatch models on the compiled tree, against Pinocchio.

- BaseParameterModel.compiled(): Y_b is the base columns of Pinocchio's (polarised)
  regressor; M, C, N and the bias at a base vector rho_b are Pinocchio's at the full vector
  P rho_b (rho_b at the base indices, zeros elsewhere) to 1e-12, and, through the
  base-parameter identity, equal the full model's at any full rho with E rho = rho_b
  (the physical parameters; tolerance from the fit residual of beta); Y_b rho_b =
  M a + C w + N on the compiled kernels alone;
- nominal models (scaling, centre-of-mass offsets, an unknown payload) and payloads compile
  and equal Pinocchio's dynamics of the same models;
- a payload schedule is a time-varying rho: the compiled dynamics at rho(t) are the
  unloaded Pinocchio model's before t_on and the loaded one's after, in full and in base
  parameters.
"""
import numpy as np
import pinocchio as pin
import pytest

from compiled_calls import Compiled
from tvic.models import Planar2R
from tvic.models.base_params import BaseParameterModel
from tvic.models.mismatch import nominal_model, payload_schedule, perturbed, with_payload
from tvic.models.robots import load_robot

TOL = 1e-12


def _rel(x, ref, floor=1e-300):
    return float(np.max(np.abs(np.asarray(x) - ref)) / max(np.max(np.abs(ref)), floor))




@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def base_models(panda):
    return {"panda": BaseParameterModel(panda), "ur5": BaseParameterModel(load_robot("ur5")),
            "planar2r": BaseParameterModel(load_robot("planar2r", gravity=[0, -9.81, 0]))}


@pytest.mark.parametrize("name", ["panda", "ur5", "planar2r"])
def test_base_model_compiled_against_pinocchio(base_models, name):
    bm = base_models[name]
    full = bm.full_model
    c = Compiled(bm)
    rng = np.random.default_rng(7)
    P = np.zeros((full.n_params, bm.n_params))
    P[bm.base.base, np.arange(bm.n_params)] = 1.0
    for rho_b in (bm.parameters(), bm.parameters() * (1 + 0.3 * rng.standard_normal(bm.n_params))):
        rho_full = P @ rho_b  # canonical: zeros at the dependent parameters
        for _ in range(3):
            q, v, w, a = bm.random_state(rng)
            sM = np.abs(full._mass(q, rho_full)).max()
            assert _rel(c.Y(q, v, w, a), bm._regressor(q, v, w, a)) <= TOL
            assert _rel(c.M(q, rho_b), full._mass(q, rho_full)) <= TOL
            assert _rel(c.C(q, v, rho_b), full._coriolis(q, v, rho_full), sM * np.abs(v).max()) <= TOL
            assert _rel(c.N(q, rho_b), full._gravity(q, rho_full), sM) <= TOL
            M, C, N = c.M(q, rho_b), c.C(q, v, rho_b), c.N(q, rho_b)
            assert _rel(c.h(q, v, rho_b), C @ v + N, sM) <= TOL
            assert _rel(c.Y(q, v, w, a) @ rho_b, M @ a + C @ w + N) <= TOL


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_base_model_compiled_has_the_physical_dynamics(base_models, name):
    """At rho_b = E rho (rho the physical parameters), the compiled base dynamics are the
    full model's (Pinocchio at rho). They differ by the dynamics of rho - P E rho, which the
    base structure puts in the regressor's null space up to its fit residual."""
    bm = base_models[name]
    full = bm.full_model
    c = Compiled(bm)
    rho = full.parameters()
    rho_b = bm.base.to_base(rho)
    tol = max(1e3 * bm.base.residual, TOL)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v, w, a = bm.random_state(rng)
        sM = np.abs(full._mass(q, rho)).max()
        assert _rel(c.M(q, rho_b), full._mass(q, rho)) <= tol
        assert _rel(c.C(q, v, rho_b), full._coriolis(q, v, rho), sM * np.abs(v).max()) <= tol
        assert _rel(c.N(q, rho_b), full._gravity(q, rho), sM) <= tol
        # and the Python path of the base model (anchored vector)
        assert _rel(c.M(q, rho_b), bm._mass(q, rho_b)) <= tol


def test_base_model_of_an_analytic_model_has_no_compiled_tree():
    assert BaseParameterModel(Planar2R()).compiled() is None


def test_base_model_compiled_is_cached(base_models):
    bm = base_models["panda"]
    assert bm.compiled() is bm.compiled()
    assert bm.with_parameters(1.1 * bm.parameters()).compiled().fns is bm.compiled().fns


@pytest.mark.parametrize("make", [
    lambda m: nominal_model(m, 0.3),
    lambda m: nominal_model(m, -0.2, payload_mass=1.5),
    lambda m: perturbed(m, mass_scale=np.linspace(0.8, 1.2, 7), inertia_scale=1.1,
                        com_offset=[0.01, -0.02, 0.005]),
    lambda m: with_payload(m, 2.0, com=[0.0, 0.05, 0.1], inertia=0.01 * np.eye(3)),
])
def test_mismatch_models_compile_and_equal_pinocchio(panda, make):
    model = make(panda)
    c = Compiled(model)
    m = model.pinocchio_model  # Pinocchio at the model's own parameters
    d = m.createData()
    rho = model.parameters()
    rng = np.random.default_rng(1)
    for _ in range(3):
        q, v, w, a = model.random_state(rng)
        M = np.array(pin.crba(m, d, q))
        M = np.triu(M) + np.triu(M, 1).T
        assert _rel(c.M(q, rho), M) <= TOL
        assert _rel(c.C(q, v, rho), pin.computeCoriolisMatrix(m, d, q, v)) <= TOL
        assert _rel(c.N(q, rho), pin.computeGeneralizedGravity(m, d, q)) <= TOL
        assert _rel(c.Y(q, v, w, a) @ rho, pin.rnea(m, d, q, v, a) - pin.nonLinearEffects(m, d, q, v)
                    + c.C(q, v, rho) @ w + c.N(q, rho)) <= TOL


def test_payload_schedule_is_a_time_varying_rho(panda, base_models):
    sched = payload_schedule(panda, 2.0, 0.5, 1.5)
    loaded = with_payload(panda, 2.0)
    c = Compiled(panda)
    bm = base_models["panda"]
    bsched = payload_schedule(bm, 2.0, 0.5, 1.5)
    cb = Compiled(bm)
    tol = max(1e3 * bm.base.residual, TOL)
    rng = np.random.default_rng(4)
    q, v, _, _ = panda.random_state(rng)
    for t, ref in ((0.2, panda), (1.0, loaded), (1.7, panda)):
        M_ref = ref._mass(q, ref.parameters())
        C_ref = ref._coriolis(q, v, ref.parameters())
        N_ref = ref._gravity(q, ref.parameters())
        assert _rel(c.M(q, sched(t)), M_ref) <= TOL
        assert _rel(c.C(q, v, sched(t)), C_ref) <= TOL
        assert _rel(c.N(q, sched(t)), N_ref) <= TOL
        assert _rel(cb.M(q, bsched(t)), M_ref) <= tol
        assert _rel(cb.N(q, bsched(t)), N_ref) <= tol
    # the loaded arm is heavier: the schedule changes the dynamics
    assert _rel(c.M(q, sched(1.0)), c.M(q, sched(0.2))) > 1e-3


def test_base_forward_dynamics_is_pinocchios_aba(base_models):
    from tvic.models import _tree_kernels as tk

    bm = base_models["panda"]
    full = bm.full_model
    cm = bm.compiled()
    w = cm.make_work()
    m = full._model
    d = m.createData()
    rng = np.random.default_rng(9)
    tol = max(1e3 * bm.base.residual, 1e-10)  # a solve with M: cond(M) times the kernels' error
    for _ in range(3):
        q, v, _, _ = bm.random_state(rng)
        tau = rng.standard_normal(bm.n_dof)
        ddq = np.zeros(bm.n_dof)
        assert tk.forward_dynamics_base(cm.data, w, q, v, tau, bm.parameters(), ddq)
        assert _rel(ddq, pin.aba(m, d, q, v, tau)) <= tol


def test_cholesky_solve_into():
    from tvic._nb import cholesky_solve_into

    rng = np.random.default_rng(0)
    for n in (1, 2, 7):
        A = rng.standard_normal((n, n))
        A = A @ A.T + n * np.eye(n)
        b = rng.standard_normal(n)
        x, L = np.zeros(n), np.zeros((n, n))
        assert cholesky_solve_into(A, b, x, L)
        np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-12 * np.abs(b).max() * n)
        if n != 2:  # n = 2 is solved in closed form, without the factor
            np.testing.assert_allclose(np.tril(L) @ np.tril(L).T, A, rtol=0,
                                       atol=1e-12 * np.abs(A).max())
    # n = 2 (closed form): refused exactly when an eigenvalue is not positive (numpy's
    # eigvalsh the reference, away from the boundary), and otherwise numpy's solve to the
    # conditioning's accuracy, also for nearly singular matrices
    for _ in range(2000):
        A = rng.standard_normal((2, 2)) * 10.0 ** rng.uniform(-3, 3)
        A = A + A.T
        if rng.random() < 0.5:
            A = A @ A.T + 10.0 ** rng.uniform(-10, 0) * np.abs(A).max() * np.eye(2)
        lam = np.linalg.eigvalsh(A)
        b = rng.standard_normal(2)
        x = np.zeros(2)
        ok = cholesky_solve_into(A, b, x, np.zeros((2, 2)))
        if lam[0] > 1e-12 * abs(lam[1]):
            assert ok
            ref = np.linalg.solve(A, b)
            cond = lam[1] / lam[0]
            assert np.abs(x - ref).max() <= 1e-14 * cond * np.abs(ref).max()
        elif lam[0] < -1e-12 * abs(lam[1]):
            assert not ok
    # not positive definite: refused, no NaN solve
    assert not cholesky_solve_into(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2), np.zeros(2),
                                   np.zeros((2, 2)))
    assert not cholesky_solve_into(np.array([[np.nan, 0.0], [0.0, 1.0]]), np.ones(2),
                                   np.zeros(2), np.zeros((2, 2)))
    assert not cholesky_solve_into(np.array([[np.nan]]), np.ones(1), np.zeros(1), np.zeros((1, 1)))
