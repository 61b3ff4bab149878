r"""What would make the MRAC certificates pass, and the map of the safe constant stiffness.

Both build on the margins of :mod:`tvic.certificates.closed_loop` at the samples of its first
pass (configurations of the box, every velocity vertex, times), where the conditions have a
closed form in the quantities a user can change:

- **gamma** (loop, with ``mu = mu' gamma``, ``X_0`` free of gamma):
  ``K/gamma - X_0 > 0  <=>  gamma < 1 / lambda_max(K^{-1/2} X_0 K^{-1/2})``;
  (Theorem 1) ``sym(K M)/gamma - M'/2 > 0  <=>  sym(K M) > 0`` and
  ``gamma < 1 / lambda_max(A^{-1/2} (M'/2) A^{-1/2})``, ``A = sym(K M)`` (no gamma helps
  where ``sym(K M)`` is indefinite: that is a matter of the stiffness *ratio*);
- **stiffness ratio** (Theorem 1): the family ``k_i^(theta) = kbar^(1 - theta) k_i^theta``
  (``kbar`` the geometric mean of the diagonal at each t; ratios raised to the power theta,
  theta = 1 the schedule, theta = 0 isotropic, where ``sym(kbar M) > 0`` always): the largest
  theta with ``sym(K_theta M) > 0`` at every sample, found by bisection;
- **stiffness rate**: does not enter either condition (docs section 10): no limit;
- **speed**: the largest factor on the velocity box for which the margins stay positive
  (bisection; both margins are concave in the factor and positive at 0).

The suggestion is a repaired schedule (gamma and, if needed, the compressed stiffness as a
piecewise-linear profile); :func:`suggest_mrac` re-checks it rigorously.

The map: for constant diagonal ``K = diag(k)`` the accepted set of each condition at the
samples is, for the loop, ``diag(k)/gamma >= X_0(q, q')`` (upward closed and convex) and for
Theorem 1 a cone-like set around the isotropic ray; :func:`stiffness_map` evaluates it on a
grid of two joints' stiffness (the others fixed), locates the boundary on every grid line by
bisection, and can verify boundary points rigorously on either side.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import _validate as V
from ..errors import ValidationError
from ._base import jsonable, sym_eig_extremes
from ._kernels import kd_stack
from ._signals import MatrixSchedule
from .closed_loop import _Problem, _sample_configs, _sample_times, _sym, check_closed_loop
from .mrac import ConfigurationBox

__all__ = ["Suggestion", "suggest_mrac", "StiffnessMap", "stiffness_map", "plot_stiffness_map"]


def _inv_sqrt_spd(A):
    w, U = np.linalg.eigh(_sym(A))
    return (U / np.sqrt(w)[..., None, :]) @ np.swapaxes(U, -1, -2), w


class _Samples:
    """Model quantities at the first-pass samples of a box (gamma-free parts)."""

    def __init__(self, model, rho, box, K=None, t_span=None, max_configs=None, n_time=64):
        n = model.n_dof
        self.n = n
        self.box = box
        self.W = box.velocity_vertices()
        mc = (2000 if n <= 3 else 64) if max_configs is None else max_configs
        self.Q, _ = _sample_configs(box, mc)
        pb = _Problem(model, rho, K if K is not None else MatrixSchedule("K", np.eye(n), n),
                      1.0, box, *(t_span if t_span is not None else (0.0, 1.0)), 0, 1.0)
        self.M, self.Cl, self.dM = pb.dynamics(self.Q)
        self.Md = np.einsum("vl,qlij->qvij", self.W, self.dM)  # (Q, V, n, n)
        self.G = np.linalg.inv(self.M)
        if K is not None:
            ts, tp = _sample_times(pb, n_time)
            self.t = ts
            self.Kt = np.stack([K.eval(pb.segs[p], [t], 0)[0] for t, p in zip(ts, tp)])

    def X0(self, c, mup, scale=1.0):
        """Loop's X with mu = mu' gamma (free of gamma), velocities times ``scale``: (Q, V, n, n)
        (cached: it does not depend on the stiffness)."""
        key = (c, float(mup), float(scale))
        cache = self.__dict__.setdefault("_x0", {})
        if key not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[key] = self._X0(c, mup, scale)
        return cache[key]

    def _X0(self, c, mup, scale):
        Md = scale * self.Md
        G = self.G[:, None]
        P = Md @ G
        X = (1 - 0.5 * c) * _sym(P) + (mup / 4.0) * G
        if c:
            X = X + (c / (4.0 * mup)) * _sym(P @ Md)
        return X

    def KM(self, K):
        """sym(K M) through (27) with gamma = 1, C = 0: stacks (T, Q, n, n)."""
        return _sym(kd_stack(1.0, K[:, None], self.M[None], np.zeros((1, 1, self.n, self.n))))


def _gamma_max_loop(Kt, X0):
    Ki, w = _inv_sqrt_spd(Kt)
    if np.any(w <= 0):
        return 0.0
    L = Ki[:, None, None] @ X0[None] @ Ki[:, None, None]
    lmax = sym_eig_extremes(L)[1]
    lmax = np.max(lmax)
    return float(1.0 / lmax) if lmax > 0 else np.inf


def _gamma_max_kd(A, B):
    lo = sym_eig_extremes(A)[0]
    if np.any(lo <= 0):
        return 0.0
    Ai, _ = _inv_sqrt_spd(A)  # (T, Q, n, n)
    L = Ai[:, :, None] @ B[None] @ Ai[:, :, None]
    lmax = np.max(sym_eig_extremes(L)[1])
    return float(1.0 / lmax) if lmax > 0 else np.inf


def _compress(Kt, theta):
    d = np.einsum("kii->ki", Kt)
    kbar = np.exp(np.mean(np.log(d), axis=1, keepdims=True))
    out = np.zeros_like(Kt)
    idx = np.arange(Kt.shape[1])
    out[:, idx, idx] = kbar ** (1 - theta) * d ** theta
    return out


@dataclass(frozen=True, eq=False)
class Suggestion:
    """What would make the MRAC certificates pass on a box (:func:`suggest_mrac`).

    Attributes
    ----------
    gamma : float
        The gamma checked [kg m^2/s].
    gamma_max : dict
        ``{"loop": .., "kd": ..}``: the conditions hold at the samples for
        ``0 < gamma < gamma_max`` (0: for no gamma).
    theta_max, max_ratio : float or None
        Largest exponent theta (and the largest joint-to-joint stiffness ratio it allows,
        ``max_t (max_i k_i / min_j k_j)^theta``) with ``sym(K_theta M) > 0`` at the samples
        (None for a non-diagonal K).
    speed_factor : dict
        Largest factor on the velocity box per condition at the checked gamma.
    rate : str
        The stiffness rate: it does not enter the conditions.
    repaired_gamma : float
    repaired_theta : float
        1 when the stiffness is kept.
    repaired_stiffness : Profile or None
        The compressed schedule (piecewise linear through the samples), None when kept.
    check : LoopCertificate or None
        The rigorous check of the repaired schedule.
    lines : tuple of str
        The suggestion in words.
    """

    gamma: float
    gamma_max: dict
    theta_max: float | None
    max_ratio: float | None
    speed_factor: dict
    rate: str
    repaired_gamma: float
    repaired_theta: float
    repaired_stiffness: object = None
    repaired_times: np.ndarray | None = None
    repaired_diagonal: np.ndarray | None = None
    check: object = None
    lines: tuple = field(default_factory=tuple)

    def to_dict(self) -> dict:
        return jsonable({"gamma": self.gamma, "gamma_max": self.gamma_max,
                         "theta_max": self.theta_max, "max_ratio": self.max_ratio,
                         "speed_factor": self.speed_factor, "rate": self.rate,
                         "repaired_gamma": self.repaired_gamma,
                         "repaired_theta": self.repaired_theta,
                         "repaired_check_passed": None if self.check is None else self.check.passed,
                         "lines": list(self.lines)})


def _bisect(ok, lo, hi, it=40):
    """Largest x in [lo, hi] with ok(x) (ok(lo) True, monotone)."""
    if ok(hi):
        return hi
    for _ in range(it):
        m = 0.5 * (lo + hi)
        if ok(m):
            lo = m
        else:
            hi = m
    return lo


def suggest_mrac(model, stiffness, gamma, box, *, t_span, lambda_dot: bool = True, rho=None,
                 mu=None, conditions=("loop", "kd"), safety: float = 0.8, verify: bool = True,
                 max_boxes: int = 4000, n_waypoints: int = 201) -> Suggestion:
    """Range of gamma, largest stiffness ratio and speed for which the MRAC certificates
    hold on ``box``, and a repaired schedule (re-checked rigorously when ``verify``).

    Parameters
    ----------
    model, stiffness, gamma, box, t_span, lambda_dot, rho, mu, conditions
        As in :func:`~tvic.certificates.closed_loop.check_closed_loop` (``conditions``: the
        deciding ones).
    safety : float
        The repaired gamma is ``safety`` times the largest admissible one (when gamma must
        change), the repaired theta ``safety`` times the largest (0 < safety < 1).
    verify : bool
        Run the rigorous check on the repaired schedule.
    n_waypoints : int
        Waypoints of the repaired stiffness profile.
    """
    from ..profiles import Diagonal, PiecewiseLinear, Profile

    n = model.n_dof
    gamma = V.scalar("gamma", gamma, positive=True)
    safety = V.scalar("safety", safety, positive=True)
    if not safety < 1:
        raise ValidationError("safety", "a factor in (0, 1)", safety)
    if not isinstance(box, ConfigurationBox):
        raise ValidationError("box", "a ConfigurationBox", box)
    rho = model.parameters() if rho is None else V.array("rho", rho, (model.n_params,))
    if not isinstance(stiffness, Profile):
        stiffness = V.array("stiffness", stiffness, (n, n))
    from .schedule import _span

    t0, t1 = _span(t_span)
    K = MatrixSchedule("stiffness", stiffness, n)
    smp = _Samples(model, rho, box, K, (t0, t1))
    c = 0 if lambda_dot else 1
    if mu is None:  # as the check chooses it
        mu = check_closed_loop(model, stiffness, gamma, box, t_span=(t0, t1), lambda_dot=lambda_dot,
                               rho=rho, conditions=("loop",), max_boxes=1).mu
    mup = float(mu) / gamma
    X0 = smp.X0(c, mup)
    Kt = smp.Kt
    A = smp.KM(Kt)
    B = 0.5 * smp.Md
    gmax = {}
    if "loop" in conditions:
        gmax["loop"] = _gamma_max_loop(Kt, X0)
    if "kd" in conditions:
        gmax["kd"] = _gamma_max_kd(A, B)
    diag = bool(np.all(np.abs(Kt - np.einsum("kii->ki", Kt)[:, :, None] * np.eye(n)) == 0)) \
        and bool(np.all(np.einsum("kii->ki", Kt) > 0))
    theta_max = max_ratio = None
    if diag:
        d = np.einsum("kii->ki", Kt)
        ratio0 = float(np.max(d.max(axis=1) / d.min(axis=1)))
        theta_max = _bisect(lambda th: bool(np.all(sym_eig_extremes(smp.KM(_compress(Kt, th)))[0] > 0)),
                            0.0, 1.0)
        max_ratio = ratio0 ** theta_max

    # speed factor at the checked gamma
    def loop_ok(s):
        return bool(np.all(sym_eig_extremes(Kt[:, None, None] / gamma - smp.X0(c, mup, s)[None])[0] > 0))

    def kd_ok(s):
        return bool(np.all(sym_eig_extremes(A[:, :, None] / gamma - s * B[None])[0] > 0))

    speed = {}
    if "loop" in conditions:
        speed["loop"] = _bisect(loop_ok, 0.0, 64.0) if loop_ok(0.0) else 0.0
    if "kd" in conditions:
        speed["kd"] = _bisect(kd_ok, 0.0, 64.0) if kd_ok(0.0) else 0.0

    # repair: compress the ratio if sym(K M) is indefinite, then lower gamma if needed
    lines = []
    theta_r = 1.0
    Kr = Kt
    new_prof = None
    times = diagonal = None
    if "kd" in conditions and gmax.get("kd", np.inf) == 0.0:
        if theta_max is None or theta_max <= 0:
            lines.append("sym(K M) is indefinite on the box for this stiffness and no ratio "
                         "compression of a diagonal K is available")
        else:
            theta_r = safety * theta_max
            times = np.linspace(t0, t1, n_waypoints)
            sg = K.segments(times)
            Kw = np.stack([K.eval(s_, [t], 0)[0] for s_, t in zip(sg, times)])
            Kwr = _compress(Kw, theta_r)
            diagonal = np.einsum("kii->ki", Kwr)
            new_prof = Diagonal(PiecewiseLinear(times, diagonal))
            Kr = _compress(Kt, theta_r)
    gr = {}
    if "loop" in conditions:
        gr["loop"] = _gamma_max_loop(Kr, X0)
    if "kd" in conditions:
        gr["kd"] = _gamma_max_kd(smp.KM(Kr), B)
    g_need = min(gr.values()) if gr else np.inf
    g_rep = gamma if gamma < safety * g_need else safety * g_need
    for k, v in gmax.items():
        what = "closed loop" if k == "loop" else "Theorem 1 (K_D > 0)"
        if v == 0.0:
            lines.append(f"{what}: no gamma works with this stiffness on the box "
                         "(sym(K M) indefinite at a sample)")
        else:
            lines.append(f"{what}: holds at the samples for 0 < gamma < {v:.6g} kg m^2/s "
                         f"(checked: {gamma:g})")
    if theta_max is not None and "kd" in conditions:
        lines.append(f"Theorem 1 needs sym(K M) > 0: largest stiffness ratio between joints "
                     f"{max_ratio:.4g} (theta <= {theta_max:.4g}; the schedule's is "
                     f"{float(np.max(np.einsum('kii->ki', Kt).max(1) / np.einsum('kii->ki', Kt).min(1))):.4g})")
    for k, v in speed.items():
        what = "closed loop" if k == "loop" else "Theorem 1"
        lines.append(f"{what}: holds at the samples for joint speeds up to {v:.4g} x the box's")
    lines.append("stiffness rate: no limit, K' does not enter the conditions (docs section 10)")
    if new_prof is not None or g_rep != gamma:
        lines.append("repaired: " + (f"gamma = {g_rep:.6g}" if g_rep != gamma else "gamma kept")
                     + (f", stiffness ratios compressed to theta = {theta_r:.4g}" if new_prof is not None
                        else ", stiffness kept"))
    else:
        lines.append("nothing to repair at the samples")
    chk = None
    if verify:
        chk = check_closed_loop(model, new_prof if new_prof is not None else stiffness, g_rep, box,
                                t_span=(t0, t1), lambda_dot=lambda_dot, rho=rho,
                                conditions=tuple(conditions), max_boxes=max_boxes)
        lines.append("the repaired schedule " + ("passes" if chk.passed else "does NOT pass")
                     + " the rigorous check over the box")
    return Suggestion(gamma, gmax, theta_max, max_ratio, speed,
                      "does not enter the conditions", float(g_rep), float(theta_r), new_prof,
                      times, diagonal, chk, tuple(lines))


# ---------------------------------------------------------------------------- map
@dataclass(frozen=True, eq=False)
class StiffnessMap:
    """Accepted constant diagonal stiffness on a grid of two joints (:func:`stiffness_map`).

    Attributes
    ----------
    joints : (int, int)
    k_i, k_j : ndarray
        Grid axes [Nm/rad].
    fixed : ndarray (n,)
        The other joints' stiffness [Nm/rad].
    margins : dict of str to ndarray (len(k_j), len(k_i))
        Sampled margin of each condition ("loop" [1/s], "kd" [kg m^2/s]) on the grid.
    boundary : dict of str to ndarray (m, 2)
        Boundary points (k_i, k_j) found by bisection on the grid lines.
    gamma : float
    verified : list of dict
        Rigorous checks on either side of boundary points (when asked).
    """

    joints: tuple
    k_i: np.ndarray
    k_j: np.ndarray
    fixed: np.ndarray
    margins: dict
    boundary: dict
    gamma: float
    box: ConfigurationBox
    verified: list = field(default_factory=list)

    def accepted(self, key=None):
        keys = list(self.margins) if key is None else [key]
        return np.all([self.margins[k] > 0 for k in keys], axis=0)

    def to_dict(self) -> dict:
        return jsonable({"joints": list(self.joints), "k_i": self.k_i, "k_j": self.k_j,
                         "fixed": self.fixed, "gamma": self.gamma,
                         "margins": {k: v for k, v in self.margins.items()},
                         "boundary": {k: v for k, v in self.boundary.items()},
                         "verified": self.verified,
                         "rate": "the stiffness rate does not enter the conditions: the region "
                                 "is the same for every dK/dt"})


def _const_margin(smp, key, k, gamma, c, mup):
    """Sampled margin of condition ``key`` at constant K = diag(k) (min over samples)."""
    K = np.diag(k)[None]
    if key == "loop":
        return float(np.min(sym_eig_extremes(K[:, None, None] / gamma - smp.X0(c, mup)[None])[0]))
    A = smp.KM(K)
    return float(np.min(sym_eig_extremes(A[:, :, None] / gamma - 0.5 * smp.Md[None])[0]))


def stiffness_map(model, gamma, box, *, joints=(0, 1), k_range=(1.0, 1000.0), fixed=None,
                  n_grid: int = 41, conditions=("loop", "kd"), lambda_dot: bool = True, rho=None,
                  mu_ratio: float = 1e-4, log: bool = True, verify: int = 0,
                  rel_step: float = 0.05, max_boxes: int = 4000) -> StiffnessMap:
    """Region of constant diagonal stiffness that the certificates accept on ``box``.

    Parameters
    ----------
    model : ManipulatorModel
    gamma : float
        [kg m^2/s]
    box : ConfigurationBox
    joints : (int, int)
        The two joints whose stiffness spans the slice.
    k_range : (float, float)
        Range of both axes [Nm/rad] (> 0).
    fixed : array (n,), optional
        The other joints' stiffness (default the geometric middle of ``k_range``).
    n_grid : int
        Points per axis.
    conditions : sequence of "loop", "kd"
    lambda_dot, rho
        As in :func:`~tvic.certificates.closed_loop.check_closed_loop`.
    mu_ratio : float
        ``mu / gamma`` of the loop's V.
    log : bool
        Logarithmic axes.
    verify : int
        Number of boundary points per condition to verify rigorously: the point moved by
        ``rel_step`` inside must pass and outside must fail (:func:`check_closed_loop`).
    """
    n = model.n_dof
    gamma = V.scalar("gamma", gamma, positive=True)
    if not isinstance(box, ConfigurationBox):
        raise ValidationError("box", "a ConfigurationBox", box)
    try:
        i, j = (int(x) for x in joints)
    except (TypeError, ValueError):
        raise ValidationError("joints", "two joint indices", joints) from None
    if not (0 <= i < n and 0 <= j < n and i != j):
        raise ValidationError("joints", f"two different joints in 0..{n - 1}", joints)
    lo, hi = (V.scalar("k_range[0]", k_range[0], positive=True),
              V.scalar("k_range[1]", k_range[1], positive=True))
    if not hi > lo:
        raise ValidationError("k_range", "k_min < k_max", k_range)
    n_grid = V.positive_int("n_grid", n_grid, minimum=3)
    rho = model.parameters() if rho is None else V.array("rho", rho, (model.n_params,))
    fixed = np.full(n, np.sqrt(lo * hi)) if fixed is None else V.array("fixed", fixed, (n,))
    if np.any(fixed <= 0):
        raise ValidationError("fixed", "positive stiffness", fixed)
    smp = _Samples(model, rho, box)
    c = 0 if lambda_dot else 1
    mup = V.scalar("mu_ratio", mu_ratio, positive=True)
    ax = np.geomspace(lo, hi, n_grid) if log else np.linspace(lo, hi, n_grid)

    def kvec(a, b):
        k = fixed.copy(); k[i] = a; k[j] = b
        return k

    margins, boundary = {}, {}
    for key in conditions:
        if key not in ("loop", "kd"):
            raise ValidationError("conditions", "a subset of ('loop', 'kd')", key)
        F = np.array([[_const_margin(smp, key, kvec(a, b), gamma, c, mup) for a in ax] for b in ax])
        margins[key] = F
        pts = []
        # bisection on every grid line where the sign changes
        for r in range(n_grid):
            for s in range(n_grid - 1):
                for (a0, b0, a1, b1, f0, f1) in ((ax[s], ax[r], ax[s + 1], ax[r], F[r, s], F[r, s + 1]),
                                                 (ax[r], ax[s], ax[r], ax[s + 1], F[s, r], F[s + 1, r])):
                    if (f0 > 0) != (f1 > 0):
                        x0, x1 = np.array([a0, b0]), np.array([a1, b1])
                        g0 = f0
                        for _ in range(24):  # 2^-24 of a grid cell
                            xm = 0.5 * (x0 + x1)
                            gm = _const_margin(smp, key, kvec(*xm), gamma, c, mup)
                            if (gm > 0) == (g0 > 0):
                                x0, g0 = xm, gm
                            else:
                                x1 = xm
                        pts.append(0.5 * (x0 + x1))
        boundary[key] = np.array(pts).reshape(-1, 2)
    verified = []
    if verify:
        for key in conditions:
            pts = boundary[key]
            if pts.size == 0:
                continue
            pick = pts[np.linspace(0, len(pts) - 1, min(verify, len(pts))).astype(int)]
            for p in pick:
                # inside / outside: along the grid direction where the margin grows
                base = _const_margin(smp, key, kvec(*p), gamma, c, mup)
                gi = np.array([_const_margin(smp, key, kvec(*(p * np.array([1 + rel_step, 1]))), gamma, c, mup),
                               _const_margin(smp, key, kvec(*(p * np.array([1, 1 + rel_step]))), gamma, c, mup)])
                d = int(np.argmax(np.abs(gi - base)))
                e = np.zeros(2); e[d] = rel_step
                up = _const_margin(smp, key, kvec(*(p * (1 + e))), gamma, c, mup)
                sgn = 1.0 if up > base else -1.0
                p_in, p_out = p * (1 + sgn * e), p * (1 - sgn * e)
                res = {"condition": key, "point": p.tolist(), "inside": p_in.tolist(),
                       "outside": p_out.tolist()}
                for tag, pt in (("inside", p_in), ("outside", p_out)):
                    cert = check_closed_loop(model, np.diag(kvec(*pt)), gamma, box, t_span=(0.0, 1.0),
                                             lambda_dot=lambda_dot, rho=rho, mu=mup * gamma,
                                             conditions=(key,), max_boxes=max_boxes)
                    res[tag + "_status"] = cert.condition(key).status
                verified.append(res)
    return StiffnessMap((i, j), ax, ax, fixed, margins, boundary, gamma, box, verified)


def plot_stiffness_map(smap: StiffnessMap, path, *, title: str | None = None):
    """Draw the accepted region of each condition (and both) on the (k_i, k_j) slice."""
    from pathlib import Path

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    keys = list(smap.margins)
    names = {"loop": "closed loop S > 0", "kd": "Theorem 1: sym K_D > 0"}
    k = len(keys) + (1 if len(keys) > 1 else 0)
    fig = Figure(figsize=(4.2 * k, 4.4), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, k, squeeze=False)[0]
    i, j = smap.joints
    panels = [(names[key], smap.margins[key] > 0, smap.boundary.get(key)) for key in keys]
    if len(keys) > 1:
        panels.append(("both (what decides with adaptation)", smap.accepted(), None))
    for ax, (name, acc, bnd) in zip(axs, panels):
        ax.pcolormesh(smap.k_i, smap.k_j, acc.astype(float), cmap="RdYlGn", vmin=0, vmax=1,
                      shading="nearest", alpha=0.55)
        if bnd is not None and bnd.size:
            ax.plot(bnd[:, 0], bnd[:, 1], ".", color="k", ms=2.5, label="boundary (bisection)")
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=7, frameon=False)
        if any(names.get(v["condition"]) == name for v in smap.verified):
            ax.plot([], [], "o", mfc="none", color="g", label="verified pass (inside)")
            ax.plot([], [], "x", color="r", label="verified fail (outside)")
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=7, frameon=False,
                      ncol=3)
        for v in smap.verified:
            if names.get(v["condition"]) == name:
                ax.plot(*v["inside"], "o", mfc="none", color="g" if v["inside_status"] == "pass" else "m", ms=5)
                ax.plot(*v["outside"], "x", color="r" if v["outside_status"] == "fail" else "m", ms=5)
        ax.set_xscale("log"); ax.set_yscale("log")
        ax.set_xlabel(f"k{i + 1} [Nm/rad]"); ax.set_ylabel(f"k{j + 1} [Nm/rad]")
        ax.set_title(name, fontsize=9)
    others = ", ".join(f"k{m + 1} = {smap.fixed[m]:.3g}" for m in range(smap.fixed.size) if m not in (i, j))
    b = smap.box
    fig.suptitle((title + "\n" if title else "") +
                 f"accepted constant stiffness (green), gamma = {smap.gamma:g} kg m^2/s"
                 + (f"; {others}" if others else "") +
                 f"\nbox: q in [{np.round(b.q_lo, 2).tolist()}, {np.round(b.q_hi, 2).tolist()}] rad, "
                 f"|q'| <= {np.round(np.maximum(np.abs(b.dq_lo), np.abs(b.dq_hi)), 2).tolist()} rad/s; "
                 "the same for every dK/dt", fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
