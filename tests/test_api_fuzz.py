"""10,000 generated calls through the Python API: each either runs (and then every logged
torque is finite) or is refused with one of the library's typed errors (ValueError or
TypeError subclasses naming the argument); nothing else escapes, ever."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from tvic.controllers import MRAC, ImpedanceTask, ModelBased, comparison_controller
from tvic.errors import TvicError
from tvic.models import Planar2R
from tvic.paper import paper_scenario
from tvic.profiles import Constant, Step
from tvic.simulation import Bounds, Chain, simulate
from tvic.simulation.chain import (Delay, GaussianNoise, PacketDrop, Quantization, RateLimit,
                                   Saturation)

PLANT = Planar2R.paper()
SC = paper_scenario()

floats = (st.floats(allow_nan=True, allow_infinity=True, width=64)
          | st.sampled_from([0.0, -1.0, 1e-3, 2e-3, 0.01, 0.05, 1.0, 1e300, 5e-324]))
small = st.floats(1e-4, 0.05)
vec2 = st.lists(floats, min_size=0, max_size=3) | st.just(None)
# element specs (type, arguments), built inside the test: construction is part of the API
elements = st.one_of(
    st.tuples(st.just(GaussianNoise), st.tuples(floats, floats, st.integers(-2, 2**64))),
    st.tuples(st.just(Quantization), st.tuples(floats, st.sampled_from(["measured", "difference", "x"]))),
    st.tuples(st.just(Delay), st.tuples(st.integers(-2, 5) | st.floats(0, 3))),
    st.tuples(st.just(RateLimit), st.tuples(floats)),
    st.tuples(st.just(Saturation), st.tuples(floats | st.lists(floats, min_size=1, max_size=3))),
    st.tuples(st.just(PacketDrop), st.tuples(floats, st.just(()) | st.just(((0.01, 0.02),)),
                                             st.integers(-1, 5))),
)


def _controller(kind, gamma, G, gain):
    if kind == "mrac":
        return MRAC(PLANT, gamma, G, gain_rho=None if gain else PLANT.parameters())
    if kind == "comparison":
        return comparison_controller(PLANT, gamma)
    return ModelBased(PLANT, PLANT.parameters(), H=np.diag([0.6, 0.3]), alpha=abs(gamma) + 0.1)


@settings(max_examples=10_000, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(kind=st.sampled_from(["mrac", "comparison", "model_based"]), gamma=floats, G=floats,
       gain=st.booleans(), horizon=small | floats, dt=st.sampled_from([1e-3, 5e-4]) | floats,
       control=st.sampled_from(["continuous", "sampled", "other"]),
       period=st.sampled_from([None, 1e-3, 2e-3, 3e-3]) | floats,
       q0=vec2, dq0=vec2, rho0=vec2, chain=st.lists(elements, max_size=3),
       log_every=st.integers(-1, 5), tau_bound=st.none() | floats,
       K=st.sampled_from(["paper", "spd", "indefinite"]))
def test_generated_api_calls_run_or_raise_typed_errors(kind, gamma, G, gain, horizon, dt, control,
                                                       period, q0, dq0, rho0, chain, log_every,
                                                       tau_bound, K):
    try:
        ctrl = _controller(kind, gamma, G, gain)
        Kp = {"paper": SC.task.stiffness, "spd": Constant(np.diag([5.0, 2.0])),
              "indefinite": Step(np.array([[1.0, 2.0], [2.0, 1.0]]).ravel().reshape(2, 2), 0.01)
              }[K]
        damping = np.diag([3.0, 1.0]) if kind == "model_based" else None
        task = ImpedanceTask(SC.task.trajectory, Kp, damping)
        res = simulate(PLANT, ctrl, task, SC.load, horizon=horizon, dt=dt, q0=q0, dq0=dq0,
                       rho0=rho0, control=control, control_period=period,
                       chain=Chain(tuple(cls(*args) for cls, args in chain)),
                       log_every=log_every, bounds=Bounds(tau=tau_bound))
    except (ValueError, TypeError) as exc:
        assert isinstance(exc, TvicError), repr(exc)
        assert str(exc)
        return
    assert res.status in ("ok", "diverged", "failed")
    assert np.all(np.isfinite(res.tau_a)) and np.all(np.isfinite(res.q))
