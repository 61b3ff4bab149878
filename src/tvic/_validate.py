"""The one boundary-validation helper of tvic.

All public constructors and functions convert and check user input with these functions,
so that every error is a :class:`tvic.errors.ValidationError` naming the argument, what was
expected and what was given. Internal code never re-validates.
"""
from __future__ import annotations

from numbers import Real

import numpy as np

from .errors import ArgumentTypeError, ValidationError

__all__ = ["array", "scalar", "spd", "positive_int", "whole_steps"]


def array(name: str, value, shape: tuple | None = None, *, finite: bool = True,
          nonneg: bool = False, max_size: int = 50_000_000) -> np.ndarray:
    """Convert ``value`` to a contiguous float64 array and check it.

    Parameters
    ----------
    name : str
        Argument name used in the error.
    value : array_like
        The input.
    shape : tuple of (int or None), optional
        Expected shape; ``None`` entries match any length.
    finite : bool
        Refuse NaN and Inf.
    nonneg : bool
        Refuse negative entries.
    """
    if isinstance(value, (str, bytes)) or value is None:
        raise ArgumentTypeError(name, "an array of numbers", value)
    try:
        a = np.ascontiguousarray(np.asarray(value, dtype=np.float64))
    except OverflowError:  # an integer beyond the float range
        raise ValidationError(name, "finite values (no NaN or Inf)", value) from None
    except (TypeError, ValueError):
        raise ArgumentTypeError(name, "an array of numbers", value) from None
    if a.size > max_size:
        raise ValidationError(name, f"at most {max_size} elements", a.shape)
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ValidationError(name, f"shape {want}", f"shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValidationError(name, "finite values (no NaN or Inf)", a)
    if nonneg and np.any(a < 0):
        raise ValidationError(name, "non-negative values", a)
    return a


def scalar(name: str, value, *, positive: bool = False, nonneg: bool = False,
           lo: float | None = None, hi: float | None = None) -> float:
    """Check a finite real scalar, optionally ``> 0``, ``>= 0`` or within ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        if isinstance(value, np.ndarray) and value.shape == ():
            value = value.item()
        else:
            raise ArgumentTypeError(name, "a real number", value)
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ValidationError(name, "a finite number", value) from None
    if not np.isfinite(v):
        raise ValidationError(name, "a finite number", v)
    if positive and not v > 0:
        raise ValidationError(name, "a number > 0", v)
    if nonneg and v < 0:
        raise ValidationError(name, "a number >= 0", v)
    if lo is not None and v < lo:
        raise ValidationError(name, f"a number >= {lo}", v)
    if hi is not None and v > hi:
        raise ValidationError(name, f"a number <= {hi}", v)
    return v


def positive_int(name: str, value, *, minimum: int = 1) -> int:
    """Check an integer ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ArgumentTypeError(name, "an integer", value)
    if value < minimum:
        raise ValidationError(name, f"an integer >= {minimum}", value)
    return int(value)


def spd(name: str, value, n: int | None = None, *, tol: float = 0.0) -> np.ndarray:
    """Check a symmetric positive-definite matrix (symmetry to 1e-9 relative).

    Returns the exactly symmetrised matrix.
    """
    a = array(name, value, (n, n) if n is not None else (None, None))
    if a.shape[0] != a.shape[1]:
        raise ValidationError(name, "a square matrix", f"shape {a.shape}")
    scale = max(1.0, float(np.max(np.abs(a)))) if a.size else 1.0
    if np.max(np.abs(a - a.T), initial=0.0) > 1e-9 * scale:
        raise ValidationError(name, "a symmetric matrix", a)
    with np.errstate(over="ignore"):
        a = 0.5 * a + 0.5 * a.T
    if a.size and float(np.max(np.abs(a))) > 1e150:
        raise ValidationError(name, "a matrix with entries of magnitude at most 1e150", a)
    try:
        lam = float(np.linalg.eigvalsh(a)[0]) if a.size else 1.0
    except np.linalg.LinAlgError:
        raise ValidationError(name, "a matrix whose eigenvalues can be computed", a) from None
    if not lam > tol:
        raise ValidationError(name, f"a positive-definite matrix (smallest eigenvalue {lam:.4g})", a)
    return np.ascontiguousarray(a)


def whole_steps(horizon: float, dt: float) -> int:
    """Number of steps ``N`` with ``N dt == horizon`` to 1e-9 relative, else an error."""
    horizon = scalar("horizon", horizon, positive=True)
    dt = scalar("dt", dt, positive=True)
    ratio = horizon / dt
    if not ratio <= 1e8 * (1 + 1e-9):  # also inf (dt = 5e-324) and nan
        raise ValidationError("horizon", f"at most 1e8 steps of dt={dt} s", horizon)
    n = round(ratio)
    if n < 1 or abs(n * dt - horizon) > 1e-9 * max(horizon, 1.0):
        raise ValidationError("horizon", f"a whole number of steps of dt={dt} s", horizon)
    if n > 100_000_000:
        raise ValidationError("horizon", "at most 1e8 steps", n)
    return int(n)
