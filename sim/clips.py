"""Rendered clips of executions: MuJoCo's offscreen renderer draws a recorded execution's joints
frame by frame, and Pillow writes them as an animated GIF.

On a machine without a display MuJoCo renders through EGL or OSMesa: ``MUJOCO_GL=egl`` (or
``osmesa``) must be set before MuJoCo is imported; ``sim`` sets ``egl`` where ``DISPLAY`` is unset
and ``MUJOCO_GL`` is not given. Debian's ``libegl1`` and ``libgl1-mesa-dri`` provide EGL without a
GPU (``.ci/run`` installs them).
"""

from __future__ import annotations

import copy
from pathlib import Path

import mujoco
import numpy as np

from .episode import Phase
from .world import Worlds, apply_to_model

__all__ = ["shown_steps", "render_clip"]


def shown_steps(phase: np.ndarray, qpos: np.ndarray, attempt_steps: int) -> np.ndarray:
    """Which recorded steps of one world a viewer shows: all but the wait at the grasp pose
    before the pinch, and the pause after attempts that ended early (their state repeated
    until the attempts' time is up). ``phase (S,)``, ``qpos (S, nq)``: the world's traces."""
    keep = np.ones(len(qpos), bool)
    n_att = int(attempt_steps)
    ready = np.flatnonzero(np.asarray(phase)[:n_att] == Phase.READY)
    if len(ready):  # the hand waits at the grasp pose until the pinch
        keep[ready[0] + 1 : n_att] = False
    q_att = np.asarray(qpos)[:n_att]
    moved = np.flatnonzero(np.any(q_att != q_att[-1], axis=1))
    keep[(moved[-1] + 2 if len(moved) else 1) : n_att] = False
    return keep


def render_clip(
    model: mujoco.MjModel,
    worlds: Worlds,
    w: int,
    qpos: np.ndarray,
    dt: float,
    path: Path,
    *,
    speed: float = 2.0,
    fps: float = 10.0,
    size: tuple[int, int] = (320, 240),
    title: str | None = None,
) -> Path:
    """Render world ``w`` of ``worlds`` (built for ``model``) through the joints ``qpos (S, nq)``
    (one row per ``dt`` seconds) as a GIF at ``path``: ``speed`` times real time, ``fps``
    frames a second, ``size`` (width, height) pixels, the camera looking at the object from
    the front and the side. Raises ``RuntimeError`` naming ``MUJOCO_GL`` where MuJoCo has no
    OpenGL context."""
    from PIL import Image, ImageDraw

    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq or len(qpos) == 0:
        raise ValueError(f"qpos must be (steps, {model.nq}); got {qpos.shape}")
    if not (speed > 0 and fps > 0 and dt > 0):
        raise ValueError(f"speed, fps and dt must be positive; got {speed}, {fps}, {dt}")
    mc = apply_to_model(copy.copy(model), worlds, w)
    d = mujoco.MjData(mc)
    d.mocap_pos[:] = np.asarray(worlds.mocap_pos[w])
    try:
        renderer = mujoco.Renderer(mc, height=size[1], width=size[0])
    except Exception as e:  # MuJoCo raises FatalError / RuntimeError without a GL context
        raise RuntimeError(
            f"MuJoCo cannot render here ({e}): set MUJOCO_GL=egl (or osmesa) before MuJoCo is "
            "imported, with Debian's libegl1 and libgl1-mesa-dri installed"
        ) from e
    cam = mujoco.MjvCamera()
    adr = mc.jnt_qposadr[mc.joint("object").id]
    cam.lookat[:] = qpos[0, adr : adr + 3] + [0.0, 0.0, 0.05]
    cam.distance, cam.azimuth, cam.elevation = 0.95, 235.0, -22.0
    stride = max(1, int(round(speed / (fps * dt))))
    idx = np.arange(0, len(qpos), stride)
    if idx[-1] != len(qpos) - 1:
        idx = np.append(idx, len(qpos) - 1)
    frames = []
    try:
        for s in idx:
            d.qpos[:] = qpos[s]
            mujoco.mj_forward(mc, d)
            renderer.update_scene(d, camera=cam)
            img = Image.fromarray(renderer.render())
            if title:
                ImageDraw.Draw(img).text((6, 4), f"{title}  {s * dt:4.1f} s", fill=(255, 255, 255))
            frames.append(img.convert("P", palette=Image.Palette.ADAPTIVE, colors=128))
    finally:
        renderer.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return path
