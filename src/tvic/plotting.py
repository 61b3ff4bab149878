"""Figures (matplotlib, imported lazily, Agg backend). Nothing here prints.

Every figure function takes results keyed by label (controllers overlaid) and optional
``spans`` (load windows [s], shaded and labelled "load applied") and ``events``
(``(t, label)`` pairs [s], drawn as labelled vertical lines: the switch of q_d, a payload
pick-up). Axes never fail on large values: non-finite samples are left out and an axis whose
peak is far above its typical values gets a symmetric-log scale (linear within the typical
band, logarithmic beyond), so that a start-up spike and a small load response are both
readable.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: Largest magnitude drawn; samples beyond it are clipped (matplotlib overflows near 1e308).
CLIP = 1e150
#: An axis gets a symmetric-log scale when its peak exceeds this many times its median.
SYMLOG_RATIO = 30.0


def pyplot():
    """matplotlib.pyplot on a non-interactive backend (Agg unless one is set)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def drawable(x) -> np.ndarray:
    """``x`` as floats with non-finite samples as NaN and magnitudes clipped to :data:`CLIP`."""
    x = np.asarray(x, dtype=float)
    return np.clip(np.where(np.isfinite(x), x, np.nan), -CLIP, CLIP)


def scale_axis(ax, values) -> str:
    """Choose the y scale of ``ax`` from the drawn ``values`` (list of arrays): ``"symlog"``
    (linear within the median of |values|, logarithmic beyond) when the peak is more than
    :data:`SYMLOG_RATIO` times the median, else ``"linear"``. Returns the scale."""
    a = np.concatenate([np.abs(np.ravel(v)) for v in values]) if values else np.zeros(0)
    a = a[np.isfinite(a)]
    if a.size == 0:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
        return "linear"
    hi, typ = float(a.max()), float(np.percentile(a, 50))
    if hi > 0 and hi > SYMLOG_RATIO * typ:
        lin = 10.0 ** np.floor(np.log10(max(typ, hi * 1e-12, 1e-300)))  # a round threshold
        ax.set_yscale("symlog", linthresh=lin, linscale=1.5)
        ax.text(0.005, 0.99, "symmetric-log axis", transform=ax.transAxes, fontsize=6,
                va="top", color="0.4")
        return "symlog"
    return "linear"


def shade(ax, spans, label=True):
    for i, (a, b) in enumerate(spans or ()):
        ax.axvspan(a, b, color="0.85", alpha=0.6, lw=0,
                   label="load applied" if (label and i == 0) else "_load")


def mark_events(ax, events, text=True):
    for t, label in events or ():
        ax.axvline(t, color="0.35", ls=":", lw=1.0)
        if text:
            ax.text(t, 1.0, f" {label}", transform=ax.get_xaxis_transform(), rotation=90,
                    va="top", ha="right", fontsize=7, color="0.3")


def _joint_axes(plt, n, title):
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.0 + 1.6 * n), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def _legend(ax, n_items):
    """The legend above the axes (never over a curve)."""
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=7,
              ncol=min(max(n_items, 1), 5), framealpha=0.8, borderaxespad=0.2)


def fig_positions(results: dict, title="Joint positions", spans=None, events=None):
    """Actual (per result) and desired joint positions [rad] over time [s]."""
    plt = pyplot()
    first = next(iter(results.values()))
    n = first.signals["q"].shape[1]
    fig, axes = _joint_axes(plt, n, title)
    for i, ax in enumerate(axes):
        shade(ax, spans, label=i == 0)
        mark_events(ax, events, text=i == 0)
        ax.plot(first.t, drawable(first.signals["q_d"][:, i]), "k--", lw=1.2,
                label="desired $q_d$")
        vals = []
        for name, r in results.items():
            y = drawable(r.signals["q"][:, i])
            vals.append(y)
            ax.plot(r.t, y, lw=1.0, label=name)
        scale_axis(ax, vals)
        ax.set_ylabel(f"$q_{i + 1}$ [rad]")
        ax.grid(alpha=0.3)
    _legend(axes[0], len(results) + 2)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def fig_signal(results: dict, key: str, ylabel: str, title: str, spans=None, xlim=None,
               columns_label=None, events=None, reference=None):
    """One subplot per column of ``signals[key]`` (time-first), results overlaid.

    ``reference`` (array of shape (n_columns,), or (n_samples, n_columns) on the first
    result's time grid) is drawn dashed as the true value (e.g. the true rho).
    """
    plt = pyplot()
    first = next(iter(results.values()))
    n = first.signals[key].shape[1]
    fig, axes = _joint_axes(plt, n, title)
    unit = ylabel.split(" ", 1)[1] if " " in ylabel else ""
    for i, ax in enumerate(axes):
        shade(ax, spans, label=i == 0)
        mark_events(ax, events, text=i == 0)
        vals = []
        for name, r in results.items():
            x = r.signals[key]
            if x.shape[1] > i:
                t = r.t
                y = drawable(x[:, i])
                if xlim:
                    m = (t >= xlim[0]) & (t <= xlim[1])
                    t, y = t[m], y[m]
                vals.append(y)
                ax.plot(t, y, lw=1.0, label=name)
        if reference is not None:
            ref = np.asarray(reference, dtype=float)
            y = np.full(first.t.shape, ref[i]) if ref.ndim == 1 else ref[:, i]
            ax.plot(first.t, y, "k--", lw=1.0, label="true value")
        lab = columns_label[i] if columns_label else f"{ylabel.split(' ')[0]}$_{i + 1}$"
        ax.set_ylabel(f"{lab} {unit}")
        ax.grid(alpha=0.3)
        if xlim:
            ax.set_xlim(*xlim)
        scale_axis(ax, vals)
    _legend(axes[0], len(results) + 1 + (reference is not None))
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def fig_parameter_error(results: dict, rho_true, title="Parameter error", spans=None,
                        events=None, torque_error=None):
    """The relative parameter error ||rho_hat - rho|| / ||rho|| of each result over time (a
    readable summary for robots with many parameters) and, with ``torque_error`` (``{label:
    (t, err)}``), a second panel with the torque prediction error of the estimate [Nm].

    ``rho_true`` is a vector, or ``{label: (n_samples, p) array}`` when the true parameters
    change along the run (a payload).
    """
    plt = pyplot()
    n_ax = 2 if torque_error else 1
    fig, axes = plt.subplots(n_ax, 1, figsize=(7.5, 1.4 + 2.2 * n_ax), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    fig.suptitle(title)
    for a in axes:
        shade(a, spans, label=a is axes[0])
        mark_events(a, events, text=a is axes[0])
    ax = axes[0]
    errs = []
    for name, r in results.items():
        rho = np.asarray(rho_true[name] if isinstance(rho_true, dict) else rho_true, dtype=float)
        scale = np.linalg.norm(rho, axis=-1)
        err = np.linalg.norm(drawable(r.signals["rho_hat"]) - rho, axis=1) / \
            np.maximum(scale, 1e-300)
        errs.append(err)
        ax.plot(r.t, np.maximum(err, 1e-16), lw=1.0, label=name)
    pos = np.concatenate(errs)
    pos = pos[np.isfinite(pos) & (pos > 0)]
    if pos.size and pos.max() > 10 * pos.min():  # a log axis only for a wide range
        ax.set_yscale("log")
    ax.set_ylabel(r"$\|\hat\rho - \rho\| / \|\rho\|$")
    ax.grid(alpha=0.3)
    if torque_error:
        a2 = axes[1]
        vals = []
        for name, (t, e) in torque_error.items():
            y = drawable(e)
            vals.append(y)
            a2.plot(t, y, lw=1.0, label=name)
        scale_axis(a2, vals)
        a2.set_ylabel(r"$\|Y(\hat\rho - \rho)\|$ [Nm]")
        a2.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    _legend(ax, len(results) + 1)
    fig.tight_layout()
    return fig


def fig_lyapunov(results: dict, title="Lyapunov function V(t)", spans=None, events=None,
                 which=None):
    """V(t) [J] (log scale) and the smallest eigenvalue of sym(K_D).

    ``which`` maps a result label to the name of its V (e.g. "V of Theorem 1"), shown in the
    legend: different controllers log different functions.
    """
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True)
    fig.suptitle(title)
    for a in (a1, a2):
        shade(a, spans, label=a is a1)
        mark_events(a, events, text=a is a1)
    any_kd = False
    for name, r in results.items():
        lab = f"{name}: {which[name]}" if which and name in which else name
        v = drawable(r.signals["V"])
        a1.semilogy(r.t, np.where(v > 0, v, np.nan), lw=1.0, label=lab)
        kd = drawable(r.signals["kd_min_eig"])
        if np.any(np.isfinite(kd)):
            any_kd = True
            a2.plot(r.t, kd, lw=1.0, label=name)
    a2.axhline(0.0, color="k", lw=0.8)
    if not any_kd:
        a2.text(0.5, 0.5, "K_D is defined for MRAC only", ha="center", va="center",
                transform=a2.transAxes, fontsize=8)
    a1.set_ylabel("V [J]")
    a2.set_ylabel(r"$\lambda_{min}$(sym $K_D$)")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    _legend(a1, len(results) + 1)
    fig.tight_layout()
    return fig


def save(fig, path) -> Path:
    """Write ``fig`` to ``path`` (atomically: a temporary name, then a rename) and close it."""
    from ._io import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix.lstrip(".") or "png"
    try:
        atomic_write(path, lambda f: fig.savefig(f, dpi=110, format=fmt))
    finally:
        pyplot().close(fig)
    return path


def plot_result(result, out_dir=None, name: str = "run", spans=None):
    """Standard figures of one run: positions, errors, torques, estimates, V. Returns the
    figures, or the written PNG paths when ``out_dir`` is given."""
    rs = {name: result}
    figs = {
        "positions": fig_positions(rs, spans=spans),
        "errors": fig_signal(rs, "e", "e [rad]", "Joint position errors", spans),
        "torques": fig_signal(rs, "tau_a", r"$\tau$ [Nm]", "Actuation torques", spans),
        "lyapunov": fig_lyapunov(rs, spans=spans),
    }
    if result.signals["rho_hat"].size:
        figs["estimates"] = fig_signal(rs, "rho_hat", r"$\hat\rho$ [model units]",
                                       "Parameter estimates", spans,
                                       reference=result.meta.get("rho_true"))
    if out_dir is None:
        return figs
    return [save(f, Path(out_dir) / f"{name}_{k}.png") for k, f in figs.items()]
