r"""Theorem 1 on the Panda, gravity on, tau_e = 0, gains from a nominal model 30 % off.

Along a simulation, :math:`V(t_2) - V(t_1) = -\int_{t_1}^{t_2} s^T K_D s\,dt` with
:math:`V = \tfrac12(s^T M s + \tilde\rho^T\Gamma\tilde\rho)` (M the plant's) and
:math:`K_D = K(t) M_g/\gamma - C_g` (the gain model's M, C at the logged states, computed
here from the model, not taken from the controller). The identity is exact for the exact
flow when the reference is smooth and q_r'' includes the Lambda' term.

Tolerance, derived: the integral is a trapezoid over the logged samples (step h = dt),
error :math:`E_h \approx c h^2`; the same samples at step 2h give :math:`T_{2h}`, and
:math:`T_h - T_{2h} \approx -3 E_h` (Richardson). We allow :math:`|T_h - T_{2h}|`, three
times the estimated quadrature error, plus :math:`10^{-8}(|V_1| + |V_2|)` for the RK4
global error (O(dt^4)) and rounding. The window starts at t1 = 0.05 s, after the fast
initial transient (q(0) is 0.05 rad off the reference, and Lambda = gamma M^-1 reaches
about 150 1/s on the wrist), where the quadrature error is largest.

Negative control: dropping the Lambda' term (q_r'' no longer the derivative of q_r')
breaks the identity beyond that tolerance, so the test can fail.
"""
import numpy as np
import pytest

from tvic.controllers import MRAC, ImpedanceTask
from tvic.models.mismatch import nominal_model
from tvic.models.robots import load_robot
from tvic.profiles import Diagonal, Sinusoid
from tvic.simulation import simulate

Q_READY = np.array([0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
GAMMA = 1.0
DT = 1e-3


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _task(K):
    # smooth reference: every joint 0.15 rad sinusoids at 0.5 Hz, phases staggered
    return ImpedanceTask(Sinusoid(Q_READY, 0.15, np.pi, 0.3 * np.arange(7)), K)


K_ANISO = Diagonal(Sinusoid(np.array([300, 300, 300, 300, 100, 100, 50.0]),
                            np.array([150, 100, 150, 100, 50, 50, 20.0]), 2 * np.pi, np.arange(7)))


def _run(panda, K, gain_rho, include_lambda_dot=True):
    ctrl = MRAC(panda, gamma=GAMMA, Gamma=1e4, gain_rho=gain_rho,
                include_lambda_dot=include_lambda_dot)
    res = simulate(panda, ctrl, _task(K), horizon=1.0, dt=DT, q0=Q_READY + 0.05,
                   rho0=panda.parameters())
    assert res.ok, res.message
    S = res.signals
    assert np.abs(S["tau_e"]).max() == 0.0
    f = np.empty(S["t"].size)
    for k in range(f.size):
        Mg = panda.mass_matrix(S["q"][k], gain_rho)
        Cg = panda.coriolis(S["q"][k], S["dq"][k], gain_rho)
        KD = S["K"][k] @ Mg / GAMMA - Cg
        f[k] = S["s"][k] @ KD @ S["s"][k]
    return S, f


def _identity(S, f, k1):
    fw = f[k1:]
    Th = np.trapezoid(fw, dx=DT)
    T2h = np.trapezoid(fw[::2], dx=2 * DT)
    assert (fw.size - 1) % 2 == 0  # the coarse rule covers the same window
    V1, V2 = S["V"][k1], S["V"][-1]
    resid = V2 - V1 + Th
    tol = abs(Th - T2h) + 1e-8 * (abs(V1) + abs(V2))
    return resid, tol, V2 - V1


@pytest.fixture(scope="module")
def nominal(panda):
    return nominal_model(panda, 0.3).parameters()


def test_theorem1_identity_panda_gravity_nominal_gains(panda, nominal):
    S, f = _run(panda, K_ANISO, nominal)
    resid, tol, dV = _identity(S, f, k1=50)
    assert dV < 0 and abs(dV) > 100 * tol  # a real change of V, resolved by the test
    assert abs(resid) <= tol, (resid, tol)
    # over the whole run, transient included, the residual is the quadrature error:
    # Richardson's estimate (T2h - Th) / 3 accounts for it to within 20 %
    fw = f
    Th, T2h = np.trapezoid(fw, dx=DT), np.trapezoid(fw[::2], dx=2 * DT)
    full = S["V"][-1] - S["V"][0] + Th
    assert abs(full - (T2h - Th) / 3) <= 0.2 * abs(full)


def test_identity_fails_without_lambda_dot(panda, nominal):
    """Negative control: q_r'' without -Lambda' e is not the derivative of q_r'."""
    S, f = _run(panda, K_ANISO, nominal, include_lambda_dot=False)
    resid, tol, _ = _identity(S, f, k1=50)
    assert abs(resid) > 3 * tol


def test_v_never_rises_where_kd_positive(panda):
    """Isotropic K = 200 I, true gains: sym(K_D) > 0 throughout, so V is non-increasing
    sample to sample (up to rounding, 1e-12 of V(0))."""
    S, f = _run(panda, 200.0 * np.eye(7), panda.parameters())
    assert S["kd_min_eig"].min() > 0
    assert np.all(f >= 0)
    dV = np.diff(S["V"])
    assert dV.max() <= 1e-12 * S["V"][0]
    assert S["V"][-1] < 0.1 * S["V"][0]
