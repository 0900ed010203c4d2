"""MuJoCo C as the tests' reference for a sampled world: its ray cast (``mj_multiRay``) and one
second of physics with the arm out of the way."""

import math

import mujoco
import numpy as np

from sim import tof
from sim.world import apply_to_model, set_world_qpos


def reference_cast(model, worlds, w, T):
    """mj_multiRay on world w's C model, robot geoms left out (the arm is out of view):
    ``(ranges (H, W), geom ids (H, W))`` from the camera pose ``T``."""
    m = apply_to_model(model, worlds, w)
    obj = model.body("object").id
    robot = [
        i
        for i in range(m.ngeom)
        if m.geom_bodyid[i] not in (0, obj)
        and not m.geom(i).name.startswith(("obstacle", "neighbour"))
    ]
    m.geom_group[robot] = 5
    d = mujoco.MjData(m)
    set_world_qpos(m, d, worlds, w)
    mujoco.mj_forward(m, d)
    rays = tof.pixel_rays() @ T[:3, :3].T
    n = rays.shape[0] * rays.shape[1]
    gid, dist = np.zeros(n, np.int32), np.zeros(n)
    groups = np.array([1, 1, 1, 0, 0, 0], np.uint8)
    pnt = np.ascontiguousarray(T[:3, 3], np.float64)
    vec = np.ascontiguousarray(rays.reshape(-1), np.float64)
    mujoco.mj_multiRay(m, d, pnt, vec, groups, 1, -1, gid, dist, None, n, 1e6)
    return np.where(gid >= 0, dist, np.inf).reshape(rays.shape[:2]), gid.reshape(rays.shape[:2])


def rest(model, worlds, w, steps: int = 240):
    """World w's object's free joint ``(at the start, after steps)`` in MuJoCo C, the arm
    straight up out of the way."""
    apply_to_model(model, worlds, w)
    data = mujoco.MjData(model)
    adr = model.jnt_qposadr[model.joint("object").id]
    data.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
    set_world_qpos(model, data, worlds, w)
    data.ctrl[:7] = data.qpos[:7]
    start = data.qpos[adr : adr + 7].copy()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return start, data.qpos[adr : adr + 7].copy()
