"""The lazy import of MuJoCo."""
from __future__ import annotations

from ..errors import MissingDependencyError


def require_mujoco():
    """The ``mujoco`` module.

    Raises
    ------
    MissingDependencyError
        When MuJoCo is not installed (``pip install tvic[mujoco]``).
    """
    try:
        import mujoco
    except ImportError as exc:
        raise MissingDependencyError(
            "the MuJoCo plant needs the optional extra tvic[mujoco] (pip install "
            f"'tvic[mujoco]'): {exc}") from None
    return mujoco
