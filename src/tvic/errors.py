"""Typed errors raised by tvic.

Every error a user can cause is a subclass of :class:`ValueError` or :class:`TypeError`
and names the argument, what was expected and what was given.
"""
from __future__ import annotations


class TvicError(Exception):
    """Base class of every tvic error."""


class ValidationError(TvicError, ValueError):
    """An argument has the wrong value, shape or is not finite.

    Parameters
    ----------
    name : str
        The argument (or key path) that is wrong.
    expected : str
        What was expected, in words.
    got : object
        What was given (summarised for arrays).
    """

    def __init__(self, name: str, expected: str, got: object):
        self.name = name
        self.expected = expected
        self.got = got
        super().__init__(f"{name}: expected {expected}, got {_summary(got)}")


class ArgumentTypeError(TvicError, TypeError):
    """An argument has the wrong type."""

    def __init__(self, name: str, expected: str, got: object):
        self.name = name
        self.expected = expected
        self.got = got
        super().__init__(f"{name}: expected {expected}, got {type(got).__name__}")


class ConfigError(TvicError, ValueError):
    """A scenario or configuration is invalid; ``errors`` lists every problem found."""

    def __init__(self, errors: list[str]):
        self.errors = list(errors)
        super().__init__("invalid configuration:\n  " + "\n  ".join(self.errors))


class MissingDependencyError(TvicError, ImportError):
    """An optional extra is needed for this feature."""


def _summary(x: object) -> str:
    try:
        import numpy as np

        if isinstance(x, np.ndarray):
            if x.size <= 6:
                return f"array {np.array2string(x, precision=4)} (shape {x.shape})"
            bad = int(np.size(x) - np.count_nonzero(np.isfinite(x))) if x.dtype.kind in "fc" else 0
            extra = f", {bad} non-finite" if bad else ""
            return f"array of shape {x.shape}{extra}"
    except Exception:  # pragma: no cover - numpy always present
        pass
    r = repr(x)
    return r if len(r) <= 80 else r[:77] + "..."


class NumericalError(TvicError, FloatingPointError):
    """A computation produced a non-finite value (a controller never returns NaN torque)."""


class TvicWarning(UserWarning):
    """Base class of tvic's warnings."""


class StabilityWarning(TvicWarning):
    """A stability assumption does not hold for the user's schedule or robot (e.g. Theorem 1's
    K_D > 0 under the paper's gain selection)."""


class OutputError(TvicError, ValueError):
    """A result cannot be written where it was asked to go (the folder is a file, not
    writable, full, already holds a result, or is being written by another process).

    Parameters
    ----------
    key : str
        The option or argument naming the location (``"--out"``, ``"directory"``).
    message : str
        What is wrong and what to do.
    kept : Path or None
        A temporary folder holding the results when the write failed after the run.
    """

    def __init__(self, key: str, message: str, kept=None):
        self.key = key
        self.kept = kept
        super().__init__(f"{key}: {message}")


class ResultLockedError(OutputError):
    """Another process is writing the same result folder."""


class ResultFileError(TvicError, ValueError):
    """A result folder is incomplete or corrupt (a file missing, or not what its manifest
    recorded)."""
