"""The one log layout: every signal a run logs, with its shape, unit and description.

The engine writes rows of one flat array in this order; :class:`LogLayout` cuts the rows
into named, time-first views; ``signals.npz`` stores the same names with the units and
descriptions inside; the plots and the docs read :data:`FIELDS`. Time ``t`` is not stored in
the rows: it is the exact grid ``t_k = k * dt * log_every``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["Field", "FIELDS", "UNITS", "DESCRIPTIONS", "LogLayout", "layout_table"]


class Field(NamedTuple):
    name: str
    shape: tuple        #: in symbols: "n" joints, "p" controller-state entries, 1 a scalar
    unit: str
    description: str


#: Logged signals, in row order (``t`` first, computed from the grid).
FIELDS = (
    Field("t", (), "s", "time on the grid t_k = k dt"),
    Field("q", ("n",), "rad", "joint positions"),
    Field("dq", ("n",), "rad/s", "joint velocities"),
    Field("q_d", ("n",), "rad", "desired positions"),
    Field("dq_d", ("n",), "rad/s", "desired velocities"),
    Field("e", ("n",), "rad", "position error q - q_d"),
    Field("de", ("n",), "rad/s", "velocity error dq - dq_d"),
    Field("tau_cmd", ("n",), "Nm", "torque commanded by the controller (before the actuation chain)"),
    Field("tau_a", ("n",), "Nm", "actuation torque applied to the plant (after the chain)"),
    Field("tau_e", ("n",), "Nm", "external torque"),
    Field("rho_hat", ("p",), "model units", "controller state (the parameter estimate for MRAC)"),
    Field("K", ("n", "n"), "Nm/rad", "stiffness K(t)"),
    Field("s", ("n",), "rad/s", "sliding variable s = dq - dq_r (MRAC; NaN otherwise)"),
    Field("V", (), "J", "the controller's Lyapunov function: Theorem 1's V = 1/2 (s^T M s + "
          "rho~^T Gamma rho~) for MRAC, Remark 1's V for the model-based and comparison laws"),
    Field("kd_min_eig", (), "kg m^2/s",
          "smallest eigenvalue of the symmetric part of K_D (MRAC; NaN otherwise)"),
    Field("D", ("n", "n"), "Nm s/rad", "damping of the target closed loop D(t)"),
)
UNITS = {f.name: f.unit for f in FIELDS}
DESCRIPTIONS = {f.name: f.description for f in FIELDS}
#: Fields the controller's ``diag`` writes (one contiguous block, this order).
DIAG_BLOCK = ("s", "V", "kd_min_eig", "D")


class LogLayout:
    """Offsets of the fields in a row for ``n`` joints and ``p`` state entries."""

    def __init__(self, n: int, p: int):
        self.n, self.p = n, p
        self.offsets: dict[str, tuple[int, int, tuple]] = {}
        c = 0
        for f in FIELDS[1:]:
            shape = tuple({"n": n, "p": p}[s] for s in f.shape)
            size = math.prod(shape)
            self.offsets[f.name] = (c, size, shape)
            c += size
        self.width = c

    def offset(self, name: str) -> int:
        return self.offsets[name][0]

    def views(self, rows: np.ndarray, dt_log: float) -> dict:
        """Named time-first views of ``rows`` (shape (N, width)) plus ``t``."""
        N = rows.shape[0]
        out = {"t": np.arange(N) * dt_log}
        for name, (c, size, shape) in self.offsets.items():
            out[name] = rows[:, c:c + size].reshape((N,) + shape)
        return out


def layout_table() -> str:
    """The layout as a markdown table (for the docs)."""
    lines = ["| signal | shape | unit | description |", "|---|---|---|---|"]
    for f in FIELDS:
        shape = "(n_samples" + "".join(f", {s}" for s in f.shape) + ")"
        lines.append(f"| `{f.name}` | {shape} | {f.unit} | {f.description} |")
    return "\n".join(lines)
