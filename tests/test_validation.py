"""Bad input is refused with a typed error naming the argument, what was expected and what
was given (hypothesis-generated inputs)."""
import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from tvic.controllers import MRAC, ImpedanceTask, ModelBased
from tvic.errors import ArgumentTypeError, ValidationError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.simulation import simulate

PLANT = Planar2R.paper()
SC = paper_scenario()
FAST = settings(max_examples=40, deadline=None)


def test_errors_are_value_errors():
    assert issubclass(ValidationError, ValueError)
    assert issubclass(ArgumentTypeError, TypeError)


@FAST
@given(st.floats(max_value=0.0) | st.just(float("nan")) | st.just(float("inf")))
def test_gamma_must_be_positive_finite(g):
    with pytest.raises(ValidationError, match="gamma"):
        MRAC(PLANT, g, 80.0)


@FAST
@given(hnp.arrays(np.float64, (3, 3), elements=st.floats(-10, 10)))
def test_gamma_matrix_must_be_spd(G):
    sym = np.allclose(G, G.T)
    spd = sym and np.linalg.eigvalsh(0.5 * (G + G.T))[0] > 0
    if spd:
        MRAC(PLANT, 0.04, G)
    else:
        with pytest.raises(ValidationError, match="Gamma"):
            MRAC(PLANT, 0.04, G)


@FAST
@given(st.sampled_from([(2,), (2, 3), (4, 4), (3, 3, 1)]))
def test_gamma_matrix_shape(shape):
    with pytest.raises(ValidationError, match=r"Gamma: expected shape \(3, 3\)"):
        MRAC(PLANT, 0.04, np.eye(3)[:1].repeat(9, 0).ravel()[: int(np.prod(shape))].reshape(shape))


@FAST
@given(hnp.arrays(np.float64, (2, 2), elements=st.floats(-5, 5)))
def test_target_inertia_must_be_spd(H):
    # the documented rule: symmetric to 1e-9 of max(1, |H|_max), positive definite
    sym = np.abs(H - H.T).max() <= 1e-9 * max(1.0, np.abs(H).max())
    ok = sym and np.linalg.eigvalsh(0.5 * (H + H.T))[0] > 0
    if ok:
        ModelBased(PLANT, PLANT.parameters(), H=H)
    else:
        with pytest.raises(ValidationError, match="H"):
            ModelBased(PLANT, PLANT.parameters(), H=H)


@FAST
@given(st.floats(max_value=0.0, allow_nan=False) | st.just(float("nan")))
def test_dt_must_be_positive(dt):
    with pytest.raises(ValidationError, match="dt"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=1.0, dt=dt)


@FAST
@given(st.floats(0.0001, 5.0))
def test_horizon_must_be_whole_steps(h):
    n = round(h / 1e-3)
    assume(not (abs(n * 1e-3 - h) <= 1e-9 * max(h, 1.0) and n >= 1))
    with pytest.raises(ValidationError, match="horizon"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=h, dt=1e-3)


@FAST
@given(hnp.arrays(np.float64, st.sampled_from([(1,), (3,), (2, 2)]), elements=st.floats(-1, 1)))
def test_initial_state_shape(q0):
    with pytest.raises(ValidationError, match="q0: expected shape"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, q0=q0)


@FAST
@given(st.sampled_from([np.nan, np.inf, -np.inf]), st.integers(0, 1))
def test_initial_state_finite(bad, i):
    q0 = np.zeros(2)
    q0[i] = bad
    with pytest.raises(ValidationError, match="q0: expected finite"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, q0=q0)
    with pytest.raises(ValidationError, match="dq0: expected finite"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, dq0=q0)


def test_other_arguments():
    with pytest.raises(ValidationError, match="control"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, control="digital")
    with pytest.raises(ValidationError, match="control_period"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, control="sampled", control_period=1.5e-3)
    with pytest.raises(ValidationError, match="controller"):
        simulate(PLANT, object(), SC.task, horizon=0.01)
    with pytest.raises(ValidationError, match="load"):
        simulate(PLANT, SC.mrac(), SC.task, np.zeros(3), horizon=0.01)
    with pytest.raises(ValidationError, match="rho0"):
        simulate(PLANT, SC.mrac(), SC.task, horizon=0.01, rho0=[1.0, 2.0])
    with pytest.raises(ValidationError, match="stiffness"):
        ImpedanceTask(SC.task.trajectory, np.eye(3))
    with pytest.raises(ArgumentTypeError, match="value"):
        ImpedanceTask(SC.task.trajectory, "stiff")
    with pytest.raises(ValidationError, match="task.damping"):
        mb = ModelBased(PLANT, PLANT.parameters(), H=np.eye(2))
        simulate(PLANT, mb, SC.task, horizon=0.01, backend="compiled")


def test_controller_model_must_match_the_plant():
    other = Planar2R(g=9.81)  # 5 parameters
    with pytest.raises(ValidationError, match="controller.model"):
        simulate(PLANT, MRAC.paper(other), SC.task, horizon=0.01)


def test_model_methods_validate(rng):
    with pytest.raises(ValidationError, match="q: expected shape"):
        PLANT.mass_matrix([0.1, 0.2, 0.3])
    with pytest.raises(ValidationError, match="dq: expected finite"):
        PLANT.coriolis([0.1, 0.2], [np.nan, 0.0])
    with pytest.raises(ArgumentTypeError, match="ddqr"):
        PLANT.regressor([0, 0], [0, 0], [0, 0], None)


@FAST
@given(hnp.arrays(np.float64, (2, 2), elements=st.floats(-20, 20)))
def test_stiffness_must_be_spd_at_every_time(K):
    """The API refuses what the scenario loader refuses: a K(t) (or D(t)) that is not
    symmetric positive definite, checked by Cholesky at its breakpoints and samples."""
    from tvic.profiles import Piecewise, Constant as C

    spd = np.allclose(K, K.T, rtol=0, atol=1e-9 * max(1, np.abs(K).max())) and \
        np.linalg.eigvalsh(0.5 * (K + K.T))[0] > 1e-12
    assume(abs(np.linalg.eigvalsh(0.5 * (K + K.T))[0]) > 1e-9)
    prof = Piecewise((1.0,), (C(np.eye(2) * 5.0), C(K)))  # fine until t = 1 s, then K
    if spd:
        ImpedanceTask(SC.task.trajectory, prof)
    else:
        with pytest.raises(ValidationError, match="stiffness"):
            ImpedanceTask(SC.task.trajectory, prof)
        with pytest.raises(ValidationError, match="damping"):
            ImpedanceTask(SC.task.trajectory, SC.task.stiffness, prof)
