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


def _load_spans(study):
    """Time intervals where tau_e != 0 (shaded in the figures)."""
    r = next((r for r in study.results.values() if "tau_e" in r.signals), None)
    if r is None:
        return []
    on = np.any(r.signals["tau_e"] != 0.0, axis=1)
    t = r.signals["t"]
    spans, k = [], 0
    while k < on.size:
        if on[k]:
            j = k
            while j + 1 < on.size and on[j + 1]:
                j += 1
            spans.append((float(t[k]), float(t[j])))
            k = j + 1
        else:
            k += 1
    return spans


def _with(study, *keys):
    return {k: r for k, r in study.results.items() if all(x in r.signals for x in keys)}


def _lead(name):
    """Figures from :mod:`tvic.plotting` (controllers overlaid, load windows shaded)."""
    from . import plotting as P

    def positions(s):
        rs = _with(s, "t", "q", "q_d")
        return P.fig_positions(rs, title="Joint positions (dashed: desired)",
                               spans=_load_spans(s)) if rs else None

    def signal(key, ylabel, title):
        def make(s):
            rs = _with(s, "t", key)
            return P.fig_signal(rs, key, ylabel, title, spans=_load_spans(s)) if rs else None
        return make

    def lyapunov(s):
        rs = _with(s, "t", "V", "kd_min_eig")
        return P.fig_lyapunov(rs, spans=_load_spans(s)) if rs else None

    return {"positions": positions,
            "errors": signal("e", "e [rad]", "Joint position errors e = q - q_d"),
            "torques": signal("tau_a", r"$\tau_a$ [Nm]", "Actuation torques"),
            "lyapunov": lyapunov}[name]


def _figures():
    try:
        from . import plotting  # noqa: F401

        lead = {k: _lead(k) for k in ("positions", "errors", "torques", "lyapunov")}
    except ImportError:  # pragma: no cover - plotting ships with tvic
        lead = {}
    own = {
        "positions": lambda s: _per_joint(s, "q", "q [rad]", "joint positions (dashed: desired)",
                                          desired="q_d"),
        "errors": lambda s: _per_joint(s, "e", "e [rad]", "position errors e = q - q_d"),
        "torques": lambda s: _per_joint(s, "tau_a", "tau_a [Nm]", "actuation torques"),
        "lyapunov": _lyapunov,
    }
    out = {k: lead.get(k, own[k]) for k in ("positions", "errors", "torques")}
    out["estimates"] = _estimates
    out["stiffness"] = _stiffness
    out["lyapunov"] = lead.get("lyapunov", own["lyapunov"])
    return out


def study_figures(study, out_dir=None, fmt: str = "png"):
    plt = _plt()
    figs, paths = {}, []
    for name, make in _figures().items():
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
