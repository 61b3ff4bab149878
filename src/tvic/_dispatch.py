"""Static dispatch of compiled code on the class of a record (tvic's internal interface).

The engine and the controllers call *generic* compiled functions: the model's dynamics
(:func:`mass`, :func:`coriolis`, :func:`gravity`, :func:`bias`, :func:`regressor`) and the
controller's :func:`step` and :func:`diag`. numba resolves each call while it compiles the
caller, from the class of the record passed (a model family's constant ``data`` named tuple,
a controller type's ``consts`` named tuple), to the functions registered for that class.
So one loop, written once, is compiled per (controller type, model family) with no
indirect calls, and, because named-tuple types are rebuilt identically in every process,
the compiled loop is cached on disk. A controller's ``step`` and ``diag`` are compiled once
as functions of their own and inlined by LLVM at each call site
(:data:`tvic._nb.llvm_inline_kernel`): passing their records of arrays by value cost more
than the 2-DOF arithmetic. A model's kernels are inlined by numba when registered with
``inline=True`` (small closed forms) and stay calls otherwise (kinematic trees).

Registering (done by :func:`tvic._nb.compile_model_functions` and
:func:`tvic.controllers.base.Controller`):

- :func:`register_model` ``(data_cls, mass, coriolis, gravity, bias, regressor)``;
- :func:`register_controller` ``(consts_cls, step, diag)``.

A class can be registered once; registering it again with other functions is an error
(two families would otherwise share compiled code).
"""
from __future__ import annotations

import numba as nb
from numba.extending import overload

__all__ = ["register_model", "register_controller", "mass", "coriolis", "gravity", "bias",
           "regressor", "step", "diag"]

_MODELS: dict = {}
_CONTROLLERS: dict = {}


def _jit(f, inline=False, llvm_inline=False):
    return nb.njit(cache=True, error_model="numpy", _nrt=False, forceinline=llvm_inline,
                   inline="always" if inline else "never")(f)


def register_model(data_cls, mass, coriolis, gravity, bias, regressor, inline=False) -> None:
    """Register a model family's kernels (plain Python functions in numba's subset) for
    its constant-data record class ``data_cls`` (a named tuple class). ``inline``: compile
    them into their callers (for small closed forms such as the 2R's, where a call costs
    more than the arithmetic; a kinematic tree's kernels stay calls, which keeps the
    engine's compilation short)."""
    fns = (mass, coriolis, gravity, bias, regressor)
    old = _MODELS.get(data_cls)
    if old is not None:
        if tuple(o.py_func for o in old) != fns:
            raise ValueError(f"model data class {data_cls.__name__} is registered twice with "
                             "different kernels")
        return
    _MODELS[data_cls] = tuple(_jit(f, inline) for f in fns)


def register_controller(consts_cls, step, diag) -> None:
    """Register a controller type's ``step`` and ``diag`` for its constants class."""
    old = _CONTROLLERS.get(consts_cls)
    if old is not None:
        if (old[0].py_func, old[1].py_func) != (step, diag):
            raise ValueError(f"controller constants class {consts_cls.__name__} is registered "
                             "twice with different functions")
        return
    _CONTROLLERS[consts_cls] = (_jit(step, llvm_inline=True), _jit(diag, llvm_inline=True),
                                _fixed_step(_jit(step, inline=True)),
                                _fixed_diag(_jit(diag, inline=True)))


def _fixed_step(f):
    """``step`` behind fixed-shape views of its arguments (:mod:`tvic._static`), for a loop
    compiled for one configuration. The step is inlined into this function at numba's
    level, so its loops see the sizes as constants when LLVM first optimises them. Passed
    in through the loop alone, the sizes arrive too late: LLVM inlines an already
    optimised body, compiled for any size (the paper run, measured: 540-610 ns per step so,
    408-416 with this wrapper)."""
    from ._static import fixed

    def step_fixed(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk):
        return f(c, fixed(w, tk[0]), fixed(md, tk[1]), fixed(mw, tk[2]), t,
                 fixed(q, tk[3]), fixed(dq, tk[3]), fixed(ref, tk[4]), fixed(x, tk[5]),
                 fixed(tau_e, tk[3]), fixed(tau, tk[3]), fixed(A, tk[6]), fixed(dx, tk[5]))

    return _jit(step_fixed, llvm_inline=True)


def _fixed_diag(f):
    """``diag`` behind fixed-shape views of its arguments (see :func:`_fixed_step`)."""
    from ._static import fixed

    def diag_fixed(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk):
        return f(c, fixed(w, tk[0]), fixed(md, tk[1]), fixed(mw, tk[2]),
                 fixed(q, tk[3]), fixed(dq, tk[3]), fixed(ref, tk[4]), fixed(x, tk[5]),
                 fixed(Mp, tk[6]), fixed(rho_p, tk[7]), fixed(out, tk[8]))

    return _jit(diag_fixed, llvm_inline=True)


def _lookup(registry, typ, what):
    cls = getattr(typ, "instance_class", None)
    if cls not in registry:
        raise nb.core.errors.TypingError(f"no {what} registered for {typ}")
    return registry[cls]


def mass(md, mw, q, rho, M):
    """``M(q; rho)`` into ``M`` for the family of ``md`` (compiled code only)."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def coriolis(md, mw, q, dq, rho, C):
    """Christoffel-consistent ``C(q, dq; rho)`` into ``C``."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def gravity(md, mw, q, rho, N):
    """``N(q; rho)`` into ``N``."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def bias(md, mw, q, dq, rho, h):
    """``h = C(q, dq; rho) dq + N(q; rho)`` into ``h``."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def regressor(md, mw, q, dq, w, a, Y):
    """Slotine-Li regressor ``Y(q, dq, w, a)`` into ``Y``."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk):
    """The controller's law at one instant; returns a status code. ``tk``: None, or the
    fixed-shape tokens of a specialised loop (:func:`_fixed_step`)."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk):
    """The controller's logged diagnostics (``tk`` as in :func:`step`)."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


@overload(mass, inline="always")
def _ol_mass(md, mw, q, rho, M):
    f = _lookup(_MODELS, md, "model kernels")[0]
    return lambda md, mw, q, rho, M: f(md, mw, q, rho, M)


@overload(coriolis, inline="always")
def _ol_coriolis(md, mw, q, dq, rho, C):
    f = _lookup(_MODELS, md, "model kernels")[1]
    return lambda md, mw, q, dq, rho, C: f(md, mw, q, dq, rho, C)


@overload(gravity, inline="always")
def _ol_gravity(md, mw, q, rho, N):
    f = _lookup(_MODELS, md, "model kernels")[2]
    return lambda md, mw, q, rho, N: f(md, mw, q, rho, N)


@overload(bias, inline="always")
def _ol_bias(md, mw, q, dq, rho, h):
    f = _lookup(_MODELS, md, "model kernels")[3]
    return lambda md, mw, q, dq, rho, h: f(md, mw, q, dq, rho, h)


@overload(regressor, inline="always")
def _ol_regressor(md, mw, q, dq, w, a, Y):
    f = _lookup(_MODELS, md, "model kernels")[4]
    return lambda md, mw, q, dq, w, a, Y: f(md, mw, q, dq, w, a, Y)


@overload(step, inline="always")
def _ol_step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk):
    fns = _lookup(_CONTROLLERS, c, "controller step")
    if isinstance(tk, nb.types.NoneType):
        f = fns[0]
        return lambda c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk: f(
            c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx)
    g = fns[2]
    return lambda c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk: g(
        c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx, tk)


@overload(diag, inline="always")
def _ol_diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk):
    fns = _lookup(_CONTROLLERS, c, "controller diagnostics")
    if isinstance(tk, nb.types.NoneType):
        f = fns[1]
        return lambda c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk: f(
            c, w, md, mw, q, dq, ref, x, Mp, rho_p, out)
    g = fns[3]
    return lambda c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk: g(
        c, w, md, mw, q, dq, ref, x, Mp, rho_p, out, tk)
