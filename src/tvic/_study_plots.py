"""Figures of a study: every controller overlaid on the same axes (matplotlib, lazily)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
        try:
            matplotlib.use("Agg")
        except Exception:  # pragma: no cover - backend already fixed by the user
            pass
    import matplotlib.pyplot as plt

    return plt


def _per_joint(study, key, ylabel, title, desired=None):
    plt = _plt()
    runs = {k: r for k, r in study.results.items() if key in r.signals}
    if not runs:
        return None
    n = next(iter(runs.values())).signals[key].shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.0 + 1.7 * n), sharex=True, squeeze=False)
    for label, r in runs.items():
        t = r.signals["t"]
        for j in range(n):
            axes[j, 0].plot(t, r.signals[key][:, j], lw=1.0, label=label)
    if desired is not None:
        r0 = next((r for r in runs.values() if desired in r.signals), None)
        if r0 is not None:
            for j in range(n):
                axes[j, 0].plot(r0.signals["t"], r0.signals[desired][:, j], "k--", lw=0.9,
                                label="desired")
    for j in range(n):
        axes[j, 0].set_ylabel(f"joint {j + 1}\n{ylabel}")
        axes[j, 0].grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _estimates(study):
    plt = _plt()
    runs = {k: r for k, r in study.results.items()
            if "rho_hat" in r.signals and r.signals["rho_hat"].shape[1] > 0}
    if not runs:
        return None
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 1.5 + 2.2 * len(runs)), squeeze=False)
    for ax, (label, r) in zip(axes[:, 0], runs.items()):
        rho = r.signals["rho_hat"]
        names = r.meta.get("parameter_names") or [f"rho{i + 1}" for i in range(rho.shape[1])]
        show = rho.shape[1] <= 12
        for i in range(rho.shape[1]):
            ax.plot(r.signals["t"], rho[:, i], lw=0.9, label=names[i] if show else None)
        ax.set_title(f"parameter estimates rho_hat, {label}")
        ax.set_ylabel("model units")
        ax.grid(alpha=0.3)
        if show:
            ax.legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _stiffness(study):
    plt = _plt()
    r = next((r for r in study.results.values() if "K" in r.signals), None)
    if r is None:
        return None
    K = r.signals["K"]
    fig, ax = plt.subplots(figsize=(8, 3))
    for j in range(K.shape[1]):
        ax.plot(r.signals["t"], K[:, j, j], lw=1.0, label=f"K{j + 1}{j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Nm/rad")
    ax.set_title("stiffness K(t), diagonal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    return fig


def _lyapunov(study):
    plt = _plt()
    runs = {k: r for k, r in study.results.items() if "V" in r.signals}
    if not runs:
        return None
    fig, ax = plt.subplots(figsize=(8, 3))
    for label, r in runs.items():
        v = r.signals["V"]
        ax.plot(r.signals["t"], np.where(v > 0, v, np.nan), lw=1.0, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [J]")
    ax.set_title("Lyapunov function (Theorem 1 for MRAC, Remark 1 for law (4))")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


FIGURES = {
    "positions": lambda s: _per_joint(s, "q", "q [rad]", "joint positions (dashed: desired)",
                                      desired="q_d"),
    "errors": lambda s: _per_joint(s, "e", "e [rad]", "position errors e = q - q_d"),
    "torques": lambda s: _per_joint(s, "tau_a", "tau_a [Nm]", "actuation torques"),
    "estimates": _estimates,
    "stiffness": _stiffness,
    "lyapunov": _lyapunov,
}


def study_figures(study, out_dir=None, fmt: str = "png"):
    plt = _plt()
    figs, paths = {}, []
    for name, make in FIGURES.items():
        fig = make(study)
        if fig is not None:
            figs[name] = fig
    if out_dir is None:
        return list(figs.values())
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    for name, fig in figs.items():
        p = d / f"{name}.{fmt}"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
