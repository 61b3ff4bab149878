r"""The metric set of :func:`tvic.metrics.window_metrics`, every window in one compiled pass.

A sweep's runs accumulate their window metrics as they proceed
(:func:`tvic.simulation.simulate` with ``windows=`` and, unless the run's signals are kept,
``keep_signals=False``: constant memory). :func:`window_metrics_all` computes the same
metrics of a result that holds its whole log, by folding the log into the same
:class:`tvic.simulation.streaming.WindowAccumulator` in one block (one implementation; the
definitions are in :mod:`tvic.simulation.streaming`).
"""
from __future__ import annotations

from ..simulation.streaming import WindowAccumulator, window_bounds

__all__ = ["window_metrics_all", "window_bounds"]


def window_metrics_all(result, windows) -> dict:
    """``{window name: metrics}`` of ``result`` (its whole log) over ``windows``
    (``(name, t0, t1)`` [s]), the dicts :func:`tvic.metrics.window_metrics` returns
    (JSON-ready), in one compiled pass."""
    sig = result.signals
    acc = WindowAccumulator(windows, sig["e"].shape[1], float(result.meta.get("dt", 1.0)),
                            int(result.meta.get("log_every", 1)),
                            result.meta.get("breakpoints", []))
    acc.update(sig)
    return acc.result()
