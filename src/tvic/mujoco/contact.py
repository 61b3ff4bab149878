r"""What the target impedance (31) predicts at a contact, beside what MuJoCo measured.

Closed loop of Theorem 2 (31), (32) with the interaction torque ``tau_e``:

.. math::

    M(q)\,\ddot e + D(t)\,\dot e + K(t)\,e = \tau_e + Y\tilde\rho,\qquad
    D(t) = \gamma I + K(t) M(q) / \gamma .

At rest (``\dot q = 0``, ``q_d`` constant) the MRAC law gives exactly
``\tau_a = -K(t) e`` (``Y(q, 0, \cdot, 0) = 0`` and ``K_D \Lambda = K``), so the static
prediction ``K(t) e = \tau_e`` holds whatever ``\tilde\rho``; the comparison law
``\tau_a = -D e' - K e`` gives the same. A contact force ``f n`` at the tip (``n`` the wall's
outward normal, ``f >= 0``) is the joint torque ``\tau_e = J(q)^T n f``; the stiffness the
wall sees at the tip along ``n`` is

.. math::

    k_n(t) = \left(n^T J(q) K(t)^{-1} J(q)^T n\right)^{-1}\ \mathrm{[N/m]},

and the damping it sees ``b_n = (n^T J D(t)^{-1} J^T n)^{-1}`` [N s/m]. A wall whose face
lies a depth ``\delta_d`` behind the desired tip position can therefore push back with at
most about ``k_n \delta_d`` at rest (the arm cannot deflect more than ``\delta_d`` along
``n``; to first order in the deflection).
"""
from __future__ import annotations

import numpy as np

from ..errors import ValidationError

__all__ = ["tip_jacobian", "apparent_stiffness", "apparent_damping", "impedance_check"]


def tip_jacobian(model, q) -> np.ndarray:
    """Jacobian of the 2R's tip position in the plane, shape (3, 2) (z row zero) [m/rad]:
    ``x = L1 (c1, s1) + L2 (c12, s12)``, differentiated by hand."""
    from ..models import Planar2R

    if not isinstance(model, Planar2R):
        raise ValidationError("model", "a tvic.models.Planar2R (the tip Jacobian of other "
                              "arms is not implemented here)", model)
    q = np.asarray(q, dtype=float)
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-model.L1 * s1 - model.L2 * s12, -model.L2 * s12],
                     [model.L1 * c1 + model.L2 * c12, model.L2 * c12],
                     [0.0, 0.0]])


def apparent_stiffness(model, q, K, normal) -> float:
    """``k_n = 1 / (n^T J K^{-1} J^T n)`` [N/m] (see the module text)."""
    J = tip_jacobian(model, q)
    n = np.asarray(normal, dtype=float)
    g = J.T @ n
    return float(1.0 / (g @ np.linalg.solve(np.asarray(K, dtype=float), g)))


def apparent_damping(model, q, D, normal) -> float:
    """``b_n = 1 / (n^T J D^{-1} J^T n)`` [N s/m]."""
    return apparent_stiffness(model, q, D, normal)


def impedance_check(result, model, wall, gamma: float) -> dict:
    """Measured interaction against the target impedance (31), sample by sample.

    Parameters
    ----------
    result : SimulationResult
        A :func:`tvic.mujoco.simulate_mujoco` run with ``wall`` as its wall 0.
    model : Planar2R
        The true arm (M for the dynamic prediction).
    wall : Wall
    gamma : float
        Theorem 2's gamma (the damping (32)).

    Returns
    -------
    dict of arrays, one value per logged sample
        ``f_measured`` [N] (MuJoCo), ``f_static`` [N] (the force whose joint torque
        ``J^T n f`` best matches ``K e``: ``(J^T n) . (K e) / |J^T n|^2``), ``tau_static``
        ``K e`` [Nm], ``tau_dynamic`` ``M e'' + D e' + K e`` [Nm] (e'' by central
        differences of the logged de), ``tau_measured`` [Nm] (MuJoCo's constraint torque
        plus the pushes' torque), ``k_n`` [N/m], ``b_n`` [N s/m], ``deflection``
        ``n . (x - x_d)`` [m] of the tip from its desired position, ``depth_desired`` the
        desired tip's depth behind the wall's face (plus the tip radius is the caller's).
    """
    s = result.signals
    t, q, e, de = s["t"], s["q"], s["e"], s["de"]
    K = s["K"]
    n_s = t.shape[0]
    nrm = wall.normal
    dde = np.gradient(de, t, axis=0) if n_s > 2 else np.zeros_like(de)
    out = {k: np.zeros(n_s) for k in ("f_static", "k_n", "b_n", "deflection", "depth_desired")}
    out["tau_static"] = np.einsum("kij,kj->ki", K, e)
    out["tau_dynamic"] = np.zeros_like(e)
    for k in range(n_s):
        M = model.mass_matrix(q[k])
        D = gamma * np.eye(2) + K[k] @ M / gamma
        out["tau_dynamic"][k] = M @ dde[k] + D @ de[k] + K[k] @ e[k]
        J = tip_jacobian(model, q[k])
        g = J.T @ nrm
        out["f_static"][k] = g @ out["tau_static"][k] / (g @ g)
        out["k_n"][k] = apparent_stiffness(model, q[k], K[k], nrm)
        out["b_n"][k] = apparent_stiffness(model, q[k], D, nrm)
        xd = model.forward_kinematics(s["q_d"][k])[1]
        x = model.forward_kinematics(q[k])[1]
        out["deflection"][k] = nrm[:2] @ (x - xd)
        out["depth_desired"][k] = wall.penetration(np.array([xd[0], xd[1], 0.0]))
    out["f_measured"] = s["f_contact"][:, 0].copy()
    out["tau_measured"] = s["tau_contact"] + s["tau_push"]
    out["t"] = t.copy()
    return out
