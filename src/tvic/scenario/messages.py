"""Error reporting of scenario files: every problem as one line naming its key path, what is
allowed (with the unit) and what was given.

- :func:`validate_section` validates one section with its pydantic schema and appends the
  formatted errors (:func:`format_error`: key path, expected, unit, got; a suggestion for an
  unknown key or a misspelled type);
- :func:`lenient` re-validates a section without its offending keys, so that the checks that
  need it (the robot's dimensions, the horizon) still run and the file gets one report;
- :func:`library_error` maps a :class:`tvic.errors.ValidationError` raised by a library
  constructor (profiles, controllers, models) to the key path of the scenario entry that
  built it: the library validates, the loader only names the key.
"""
from __future__ import annotations

import difflib
import re
import typing

from pydantic import BaseModel, TypeAdapter
from pydantic import ValidationError as PydanticValidationError

from . import schema as S

__all__ = ["SECTIONS", "ADAPTERS", "SIGN", "format_error", "validate_section", "lenient",
           "library_error", "got", "short", "key_path", "depth", "ESSENTIAL"]


def section_type(f):
    """The field's type with its constraints and discriminator (the FieldInfo as metadata)."""
    from pydantic import Field

    kw = {}
    if f.discriminator is not None:
        kw["discriminator"] = f.discriminator
    return typing.Annotated[(f.annotation, *f.metadata, Field(**kw))] if (f.metadata or kw) \
        else f.annotation


SECTIONS = {name: (section_type(f), f.is_required())
             for name, f in S.ScenarioSpec.model_fields.items()}
ADAPTERS = {name: TypeAdapter(ann) for name, (ann, _) in SECTIONS.items()}
SIGN = TypeAdapter(S.LoadSign)
TAGS = set(S.PROFILE_SPECS) | set(S.CONTROLLER_SPECS)


# --- error formatting -------------------------------------------------------------------

def unwrap_type(tp):
    while True:
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            tp = typing.get_args(tp)[0]
        elif origin is typing.Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
            else:
                return tp
        else:
            return tp


def walk(tp, loc):
    """(type at loc, FieldInfo of the last field) following ``loc`` through the schema."""
    info = None
    for el in loc:
        tp = unwrap_type(tp)
        origin = typing.get_origin(tp)
        if isinstance(el, int):
            if origin is list:
                tp = typing.get_args(tp)[0]
                continue
            return None, info
        if origin is typing.Union:
            members = [unwrap_type(a) for a in typing.get_args(tp)]
            match = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)
                     and el in tag_values(m)]
            if match:
                tp = match[0]
                continue
            return None, info
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            f = tp.model_fields.get(el)
            if f is None:
                return None, info
            info = f
            tp = f.annotation
            continue
        return None, info
    return unwrap_type(tp), info


def tag_values(model) -> set:
    for key in ("shape", "type"):
        f = model.model_fields.get(key)
        if f is not None and typing.get_origin(f.annotation) is typing.Literal:
            return set(typing.get_args(f.annotation))
    return set()


def key_path(loc) -> str:
    out = ""
    for el in loc:
        if isinstance(el, int):
            out += f"[{el}]"
        else:
            out += ("." if out else "") + str(el)
    return out


def got(x) -> str:
    if isinstance(x, dict):
        keys = ", ".join(list(map(str, x))[:8])
        return f"a table with keys [{keys}]" if x else "an empty table"
    if isinstance(x, list):
        return f"a list of {len(x)} items" if len(x) > 6 else short(repr(x))
    if isinstance(x, bool):
        return "true" if x else "false"
    return short(repr(x))


def short(r: str) -> str:
    return r if len(r) <= 80 else r[:77] + "..."


def unit_of(info) -> str:
    if info is None or not info.description:
        return ""
    m = re.search(r"\[([^\]]+)\]", info.description)
    return f" [{m.group(1)}]" if m else ""


EXPECT = {
    "greater_than": lambda c: f"a number > {c['gt']}",
    "greater_than_equal": lambda c: f"a number >= {c['ge']}",
    "less_than": lambda c: f"a number < {c['lt']}",
    "less_than_equal": lambda c: f"a number <= {c['le']}",
    "finite_number": lambda c: "a finite number (no nan or inf)",
    "float_type": lambda c: "a number",
    "int_type": lambda c: "an integer",
    "bool_type": lambda c: "true or false",
    "string_type": lambda c: "a string",
    "list_type": lambda c: "a list",
    "literal_error": lambda c: f"one of {c['expected']}",
    "too_long": lambda c: f"at most {c['max_length']} items",
    "too_short": lambda c: f"at least {c['min_length']} items",
    "string_too_long": lambda c: f"a string of at most {c['max_length']} characters",
    "union_tag_invalid": lambda c: f"{c['discriminator']} one of {c['expected_tags']}",
    "union_tag_not_found": lambda c: f"a table with a {c['discriminator']} key",
    "model_attributes_type": lambda c: "a table",
    "model_type": lambda c: "a table",
    "dict_type": lambda c: "a table",
}


def format_error(err: dict, section: str, root_tp) -> str:
    loc_full = (section,) + tuple(err["loc"])
    loc = tuple(x for x in loc_full if not (isinstance(x, str) and x in TAGS))
    path = key_path(loc)
    typ = err["type"]
    ctx = err.get("ctx") or {}
    given = err.get("input")
    if typ == "missing":
        return f"{path}: required key missing"
    if typ == "extra_forbidden":
        parent, _ = walk(root_tp, err["loc"][:-1])
        allowed = sorted(parent.model_fields) if isinstance(parent, type) and \
            issubclass(parent, BaseModel) else []
        key = str(err["loc"][-1])
        hint = difflib.get_close_matches(key, allowed, n=1)
        msg = f"{path}: unknown key"
        if hint:
            msg += f" (did you mean '{hint[0]}'?)"
        if allowed:
            msg += f"; allowed keys: {', '.join(allowed)}"
        return msg
    if typ == "union_tag_invalid":
        tag, options = str(ctx.get("tag")), tag_options(ctx.get("expected_tags", ""))
        hint = difflib.get_close_matches(tag, options, n=1, cutoff=0.5)
        return (f"{path}.{ctx.get('discriminator', 'type').strip(chr(39))}: expected one of "
                f"{', '.join(map(repr, options))}, got {tag!r}"
                + (f" (did you mean {hint[0]!r}?)" if hint else ""))
    _, info = walk(root_tp, err["loc"])
    unit = unit_of(info)
    if typ in EXPECT:
        try:
            expected = EXPECT[typ](ctx)
        except KeyError:
            expected = err["msg"]
    else:
        msg = err["msg"]
        expected = msg[len("expected "):] if msg.startswith("expected ") else \
            msg.replace("Input should be ", "")
    return f"{path}: expected {expected}{unit}, got {got(given)}"


def tag_options(expected: str) -> list:
    """The tags of a pydantic ``expected_tags`` string ("'a', 'b', 'c'")."""
    return [t.strip().strip("'\"") for t in str(expected).split(",") if t.strip()]


def validate_section(name, value, errors):
    try:
        return ADAPTERS[name].validate_python(value)
    except PydanticValidationError as exc:
        for err in exc.errors():
            errors.append(format_error(err, name, SECTIONS[name][0]))
        return None


#: Keys without which a section cannot stand in for the rest of the checks.
ESSENTIAL = {"robot": {"name", "urdf"}, "simulation": {"horizon"}}


def lenient(name, value):
    """The section validated without its offending keys (already reported), so that the
    checks needing it (the robot's dimensions, the horizon) can still run; None if that
    fails too."""
    try:
        ADAPTERS[name].validate_python(value)
    except PydanticValidationError as exc:
        bad = {e["loc"][0] for e in exc.errors() if e["loc"]}
    else:  # pragma: no cover - only called after a failure
        return None
    if bad & ESSENTIAL.get(name, set()) or not bad:
        return None
    try:
        return ADAPTERS[name].validate_python({k: v for k, v in value.items() if k not in bad})
    except PydanticValidationError:
        return None


def depth(x, d=0) -> int:
    if d > 64:
        return d
    if isinstance(x, dict):
        return max([depth(v, d + 1) for v in x.values()], default=d + 1)
    if isinstance(x, list):
        return max([depth(v, d + 1) for v in x], default=d + 1)
    return d


def library_error(key: str, exc) -> str:
    """The message of a library error at the scenario key ``key``: a
    :class:`tvic.errors.ValidationError` for argument ``name`` becomes
    ``"<key>.<name>: expected ..., got ..."`` (``"<key>: ..."`` when the argument is the
    whole entry); any other error is ``"<key>: <message>"``."""
    name = getattr(exc, "name", None)
    expected = getattr(exc, "expected", None)
    if name is None or expected is None:
        return f"{key}: {exc}"
    text = str(exc)
    rest = text[len(name) + 2:] if text.startswith(f"{name}: ") else text
    return f"{key}.{name}: {rest}" if name else f"{key}: {rest}"
