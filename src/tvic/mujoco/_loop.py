r"""The compiled closed loop on MuJoCo: controller ticks and ``mj_step`` in one compiled loop.

The Python loop of :func:`tvic.mujoco.simulate_mujoco` pays the interpreter on every step
(setting ``qfrc_applied``, calling ``mj_step`` through the bindings, logging), which costs
more than MuJoCo's step of a small arm. For runs without walls or pushes this module runs
the same loop compiled: MuJoCo's C functions ``mj_step`` and ``mj_forward`` are called
from the compiled code through ``ctypes`` function pointers passed as arguments (their
type depends only on the signature, so the loop is cached on disk), on the raw addresses
of the ``MjModel`` and ``MjData`` of the run, and the controller tick is the engine's own
compiled :func:`tvic.simulation.engine.tick`, the same code as
:class:`tvic.simulation.ControlStepper`.

Conventions are those of the Python loop, step for step: the task and the controller at
``t_k = k h``, the load at mid-step ``t_k + h/2``, the tip site at the logged state
(``mj_kinematics`` before every logged step; with an acceleration-feedback law
``mj_forward``, so that ``qacc`` is the Python loop's; MuJoCo's step recomputes these from
the state, so neither changes the trajectory). ``d.time`` is not written inside the loop (nothing
in these models depends on it); it is set to the final time afterwards.

The pointers are passed as 64-bit integers: on the 64-bit platforms MuJoCo's wheels exist
for, a pointer and an unsigned 64-bit integer are passed in the same registers.
"""
from __future__ import annotations

import ctypes
import glob
import os

import numba as nb
import numpy as np

from .._signal_kernel import signal_eval
from ..simulation import engine as E

#: Loop status codes (besides the engine's OK and its controller/chain statuses).
DIVERGED_STATE = 100   #: MuJoCo's state is not finite, or |q| is over its bound
MUJOCO_WARNING = 101   #: MuJoCo warned of a bad acceleration (it then resets the state)

_FNS = None


def mujoco_functions():
    """``(mj_step, mj_forward, mj_kinematics)`` as ctypes function pointers
    ``(uint64, uint64) -> None``."""
    global _FNS
    if _FNS is None:
        import mujoco

        libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*")))
        if not libs:
            raise OSError("MuJoCo's shared library was not found beside its Python package")
        lib = ctypes.CDLL(libs[0])
        fns = []
        for name in ("mj_step", "mj_forward", "mj_kinematics"):
            f = getattr(lib, name)
            f.argtypes = [ctypes.c_uint64, ctypes.c_uint64]
            f.restype = None
            fns.append(f)
        _FNS = tuple(fns)
    return _FNS


# the GIL is kept: MuJoCo calls tvic's Python warning hook from inside mj_step
@nb.njit(cache=True, error_model="numpy", _nrt=False)
def run(step, forward, kinematics, ma, da, qpos, qvel, qacc, qfrc, warn, bad, site_xpos, tip,
        T, g, Cm, ctl, S, cc, cs, load, te, d1, d2, k0, k1, n_steps, hold, log_every, h,
        period, bound_q, acc, zero, tau, Lq, Ldq, Lqd, Ldqd, Lcmd, Lta, Lte, Lrho, LK, Ltip):
    """Steps ``k0 <= k < k1`` of the run (``k = n_steps`` only logs); returns
    ``(status, k)``: ``E.OK`` and ``k1``, or the status and step of the stop."""
    n = qpos.shape[0]
    w0 = warn[bad]
    for k in range(k0, k1):
        t = k * h
        if k % hold == 0:
            E.eval_slot(T, g, t)
            a = qacc if acc else zero
            st = E.tick(Cm, ctl, g, S, cc, cs, t, qpos, qvel, S.x, a, period)
            if st != E.OK:
                return st, k
            for i in range(n):
                tau[i] = S.tau_hold[i]
        signal_eval(t + 0.5 * h, load[0], load[1], load[2], load[3], te, d1, d2)
        for i in range(n):
            qfrc[i] = tau[i] + te[i]
        if k % log_every == 0:
            if acc:
                forward(ma, da)  # qacc at the logged state, as the Python loop has it
            elif tip >= 0:
                kinematics(ma, da)  # the tip site at the logged state
            r = k // log_every
            for i in range(n):
                Lq[r, i] = qpos[i]
                Ldq[r, i] = qvel[i]
                Lqd[r, i] = g.ref.qd[i]
                Ldqd[r, i] = g.ref.dqd[i]
                Lcmd[r, i] = S.tau_cmd[i]
                Lta[r, i] = tau[i]
                Lte[r, i] = te[i]
                for j in range(n):
                    LK[r, i, j] = g.ref.K[i, j]
            for i in range(S.x.shape[0]):
                Lrho[r, i] = S.x[i]
            if tip >= 0:
                for i in range(3):
                    Ltip[r, i] = site_xpos[tip, i]
        if k == n_steps:
            return E.OK, k + 1
        step(ma, da)
        if warn[bad] > w0:
            return MUJOCO_WARNING, k + 1
        for i in range(n):
            if not (np.isfinite(qpos[i]) and np.isfinite(qvel[i])) or abs(qpos[i]) > bound_q:
                return DIVERGED_STATE, k + 1
    return E.OK, k1
