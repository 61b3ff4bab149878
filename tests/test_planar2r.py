"""The analytic 2R against references: the regressor identity, M SPD, M' = C + C^T by finite
differences, and the Coriolis vector against Lagrange's equations."""
import numpy as np
import pytest

from tvic.models import Planar2R


def _states(rng, n=200):
    return [(rng.uniform(-np.pi, np.pi, 2), rng.normal(0, 2, 2), rng.normal(0, 2, 2),
             rng.normal(0, 5, 2)) for _ in range(n)]


@pytest.mark.parametrize("model", [Planar2R.paper(), Planar2R(g=9.81), Planar2R(m1=1.3, m2=0.7, L1=0.8,
                                                                                Lc1=0.35, Lc2=0.2, I1=0.05, I2=0.01)])
def test_regressor_identity(model, rng):
    rho = model.parameters()
    for q, v, w, a in _states(rng):
        lhs = model.regressor(q, v, w, a) @ rho
        rhs = model.mass_matrix(q) @ a + model.coriolis(q, v) @ w + model.gravity(q)
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * (1 + np.abs(rhs).max()))


def test_paper_parameters():
    np.testing.assert_allclose(Planar2R.paper().parameters(), [1.5, 0.64, 0.4], rtol=1e-15)


def test_mass_matrix_spd(rng):
    m = Planar2R.paper()
    for q, *_ in _states(rng):
        M = m.mass_matrix(q)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0.05


@pytest.mark.parametrize("model", [Planar2R.paper(), Planar2R(g=9.81)])
def test_mdot_equals_c_plus_ct(model, rng):
    h = 1e-6
    for q, v, *_ in _states(rng, 50):
        Mdot = (model.mass_matrix(q + h * v) - model.mass_matrix(q - h * v)) / (2 * h)
        C = model.coriolis(q, v)
        np.testing.assert_allclose(Mdot, C + C.T, atol=1e-8)
        # M' - 2C is skew-symmetric
        S = Mdot - 2 * C
        np.testing.assert_allclose(S + S.T, 0, atol=1e-8)


def test_coriolis_vector_from_lagrange(rng):
    """C(q, v) v = M'(q, v) v - 1/2 d/dq (v^T M(q) v), by finite differences of M only."""
    m = Planar2R.paper()
    h = 1e-6
    for q, v, *_ in _states(rng, 50):
        Mdot = (m.mass_matrix(q + h * v) - m.mass_matrix(q - h * v)) / (2 * h)
        grad = np.array([(v @ m.mass_matrix(q + h * e) @ v - v @ m.mass_matrix(q - h * e) @ v) / (2 * h)
                         for e in np.eye(2)])
        np.testing.assert_allclose(m.coriolis(q, v) @ v, Mdot @ v - 0.5 * grad, atol=1e-7)


def test_gravity_is_potential_gradient(rng):
    """N = dU/dq with U = g (m1 Lc1 sin q1 + m2 (L1 sin q1 + Lc2 sin(q1 + q2)))."""
    m = Planar2R(g=9.81)

    def U(q):
        return m.g * (m.m1 * m.Lc1 * np.sin(q[0]) + m.m2 * (m.L1 * np.sin(q[0]) + m.Lc2 * np.sin(q[0] + q[1])))

    h = 1e-6
    for q, *_ in _states(rng, 30):
        grad = np.array([(U(q + h * e) - U(q - h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(m.gravity(q), grad, atol=1e-7)


def test_forward_dynamics_inverts_the_equation(rng):
    m = Planar2R(g=9.81)
    for q, v, _, tau in _states(rng, 30):
        a = m.forward_dynamics(q, v, tau)
        np.testing.assert_allclose(m.mass_matrix(q) @ a + m.coriolis(q, v) @ v + m.gravity(q), tau, atol=1e-10)


def test_invalid_physical_parameters():
    with pytest.raises(ValueError, match="m1"):
        Planar2R(m1=-1.0)
    with pytest.raises(ValueError, match="Lc2"):
        Planar2R(Lc2=float("nan"))


def test_small_linear_algebra_kernels(rng):
    from tvic._nb import inv_into, solve_into, sym_min_eig

    for n in (1, 2, 3, 7):
        A = rng.normal(size=(n, n)) + n * np.eye(n)
        A[[0, -1]] = A[[-1, 0]]  # force pivoting
        b = rng.normal(size=n)
        x, inv = np.empty(n), np.empty((n, n))
        assert solve_into(A, b, x, np.empty((n, n + 1)))
        np.testing.assert_allclose(A @ x, b, atol=1e-10)
        assert inv_into(A, inv, np.empty((n, 2 * n)))
        np.testing.assert_allclose(inv @ A, np.eye(n), atol=1e-10)
        S = A + A.T
        np.testing.assert_allclose(sym_min_eig(A, np.empty((n, n))), np.linalg.eigvalsh(S / 2)[0], atol=1e-10)
    assert not solve_into(np.zeros((2, 2)), np.ones(2), np.empty(2), np.empty((2, 3)))
    assert not inv_into(np.full((2, 2), np.nan), np.empty((2, 2)), np.empty((2, 4)))
