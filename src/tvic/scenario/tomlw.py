"""A small TOML writer for resolved scenarios (the subset tomllib reads back exactly).

Floats are written with ``repr`` (the shortest string that round-trips), so a dumped
scenario parses back to bit-identical numbers. Top-level tables become ``[section]``,
lists of tables ``[[section]]``, deeper tables ``[a.b]``; tables inside arrays are
inline.
"""
from __future__ import annotations

import json
import math
import re

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    out = json.dumps(s, ensure_ascii=False)
    return out.replace("\x7f", "\\u007F")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write a non-finite float {v!r}")
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_list(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _table(lines: list, path: list, d: dict, header: str | None):
    if header is not None:
        lines.append("")
        lines.append(header)
    subs = []
    for k, v in d.items():
        if isinstance(v, dict):
            subs.append((k, v))
        elif _is_table_list(v) and not path:
            subs.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in subs:
        p = path + [k]
        name = ".".join(_key(x) for x in p)
        if isinstance(v, dict):
            _table(lines, p, v, f"[{name}]")
        else:
            for item in v:
                _table(lines, p, item, f"[[{name}]]")


def dumps(data: dict, comment: str = "") -> str:
    """TOML text of ``data`` (nested dicts, lists, str, bool, int, finite float)."""
    lines = [f"# {c}" if c else "#" for c in comment.splitlines()] if comment else []
    _table(lines, [], data, None)
    return "\n".join(lines).lstrip("\n") + "\n"
