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
    _CONTROLLERS[consts_cls] = (_jit(step, llvm_inline=True), _jit(diag, llvm_inline=True))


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


def step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx):
    """The controller's law at one instant; returns a status code."""
    raise NotImplementedError("tvic._dispatch functions are called from compiled code")


def diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out):
    """The controller's logged diagnostics."""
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
def _ol_step(c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx):
    f = _lookup(_CONTROLLERS, c, "controller step")[0]
    return lambda c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx: f(
        c, w, md, mw, t, q, dq, ref, x, tau_e, tau, A, dx)


@overload(diag, inline="always")
def _ol_diag(c, w, md, mw, q, dq, ref, x, Mp, rho_p, out):
    f = _lookup(_CONTROLLERS, c, "controller diagnostics")[1]
    return lambda c, w, md, mw, q, dq, ref, x, Mp, rho_p, out: f(
        c, w, md, mw, q, dq, ref, x, Mp, rho_p, out)
