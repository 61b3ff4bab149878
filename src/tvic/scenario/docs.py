"""The key reference of the scenario format, generated from :mod:`tvic.scenario.schema`.

``python -m tvic.scenario.docs`` prints the markdown tables that docs/scenario.md embeds
between the ``<!-- keys:begin -->`` and ``<!-- keys:end -->`` markers (a test checks that
the file is up to date).
"""
from __future__ import annotations

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from . import schema as S

BEGIN, END = "<!-- keys:begin -->", "<!-- keys:end -->"


def _default(f) -> str:
    if f.is_required():
        return "required"
    d = f.get_default(call_default_factory=True)
    if d is None:
        return "-"
    if isinstance(d, BaseModel):
        return "(table)"
    if isinstance(d, bool):
        return "`true`" if d else "`false`"
    if isinstance(d, str):
        return f'`"{d}"`'
    if d is PydanticUndefined:
        return "required"
    return f"`{d!r}`"


def _table(title: str, model, skip=()) -> list[str]:
    rows = [f"### {title}", "", "| key | default | meaning, unit |", "|---|---|---|"]
    for name, f in model.model_fields.items():
        if name in skip:
            continue
        desc = (f.description or "").replace("|", "\\|")
        rows.append(f"| `{name}` | {_default(f)} | {desc} |")
    return rows + [""]


SECTIONS = [
    ("[scenario]", S.ScenarioInfo),
    ("[robot]", S.RobotSpec),
    ("[robot.parameters] (planar2r)", S.Planar2RParams),
    ("[robot.nominal]", S.NominalSpec),
    ("[robot.payload]", S.PayloadSpec),
    ('[[controllers]] type = "mrac"', S.MRACSpec),
    ("[controllers.adaptation] (mrac)", S.AdaptationSpec),
    ('[[controllers]] type = "comparison"', S.ComparisonSpec),
    ('[[controllers]] type = "model_based"', S.ModelBasedSpec),
    ("[initial]", S.InitialSpec),
    ("[simulation]", S.SimulationSpec),
    ("[plant_effects]", S.PlantEffectsSpec),
    ("[actuation]", S.ActuationSpec),
    ("[log]", S.LogSpec),
    ("[metrics]", S.MetricsSpec),
    ("[[metrics.windows]] (or inline tables in metrics.windows)", S.WindowSpec),
    ("[plant]", S.PlantSpec),
    ("[[contact]]", S.ContactSpec),
]

PROFILES = [
    ('shape = "constant"', S.ConstantSpec),
    ('shape = "sinusoid"', S.SinusoidSpec),
    ('shape = "waypoints"', S.WaypointsSpec),
    ('shape = "step"', S.StepSpec),
    ('shape = "piecewise"', S.PiecewiseSpec),
    ('shape = "paper"', S.PaperSpec),
]


def key_reference() -> str:
    """Markdown tables of every key: default, meaning and unit."""
    out = ["## Top-level sections", "", "| section | required | meaning, unit |", "|---|---|---|"]
    for name, f in S.ScenarioSpec.model_fields.items():
        out.append(f"| `[{name}]` | {'yes' if f.is_required() else 'no'} | "
                   f"{(f.description or '').replace('|', chr(92) + '|')} |")
    out.append("")
    for title, model in SECTIONS:
        out += _table(title, model)
    out += ["## Profiles", "",
            "`[trajectory]` (q_d(t) [rad]), `[stiffness]` (K(t) [Nm/rad]), `[damping]` "
            "(D(t) [Nm s/rad]), `[load]` (tau_e(t) [Nm], plus `sign`) and every piece of a "
            "piecewise profile are one of these tables, chosen by `shape`.", ""]
    for title, model in PROFILES:
        out += _table(title, model)
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(key_reference(), end="")
