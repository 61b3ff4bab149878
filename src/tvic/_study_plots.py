"""Figures of a study: every controller overlaid on the same axes (:mod:`tvic.plotting`).

Each figure is drawn on its own: one that fails (a run with no samples, a value matplotlib
cannot draw) is skipped with a note, and the others are written. Marked on every time axis:
the load windows (shaded, "load applied"), the switch of a piecewise q_d and a payload's
pick-up and release (dotted lines). Titles name the scenario and, when it has one, the
variant (``[scenario] variant``, e.g. the load-sign reading of the paper).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import plotting as P

_plt = P.pyplot  # the name tvic.cli.check uses

#: Above this many parameters the estimates figure shows the relative parameter error
#: instead of one line per parameter.
MAX_PARAMETER_LINES = 12

#: Which Lyapunov function each controller type logs (see tvic.simulation's V signal).
V_NAME = {"mrac": "V of Theorem 1 (MRAC)", "comparison": "V of Remark 1 (law (4))",
          "model_based": "V of Remark 1 (law (4))"}


def load_spans(study):
    """Time intervals [s] where tau_e != 0 (shaded in the figures)."""
    runs = [r for r in study.results.values() if "tau_e" in r.signals and r.signals["tau_e"].size]
    if not runs:
        return []
    r = max(runs, key=lambda r: r.signals["t"].size)  # a run that diverged early has no load
    on = np.any(np.asarray(r.signals["tau_e"]) != 0.0, axis=1)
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


def events(study):
    """``(t, label)`` of the scenario's events inside the horizon: the switches of a
    piecewise q_d, a payload's pick-up and release, and the first tick at which each run's
    saturation, rate limit or packet drops acted (from the chain's counters)."""
    sc = study.scenario or {}
    T = float(sc.get("simulation", {}).get("horizon", np.inf) or np.inf)
    out = []
    traj = sc.get("trajectory", {})
    if traj.get("shape") == "piecewise":
        out += [(float(t), "q_d switches") for t in traj.get("ends", [])]
    elif traj.get("shape") == "paper":
        from .paper import TRACKING_END

        out.append((TRACKING_END, "q_d switches"))
    pay = sc.get("robot", {}).get("payload")
    if isinstance(pay, dict) and "t_pick" in pay:
        out.append((float(pay["t_pick"]), "payload picked up"))
        if pay.get("t_release") is not None:
            out.append((float(pay["t_release"]), "payload released"))
    names = {"saturation": "saturation", "rate_limit": "rate limit", "packet_drop": "drops"}
    for label, r in getattr(study, "results", {}).items():
        counters = (getattr(r, "meta", None) or {}).get("chain_counters") or {}
        for key, what in names.items():
            c = counters.get(key)
            if c and c.get("count") and c.get("first_t") is not None:
                who = f"{label}: " if len(study.results) > 1 else ""
                out.append((float(c["first_t"]), f"{who}{what} {c['first_t']:.3g}-"
                            f"{c['last_t']:.3g} s"))
    return [(t, lab) for t, lab in out if 0.0 <= t <= T]


def _title(study, what):
    variant = (study.scenario or {}).get("scenario", {}).get("variant")
    return f"{study.name}" + (f" ({variant})" if variant else "") + f": {what}"


def _with(study, *keys):
    return {k: r for k, r in study.results.items()
            if all(x in r.signals for x in keys) and r.signals["t"].size}


def _controller_type(study, label):
    r = study.results.get(label)
    kind = (r.meta.get("controller") if r is not None else None) or ""
    for c in (study.scenario or {}).get("controllers", []):
        if c.get("label") == label:
            return c.get("type", kind)
    return kind


def _positions(s, sp, ev):
    rs = _with(s, "t", "q", "q_d")
    return P.fig_positions(rs, _title(s, "joint positions (dashed: desired)"), sp, ev) \
        if rs else None


def _signal(key, ylabel, what):
    def make(s, sp, ev):
        rs = _with(s, "t", key)
        return P.fig_signal(rs, key, ylabel, _title(s, what), sp, events=ev) if rs else None
    return make


def _estimates(s, sp, ev):
    rs = {k: r for k, r in _with(s, "t", "rho_hat").items() if r.signals["rho_hat"].shape[1]}
    if not rs:
        return None
    r0 = next(iter(rs.values()))
    p = r0.signals["rho_hat"].shape[1]
    rho = r0.meta.get("rho_true")
    rho = np.asarray(rho, dtype=float) if rho is not None and len(rho) == p else None
    if p > MAX_PARAMETER_LINES:
        if rho is None:
            return None
        truth, tau_err = rho, None
        try:
            truth, tau_err = model_errors(s, rs)
        except Exception:  # noqa: BLE001 - no model to rebuild: the parameter error alone
            pass
        payload = any(lab == "payload picked up" for _, lab in ev)
        what = f"the {p} parameter estimates: relative error" + (
            " and torque prediction error" if tau_err else "") + (
            "\n(against the true rho without the payload)" if payload and truth is rho
            else "")
        return P.fig_parameter_error(rs, truth, _title(s, what), sp, ev, torque_error=tau_err)
    names = r0.meta.get("parameter_names") or [f"rho{i + 1}" for i in range(p)]
    labels = [n.split(" [")[0] for n in names]
    unit = f"[{names[0].split(' [')[1]}" if " [" in names[0] else "[model units]"
    return P.fig_signal(rs, "rho_hat", f"rho {unit}",
                        _title(s, "parameter estimates (dashed: true value)"
                               if rho is not None else "parameter estimates"),
                        sp, columns_label=labels, events=ev, reference=rho)


def model_errors(study, runs, n_points: int = 300):
    """``({label: true rho at every sample}, {label: (t, ||Y(q, dq, dq, ddq) (rho_hat -
    rho(t))||)})``: the true parameters along each run (with a payload schedule) and the error
    of the inverse-dynamics torque predicted with the estimate [Nm], at ``n_points`` samples
    (ddq by central differences of the logged dq). The plant is rebuilt from the resolved
    scenario; errors propagate (the caller draws the parameter error alone)."""
    import copy

    from .scenario import parse_scenario

    sc = parse_scenario(copy.deepcopy(study.scenario))
    plant, sched = sc.plant, sc.plant_params
    truth, tau = {}, {}
    for label, r in runs.items():
        t = r.signals["t"]
        rho_t = np.array([sched(ti) for ti in t]) if sched is not None else \
            np.broadcast_to(plant.parameters(), r.signals["rho_hat"].shape)
        truth[label] = rho_t
        if not {"q", "dq"} <= set(r.signals) or t.size < 3:
            continue
        q, dq, rh = r.signals["q"], r.signals["dq"], r.signals["rho_hat"]
        k = np.unique(np.linspace(1, t.size - 2, min(n_points, t.size - 2)).astype(int))
        ddq = (dq[k + 1] - dq[k - 1]) / (t[k + 1] - t[k - 1])[:, None]
        err = np.array([np.linalg.norm(plant.regressor(q[i], dq[i], dq[i], a) @ (rh[i] - rho_t[i]))
                        for i, a in zip(k, ddq)])
        tau[label] = (t[k], err)
    return truth, tau


def _stiffness(s, sp, ev):
    r = next(iter(_with(s, "t", "K").values()), None)
    if r is None:
        return None
    plt = P.pyplot()

    K = P.drawable(r.signals["K"])
    fig, ax = plt.subplots(figsize=(7.5, 3))
    P.shade(ax, sp)
    P.mark_events(ax, ev)
    for j in range(K.shape[1]):
        ax.plot(r.signals["t"], K[:, j, j], lw=1.0, label=f"K{j + 1}{j + 1}")
    P.scale_axis(ax, [K[:, j, j] for j in range(K.shape[1])])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Nm/rad")
    ax.set_title(_title(s, "stiffness K(t), diagonal"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    return fig


def _lyapunov(s, sp, ev):
    rs = _with(s, "t", "V", "kd_min_eig")
    if not rs:
        return None
    which = {k: V_NAME.get(_controller_type(s, k), "V") for k in rs}
    kinds = set(which.values())
    what = "Lyapunov functions V(t): " + ("each controller its own V, not comparable in "
                                          "value" if len(kinds) > 1 else next(iter(kinds)))
    return P.fig_lyapunov(rs, _title(s, what), sp, ev, which=which)


FIGURES = {
    "positions": _positions,
    "errors": _signal("e", "e [rad]", "joint position errors e = q - q_d"),
    "torques": _signal("tau_a", r"$\tau_a$ [Nm]", "actuation torques"),
    "estimates": _estimates,
    "stiffness": _stiffness,
    "lyapunov": _lyapunov,
}


def study_figures(study, out_dir=None, fmt: str = "png"):
    """``(figures, notes)``: the written paths (or, without ``out_dir``, the matplotlib
    figures) and a note per figure that could not be drawn or written."""
    spans, ev = load_spans(study), events(study)
    out, notes = [], []
    d = Path(out_dir) if out_dir is not None else None
    if d is not None:
        d.mkdir(parents=True, exist_ok=True)
    for name, make in FIGURES.items():
        try:
            fig = make(study, spans, ev)
            if fig is None:
                continue
            out.append(fig if d is None else P.save(fig, d / f"{name}.{fmt}"))
        except OSError:
            raise  # a full disk or a vanished folder is the writer's business
        except Exception as exc:  # noqa: BLE001 - a figure never stops the others
            notes.append(f"{name}.{fmt}: not drawn ({type(exc).__name__}: {exc})")
            if d is not None:
                P.pyplot().close("all")
    return out, notes
