"""Reading scenario files: size-capped UTF-8 text, TOML or JSON, ``--set`` overrides.

Every failure is a :class:`tvic.errors.ConfigError` naming the file or the override (a file
that is missing, a folder, too large, not UTF-8, a NUL byte or a symlink loop in its name).
"""
from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

from ..errors import ConfigError
from .messages import got

__all__ = ["MAX_FILE_BYTES", "read_text", "parse_text", "apply_overrides"]

#: Largest scenario, CSV or URDF file read, in bytes.
MAX_FILE_BYTES = 5_000_000


def read_text(path: Path, what: str) -> str:
    try:
        st = path.stat()
    except OSError as exc:
        raise ConfigError([f"{what}: cannot read {str(path)!r}: {exc.strerror or exc}"]) from None
    except ValueError as exc:  # a NUL byte in the name
        raise ConfigError([f"{what}: cannot read {str(path)!r}: {exc}"]) from None
    if not path.is_file():
        raise ConfigError([f"{what}: {str(path)!r} is not a file"])
    if st.st_size > MAX_FILE_BYTES:
        raise ConfigError([f"{what}: expected a file of at most {MAX_FILE_BYTES} bytes, got "
                           f"{st.st_size} bytes ({str(path)!r})"])
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{what}: expected UTF-8 text, got an undecodable byte at offset "
                           f"{exc.start} ({str(path)!r})"]) from None
    except OSError as exc:
        raise ConfigError([f"{what}: cannot read {str(path)!r}: {exc}"]) from None


def parse_text(text: str, fmt: str = "toml", what: str = "scenario") -> dict:
    """Parse TOML (or JSON) text to a dict; syntax errors become a ConfigError."""
    try:
        if fmt == "json":
            data = json.loads(text, parse_constant=lambda c: float(c))
        else:
            data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{what}: not valid TOML: {exc}"]) from None
    except json.JSONDecodeError as exc:
        raise ConfigError([f"{what}: not valid JSON: {exc}"]) from None
    except RecursionError:
        raise ConfigError([f"{what}: nested too deeply"]) from None
    if not isinstance(data, dict):
        raise ConfigError([f"{what}: expected a table at the top level, got {got(data)}"])
    return data


def apply_overrides(raw: dict, overrides) -> dict:
    """Apply ``"key.path=value"`` overrides (value in TOML syntax; a bare word is a string).

    List items are addressed by index: ``controllers.0.gamma=0.1``.
    """
    data = copy.deepcopy(raw)
    errors = []
    for item in overrides or ():
        if "=" not in item:
            errors.append(f"override {item!r}: expected KEY.PATH=VALUE")
            continue
        key, text = item.split("=", 1)
        keys = [k.strip() for k in key.strip().split(".")]
        if not all(keys):
            errors.append(f"override {item!r}: empty key in {key!r}")
            continue
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        node = data
        try:
            for k in keys[:-1]:
                if isinstance(node, list):
                    node = node[int(k)]
                else:
                    node = node.setdefault(k, {})
            last = keys[-1]
            if isinstance(node, list):
                node[int(last)] = value
            elif isinstance(node, dict):
                node[last] = value
            else:
                raise TypeError
        except (ValueError, IndexError, TypeError, AttributeError):
            errors.append(f"override {item!r}: {key!r} does not address a key of the scenario")
    if errors:
        raise ConfigError(errors)
    return data
