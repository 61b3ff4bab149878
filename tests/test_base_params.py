"""Identifiable base parameters against references.

- the base count equals the numerical rank of stacked regressors, computed independently
  by an SVD, and the hand-derived counts of the planar 2R (4 horizontal: Izz1 + m2 L1^2,
  Izz2, mcx2, mcy2; 6 vertical: plus mcx1 + m2 L1 and mcy1; the analytic 2R's own 3 and 5);
- the round trip ``to_base(to_full(rho_b)) == rho_b`` is exact (bitwise);
- the reduction is exact on fresh states: ``Y_b E rho = Y rho``, and the base-parameter
  model has the full model's M, C, N and forward dynamics;
- an MRAC controller adapts in the base set.
"""
import pickle

import numpy as np
import pytest

from tvic.errors import ValidationError
from tvic.models import Planar2R
from tvic.models.base_params import BaseParameterModel, base_parameters
from tvic.models.robots import load_robot


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def models(panda):
    return {"panda": panda, "ur5": load_robot("ur5"),
            "panda-0g": panda.with_gravity([0, 0, 0]), "planar2r": load_robot("planar2r")}


def _svd_rank(model, seed, n=80):
    rng = np.random.default_rng(seed)
    W = np.vstack([model.regressor(*model.random_state(rng)) for _ in range(n)])
    s = np.linalg.svd(W, compute_uv=False)  # unscaled: noise columns stay at rounding level
    assert np.sum(s > 1e-9 * s[0]) == np.sum(s > 1e-13 * s[0])  # a clear gap
    return int(np.sum(s > 1e-9 * s[0]))


@pytest.mark.parametrize("name", ["panda", "ur5", "panda-0g", "planar2r"])
def test_count_equals_independent_rank(models, name):
    m = models[name]
    b = base_parameters(m, seed=3)
    assert b.n_base == _svd_rank(m, seed=11)  # different states, different algorithm
    assert b.n_base < m.n_params
    assert b.residual < 1e-12


@pytest.mark.parametrize("gravity,count", [(None, 4), ((0.0, -9.81, 0.0), 6)])
def test_planar2r_urdf_hand_derived_count(gravity, count):
    m = load_robot("planar2r", **({} if gravity is None else {"gravity": gravity}))
    assert base_parameters(m).n_base == count


def test_analytic_2r_parameters_are_already_base():
    assert base_parameters(Planar2R()).n_base == 3
    assert base_parameters(Planar2R(g=9.81)).n_base == 5


def test_seeded_and_reproducible(panda):
    a, b = base_parameters(panda, seed=5), base_parameters(panda, seed=5)
    np.testing.assert_array_equal(a.base, b.base)
    np.testing.assert_array_equal(a.beta, b.beta)


def test_round_trip_is_exact(panda, rng):
    b = base_parameters(panda)
    for _ in range(20):
        rb = rng.normal(size=b.n_base)
        assert np.array_equal(b.to_base(b.to_full(rb)), rb)
        anchored = b.to_full(rb, anchor=panda.parameters())
        np.testing.assert_allclose(b.to_base(anchored), rb, rtol=0, atol=1e-13 * (1 + np.abs(rb).max()))
    E = b.projection
    np.testing.assert_array_equal(E[:, b.base], np.eye(b.n_base))


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_reduction_exact_on_fresh_states(models, name, rng):
    m = models[name]
    b = base_parameters(m, seed=0)
    bm = BaseParameterModel(m, b)
    for _ in range(100):
        q, v, w, a = m.random_state(rng, scale=2.0)
        rho = rng.normal(size=m.n_params)  # any parameters, physical or not
        full = m.regressor(q, v, w, a) @ rho
        red = bm.regressor(q, v, w, a) @ b.to_base(rho)
        assert np.linalg.norm(red - full) <= 1e-10 * np.linalg.norm(full)


def test_base_model_dynamics_equal_full(panda, rng):
    bm = BaseParameterModel(panda)
    rb = bm.parameters()
    for _ in range(20):
        q, v, w, tau = panda.random_state(rng)
        for f, args in ((lambda mm, r: mm.mass_matrix(q, r), ()), (lambda mm, r: mm.coriolis(q, v, r), ()),
                        (lambda mm, r: mm.gravity(q, r), ()),
                        (lambda mm, r: mm.forward_dynamics(q, v, tau, r), ())):
            np.testing.assert_allclose(f(bm, rb), f(panda, None), rtol=1e-12, atol=1e-12)
        # identity in the base set
        lhs = bm.regressor(q, v, w, tau) @ rb
        rhs = bm.mass_matrix(q) @ tau + bm.coriolis(q, v) @ w + bm.gravity(q)
        assert np.linalg.norm(lhs - rhs) <= 1e-10 * np.linalg.norm(rhs)


def test_base_model_at_other_parameters(panda, rng):
    """A nominal base vector E rho_nom gives the nominal model's dynamics."""
    bm = BaseParameterModel(panda)
    nom = panda.with_parameters(1.3 * panda.parameters())
    rb = bm.base.to_base(nom.parameters())
    q, v, *_ = panda.random_state(rng)
    np.testing.assert_allclose(bm.mass_matrix(q, rb), nom.mass_matrix(q), rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(bm.coriolis(q, v, rb), nom.coriolis(q, v), rtol=1e-11, atol=1e-12)


def test_names_and_combinations(panda):
    b = base_parameters(panda)
    assert len(b.names) == b.n_base
    k = next(i for i, n in enumerate(b.names) if "(+" in n)
    combo = b.combination(k)
    rho = panda.parameters()
    np.testing.assert_allclose(sum(c * rho[panda.parameter_names.index(nm)] for nm, c in combo),
                               b.to_base(rho)[k], rtol=1e-13)


def test_pickle(panda, rng):
    bm = BaseParameterModel(panda)
    other = pickle.loads(pickle.dumps(bm))
    q, v, w, a = panda.random_state(rng)
    np.testing.assert_array_equal(other.regressor(q, v, w, a), bm.regressor(q, v, w, a))


def test_wrong_structure():
    with pytest.raises(ValidationError):
        BaseParameterModel(load_robot("planar2r"), base_parameters(Planar2R()))


def test_mrac_adapts_in_the_base_set(panda):
    from tvic.controllers import MRAC, ImpedanceTask
    from tvic.profiles import Sinusoid
    from tvic.simulation import simulate

    bm = BaseParameterModel(panda)
    q0 = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    task = ImpedanceTask(Sinusoid(q0, 0.1, np.pi), 200.0 * np.eye(7))
    ctrl = MRAC(bm, gamma=2.0, Gamma=200.0, gain_rho=bm.parameters())
    dq0 = task.reference(0.0).dqd
    res = simulate(bm, ctrl, task, horizon=0.2, rho0=bm.parameters(), dq0=dq0)
    assert res.ok and res.signals["rho_hat"].shape == (201, bm.n_params)
    # started on the trajectory (s(0) = 0) with the true base parameters: the base-set
    # regressor compensates the dynamics exactly, so e and s stay at rounding level and
    # the estimate does not move
    assert np.abs(res.signals["e"]).max() < 1e-9
    np.testing.assert_allclose(res.signals["rho_hat"][-1], bm.parameters(), rtol=0, atol=1e-9)
