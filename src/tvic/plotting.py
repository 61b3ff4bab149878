"""Figures (matplotlib, imported lazily, Agg backend). Nothing here prints."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _shade(ax, spans):
    for a, b in spans or ():
        ax.axvspan(a, b, color="0.85", alpha=0.6, lw=0, label="_load")


def _joint_axes(plt, n, title):
    fig, axes = plt.subplots(n, 1, figsize=(7.5, 2.0 + 1.6 * n), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def fig_positions(results: dict, title="Joint positions", spans=None):
    """Actual (per result) and desired joint positions [rad] over time [s]."""
    plt = _plt()
    first = next(iter(results.values()))
    n = first.signals["q"].shape[1]
    fig, axes = _joint_axes(plt, n, title)
    for i, ax in enumerate(axes):
        _shade(ax, spans)
        ax.plot(first.t, first.signals["q_d"][:, i], "k--", lw=1.2, label="desired $q_d$")
        for name, r in results.items():
            ax.plot(r.t, r.signals["q"][:, i], lw=1.0, label=name)
        ax.set_ylabel(f"$q_{i + 1}$ [rad]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def fig_signal(results: dict, key: str, ylabel: str, title: str, spans=None, xlim=None,
               columns_label=None):
    """One subplot per column of ``signals[key]`` (time-first), results overlaid."""
    plt = _plt()
    first = next(iter(results.values()))
    n = first.signals[key].shape[1]
    fig, axes = _joint_axes(plt, n, title)
    for i, ax in enumerate(axes):
        _shade(ax, spans)
        for name, r in results.items():
            x = r.signals[key]
            if x.shape[1] > i:
                ax.plot(r.t, x[:, i], lw=1.0, label=name)
        lab = columns_label[i] if columns_label else f"{ylabel.split(' ')[0]}$_{i + 1}$"
        ax.set_ylabel(f"{lab} {ylabel.split(' ', 1)[1] if ' ' in ylabel else ''}")
        ax.grid(alpha=0.3)
        if xlim:
            ax.set_xlim(*xlim)
            m = (first.t >= xlim[0]) & (first.t <= xlim[1])
            vals = np.concatenate([r.signals[key][m, i] for r in results.values()
                                   if r.signals[key].shape[1] > i])
            if vals.size:
                pad = 0.05 * (vals.max() - vals.min() + 1e-9)
                ax.set_ylim(vals.min() - pad, vals.max() + pad)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def fig_lyapunov(results: dict, title="Lyapunov function V(t)", spans=None):
    """V(t) [J] (log scale) and the smallest eigenvalue of sym(K_D)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True)
    fig.suptitle(title)
    _shade(a1, spans)
    _shade(a2, spans)
    for name, r in results.items():
        a1.semilogy(r.t, np.maximum(r.signals["V"], 1e-12), lw=1.0, label=name)
        kd = r.signals["kd_min_eig"]
        if np.any(np.isfinite(kd)):
            a2.plot(r.t, kd, lw=1.0, label=name)
    a2.axhline(0.0, color="k", lw=0.8)
    a1.set_ylabel("V [J]")
    a2.set_ylabel(r"$\lambda_{min}$(sym $K_D$)")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _plt().close(fig)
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
                                       "Parameter estimates", spans)
    if out_dir is None:
        return figs
    return [save(f, Path(out_dir) / f"{name}_{k}.png") for k, f in figs.items()]
