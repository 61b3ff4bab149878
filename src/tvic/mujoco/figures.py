"""Figures of a contact run: measured force and torque against the target impedance (31)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def contact_figure(result, check, path, title: str = "") -> Path:
    """Four panels: the normal force (MuJoCo's, the static prediction from K e, and
    ``k_n`` times the deflection); the joint torque of the contact against ``K e`` and
    ``M e'' + D e' + K e``; the penetration; K(t) and the apparent stiffness ``k_n``.

    Parameters
    ----------
    result : SimulationResult (a MuJoCo run with a wall)
    check : dict
        :func:`tvic.mujoco.contact.impedance_check` of the run.
    path : str or Path
        The PNG.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    s = result.signals
    t = s["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(t, check["f_measured"], label="MuJoCo (mj_contactForce)", lw=2)
    ax[0].plot(t, check["f_static"], "--", label="static (31): (J^T n).(K e)/|J^T n|^2")
    ax[0].plot(t, check["k_n"] * check["deflection"], ":", label="k_n x deflection (linear)")
    ax[0].set_ylabel("normal force [N]")
    ax[0].legend(fontsize=7)
    for j in range(s["q"].shape[1]):
        ax[1].plot(t, check["tau_measured"][:, j], lw=2, label=f"MuJoCo qfrc_constraint+push, joint {j + 1}")
        ax[1].plot(t, check["tau_dynamic"][:, j], "--", label=f"M e'' + D e' + K e, joint {j + 1}")
        ax[1].plot(t, check["tau_static"][:, j], ":", label=f"K e, joint {j + 1}")
    ax[1].set_ylabel("joint torque [Nm]")
    ax[1].legend(fontsize=6, ncol=2)
    if s["penetration"].size:
        ax[2].plot(t, 1e3 * s["penetration"][:, 0])
    ax[2].set_ylabel("penetration [mm]")
    ax[3].plot(t, s["K"][:, 0, 0], label="K11 [Nm/rad]")
    ax[3].plot(t, s["K"][:, 1, 1], label="K22 [Nm/rad]")
    ax[3].plot(t, check["k_n"], label="k_n at the tip [N/m]")
    ax[3].set_ylabel("stiffness")
    ax[3].set_xlabel("t [s]")
    ax[3].legend(fontsize=7)
    fig.suptitle(title or "contact: MuJoCo against the target impedance (31)", fontsize=10)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def push_residual(result, model, gamma: float) -> np.ndarray:
    """``M e'' + D e' + K e - tau_push`` [Nm] along a run with pushes (no walls): what the
    target impedance (31) leaves unexplained (``Y rho~`` and the differencing error)."""
    s = result.signals
    t, q, e, de, K = s["t"], s["q"], s["e"], s["de"], s["K"]
    dde = np.gradient(de, t, axis=0)
    out = np.zeros_like(e)
    for k in range(t.shape[0]):
        M = model.mass_matrix(q[k])
        D = gamma * np.eye(q.shape[1]) + K[k] @ M / gamma
        out[k] = M @ dde[k] + D @ de[k] + K[k] @ e[k] - s["tau_push"][k]
    return out


def push_figure(result, model, gamma: float, path, title: str = "") -> Path:
    """Two panels: the pushes' joint torque against ``K e`` and ``M e'' + D e' + K e``
    (the target impedance (31)), and K(t)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    s = result.signals
    t = s["t"]
    res = push_residual(result, model, gamma)
    dyn = res + s["tau_push"]
    Ke = np.einsum("kij,kj->ki", s["K"], s["e"])
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j in range(s["q"].shape[1]):
        ax[0].plot(t, s["tau_push"][:, j], lw=2, label=f"J_p^T F (MuJoCo), joint {j + 1}")
        ax[0].plot(t, dyn[:, j], "--", label=f"M e'' + D e' + K e, joint {j + 1}")
        ax[0].plot(t, Ke[:, j], ":", label=f"K e, joint {j + 1}")
    ax[0].set_ylabel("joint torque [Nm]")
    ax[0].legend(fontsize=6, ncol=2)
    ax[1].plot(t, s["K"][:, 0, 0], label="K11")
    ax[1].plot(t, s["K"][:, 1, 1], label="K22")
    ax[1].set_ylabel("K [Nm/rad]")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(fontsize=7)
    fig.suptitle(title or "push: MuJoCo against the target impedance (31)", fontsize=10)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p
