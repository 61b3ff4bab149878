r"""Compile-time specialisation of the compiled loop (tvic's internal interface).

numba compiles one machine-code version of a function per combination of argument *types*.
The engine's records (named tuples of arrays and numbers) normally leave every size and
every option to run time: one compiled loop then serves every configuration of a controller
type and model family, and each option costs a branch and a live value per step. This module
lets the same source be compiled for one configuration, with three devices that only change
types, never the code of a law:

1. **Static fields.** A record class lists in ``STATIC`` the fields (booleans and small
   non-negative integers) that select code paths. The code reads them as
   ``static(rec.field)``. In a generic run the field holds its value and :func:`static`
   returns it. :func:`specialise_static` replaces each by a tuple whose *length* is the
   value; numba types ``len()`` of a tuple as a constant, so :func:`static` becomes a
   literal and LLVM deletes the branches the configuration does not take (and never
   compiles their code into machine code worth keeping).
2. **Stack scratch** (:class:`Stack` tokens). The per-run scratch and state arrays are
   copied into stack buffers of compile-time shape on entry and back on exit. The compiler
   then knows they alias nothing else, keeps their elements in registers across the inlined
   kernels, and folds every ``x.shape[0]`` into a constant (so the 2-DOF loops unroll).
3. **Fixed-shape views** (:class:`View` tokens). Constant arrays (the controller's and the
   model's constants, the reference slots, the bounds) get a view of the same memory whose
   shape is a compile-time constant: no copy, the same aliasing, sizes folded.

A token mirrors its record: a plain tuple with one entry per field (``None`` leaves a field
as it is), a :class:`Stack` or :class:`View` holding the shape for an array. Shapes live in
the token's *type* (``Stack(((0, 0), (0, 0, 0)))`` is shape (2, 3)), so the compiled
function is specialised per shape and cached on disk like any other.

Python helpers: :func:`specialise_static` (the static fields of nested records),
:func:`token` and :func:`view_any` (tokens from a record's or an array's actual shapes).
Compiled helpers: :func:`static`, :func:`on_entry` (a record with its token applied, for
the loop's entry), :func:`on_exit` (the stack arrays copied back into the caller's),
:func:`fixed` (fixed-shape views of an array or record, type unchanged: the controller's
step wrapper, :func:`tvic._dispatch._fixed_step`) and :func:`with_field` (a record with one
field replaced).

Two numba behaviours shape this module (docs/engine.md): an identity overload inlined at
numba's level (``inline="always"``) inside the engine's inlined kernels lost the plant's
right-hand side, so :func:`static` is a call (LLVM inlines it); and numba's dead-code
elimination drops a write into an array of a record it does not know may alias an
argument, so :func:`fixed` is registered with numba's alias analysis and the records of
:func:`on_entry` are only passed on to functions.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types
from numba.core import cgutils, ir_utils
from numba.extending import intrinsic, overload

__all__ = ["Stack", "View", "static", "specialise_static", "specialise_static_value", "token",
           "view_any", "on_entry", "on_exit", "fixed", "with_field", "MAX_STACK_ITEMS",
           "MAX_VIEW_ITEMS"]

#: Largest array (elements) copied to the stack; larger ones stay where they are.
MAX_STACK_ITEMS = 4096
#: Largest array (elements) given a fixed-shape view.
MAX_VIEW_ITEMS = 1 << 16


class Stack(NamedTuple):
    """Token: copy this array to a stack buffer of shape ``len(d) for d in dims``."""

    dims: tuple


class View(NamedTuple):
    """Token: view this (C-contiguous) array with the compile-time shape of ``dims``."""

    dims: tuple


def _dims(shape) -> tuple:
    return tuple((0,) * int(d) for d in shape)


# --- static fields ----------------------------------------------------------------------
def static(x):
    """The value of a static field: ``x`` itself, or ``len(x)`` for its encoded form (a
    tuple whose length is the value; a compile-time constant in compiled code)."""
    return len(x) if isinstance(x, tuple) else x


@overload(static)
def _ol_static(x):
    # a call, not numba-level inlining: LLVM inlines so small a function anyway, and
    # numba's IR inliner, nested inside the engine's inlined kernels, miscompiled it here
    if isinstance(x, types.BaseTuple):
        v = len(x.types)
        return lambda x: v
    return lambda x: x


def _encode(name, value):
    if isinstance(value, np.ndarray):
        return tuple(_encode(name, v) for v in value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return (0,) * int(bool(value))
    if isinstance(value, (int, np.integer)) and 0 <= int(value) <= 64:
        return (0,) * int(value)
    raise TypeError(f"static field {name!r}: a bool, a small non-negative int or an array "
                    f"of them, got {value!r}")


_STATIC_PLANS: dict = {}


def specialise_static(rec):
    """``rec`` (nested named tuples) with every field its class lists in ``STATIC``
    replaced by its encoded form (:func:`static`). Other fields are kept as they are;
    nested records are specialised in turn (a record with no static field at any depth is
    returned as it is)."""
    cls = type(rec)
    plan = _STATIC_PLANS.get(cls)
    if plan is None:
        if not (isinstance(rec, tuple) and hasattr(rec, "_fields")):
            return rec
        names = getattr(cls, "STATIC", ())
        plan = _STATIC_PLANS[cls] = tuple(f in names for f in rec._fields)
    vals = None
    for i, (is_static, v) in enumerate(zip(plan, rec)):
        if is_static:
            w = _encode(rec._fields[i], v)
        elif type(v) is not np.ndarray and isinstance(v, tuple) and hasattr(v, "_fields"):
            w = specialise_static(v)
            if w is v:
                continue
        else:
            continue
        if vals is None:
            vals = list(rec)
        vals[i] = w
    return rec if vals is None else cls(*vals)


def specialise_static_value(value):
    """The encoded form of one static value (a bool or a small non-negative int)."""
    return _encode("value", value)


# --- tokens ------------------------------------------------------------------------------
def _token(rec, kind, cap):
    if isinstance(rec, np.ndarray):
        if rec.size <= cap and rec.flags.c_contiguous and rec.flags.aligned and \
                rec.ndim >= 1 and rec.dtype in (np.float64, np.int64, np.uint64):
            return kind(_dims(rec.shape))
        return None
    if isinstance(rec, tuple) and hasattr(rec, "_fields"):
        toks = tuple(_token(v, kind, cap) for v in rec)
        return toks if any(t is not None for t in toks) else None
    return None


def token(rec, stack=(), skip=()):
    """The token of a record (a named tuple): the arrays of the fields named in ``stack``
    (and of the records they hold) go to the stack, those named in ``skip`` stay as they
    are, every other (C-contiguous) array gets a fixed-shape view. Arrays above
    :data:`MAX_STACK_ITEMS` (stack) or :data:`MAX_VIEW_ITEMS` (views) elements are left as
    they are. None when nothing would change."""
    if not (isinstance(rec, tuple) and hasattr(rec, "_fields")):
        raise TypeError(f"a token is made for a record (a named tuple), got {type(rec)}")
    toks = tuple(None if f in skip else
                 _token(v, Stack, MAX_STACK_ITEMS) if f in stack else
                 _token(v, View, MAX_VIEW_ITEMS) for f, v in zip(rec._fields, rec))
    return toks if any(t is not None for t in toks) else None


def view_any(v):
    """The :class:`View` token of one array or record (None when it gets none)."""
    return _token(v, View, MAX_VIEW_ITEMS)


# --- compiled helpers ----------------------------------------------------------------------
def _sizes(tok):
    return [len(d.types) for d in tok.types[0].types]


def _array_struct(context, builder, rty, data, sizes, itemsize, meminfo, parent=None):
    strides = []
    acc = itemsize
    for z in reversed(sizes):
        strides.insert(0, acc)
        acc *= z
    out = context.make_array(rty)(context, builder)
    c = context.get_constant
    context.populate_array(out, data=data, shape=[c(types.intp, z) for z in sizes],
                           strides=[c(types.intp, z) for z in strides],
                           itemsize=c(types.intp, itemsize), meminfo=meminfo, parent=parent)
    return out._getvalue()


@intrinsic
def _stack_copy(typingctx, a, tok):
    sizes = _sizes(tok)
    rty = types.Array(a.dtype, len(sizes), "C")

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        ll = context.get_data_type(a.dtype)
        total = 1
        for z in sizes:
            total *= z
        buf = cgutils.alloca_once(builder, ll, size=max(total, 1))
        isz = context.get_abi_sizeof(ll)
        if total:
            cgutils.raw_memcpy(builder, builder.bitcast(buf, cgutils.voidptr_t),
                               builder.bitcast(src.data, cgutils.voidptr_t),
                               context.get_constant(types.intp, total), isz)
        null = cgutils.get_null_value(src.meminfo.type)
        return _array_struct(context, builder, rty, buf, sizes, isz, null)

    return rty(a, tok), codegen


@intrinsic
def _fixed_view(typingctx, a, tok):
    sizes = _sizes(tok)
    rty = types.Array(a.dtype, len(sizes), "C", readonly=not a.mutable)

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        isz = context.get_abi_sizeof(context.get_data_type(a.dtype))
        return _array_struct(context, builder, rty, src.data, sizes, isz, src.meminfo,
                             src.parent)

    return rty(a, tok), codegen


def _fixed_value(context, builder, ty, val, tok):
    """LLVM value of ``val`` (numba type ``ty``) with :class:`View` token ``tok`` applied:
    an array's view, or a record rebuilt with its arrays' views (same numba type)."""
    if isinstance(tok, types.NoneType):
        return val
    if isinstance(ty, types.Array):
        if not (ty.layout == "C" and _is_token_of(tok, View)):
            return val
        sizes = _sizes(tok)
        if len(sizes) != ty.ndim:
            raise TypeError(f"a View of {len(sizes)} dimensions for an array of {ty.ndim}")
        src = context.make_array(ty)(context, builder, val)
        isz = context.get_abi_sizeof(context.get_data_type(ty.dtype))
        return _array_struct(context, builder, ty, src.data, sizes, isz, src.meminfo,
                             src.parent)
    if isinstance(ty, types.BaseTuple) and isinstance(tok, types.BaseTuple) and \
            len(tok.types) == len(ty.types):
        items = [_fixed_value(context, builder, ft, builder.extract_value(val, i), tt)
                 for i, (ft, tt) in enumerate(zip(ty.types, tok.types))]
        out = context.get_constant_undef(ty)
        for i, v in enumerate(items):
            out = builder.insert_value(out, v, i)
        return out
    return val


@intrinsic
def fixed(typingctx, a, tok):
    """``a`` (an array or a record of them) with the fixed-shape views of a :class:`View`
    token (compiled code only); the type is unchanged, only the shapes become constants."""
    def codegen(context, builder, sig, args):
        return _fixed_value(context, builder, sig.args[0], args[0], sig.args[1])

    return a(a, tok), codegen


def _aliases_its_first_argument(lhs, args, alias_map, arg_aliases):
    """numba's alias-analysis hook (``ir_utils.alias_func_extensions``): the result
    ``lhs`` of ``fixed(a, tok)`` may alias ``a``."""
    rhs = args[0].name
    if rhs in arg_aliases:
        arg_aliases.add(lhs)
    else:
        alias_map.setdefault(rhs, set()).add(lhs)
        alias_map.setdefault(lhs, set()).add(rhs)


# numba's dead-code elimination drops a write into an array of a record unless it knows
# the record may alias an argument: without this, ``w = fixed(w, tk)`` followed by
# ``w.e[0] = 1.0`` lost the write (found by the specialised loop's tests)
ir_utils.alias_func_extensions[("fixed", __name__)] = _aliases_its_first_argument


@intrinsic
def _copy_back(typingctx, dst, src):
    def codegen(context, builder, sig, args):
        d = context.make_array(sig.args[0])(context, builder, args[0])
        s = context.make_array(sig.args[1])(context, builder, args[1])
        isz = context.get_abi_sizeof(context.get_data_type(sig.args[0].dtype))
        cgutils.raw_memcpy(builder, builder.bitcast(d.data, cgutils.voidptr_t),
                           builder.bitcast(s.data, cgutils.voidptr_t), s.nitems, isz)
        return context.get_dummy_value()

    return types.void(dst, src), codegen


def on_entry(rec, tok):
    """``rec`` with its token applied (compiled code only). Pass the result on to a
    function: numba's dead-code elimination does not know that the new record aliases
    ``rec``, so a write into one of its arrays in the same function could be dropped
    (:func:`fixed` is registered as an alias; this record constructor cannot be)."""
    raise NotImplementedError("tvic._static.on_entry is called from compiled code")


def on_exit(dst, src, tok):
    """Copy the stack arrays of ``src`` (made by :func:`on_entry` from ``dst`` with
    ``tok``) back into ``dst`` (compiled code only)."""
    raise NotImplementedError("tvic._static.on_exit is called from compiled code")


def _is_token_of(tok, cls):
    return isinstance(tok, types.BaseNamedTuple) and tok.instance_class is cls


def _record_fields(rec):
    if isinstance(rec, types.BaseNamedTuple):
        return list(rec.instance_class._fields), rec.instance_class
    return None, None


def _generated(name, body, env):
    ns = dict(env)
    exec(body, ns)  # noqa: S102 (the function of one record type, generated from its fields)
    return ns[name]


def _entry_expr(ftype, ttype, src, tsrc):
    """The expression that applies token ``tsrc`` (type ``ttype``) to ``src`` (``ftype``).
    Arrays are handled here, in the record's own function: numba without its runtime
    refuses a function that returns an array it did not receive."""
    if isinstance(ttype, types.NoneType):
        return src
    if isinstance(ftype, types.Array):
        if _is_token_of(ttype, Stack):
            return f"_stack_copy({src}, {tsrc})"
        if _is_token_of(ttype, View) and ftype.layout == "C":
            return f"_fixed_view({src}, {tsrc})"
        return src
    return f"on_entry({src}, {tsrc})"


@overload(on_entry, inline="always")
def _ol_on_entry(rec, tok):
    if isinstance(tok, types.NoneType):
        return lambda rec, tok: rec
    fields, cls = _record_fields(rec)
    if fields is None or not isinstance(tok, types.BaseTuple) or len(tok.types) != len(fields):
        return None
    args = ", ".join(_entry_expr(rec.types[i], tok.types[i], f"rec.{f}", f"tok[{i}]")
                     for i, f in enumerate(fields))
    return _generated("impl", f"def impl(rec, tok):\n    return cls({args})\n",
                      {"cls": cls, "on_entry": on_entry, "_stack_copy": _stack_copy,
                       "_fixed_view": _fixed_view})


@overload(on_exit, inline="always")
def _ol_on_exit(dst, src, tok):
    if isinstance(tok, types.NoneType):
        return lambda dst, src, tok: None
    fields, _ = _record_fields(dst)
    if fields is None or not isinstance(tok, types.BaseTuple) or len(tok.types) != len(fields):
        return None
    lines = []
    for i, f in enumerate(fields):
        ft, tt = dst.types[i], tok.types[i]
        if isinstance(tt, types.NoneType):
            continue
        if isinstance(ft, types.Array):
            if _is_token_of(tt, Stack):
                lines.append(f"    _copy_back(dst.{f}, src.{f})\n")
        else:
            lines.append(f"    on_exit(dst.{f}, src.{f}, tok[{i}])\n")
    return _generated("impl", f"def impl(dst, src, tok):\n{''.join(lines)}    return None\n",
                      {"on_exit": on_exit, "_copy_back": _copy_back})


def with_field(rec, name, value):
    """``rec`` with its field ``name`` (a constant string) replaced by ``value`` (compiled
    code only; numba has no ``_replace``)."""
    raise NotImplementedError("tvic._static.with_field is called from compiled code")


@overload(with_field, inline="always")
def _ol_with_field(rec, name, value):
    fields, cls = _record_fields(rec)
    if fields is None or not isinstance(name, types.StringLiteral) or \
            name.literal_value not in fields:
        return None
    args = ", ".join("value" if f == name.literal_value else f"rec.{f}" for f in fields)
    return _generated("impl", f"def impl(rec, name, value):\n    return cls({args})\n",
                      {"cls": cls})
