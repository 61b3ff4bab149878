r"""Stability certificates for time-varying impedance schedules (issue 4).

"Is this schedule stable, by how much, and if not, what is the nearest one that is?"
Offline (before the robot moves) and online (from a run's log).

API (every function validates its inputs with :mod:`tvic._validate` and raises
:class:`tvic.errors.ValidationError` naming the argument; nothing prints)
------------------------------------------------------------------------------------------

Lemma 1 / conditions (3), constant SPD ``H``, schedules ``K(t)``, ``D(t)`` (tvic Profiles or
constant arrays; other objects with ``evaluate(t)`` are checked at samples only):

``check_schedule(H, K, D, alpha=None, t_span=(t0, t1), *, n_samples=400, rtol=1e-6, max_evals=200_000) -> ScheduleCertificate``
    Rows (3a), (3b), (3c) [worst margin = smallest eigenvalue of the symmetric part, its
    time, certified lower bound for the WHOLE interval, pass/fail/unknown], symmetry of K and
    D, ``Omega = sup ||K'||_2`` (sampled and certified bound). ``alpha=None`` picks the
    middle of :func:`alpha_interval`'s certified part.
``alpha_interval(H, K, D, t_span) -> AlphaInterval``
    ``lo``, ``hi`` (open ends; every alpha outside fails at a sample), ``inner`` (certified
    sub-interval or None), ``empty``, ``contains(alpha)``. Always one interval (proof in
    :class:`AlphaInterval`).
``simple_damping(H, alpha, eps) -> Profile``
    (5): ``D = alpha H + eps I``.
``minimal_damping(H, K, alpha, t_span, *, shape="identity"|"H", eps, rate_margin) -> MinimalDamping``
    The pointwise smallest ``D = alpha H + phi(t) S`` satisfying (3), as a Profile, checked.
``repair_rate(K, alpha, t_span, *, D=None, margin=None) -> RateRepair``
    Diagonal K: the pointwise greatest schedule ``<= K`` satisfying the rate condition (3c).

MRAC (Theorems 1 and 2):

``check_mrac(model, task, gamma, Gamma, gain_rho=None, *, along="desired"|SimulationResult|ConfigurationBox|dict, t_span) -> MracCertificate``
    Rows: ``K_D = K M/gamma - C > 0`` (worst margin, time, q and q' there, runs of time where
    indefinite), Lambda SPD, Gamma SPD, continuity of K_D and the reference.
``check_mrac_controller(controller, task, **kw)``: the same from an :class:`~tvic.controllers.MRAC`.
``warn_theorem1(model, task, gamma, Gamma, gain_rho=None, *, t_span, along="desired") -> MracCertificate``
    ``warnings.warn(..., StabilityWarning)`` when Theorem 1's assumptions fail.
``check_theorem2_loop(model, task, gamma, alpha=None, *, along="desired"|SimulationResult, t_span) -> ScheduleCertificate``
    (3) for the closed loop (31)-(32) with ``H = M(q)`` and ``D = gamma I + K M/gamma``,
    plus the exact rate condition of that loop (time-varying H, non-symmetric D).

``check_varying_loop(model, task, alpha=None, *, H=None|SPD, H_rho, damping_gamma, damping_rho, along, t_span) -> ScheduleCertificate``
    The same for any target with ``H = M(q)`` or the damping (32) (the model-based law of
    Remark 5 and the paper's comparison controller).

The MRAC closed loop as it is, over a box (:mod:`tvic.certificates.closed_loop`; proofs in
docs/certificates.md section 10):

``check_closed_loop(model, stiffness, gamma, box, *, t_span, lambda_dot=True, rho=None, mu=None, conditions=("loop", "kd")) -> LoopCertificate``
    ``S = K/gamma - X(q, q') > 0`` (``V = |M e' + gamma e|^2/2 + mu |e|^2/2`` decreases along
    the loop at ``rho~ = 0``; K' does not enter) and Theorem 1's ``sym K_D > 0``, each as a
    sampled first pass (``gate=False``) and a rigorous branch and bound over (t, q) boxes
    with enclosures of M(q), dM/dq (:func:`mass_enclosure`, exact trigonometric expansion
    for revolute chains).
``suggest_mrac(model, stiffness, gamma, box, *, t_span, ...) -> Suggestion``
    Range of gamma, largest stiffness ratio, speed factor; a repaired schedule, re-checked.
``stiffness_map(model, gamma, box, *, joints, k_range, fixed, ...) -> StiffnessMap``, ``plot_stiffness_map``
    The region of constant diagonal stiffness the certificates accept (2-D slices).
``mrac_gates(controller, plant)``: which rows decide for an MRAC controller, and why.

One call for ``tvic check``:

``certify(controller, task, *, t_span, result=None, box=None, alpha=None) -> CertificateReport``
    Every certificate that applies to an MRAC or ModelBased controller on a task (and, with
    ``result``, along the run plus the Lyapunov monitor). Exit status 0 iff ``.passed``.

Online:

``lyapunov_monitor(result, tol=None, *, rtol=1e-9) -> MonitorReport``
    Rises of the logged V between consecutive samples while ``tau_e = 0``, steps touching a
    breakpoint excluded; for MRAC, whether each rise is explained by ``K_D`` indefinite.

Reports:

``CertificateReport.of(*certs, labels=None)``: ``.rows`` (``Row(name, passed, margin,
worst_time, status, certified, note)``), ``.passed``, ``.to_dict()`` / ``.to_json()``,
``.format_table()``, ``.series()``.
``plot_margins(report_or_certs, path)``: margins over time, one panel per condition.

Every certificate (ScheduleCertificate, MracCertificate, MonitorReport) has ``.rows``,
``.passed``, ``.to_dict()`` and ``.series()``.

What "certified" means. For Profiles, every entry of K and D is a piecewise polynomial
plus sinusoids with rigorous derivative bounds on any interval; with Weyl's inequality
``|lambda_min(A(t)) - lambda_min(A(s))| <= sup ||A'||_2 |t - s|`` a branch and bound
(:mod:`tvic.certificates._bnb`) brackets the infimum of each margin over the whole interval
(and refines until the sign is decided). The rate condition (3c) uses bounds of ``K''`` and
``D''``. Breakpoints are examined from both sides; an upward jump of ``K + alpha D`` fails
(3c). State-dependent quantities (``K_D``, ``H = M(q)``) have no derivative bound through the
model interface: they are sampled, and the rows say ``certified=False``.
"""
from .mrac import (ConfigurationBox, MracCertificate, StabilityWarning, check_mrac,
                   check_mrac_controller, check_theorem2_loop, check_varying_loop,
                   warn_theorem1)
from .certify import certify, mrac_gates
from .closed_loop import LoopCertificate, check_closed_loop, informational, loop_matrices
from .enclosure import BoxBounds, EnclosureError, MassEnclosure, mass_enclosure, trig_degrees
from .safe import StiffnessMap, Suggestion, plot_stiffness_map, stiffness_map, suggest_mrac
from .monitor import Episode, MonitorReport, lyapunov_monitor
from .report import CertificateReport, plot_margins
from ._base import ConditionResult, Row
from .schedule import (AlphaInterval, MinimalDamping, RateRepair, ScheduleCertificate,
                       alpha_interval, check_schedule, minimal_damping, repair_rate,
                       simple_damping)

__all__ = [
    "check_schedule", "alpha_interval", "simple_damping", "minimal_damping", "repair_rate",
    "check_mrac", "check_mrac_controller", "warn_theorem1", "check_theorem2_loop",
    "check_varying_loop", "certify", "mrac_gates",
    "check_closed_loop", "loop_matrices", "informational", "LoopCertificate",
    "suggest_mrac", "Suggestion", "stiffness_map", "StiffnessMap", "plot_stiffness_map",
    "mass_enclosure", "MassEnclosure", "BoxBounds", "EnclosureError", "trig_degrees",
    "lyapunov_monitor", "CertificateReport", "plot_margins",
    "ScheduleCertificate", "AlphaInterval", "MinimalDamping", "RateRepair", "MracCertificate",
    "ConfigurationBox", "MonitorReport", "Episode", "ConditionResult", "Row", "StabilityWarning",
]
