"""Result types shared by the certificates: one condition, one table row, JSON helpers."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

#: Outcome of one condition. "pass": certified for the whole interval (or, for sampled
#: checks, at every sample *and* the row says ``certified=False``); "fail": a violation
#: was exhibited; "unknown": neither (no derivative bound, or the margin is within the
#: tolerance of zero, or the budget ran out).
STATUSES = ("pass", "fail", "unknown")


class Row(NamedTuple):
    """One line of a certificate table (what ``tvic check`` prints)."""

    name: str            #: condition, in words with the paper's equation number
    passed: bool         #: True only when the condition holds (certified or sampled, see ``certified``)
    margin: float        #: worst margin found (smallest eigenvalue of the symmetric part, > 0 holds)
    worst_time: float    #: time [s] of the worst margin (NaN when not time-dependent)
    status: str          #: "pass", "fail" or "unknown"
    certified: bool      #: True when the verdict is rigorous (whole-interval pass, or a concrete violation)
    note: str            #: how it was established, or why it could not be
    gate: bool = True    #: True when the row decides the exit status (False: informational)


def finite_or_str(x):
    """JSON-safe float: finite floats as they are, others as strings ("-inf", "nan")."""
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else str(x)


def jsonable(obj):
    """Recursively convert numpy types and non-finite floats for ``json.dumps``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return finite_or_str(obj)
    return obj


@dataclass(frozen=True, eq=False)
class ConditionResult:
    """Verdict on one matrix inequality ``A(t) > 0`` over a time span.

    Attributes
    ----------
    key : str
        Short identifier ("3a", "3b", "3c", "kd", ...).
    name : str
        The inequality in words, with the paper's equation number.
    status : str
        "pass", "fail" or "unknown" (see :data:`STATUSES`).
    margin : float
        Smallest sampled value of ``lambda_min(sym A(t))`` (an upper bound on the infimum).
    lower_bound : float
        Certified lower bound on the infimum over the whole span (``-inf`` if none).
    worst_time : float
        Time [s] of ``margin``.
    certified : bool
        The verdict is rigorous: a pass certified for the whole span (derivative bounds were
        available), or a fail exhibited at a concrete instant (and configuration). False for
        passes seen only at samples and for "unknown".
    units : str
        Units of the margin.
    note : str
        How the verdict was reached, or why it could not be.
    t, values : ndarray
        Every sampled time and margin (for plots).
    where : dict
        Extra location information (configuration, velocity) for state-dependent checks.
    gate : bool
        True when the condition decides ``passed`` of its certificate (and the exit status
        of ``tvic check``); False for informational rows (a sampled first pass, a lemma whose
        hypotheses the loop does not meet).
    """

    key: str
    name: str
    status: str
    margin: float
    lower_bound: float
    worst_time: float
    certified: bool
    units: str = ""
    note: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    where: dict = field(default_factory=dict)
    gate: bool = True

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def row(self) -> Row:
        return Row(self.name, self.passed, float(self.margin), float(self.worst_time),
                   self.status, bool(self.certified), self.note, bool(self.gate))

    def to_dict(self) -> dict:
        return jsonable({
            "key": self.key, "name": self.name, "status": self.status, "passed": self.passed,
            "margin": self.margin, "lower_bound": self.lower_bound,
            "worst_time": self.worst_time, "certified": self.certified, "units": self.units,
            "note": self.note, "where": self.where, "gate": self.gate,
        })


def sym_eig_extremes(A):
    """``(lambda_min, lambda_max)`` of the symmetric part of a stack ``(..., n, n)``.

    Closed form for n <= 2 (the hot path of the box checks), ``eigvalsh`` otherwise.
    """
    n = A.shape[-1]
    if n == 1:
        return A[..., 0, 0], A[..., 0, 0]
    if n == 2:
        a, d = A[..., 0, 0], A[..., 1, 1]
        b = 0.5 * (A[..., 0, 1] + A[..., 1, 0])
        m = 0.5 * (a + d)
        r = np.hypot(0.5 * (a - d), b)
        return m - r, m + r
    w = np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, -1, -2)))
    return w[..., 0], w[..., -1]


def status_from(lower: float, best: float, bounded: bool, complete: bool) -> str:
    """Verdict from a certified bracket ``[lower, best]`` of the infimum of a margin."""
    if best <= 0:
        return "fail"
    if bounded and lower > 0:
        return "pass"
    return "unknown"


class ConditionSet:
    """Mixin for certificates holding ``conditions`` (a tuple of :class:`ConditionResult`)."""

    def condition(self, key: str) -> "ConditionResult":
        for c in self.conditions:
            if c.key == key:
                return c
        raise KeyError(key)

    @property
    def passed(self) -> bool:
        """True when every deciding condition (``gate``) holds."""
        return all(c.passed for c in self.conditions if c.gate)

    @property
    def rows(self) -> list:
        return [c.row() for c in self.conditions]
