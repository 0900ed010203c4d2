"""One grasp executed in MJX and kept for playing back: the world a perceived scene stands for,
the execution with its traces, and every drawn geom's pose at each frame.

    pb = sim.playback.execute_scene(scene)       # scene: world frame, table at sim.world.TABLE_Z
    pb.duration, pb.success, pb.frame(2.5)       # geom poses 2.5 s into the execution
    pb.finger_torque, pb.threshold               # per-finger filtered torque (the sensing) and N m

The simulated world is built from what the planner believes (:func:`world_from_scene`): the
target becomes a solid of its Gaussian's size standing on the table (a cylinder when its footprint
is round, a box otherwise), each obstacle an immovable cylinder. The execution is
:class:`sim.episode.Executor`'s (``record=True``); frames are computed on the host by MuJoCo C's
kinematics from the recorded joint positions. The wait at the grasp pose until the attempts' time is
up is cut from the timeline; ``cut_s`` says how much.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import jax
import mujoco
import numpy as np

import gaussgrasp as gg

from .clips import shown_steps
from .config import executor_for
from .episode import PHASE_NAMES, EpisodeConfig, EpisodeParams
from .objects import ObjectSpec
from .world import (
    PARKED_X,
    TABLE_Z,
    WorldOptions,
    Worlds,
    apply_to_model,
    place_obstacle,
    sample_worlds,
    with_layout,
)

__all__ = [
    "Playback",
    "world_from_scene",
    "execute_scene",
    "obstacle_slots",
    "target_solid",
    "trust_caveats",
    "DENSITY",
]

DENSITY = 400.0
"""kg/m^3 of the solid that stands for a perceived target (its mass is clipped to 0.05-1 kg)."""


def target_solid(target: gg.Gaussian, table_z: float) -> tuple[ObjectSpec, float]:
    """The solid that stands for a target Gaussian in the simulation (uniform density: a box of
    std = size / sqrt(12), or, for a round footprint, a cylinder of its 2-sigma diameter, upright
    on the table) and its yaw."""
    c = np.asarray(target.cov, np.float64)
    m = np.asarray(target.mean, np.float64)
    val, vec = np.linalg.eigh(c[:2, :2])
    s_minor, s_major = np.sqrt(np.maximum(val, 1e-8))
    yaw = math.atan2(vec[1, 1], vec[0, 1])
    height = float(np.clip(m[2] - table_z + math.sqrt(3.0 * max(c[2, 2], 0.0)), 0.03, 0.35))
    if s_minor / s_major > 0.8:  # a round footprint: r = 2 std
        d = float(np.clip(2.0 * (s_minor + s_major), 0.02, 0.3))
        volume = math.pi * d * d / 4 * height
        spec = ObjectSpec.cylinder(d, height, float(np.clip(DENSITY * volume, 0.05, 1.0)))
        return dataclasses.replace(spec, name="perceived target"), 0.0
    w = float(np.clip(math.sqrt(12.0) * s_major, 0.02, 0.3))
    dp = float(np.clip(math.sqrt(12.0) * s_minor, 0.02, 0.3))
    spec = ObjectSpec.box(w, dp, height, float(np.clip(DENSITY * w * dp * height, 0.05, 1.0)))
    return dataclasses.replace(spec, name="perceived target"), yaw


HAND_OPENING = 0.13
"""Metres: the simulated hand's fingertips open this far (``gg.HandModel.default``)."""


def trust_caveats(scene: gg.Scene, alpha: float) -> list[str]:
    """Why an execution of ``scene`` (world frame, table at ``TABLE_Z``) with a grasp of
    steepness ``alpha`` (radians) says little about the real object, in words: a target solid
    nearly as wide as the hand opens (a Gaussian widened by a handle or a merged neighbour:
    a real mug 8 cm across perceived with its handle stands as a 12 cm cylinder), or a grasp
    planned for an inclined Gaussian (the solid stands upright). Empty when neither holds."""
    spec, _ = target_solid(scene.target, TABLE_Z)
    out = []
    width = min(spec.size_m[:2])
    if width > HAND_OPENING - 0.02:
        out.append(
            f"the simulated target is a {spec.shape} {100 * width:.0f} cm across (its Gaussian's "
            f"size), nearly the hand's {100 * HAND_OPENING:.0f} cm opening: a handle or a "
            "neighbour merged into its cluster widens it"
        )
    a = math.degrees(alpha)
    if 1.0 < a < 89.0:
        out.append(
            f"the grasp approaches at {a:.0f} degrees, planned for an inclined Gaussian, while "
            "the simulated solid stands upright"
        )
    return out


def obstacle_slots(scene: gg.Scene) -> int:
    """Obstacle geoms of the model an execution of ``scene`` uses: its obstacles, at least 3
    (each count is its own compiled program)."""
    return max(3, int(np.asarray(scene.obstacle_mask).sum()))


def _check_scene(scene: gg.Scene) -> None:
    if abs(float(scene.table_z) - TABLE_Z) > 1e-6:
        raise ValueError(f"the scene's table must be at z = {TABLE_Z} (sim.world.TABLE_Z)")
    for name, arr in (("target mean", scene.target.mean), ("target cov", scene.target.cov)):
        if not np.all(np.isfinite(np.asarray(arr))):
            raise ValueError(f"the scene's {name} is not finite")


def world_from_scene(model: mujoco.MjModel, scene: gg.Scene, seed: int = 0) -> Worlds:
    """A batch of one world that stands for ``scene`` (world frame, the table at ``TABLE_Z``):
    the target as a free solid of its Gaussian's size (:func:`_target_spec`), each of the scene's
    obstacles as an immovable cylinder (radius 2 std, from the table up to its 2-sigma top). The
    planner is told ``scene`` itself. ``model`` must have at least as many obstacle geoms as the
    scene has obstacles (``sim.models.arm_hand_model(num_obstacles=...)``)."""
    _check_scene(scene)
    K = 0
    while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{K}") >= 0:
        K += 1
    return _world(model, scene, K, *target_solid(scene.target, TABLE_Z), seed)


def _world(model, scene: gg.Scene, K: int, spec: ObjectSpec, yaw: float, seed: int) -> Worlds:
    """:func:`world_from_scene` for a checked scene, the model's obstacle count ``K`` and the
    target's solid."""
    mask = np.asarray(scene.obstacle_mask)
    means = np.asarray(scene.obstacles.mean, np.float64)[mask]
    covs = np.asarray(scene.obstacles.cov, np.float64)[mask]
    if len(means) > K:
        raise ValueError(f"the scene has {len(means)} obstacles; the model has {K} obstacle geoms")
    opts = WorldOptions(num_obstacles=K, p_hidden=0.0, max_visible=0, perception="exact")
    w = sample_worlds(model, [spec], np.zeros(1, int), np.random.default_rng(seed), opts)
    m = np.asarray(scene.target.mean, np.float64)
    obj_q = np.array(w.object_qpos, np.float64)
    obj_q[0, :3] = [m[0], m[1], TABLE_Z + spec.size_m[2] / 2 + 0.0005]
    obj_q[0, 3:] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    size = np.array(w.geom_size, np.float64)
    rbound = np.array(w.geom_rbound, np.float64)
    mocap = np.array(w.mocap_pos, np.float64)
    for k in range(len(means)):  # the others stay parked (sample_worlds)
        r = float(np.clip(2.0 * math.sqrt(0.5 * (covs[k, 0, 0] + covs[k, 1, 1])), 0.01, 0.1))
        top = means[k, 2] + 2.0 * math.sqrt(max(covs[k, 2, 2], 0.0))
        h = float(np.clip(top - TABLE_Z, 0.02, 0.4))
        gid = model.geom(f"obstacle{k}").id
        place_obstacle(mocap[0], size[0], rbound[0], gid, k, means[k], r, h)
    return with_layout(w, obj_q, mocap, size, rbound, jax.tree.map(lambda a: a[None], scene))


def _geom_mesh(model: mujoco.MjModel, g: int):
    import trimesh

    t, s = model.geom_type[g], model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * s)
    elif t == mujoco.mjtGeom.mjGEOM_PLANE:
        mesh = trimesh.creation.box(extents=(2 * s[0], 2 * s[1], 0.004))
        mesh.apply_translation((0, 0, -0.002))
    elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=32)
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[16, 16])
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=s[0])
    elif t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        mesh = trimesh.Trimesh(model.mesh_vert[va : va + vn], model.mesh_face[fa : fa + fn])
    else:
        return None
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


@dataclasses.dataclass
class Playback:
    """A recorded execution. Poses are in the simulation's world frame."""

    time: np.ndarray
    """``(F,)`` seconds on the timeline at each frame."""
    geom_names: list[str]
    meshes: list[tuple[np.ndarray, np.ndarray]]
    """Each drawn geom's (vertices, faces) in its own frame."""
    colours: np.ndarray
    """``(G, 3)`` uint8."""
    geom_pos: np.ndarray
    """``(F, G, 3)``."""
    geom_wxyz: np.ndarray
    """``(F, G, 4)``."""
    step_time: np.ndarray
    """``(S,)`` seconds on the timeline at each simulation step."""
    finger_torque: np.ndarray
    """``(S, finger)``: each finger's sensed number (N m, ``Gripper.per_finger``): thumb,
    finger1, finger2's larger |filtered torque| of their joints; or the two jaws'."""
    phase: np.ndarray
    """``(S,)`` indices into :data:`sim.episode.PHASE_NAMES`."""
    threshold: float
    sensing_phases: tuple[str, ...]
    success: bool
    attempts: int
    collisions: int
    lifted_m: float
    grasp_position: np.ndarray
    """``(attempts, 3)``: the palm position of each attempt's grasp."""
    grasp_rotation: np.ndarray
    contact_points: np.ndarray
    """``(attempts, 3)``: where each attempt's collision was felt (NaN: none)."""
    cut_s: float
    """Seconds of waiting at the grasp pose (until the attempts' time is up) cut from the timeline."""
    final_start_s: float
    """When the pinch starts on the timeline (then the lift and the hold)."""
    object_geom: int
    """Index into ``geom_names`` of the target solid."""

    @property
    def duration(self) -> float:
        return float(self.time[-1]) if len(self.time) else 0.0

    def frame_index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.time, t, side="right") - 1, 0, len(self.time) - 1))

    def frame(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(pos (G, 3), wxyz (G, 4))`` of the frame at or before ``t`` seconds."""
        i = self.frame_index(t)
        return self.geom_pos[i], self.geom_wxyz[i]

    def phase_at(self, t: float) -> str:
        """The execution's phase at ``t`` seconds: one of :data:`sim.episode.PHASE_NAMES`, or 'pinch,
        lift, hold' after the attempts."""
        if t >= self.final_start_s:
            return "pinch, lift, hold"
        i = int(np.clip(np.searchsorted(self.step_time, t), 0, len(self.step_time) - 1))
        return PHASE_NAMES[int(self.phase[i])]


def execute_scene(
    scene: gg.Scene,
    *,
    seed: int = 0,
    fps: float = 30.0,
    config: EpisodeConfig | None = None,
    params: EpisodeParams | None = None,
) -> Playback:
    """Execute the grasp of ``scene``'s target in MJX (plan, approach with torque sensing,
    re-plans, pinch, lift, hold) in the world :func:`world_from_scene` builds, and keep it for
    playback at ``fps`` frames a second. The first call for a new obstacle count compiles the
    execution program (minutes on a small CPU; cached in the process)."""
    if not fps > 0:
        raise ValueError(f"fps must be positive; got {fps}")
    cfg = dataclasses.replace(config or EpisodeConfig(), record=True)
    params = params or EpisodeParams()
    _check_scene(scene)
    spec, yaw = target_solid(scene.target, TABLE_Z)
    K = obstacle_slots(scene)
    ex = executor_for(spec, cfg, "auto", K)
    worlds = _world(ex.model, scene, K, spec, yaw, seed)
    out = jax.device_get(ex(worlds, params, jax.random.key(seed)))
    tr = out.traces
    dt = ex.dt
    n_att = ex.attempt_steps()
    used = int(out.attempts[0])
    keep = shown_steps(np.asarray(tr["phase"][0]), np.asarray(tr["qpos"][0]), n_att)
    qpos = np.asarray(tr["qpos"][0])[keep]
    filt = np.asarray(tr["filtered_torque"][0])[keep]
    phase = np.asarray(tr["phase"][0])[keep]
    step_time = dt * np.arange(1, len(qpos) + 1)
    # frames: MuJoCo C's kinematics of the recorded joints
    mc = apply_to_model(copy.copy(ex.model), worlds, 0)
    d = mujoco.MjData(mc)
    d.mocap_pos[:] = np.asarray(worlds.mocap_pos[0])
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, len(qpos), stride)
    if idx[-1] != len(qpos) - 1:
        idx = np.append(idx, len(qpos) - 1)
    obj_geoms = [mc.geom(n).id for n in ("object_box", "object_cyl")]
    target_geom = obj_geoms[0] if spec.shape == "box" else obj_geoms[1]
    drawn = []
    for g in range(mc.ngeom):
        if g in obj_geoms and g != target_geom:
            continue  # the shrunken twin inside the target
        b = mc.geom_bodyid[g]
        if mc.body_mocapid[b] >= 0 and d.mocap_pos[mc.body_mocapid[b], 0] >= PARKED_X:
            continue  # an unused obstacle
        drawn.append(g)
    pos = np.zeros((len(idx), len(drawn), 3), np.float32)
    wxyz = np.zeros((len(idx), len(drawn), 4), np.float32)
    quat = np.zeros(4)
    for f, s in enumerate(idx):
        d.qpos[:] = qpos[s]
        mujoco.mj_kinematics(mc, d)
        pos[f] = d.geom_xpos[drawn]
        for j, g in enumerate(drawn):
            mujoco.mju_mat2Quat(quat, d.geom_xmat[g])
            wxyz[f, j] = quat
    meshes = [_geom_mesh(mc, g) for g in drawn]
    return Playback(
        time=step_time[idx],
        geom_names=[mc.geom(g).name or f"geom{g}" for g in drawn],
        meshes=meshes,
        colours=(np.clip(mc.geom_rgba[drawn, :3], 0, 1) * 255).astype(np.uint8),
        geom_pos=pos,
        geom_wxyz=wxyz,
        step_time=step_time,
        finger_torque=np.asarray(ex.rig.gripper.per_finger(filt)),
        phase=phase,
        threshold=float(params.sensing.torque_threshold),
        sensing_phases=("via", "pre-grasp", "approach"),
        success=bool(out.success[0]),
        attempts=used,
        collisions=int(out.collisions[0]),
        lifted_m=float(out.object_height[0]),
        grasp_position=np.asarray(out.grasp_position[0])[:used],
        grasp_rotation=np.asarray(out.grasp_rotation[0])[:used],
        contact_points=np.asarray(out.contact_points[0])[:used],
        cut_s=float((~keep).sum() * dt),
        final_start_s=float(keep[:n_att].sum() * dt),
        object_geom=drawn.index(target_geom),
    )
