r"""The certificates applied to the paper's own scenario (section 4, Table 2) on the 2R.

``paper_report()`` builds every check reported in ``docs/certificates.md``:

- Theorem 1's assumptions under the Theorem 2 gains (27), K(t) = diag(5 + 4 sin pi t,
  5 - 4 cos pi t), gamma = 0.04, Gamma = 80 I, true model: along the desired trajectory
  over [0, 6] s and [0, horizon], over a box of configurations and velocities that covers the
  desired motion, and (with ``run=True``) along the simulated run;
- Lemma 1's conditions (3) for the closed loop (31)-(32) (``H = M(q)``,
  ``D = gamma I + K M / gamma``) along the desired trajectory;
- the rate condition (3c) of the paper's K(t) with the simple damping (5) and a constant H
  (what alpha K(t) alone demands, whatever the damping);
- the Lyapunov monitor of the run.
"""
from __future__ import annotations

import numpy as np

from .mrac import ConfigurationBox, check_mrac, check_theorem2_loop
from .monitor import lyapunov_monitor
from .report import CertificateReport
from .schedule import check_schedule, simple_damping

__all__ = ["paper_report", "paper_box"]


def paper_box(n_q: int = 9) -> ConfigurationBox:
    """A box that covers the desired motion (39): q_d ranges and |q_d'| maxima
    (``2 pi * pi/6`` and ``2 pi * pi/5`` rad/s)."""
    q1, q2 = np.pi / 4, -np.pi / 4
    a1, a2 = np.pi / 6, np.pi / 5
    v1, v2 = 2 * np.pi * a1, 2 * np.pi * a2
    return ConfigurationBox([q1 - a1, q2 - a2], [q1 + a1, q2 + a2], [-v1, -v2], [v1, v2], n_q=n_q)


def paper_report(horizon: float = 20.0, *, run: bool = True, box_span: float = 2.0) -> CertificateReport:
    """Every certificate of the paper scenario as one report (see module docstring).

    Parameters
    ----------
    horizon : float
        End of the checked span [s] (the paper's run lasts 20 s).
    run : bool
        Also simulate the paper's MRAC run (RK4, 1 kHz) and check along it / monitor V.
    box_span : float
        Time span of the box check [s] (K(t) has period 2 s, so 2 s covers every value).
    """
    from ..paper import paper_scenario

    sc = paper_scenario()
    model, task = sc.plant, sc.task
    certs, labels = [], []
    certs.append(check_mrac(model, task, 0.04, 80.0, t_span=(0.0, 6.0)))
    labels.append("MRAC along q_d, [0, 6] s")
    certs.append(check_mrac(model, task, 0.04, 80.0, t_span=(0.0, horizon)))
    labels.append(f"MRAC along q_d, [0, {horizon:g}] s")
    certs.append(check_mrac(model, task.stiffness, 0.04, 80.0, along=paper_box(),
                            t_span=(0.0, box_span)))
    labels.append(f"MRAC over the box, [0, {box_span:g}] s")
    certs.append(check_theorem2_loop(model, task, 0.04, t_span=(0.0, horizon)))
    labels.append("(3) for the loop (31)-(32)")
    H = np.eye(2)
    for a in (2.0, 2.2):
        certs.append(check_schedule(H, task.stiffness, simple_damping(H, a, 0.04), a, (0.0, 2.0)))
        labels.append(f"(3) for K(t) with (5), H = I, alpha = {a:g}")
    if run:
        res = sc.run(sc.mrac(), horizon=horizon)
        certs.append(check_mrac(model, task.stiffness, 0.04, 80.0, along=res))
        labels.append("MRAC along the run")
        certs.append(lyapunov_monitor(res))
        labels.append("monitor of the run")
    return CertificateReport.of(*certs, labels=labels)
