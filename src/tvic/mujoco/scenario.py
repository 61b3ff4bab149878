"""Scenario files on the MuJoCo plant: :func:`build_plant` and :func:`run_scenario`."""
from __future__ import annotations

import numpy as np

from ..errors import ValidationError
from .mjcf import Push, Wall
from .plant import MujocoPlant, simulate_mujoco

__all__ = ["build_plant", "run_scenario"]


def build_plant(scenario) -> tuple[MujocoPlant, tuple]:
    """``(plant, pushes)`` from a scenario's resolved [plant] and [[contact]] tables."""
    eng = scenario.engine or {}
    pl = eng.get("plant", {})
    if pl.get("engine") != "mujoco":
        raise ValidationError("plant.engine", "'mujoco' (a [plant] table with engine = "
                              "'mujoco')", pl.get("engine", "tvic"))
    walls, pushes = [], []
    for i, c in enumerate(eng.get("contact", [])):
        if c["type"] == "wall":
            walls.append(Wall(point=c["point"], normal=c["normal"], t_on=c.get("t_on", 0.0),
                              solref=tuple(c["solref"]), solimp=tuple(c["solimp"]),
                              friction=c.get("friction", 0.0), name=f"wall{len(walls)}"))
        else:
            pushes.append(Push(body=c["body"], force=c["force"], point=c["point"],
                               t_on=c.get("t_on", 0.0), t_off=c["t_off"]))
    timestep = pl.get("timestep") or scenario.sim.get("dt", 1e-3)
    plant = MujocoPlant.planar2r(scenario.plant, timestep=timestep,
                                 integrator=pl.get("integrator", "rk4"), walls=walls,
                                 tip_radius=pl.get("tip_radius", 0.02))
    return plant, tuple(pushes)


def run_scenario(scenario, progress=None) -> dict:
    """Every controller of the scenario on its MuJoCo plant: ``{label: SimulationResult}``.
    The control period is ``simulation.control_period`` (default: MuJoCo's timestep)."""
    plant, pushes = build_plant(scenario)
    out = {}
    for label, ctrl in scenario.controllers.items():
        r = simulate_mujoco(plant, ctrl, scenario.task, scenario.load,
                            horizon=scenario.sim["horizon"],
                            control_period=scenario.sim.get("control_period"),
                            q0=scenario.q0, dq0=scenario.dq0, rho0=scenario.rho0.get(label),
                            chain=scenario.sim.get("chain"), pushes=pushes,
                            progress=None if progress is None else
                            (lambda k, n, label=label: progress(label, k, n)))
        r.meta["label"] = label
        out[label] = r
    return out


def rmse(a, b) -> np.ndarray:
    """Per-joint RMSE of two time-first arrays over all their samples."""
    return np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2, axis=0))
