"""One entry point for ``tvic check``: every certificate that applies to a controller + task."""
from __future__ import annotations

from .. import _validate as V
from ..errors import ValidationError
from .monitor import lyapunov_monitor
from .mrac import ConfigurationBox, check_mrac, check_mrac_controller, check_varying_loop
from .report import CertificateReport
from .schedule import check_schedule

__all__ = ["certify"]


def certify(controller, task, *, t_span, result=None, box: ConfigurationBox | None = None,
            alpha=None, n_samples: int | None = None) -> CertificateReport:
    """Run the certificates that apply to ``controller`` on ``task`` over ``t_span``.

    - :class:`~tvic.controllers.MRAC`: Theorem 1's assumptions along the desired trajectory
      (:func:`check_mrac`; estimate-based gains are checked with the model's own parameters,
      said in the label), over ``box`` if given, and Lemma 1's conditions for the closed loop
      (31)-(32) (:func:`check_varying_loop`).
    - :class:`~tvic.controllers.ModelBased` with a constant ``H`` and the task's damping
      profile: :func:`check_schedule` (certified for the whole span). With ``H = M(q)`` or the
      damping (32): :func:`check_varying_loop` (sampled).
    - with ``result`` (a run of this controller): the checks along the run and
      :func:`lyapunov_monitor`.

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

    Returns
    -------
    CertificateReport
        ``.passed`` is True only when every row holds (``tvic check`` exit status 0).
    """
    from ..controllers import MRAC, ImpedanceTask, ModelBased

    if not isinstance(task, ImpedanceTask):
        raise ValidationError("task", "an ImpedanceTask", task)
    if alpha is not None:
        alpha = V.scalar("alpha", alpha, positive=True)
    certs, labels = [], []
    if isinstance(controller, MRAC):
        model = controller.model
        rho = controller.gain_rho if controller.gain_rho is not None else model.parameters()
        suffix = "" if controller.gain_rho is not None else \
            " (estimate-based gains: checked with the model's own parameters)"
        certs.append(check_mrac(model, task, controller.gamma, controller.Gamma, rho,
                                t_span=t_span, n_samples=n_samples))
        labels.append("Theorem 1 along q_d" + suffix)
        if box is not None:
            certs.append(check_mrac(model, task, controller.gamma, controller.Gamma, rho,
                                    along=box, t_span=t_span))
            labels.append("Theorem 1 over the box" + suffix)
        certs.append(check_varying_loop(model, task, alpha, H=None, H_rho=rho,
                                        damping_gamma=controller.gamma, damping_rho=rho,
                                        t_span=t_span, n_samples=n_samples))
        labels.append("Lemma 1 for the loop (31)-(32)")
        if result is not None:
            certs.append(check_mrac_controller(controller, task, along=result))
            labels.append("Theorem 1 along the run")
    elif isinstance(controller, ModelBased):
        model = controller.model
        if controller.H is not None and controller.damping_gamma is None:
            if task.damping is None:
                raise ValidationError("task.damping", "a damping profile D(t) for the model-based law", None)
            certs.append(check_schedule(controller.H, task.stiffness, task.damping, alpha, t_span))
            labels.append("Lemma 1 (3)")
        else:
            certs.append(check_varying_loop(model, task, alpha, H=controller.H,
                                            H_rho=controller.model_rho,
                                            damping_gamma=controller.damping_gamma,
                                            damping_rho=controller.damping_rho,
                                            t_span=t_span, n_samples=n_samples))
            labels.append("Lemma 1 (3), configuration-dependent H or D")
    else:
        raise ValidationError("controller", "an MRAC or ModelBased controller", controller)
    if result is not None:
        certs.append(lyapunov_monitor(result))
        labels.append("Lyapunov monitor of the run")
    return CertificateReport.of(*certs, labels=labels)
