"""One entry point for ``tvic check``: every certificate that applies to a controller + task,
and which of their rows decide the verdict."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from .closed_loop import check_closed_loop, informational
from .monitor import lyapunov_monitor
from .mrac import ConfigurationBox, check_mrac, check_mrac_controller, check_varying_loop
from .report import CertificateReport
from .schedule import check_schedule

__all__ = ["certify", "mrac_gates"]


def mrac_gates(controller, plant=None) -> dict:
    """Which certificate decides for an MRAC controller, and why.

    Returns ``{"loop": bool, "kd": bool, "why": str}``:

    - ``loop`` (the closed-loop certificate over the box decides) when the gains are built
      from the plant's own parameters (given ``plant``, compared with it; without ``plant``
      the gain model is taken to be the plant): at ``rho~ = 0`` the loop is then exactly
      (31)-(32) (or its exact form with ``Lambda' e``);
    - ``kd`` (Theorem 1's ``sym K_D > 0`` over the box decides) when the controller adapts
      (only Theorem 1's V covers ``rho~ != 0``), or when the gains come from another model
      (no closed-loop certificate applies then).
    """
    if controller.gain_rho is None:
        return {"loop": False, "kd": True, "why": "gains from the estimate rho_hat: K_D depends "
                "on the run; Theorem 1 over the box with the model's own parameters is checked "
                "but cannot be guaranteed before the run"}
    same = True
    if plant is not None:
        same = (plant.n_params == controller.model.n_params
                and np.array_equal(np.asarray(controller.gain_rho), plant.parameters()))
    if same and controller.adapt:
        why = ("gains from the plant's parameters and adaptation on: the closed-loop "
               "certificate covers the loop at rho~ = 0, Theorem 1 (K_D > 0) covers "
               "adaptation; both decide")
        return {"loop": True, "kd": True, "why": why}
    if same:
        return {"loop": True, "kd": False, "why": "gains from the plant's parameters, no "
                "adaptation: the closed-loop certificate decides (Theorem 1's K_D is shown); "
                "it covers rho_hat = rho: a frozen wrong estimate adds the constant input "
                "Y rho~, which it does not cover"}
    return {"loop": False, "kd": True, "why": "gains from a model other than the plant: the loop "
            "is not (31)-(32); Theorem 1's assumption (K_D > 0 over the box) decides"}


def _along(task, t_span, n, m: int = 32):
    """Configurations of the desired motion at ``m`` times (for the sampled first pass)."""
    t0, t1 = float(t_span[0]), float(t_span[1])
    return np.stack([np.asarray(task.trajectory(float(t)), float).reshape(n)
                     for t in np.linspace(t0, t1, m)])


def _gated(cert, keys_on: set, keys_off: set):
    conds = []
    for c in cert.conditions:
        if c.key in keys_off:
            c = replace(c, gate=False)
        elif c.key in keys_on:
            c = replace(c, gate=True)
        conds.append(c)
    return replace(cert, conditions=tuple(conds))


def certify(controller, task, *, t_span, result=None, box: ConfigurationBox | None = None,
            alpha=None, n_samples: int | None = None, plant=None,
            max_boxes: int = 4000) -> CertificateReport:
    """Run the certificates that apply to ``controller`` on ``task`` over ``t_span``.

    - :class:`~tvic.controllers.MRAC` (see :func:`mrac_gates` for what decides):

      * over ``box`` (default :meth:`ConfigurationBox.around` the desired motion, 0.05 rad
        and 0.2 rad/s of margin): the closed-loop certificate and Theorem 1's
        ``sym K_D > 0`` (:func:`~tvic.certificates.closed_loop.check_closed_loop`), each as a
        sampled first pass (informational) and a rigorous branch and bound (deciding);
      * Theorem 1 along ``q_d`` (:func:`check_mrac`, sampled): ``Lambda`` and ``Gamma`` SPD
        decide, the ``K_D`` and continuity rows inform;
      * Lemma 1's conditions for (31)-(32) (:func:`check_varying_loop`): informational only,
        Lemma 1 needs a symmetric D and constant H, which (32) and M(q) are not.
    - :class:`~tvic.controllers.ModelBased` with a constant ``H`` and the task's damping
      profile: :func:`check_schedule` (certified for the whole span). With ``H = M(q)`` and the
      damping (32) from the exact model, the loop is (31) without adaptation: the
      closed-loop certificate (c = 1) decides. Otherwise :func:`check_varying_loop` (sampled).
    - with ``result`` (a run of this controller): the checks along it and
      :func:`lyapunov_monitor` (informational for MRAC).

    Parameters
    ----------
    controller : MRAC or ModelBased
    task : ImpedanceTask
    t_span : (float, float)
        Interval [s] (e.g. ``(0, horizon)``).
    result : SimulationResult, optional
    box : ConfigurationBox, optional
    alpha : float, optional
        The alpha of (3); None searches for one (Lemma 1 asks for existence).
    n_samples : int, optional
        Samples along the trajectory (default one per ms).
    plant : ManipulatorModel, optional
        The true plant (decides whether the gains are built from it).
    max_boxes : int
        Budget of the branch and bound per condition.

    Returns
    -------
    CertificateReport
        ``.passed`` is True only when every deciding row holds (``tvic check`` exit status 0).
    """
    from ..controllers import MRAC, ImpedanceTask, ModelBased

    if not isinstance(task, ImpedanceTask):
        raise ValidationError("task", "an ImpedanceTask", task)
    if alpha is not None:
        alpha = V.scalar("alpha", alpha, positive=True)
    if box is not None and not isinstance(box, ConfigurationBox):
        raise ValidationError("box", "a ConfigurationBox", box)
    certs, labels = [], []
    if isinstance(controller, MRAC):
        model = controller.model
        gates = mrac_gates(controller, plant)
        rho = controller.gain_rho if controller.gain_rho is not None else model.parameters()
        if box is None:
            box = ConfigurationBox.around(task, t_span, q_margin=0.05, dq_margin=0.2)
        on = {k for k in ("loop", "kd") if gates[k]}
        loop = check_closed_loop(model, task.stiffness, controller.gamma, box, t_span=t_span,
                                 lambda_dot=controller.include_lambda_dot, rho=rho,
                                 max_boxes=max_boxes, rigorous=tuple(on),
                                 extra_configs=_along(task, t_span, model.n_dof))
        loop = _gated(loop, on, {"loop", "kd"} - on)
        loop = replace(loop, notes=loop.notes + (gates["why"],))
        certs.append(loop)
        labels.append("MRAC over the box")
        th1 = check_mrac(model, task, controller.gamma, controller.Gamma, rho,
                         t_span=t_span, n_samples=n_samples)
        th1 = _gated(th1, {"lambda", "Gamma"}, {"kd", "continuity"})
        certs.append(th1)
        labels.append("Theorem 1 along q_d (sampled)")
        certs.append(informational(check_varying_loop(
            model, task, alpha, H=None, H_rho=rho, damping_gamma=controller.gamma,
            damping_rho=rho, t_span=t_span, n_samples=n_samples)))
        labels.append("Lemma 1 as stated, for (31)-(32) (informational)")
        if result is not None:
            certs.append(informational(check_mrac_controller(controller, task, along=result)))
            labels.append("Theorem 1 along the run")
    elif isinstance(controller, ModelBased):
        model = controller.model
        if controller.H is not None and controller.damping_gamma is None:
            if task.damping is None:
                raise ValidationError("task.damping", "a damping profile D(t) for the model-based law", None)
            certs.append(check_schedule(controller.H, task.stiffness, task.damping, alpha, t_span))
            labels.append("Lemma 1 (3)")
        else:
            exact = (controller.H is None and controller.damping_gamma is not None
                     and np.array_equal(controller.model_rho, controller.damping_rho)
                     and (plant is None or np.array_equal(controller.model_rho, plant.parameters())))
            vl = check_varying_loop(model, task, alpha, H=controller.H,
                                    H_rho=controller.model_rho,
                                    damping_gamma=controller.damping_gamma,
                                    damping_rho=controller.damping_rho,
                                    t_span=t_span, n_samples=n_samples)
            if exact:
                if box is None:
                    box = ConfigurationBox.around(task, t_span, q_margin=0.05, dq_margin=0.2)
                lc = check_closed_loop(model, task.stiffness, controller.damping_gamma, box,
                                       t_span=t_span, lambda_dot=False,
                                       rho=controller.model_rho, conditions=("loop",),
                                       max_boxes=max_boxes)
                certs.append(lc)
                labels.append("closed loop (31)-(32) over the box")
                vl = informational(vl)
            certs.append(vl)
            labels.append("Lemma 1 (3), configuration-dependent H or D"
                          + (" (informational)" if exact else ""))
    else:
        raise ValidationError("controller", "an MRAC or ModelBased controller", controller)
    if result is not None:
        certs.append(lyapunov_monitor(result))
        labels.append("Lyapunov monitor of the run")
    return CertificateReport.of(*certs, labels=labels)
