r"""Pictures of the motion: a filmstrip PNG and an animated GIF of the arm for any run.

Two backends, chosen by :func:`pick_backend`:

- ``"mujoco"``: MuJoCo's offscreen renderer (``mujoco.Renderer``; needs a GL backend, e.g.
  ``MUJOCO_GL=egl`` or ``osmesa``) drawing the :class:`tvic.mujoco.MujocoPlant` the run used,
  walls included.
- ``"matplotlib"``: the links drawn from tvic's own forward kinematics
  (:meth:`tvic.models.Planar2R.forward_kinematics`; for URDF arms the joint origins from
  Pinocchio, projected on the x-z plane), with the desired pose as a dashed ghost and the
  walls as lines. Used whenever GL is missing, when ``TVIC_NO_GL=1`` is set, or on request.

>>> from tvic.render import filmstrip, animation           # doctest: +SKIP
>>> filmstrip(result, model, "run.png")                       # doctest: +SKIP
>>> animation(result, model, "run.gif")                       # doctest: +SKIP
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import _validate as V
from .errors import ValidationError

__all__ = ["filmstrip", "animation", "pick_backend", "gl_available", "BACKENDS",
           "link_points"]

BACKENDS = ("auto", "mujoco", "matplotlib")
_GL: dict = {}


def gl_available() -> bool:
    """Whether MuJoCo can render offscreen here (tried once per process on a one-geom
    model; False without MuJoCo, without a GL backend, or with ``TVIC_NO_GL=1``)."""
    if os.environ.get("TVIC_NO_GL", "") not in ("", "0"):
        return False
    if "ok" not in _GL:
        try:
            import mujoco

            m = mujoco.MjModel.from_xml_string(
                '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>')
            r = mujoco.Renderer(m, 16, 16)
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            r.update_scene(d)
            img = r.render()
            r.close()
            _GL["ok"] = img.shape == (16, 16, 3)
        except Exception as exc:  # noqa: BLE001 - any failure means no GL here
            _GL["ok"] = False
            _GL["why"] = f"{type(exc).__name__}: {exc}"
    return _GL["ok"]


def pick_backend(backend: str = "auto", plant=None) -> str:
    """``"mujoco"`` when asked for (or ``"auto"``) with a MuJoCo plant and GL available,
    else ``"matplotlib"``; asking for ``"mujoco"`` without either falls back too (the
    reason is in :func:`gl_available`'s record)."""
    if backend not in BACKENDS:
        raise ValidationError("backend", f"one of {list(BACKENDS)}", backend)
    if backend == "matplotlib" or plant is None:
        return "matplotlib"
    return "mujoco" if gl_available() else "matplotlib"


def link_points(model, q) -> np.ndarray:
    """The arm's polyline in the drawing plane, shape (m, 2) [m]: base, joints, tip.

    The 2R: ``(0, 0)``, elbow, tip from :meth:`~tvic.models.Planar2R.forward_kinematics`.
    A URDF arm: the origins of its joints and of its tool frame in the base frame
    (Pinocchio), projected on the x-z plane."""
    from .models import Planar2R

    if isinstance(model, Planar2R):
        return np.vstack([np.zeros(2), model.forward_kinematics(q)])
    pin_model = getattr(model, "pinocchio_model", None)
    if pin_model is None:
        raise ValidationError("model", "a Planar2R or a URDF (Pinocchio) model", model)
    import pinocchio as pin

    pm = pin_model() if callable(pin_model) else pin_model
    data = pm.createData()
    pin.forwardKinematics(pm, data, np.asarray(q, dtype=float))
    pts = [np.zeros(3)] + [data.oMi[i].translation.copy() for i in range(1, pm.njoints)]
    try:
        tool = getattr(model, "tool_frame")
        tool = tool() if callable(tool) else tool
        if tool:
            pts.append(model.frame_pose(tool, q)[1] if isinstance(model.frame_pose(tool, q),
                                                                  tuple) else pts[-1])
    except Exception:  # noqa: BLE001 - no tool frame: the last joint ends the line
        pass
    P = np.array(pts)
    return P[:, [0, 2]]


def _frames(result, n_frames: int) -> np.ndarray:
    n = result.signals["t"].shape[0]
    n_frames = V.positive_int("frames", n_frames)
    return np.unique(np.linspace(0, n - 1, min(n_frames, n)).round().astype(int))


def _mpl_frame(ax, model, q, qd, walls, lim, title):
    P = link_points(model, q)
    if qd is not None:
        Pd = link_points(model, qd)
        ax.plot(Pd[:, 0], Pd[:, 1], "--", color="0.6", lw=1.5)
    ax.plot(P[:, 0], P[:, 1], "-o", color="tab:blue", lw=3, ms=5)
    ax.plot(P[-1, 0], P[-1, 1], "o", color="tab:red", ms=6)
    for w in walls or ():
        tvec = np.array([-w.normal[1], w.normal[0]])
        a, b = w.point[:2] - 2 * tvec, w.point[:2] + 2 * tvec
        ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:brown", lw=3)
        ax.fill([a[0], b[0], b[0] - 0.05 * w.normal[0], a[0] - 0.05 * w.normal[0]],
                [a[1], b[1], b[1] - 0.05 * w.normal[1], a[1] - 0.05 * w.normal[1]],
                color="tab:brown", alpha=0.3)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def _reach(model, Q) -> float:
    pts = np.vstack([link_points(model, q) for q in Q[:: max(1, len(Q) // 50)]])
    return float(np.max(np.abs(pts))) * 1.15 + 0.05


def _walls_of(result, plant):
    return getattr(plant, "walls", ()) if plant is not None else ()


def _mj_images(result, plant, idx, size=(320, 240)):
    import mujoco

    m = plant.mj_model
    d = mujoco.MjData(m)
    r = mujoco.Renderer(m, size[1], size[0])
    imgs = []
    t = result.signals["t"]
    try:
        for k in idx:
            d.qpos[:] = result.signals["q"][k]
            for i, w in enumerate(plant.walls):
                mid = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY,
                                                            f"wall{i}")])
                d.mocap_pos[mid] = w.center if t[k] > w.t_on or w.t_on == 0 else \
                    w.center + np.array([0, 0, 100.0])
            mujoco.mj_forward(m, d)
            cam = "top" if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top") >= 0 else -1
            r.update_scene(d, camera=cam)
            imgs.append(_caption(r.render().copy(), f"t = {t[k]:.2f} s"))
    finally:
        r.close()
    return imgs


def _caption(img, text):
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    ImageDraw.Draw(im).text((6, 4), text, fill=(0, 0, 0))
    return np.asarray(im)


def _mpl_images(result, model, idx, walls, size=(320, 240)):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    s = result.signals
    lim = _reach(model, s["q"])
    imgs = []
    fig, ax = plt.subplots(figsize=(size[0] / 80, size[1] / 80), dpi=80)
    try:
        for k in idx:
            ax.clear()
            _mpl_frame(ax, model, s["q"][k], s["q_d"][k] if "q_d" in s else None, walls, lim,
                       f"t = {s['t'][k]:.2f} s")
            fig.canvas.draw()
            imgs.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    finally:
        plt.close(fig)
    return imgs


def _images(result, model, idx, backend, plant):
    if backend == "mujoco":
        return _mj_images(result, plant, idx)
    return _mpl_images(result, model, idx, _walls_of(result, plant))


def filmstrip(result, model, path, *, frames: int = 8, backend: str = "auto",
              plant=None) -> dict:
    """Write a filmstrip PNG of the run: ``frames`` poses at evenly spaced samples.

    Parameters
    ----------
    result : SimulationResult
    model : ManipulatorModel
        The arm (forward kinematics of the matplotlib backend).
    path : str or Path
        The PNG to write.
    frames : int
    backend : {"auto", "mujoco", "matplotlib"}
    plant : tvic.mujoco.MujocoPlant, optional
        The MuJoCo plant of the run (needed by the MuJoCo backend, and to draw its walls).

    Returns
    -------
    dict
        ``{"path", "backend", "frames"}``.
    """
    from PIL import Image

    be = pick_backend(backend, plant)
    idx = _frames(result, frames)
    imgs = _images(result, model, idx, be, plant)
    h = max(i.shape[0] for i in imgs)
    strip = np.concatenate([np.pad(i, ((0, h - i.shape[0]), (0, 0), (0, 0)),
                                   constant_values=255) for i in imgs], axis=1)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(strip.astype(np.uint8)).save(p)
    return {"path": str(p), "backend": be, "frames": len(imgs)}


def animation(result, model, path, *, frames: int = 60, fps: float = 15.0,
              backend: str = "auto", plant=None) -> dict:
    """Write an animated GIF of the run (``frames`` evenly spaced samples at ``fps``).
    Parameters as :func:`filmstrip`; returns ``{"path", "backend", "frames"}``."""
    from PIL import Image

    fps = V.scalar("fps", fps, positive=True)
    be = pick_backend(backend, plant)
    idx = _frames(result, frames)
    imgs = [Image.fromarray(i.astype(np.uint8)) for i in _images(result, model, idx, be, plant)]
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    imgs[0].save(p, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return {"path": str(p), "backend": be, "frames": len(imgs)}
