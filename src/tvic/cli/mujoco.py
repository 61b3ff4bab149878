"""``tvic mujoco``: run a scenario file on the MuJoCo plant (extra tvic[mujoco]); write the
signals, the contact figures, a filmstrip PNG and an animated GIF, and a report."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from . import app


@app.command("mujoco")
def mujoco_cmd(
    scenario: Path = typer.Argument(..., help="Scenario file with [plant] engine = 'mujoco'."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (default "
                                       "results/mujoco/NAME, NAME the scenario's name)."),
    compare: bool = typer.Option(False, "--compare", help="Also run tvic's own RK4 plant "
                                 "with the same sampled control and print the RMSE between "
                                 "the two (free space only)."),
    backend: str = typer.Option("auto", "--backend", help="Pictures: auto, mujoco "
                                "(offscreen GL) or matplotlib."),
    frames: int = typer.Option(8, "--frames", help="Poses in the filmstrip."),
    gif_frames: int = typer.Option(60, "--gif-frames", help="Frames of the GIF (0: none)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing on success."),
):
    """Run SCENARIO on the MuJoCo plant and write signals, figures and pictures."""
    import numpy as np

    from ..scenario import load_scenario
    from .simulate import consoles, user_errors

    con, err = consoles(quiet)
    with user_errors(err):
        from ..mujoco import require_mujoco
        from ..mujoco.contact import impedance_check
        from ..mujoco.figures import contact_figure
        from ..mujoco.scenario import build_plant, rmse, run_scenario
        from ..render import animation, filmstrip

        require_mujoco()
        sc = load_scenario(scenario)
        plant, pushes = build_plant(sc)
        d = out or Path("results") / "mujoco" / sc.name
        d.mkdir(parents=True, exist_ok=True)
        con.print(f"MuJoCo plant: integrator {plant.integrator}, timestep {plant.timestep} s, "
                  f"{len(plant.walls)} wall(s), {len(pushes)} push(es)")
        results = run_scenario(sc)
        lines = [f"# {sc.name} on the MuJoCo plant", "", sc.description, "",
                 f"MuJoCo {results and next(iter(results.values())).meta['mujoco_version']}, "
                 f"integrator {plant.integrator}, timestep {plant.timestep} s.", ""]
        summary = {}
        for label, r in results.items():
            r.save(d, name=label)
            e_rmse = rmse(r.e, 0.0)
            info = {"status": r.status, "message": r.message, "rmse_e": e_rmse.tolist()}
            con.print(f"{label}: {r.status} {r.message} RMSE e = {np.array2string(e_rmse, precision=4)} rad")
            lines += [f"## {label}", "", f"status {r.status} {r.message}", "",
                      f"position RMSE {np.array2string(e_rmse, precision=4)} rad", ""]
            if plant.walls:
                gamma = float(getattr(sc.controllers[label], "gamma", None) or
                              getattr(sc.controllers[label], "damping_gamma", 0.04))
                chk = impedance_check(r, sc.plant, plant.walls[0], gamma)
                fig = contact_figure(r, chk, d / f"contact_{label}.png", title=f"{sc.name}: {label}")
                inc = r.signals["f_contact"][:, 0] > 0
                info.update(f_peak=float(r.signals["f_contact"][:, 0].max()),
                            penetration_peak=float(r.signals["penetration"][:, 0].max()),
                            f_final=float(chk["f_measured"][-1]),
                            f_static_final=float(chk["f_static"][-1]),
                            contact_samples=int(inc.sum()))
                con.print(f"  contact: peak force {info['f_peak']:.4g} N, peak penetration "
                          f"{1e3 * info['penetration_peak']:.4g} mm; final force "
                          f"{info['f_final']:.4g} N (static prediction from K e: "
                          f"{info['f_static_final']:.4g} N)")
                lines += [f"![contact]({fig.name})", "",
                          f"peak force {info['f_peak']:.4g} N, peak penetration "
                          f"{1e3 * info['penetration_peak']:.4g} mm, final force "
                          f"{info['f_final']:.4g} N against {info['f_static_final']:.4g} N "
                          "predicted by K e at rest.", ""]
            if pushes and not plant.walls:
                from ..mujoco.figures import push_figure, push_residual

                gamma = float(getattr(sc.controllers[label], "gamma", None) or 0.04)
                fig = push_figure(r, sc.plant, gamma, d / f"push_{label}.png",
                                  title=f"{sc.name}: {label}")
                res = push_residual(r, sc.plant, gamma)
                info["push_residual_max"] = float(np.abs(res).max())
                con.print(f"  push: largest |M e'' + D e' + K e - J_p^T F| = "
                          f"{info['push_residual_max']:.3g} Nm (at the switches of the push "
                          "and of K(t), where e'' jumps and the central difference straddles "
                          "the jump)")
                lines += [f"![push]({fig.name})", ""]
            fs = filmstrip(r, sc.plant, d / f"filmstrip_{label}.png", frames=frames,
                           backend=backend, plant=plant)
            lines += [f"![filmstrip]({Path(fs['path']).name}) ({fs['backend']})", ""]
            if gif_frames > 0:
                an = animation(r, sc.plant, d / f"motion_{label}.gif", frames=gif_frames,
                               backend=backend, plant=plant)
                lines += [f"[animation]({Path(an['path']).name}) ({an['backend']})", ""]
                info["pictures_backend"] = an["backend"]
            if compare:
                if plant.walls or pushes:
                    con.print("  --compare: skipped (tvic's own plant has no walls or pushes)")
                else:
                    from ..simulation import simulate

                    ref = simulate(sc.plant, sc.controllers[label], sc.task, sc.load,
                                   horizon=r.meta["horizon"], dt=plant.timestep,
                                   control="sampled", control_period=r.meta["control_period"],
                                   q0=sc.q0, dq0=sc.dq0, rho0=sc.rho0.get(label))
                    diff = rmse(r.q, ref.q)
                    info["rmse_vs_tvic_rk4"] = diff.tolist()
                    con.print(f"  RMSE q(MuJoCo) - q(tvic RK4, same sampled control): "
                              f"{np.array2string(diff, precision=3)} rad")
                    lines += [f"RMSE against tvic's RK4 plant with the same sampled control: "
                              f"{np.array2string(diff, precision=3)} rad", ""]
            summary[label] = info
        (d / "mujoco.json").write_text(json.dumps(
            {"scenario": sc.name, "integrator": plant.integrator, "timestep": plant.timestep,
             "runs": summary}, indent=2))
        (d / "report.md").write_text("\n".join(lines) + "\n")
        con.print(f"wrote {d}")
        if any(r.status != "ok" for r in results.values()):
            raise typer.Exit(1)
