r"""Closed-loop simulation: plant (1) + controller + task + external load.

.. math::

    M(q)\ddot q + C(q, \dot q)\dot q + N(q) - \tau_e(t) = \tau_a ,

integrated with fixed-step RK4 on the exact grid ``t_k = k dt`` (default 1 ms), the
controller state (rho_hat) integrated with the plant. Three engines, one set of control
laws:

- ``backend="compiled"``: the numba loop (:mod:`tvic.simulation._compiled`) for models
  with compiled kernels (the analytic 2R); hundreds of thousands of steps per second.
- ``backend="python"``: the same RK4 in Python calling the controller objects; works
  with any model (Pinocchio URDF robots).
- ``method="scipy"``: an adaptive scipy solver at tight tolerance (continuous control
  only), split at every declared breakpoint, as a cross-check of the fixed-step runs.

Every run logs, at every ``t_k``: t, q, dq, q_d, dq_d, e, de, tau_a, tau_e, rho_hat, s, V
(Theorem 1 for MRAC, Remark 1 for the model-based law), K(t), D(t) and the smallest
eigenvalue of sym(K_D). A run whose state turns non-finite stops there with
``status = "diverged"`` and a message naming the step, the joint and the quantity.
"""
from __future__ import annotations

import numpy as np

from .. import _validate as V
from ..controllers import MRAC, ImpedanceTask, ModelBased
from ..errors import NumericalError, ValidationError
from ..models.base import ManipulatorModel
from ..profiles import Constant, Profile, as_profile
from .result import SimulationResult

__all__ = ["simulate", "SimulationResult", "CONTROL_MODES", "BACKENDS"]

CONTROL_MODES = ("continuous", "sampled")
BACKENDS = ("auto", "compiled", "python")
METHODS = ("rk4", "scipy")


def _choice(name, value, allowed):
    if value not in allowed:
        raise ValidationError(name, f"one of {list(allowed)}", value)
    return value


def simulate(plant: ManipulatorModel, controller, task: ImpedanceTask, load: Profile | None = None,
             *, horizon: float, dt: float = 1e-3, q0=None, dq0=None, rho0=None,
             control: str = "continuous", control_period: float | None = None,
             method: str = "rk4", backend: str = "auto", rtol: float = 1e-10,
             atol: float = 1e-12, plant_params: Profile | None = None,
             progress=None) -> SimulationResult:
    """Simulate the closed loop.

    Parameters
    ----------
    plant : ManipulatorModel
        The true plant; its own ``parameters()`` are the true rho.
    controller : MRAC or ModelBased
        The control law (pure function; see :mod:`tvic.controllers`).
    task : ImpedanceTask
        Desired trajectory q_d(t), stiffness K(t) and optional damping D(t).
    load : Profile, shape (n,), optional
        External torque tau_e(t) [Nm]; zero if omitted.
    horizon : float
        Final time [s], a whole number of steps.
    dt : float
        Integration step [s] (> 0).
    q0, dq0 : array, shape (n,), optional
        Initial state; default ``q0 = q_d(0)``, ``dq0 = 0`` (SPEC section 4).
    rho0 : array, shape (p,), optional
        Initial estimate (MRAC); default zeros.
    control : {"continuous", "sampled"}
        Controller at every RK4 stage, or held for ``control_period`` (zero-order hold).
    control_period : float, optional
        Sampling period [s], a whole multiple of ``dt``; default ``dt``.
    method : {"rk4", "scipy"}
        Fixed-step RK4 or an adaptive scipy solver (DOP853, ``rtol``/``atol``).
    backend : {"auto", "compiled", "python"}
        Engine for RK4; "auto" takes the compiled loop when plant and controller have
        compiled kernels.
    plant_params : Profile, shape (p,), optional
        The plant's true parameters as a function of time (e.g. a payload picked up at
        ``t1``: a :func:`~tvic.profiles.Step`-like piecewise constant profile); default the
        plant's own constant ``parameters()``. Runs in the Python engine; the logged
        ``V`` uses the current true parameters.
    progress : callable, optional
        ``progress(k, n_steps)``, called about 200 times along a Python-engine run (a UI's
        progress bar), and at the start and end of a compiled run.

    Returns
    -------
    SimulationResult
    """
    if not isinstance(plant, ManipulatorModel):
        raise ValidationError("plant", "a ManipulatorModel", plant)
    if not isinstance(controller, (MRAC, ModelBased)):
        raise ValidationError("controller", "an MRAC or ModelBased controller", controller)
    if not isinstance(task, ImpedanceTask):
        raise ValidationError("task", "an ImpedanceTask", task)
    n = plant.n_dof
    if task.n_dof != n:
        raise ValidationError("task", f"{n} joints (the plant's)", task.n_dof)
    if controller.model.n_dof != n or controller.model.n_params != plant.n_params:
        raise ValidationError(
            "controller.model", f"the plant's parameterisation ({n} joints, {plant.n_params} "
            "parameters; V of Theorem 1 compares rho_hat with the plant's rho)",
            f"{controller.model.n_dof} joints, {controller.model.n_params} parameters")
    if (isinstance(controller, ModelBased) and controller.damping_gamma is None
            and task.damping is None):
        raise ValidationError("task.damping", "a damping profile D(t) for the model-based law "
                              "(or the controller's damping_gamma)", None)
    load = Constant(np.zeros(n)) if load is None else as_profile("load", load, (n,))
    n_steps = V.whole_steps(horizon, dt)
    dt = float(dt)
    _choice("control", control, CONTROL_MODES)
    _choice("method", method, METHODS)
    _choice("backend", backend, BACKENDS)
    hold = 1
    if control_period is not None:
        cp = V.scalar("control_period", control_period, positive=True)
        hold = round(cp / dt)
        if hold < 1 or abs(hold * dt - cp) > 1e-9 * cp:
            raise ValidationError("control_period", f"a whole multiple of dt={dt} s", cp)
    if control == "continuous" and hold != 1:
        raise ValidationError("control_period", "None with continuous control (use control='sampled')",
                              control_period)
    ref0 = task.reference(0.0)
    q0 = ref0.qd.copy() if q0 is None else V.array("q0", q0, (n,))
    dq0 = np.zeros(n) if dq0 is None else V.array("dq0", dq0, (n,))
    state0 = controller.initial_state(rho0)
    if plant_params is not None:
        plant_params = as_profile("plant_params", plant_params, (plant.n_params,))
    meta = {
        "plant": plant.name, "controller": controller.name, "n_dof": n, "dt": dt,
        "horizon": n_steps * dt, "n_steps": n_steps, "control": control,
        "control_period": hold * dt, "method": method,
        "breakpoints": np.unique(np.concatenate([task.breakpoints, load.breakpoints])).tolist(),
        "rho_true": plant.parameters().tolist(),
        "parameter_names": plant.parameter_names,
        "gamma": getattr(controller, "gamma", None) or getattr(controller, "damping_gamma", None),
    }
    if method == "scipy":
        if control != "continuous":
            raise ValidationError("control", "'continuous' with method='scipy'", control)
        from ._python import run_scipy

        meta.update(backend="scipy", rtol=rtol, atol=atol)
        return run_scipy(plant, controller, task, load, q0, dq0, state0, dt, n_steps,
                         rtol, atol, meta, plant_params)
    can_compile = (plant.kernels is not None and controller.model.kernels is plant.kernels)
    if backend == "compiled" and not can_compile:
        raise ValidationError("backend", "'python' or 'auto' for models without compiled kernels",
                              backend)
    if backend == "compiled" and plant_params is not None:
        raise ValidationError("backend", "'python' or 'auto' with time-varying plant_params", backend)
    if backend == "python" or not can_compile or plant_params is not None:
        from ._python import run_python

        meta["backend"] = "python"
        return run_python(plant, controller, task, load, q0, dq0, state0, dt, n_steps,
                          control == "sampled", hold, meta, plant_params, progress)
    meta["backend"] = "compiled"
    if progress is not None:
        progress(0, n_steps)
    res = _run_compiled(plant, controller, task, load, q0, dq0, state0, dt, n_steps,
                        control == "sampled", hold, meta)
    if progress is not None:
        progress(n_steps, n_steps)
    return res


def controller_spec(controller, n: int, p: int, rho_plant=None):
    """Pack a controller's constant parameters for the compiled loop.

    ``I_SAME`` marks a controller whose model evaluation (gains of MRAC with fixed
    ``gain_rho``, or the model of law (4)) uses exactly the plant's parameters, so the plant
    reuses it instead of evaluating the same M, C, N again.
    """
    from . import _compiled as C

    ci = np.zeros(8, dtype=np.int64)
    cf = np.zeros(4)
    eye = np.eye(p)
    if isinstance(controller, MRAC):
        ci[C.I_LAMBDA_DOT] = controller.include_lambda_dot
        ci[C.I_FORCE_COMP] = controller.force_compensation
        ci[C.I_ADAPT] = controller.adapt
        ci[C.I_GAIN_EST] = controller.gains_from_estimate
        ci[C.I_GDIAG] = controller._gdiag
        cf[C.F_GAMMA] = controller.gamma
        cf[C.F_FLOOR] = controller.mass_floor
        rho_g = np.zeros(p) if controller.gain_rho is None else controller.gain_rho
        ci[C.I_SAME] = (rho_plant is not None and controller.gain_rho is not None
                        and np.array_equal(controller.gain_rho, rho_plant))
        return (C.KIND_MRAC, ci, cf, controller._Ginv, controller.Gamma, np.zeros((n, n)),
                np.ascontiguousarray(rho_g), np.zeros(p))
    ci[C.I_H_MODEL] = controller.H is None
    ci[C.I_D_THM2] = controller.damping_gamma is not None
    cf[C.F_ALPHA] = controller.alpha
    cf[C.F_DGAMMA] = controller.damping_gamma or 0.0
    rho_g = controller.damping_rho if controller.damping_rho is not None else np.zeros(p)
    H = controller.H if controller.H is not None else np.zeros((n, n))
    ci[C.I_SAME] = rho_plant is not None and np.array_equal(controller.model_rho, rho_plant)
    return (C.KIND_MODEL_BASED, ci, cf, eye, eye, H, np.ascontiguousarray(rho_g),
            np.ascontiguousarray(controller.model_rho))


def function_tuple(kernels):
    """Model kernels as one-element tuples, which numba types as first-class function types
    (a plain tuple of dispatchers would be typed per function and defeat the disk cache)."""
    return tuple((f,) for f in kernels)


def _alloc_logs(N, n, p):
    return (np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n)),
            np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, p)), np.zeros((N, n)),
            np.zeros(N), np.zeros((N, n, n)), np.zeros((N, n, n)), np.zeros(N))


def _signals_from_logs(logs, dt, n_kept, p_state):
    (q, dq, qd, dqd, tau, te, rho, s, Vv, K, D, kd) = (a[:n_kept] for a in logs)
    t = np.arange(n_kept) * dt
    return {"t": t, "q": q, "dq": dq, "q_d": qd, "dq_d": dqd, "e": q - qd, "de": dq - dqd,
            "tau_a": tau, "tau_e": te, "rho_hat": rho[:, :p_state], "s": s, "V": Vv, "K": K,
            "D": D, "kd_min_eig": kd}


def failure_message(status, step, quantity, index, dt, joint_names, param_names):
    from . import _compiled as C

    t = step * dt
    if status == C.SINGULAR_GAIN:
        return f"step {step} (t = {t:.6g} s): the inertia matrix used in the gains is singular"
    if status == C.SINGULAR_PLANT:
        return f"step {step} (t = {t:.6g} s): the plant's inertia matrix is singular"
    qname = C.QUANTITIES[quantity]
    names = param_names if qname == "rho_hat" else joint_names
    which = names[index] if index < len(names) else str(index)
    return (f"diverged at step {step} (t = {t:.6g} s): {qname} of {which} "
            f"(index {index}) is not finite")


def _run_compiled(plant, controller, task, load, q0, dq0, state0, dt, n_steps, sampled, hold, meta):
    from . import _compiled as C

    n, p = plant.n_dof, plant.n_params
    kind, ci, cf, Ginv, Gamma, H, rho_g, rho_m = controller_spec(controller, n, p,
                                                                 plant.parameters())
    rho0 = state0 if state0.size == p else np.zeros(p)
    has_D = task.damping is not None
    Dsig = task.damping.signal if has_D else Constant(np.zeros((n, n))).signal
    logs = _alloc_logs(n_steps + 1, n, p)
    status, step, quantity, index = C.run(
        function_tuple(plant.kernels), np.ascontiguousarray(plant.parameters()), kind, ci, cf, Ginv, Gamma,
        H, rho_g, rho_m, task.trajectory.signal.arrays(), task.stiffness.signal.arrays(),
        Dsig.arrays(), has_D, load.signal.arrays(), q0, dq0, np.ascontiguousarray(rho0), dt,
        n_steps, sampled, hold, logs)
    ok = status == C.OK
    n_kept = n_steps + 1 if ok else step
    res = SimulationResult(_signals_from_logs(logs, dt, n_kept, controller.n_state), meta=meta)
    if not ok:
        res.status = "diverged"
        res.message = failure_message(status, step, quantity, index, dt, plant.joint_names,
                                      plant.parameter_names)
    return res
