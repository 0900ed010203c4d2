"""Randomized worlds, on the host: where the object and the obstacles stand, their sizes, masses
and friction (as per-world MJX model fields), and what the planner is told about them. The object
is its parts in the model's part slots (sizes, poses, principal axes per world:
``sim.models.ObjectSlots``) or, a mesh object, its hull's collision data and triangles
(``sim.meshes``).

The planner's input, without the simulated camera, is each object's true Gaussian degraded by a
model of a single front view (:func:`front_view_estimate`):

1. calibration: the whole estimate is rotated about the camera by a random 1-2 degree rotation
   (the paper's camera-to-arm calibration error);
2. a ToF camera sees only the faces toward it: the mean moves toward the camera by a random 60-100%
   of the object's half depth along the horizontal view ray, and the variance along that ray shrinks
   to a random 10-30% of the true one (with its correlations removed);
3. range noise: 3 mm (one sigma) on every coordinate of the mean.

Obstacles: up to ``num_obstacles`` static cylinders. With probability ``p_hidden`` one of them
stands right behind the target, seen from the camera, and is occluded (absent from the planner's
scene): the fingers meet it unexpectedly, as in the paper's experiments. The others are visible
and estimated as above. None stands within ``home_clearance`` of the arm and hand at home.
Obstacles are mocap bodies: they do not move when touched.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import zlib

import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Bool, Float

import gaussgrasp as gg
from gaussgrasp.types import pytree_dataclass

from . import control
from .meshes import MESH_FACES, convex_arrays, hull_triangles
from .models import slot_name
from .objects import ObjectSpec
from .parts import PART_KINDS, Part, quat_matrix

__all__ = [
    "WorldOptions",
    "Worlds",
    "sample_worlds",
    "front_view_estimate",
    "apply_to_model",
    "CAMERA_POS",
    "HomeClearance",
    "home_qpos",
]

CAMERA_POS = np.array([0.0, -0.95, 1.55])
"""The ToF camera on the robot's head, world frame, metres (behind and above the arm's base)."""
TABLE_Z = 0.75


@dataclasses.dataclass(frozen=True)
class WorldOptions:
    """How trials are randomized (see the module docstring)."""

    num_obstacles: int = 3
    p_hidden: float = 0.5
    """Probability of an occluded obstacle right behind the target."""
    max_visible: int = 1
    """Visible obstacles: 0..max_visible, uniformly."""
    perception: str = "front_view"
    """'tof' (the simulated SR4000 and ``perceive_frames``, :mod:`sim.camera`; the closed loop:
    ``sample_worlds`` then leaves the front-view estimate in ``scene`` until
    ``sim.camera.perceive_worlds`` replaces it, as ``run_trials`` does), 'front_view' (the
    degradation model) or 'exact' (the true Gaussians, for ablations)."""
    calibration_deg: tuple[float, float] = (1.0, 2.0)
    mean_noise: float = 0.003
    depth_shift: tuple[float, float] = (0.6, 1.0)
    depth_variance: tuple[float, float] = (0.1, 0.3)
    friction_scale: tuple[float, float] = (0.85, 1.15)
    region_x: tuple[float, float] = (-0.10, 0.10)
    region_y: tuple[float, float] = (0.02, 0.12)
    home_clearance: float = 0.01
    """Obstacles stand at least this far (metres) from the arm and hand in their home pose (where
    each trial starts: the arm is parked there before the camera looks); a draw closer than that
    is drawn again (:class:`HomeClearance`). Negative: no check (the obstacle may stand in the
    resting hand, as in the worlds before 2026-12-17: about 2 in 100)."""

    def __post_init__(self):
        if not math.isfinite(self.home_clearance):
            raise ValueError(f"home_clearance must be finite; got {self.home_clearance}")
        if self.perception not in ("tof", "front_view", "exact"):
            raise ValueError(
                f"perception must be 'tof', 'front_view' or 'exact'; got {self.perception!r}"
            )
        if not 0 <= self.p_hidden <= 1:
            raise ValueError(f"p_hidden must be in [0, 1]; got {self.p_hidden}")
        if self.num_obstacles < 1 or self.max_visible + 1 > self.num_obstacles:
            raise ValueError("num_obstacles must be at least max_visible + 1 (one hidden slot)")


@pytree_dataclass
class Worlds:
    """A batch of randomized worlds (leading axis: world)."""

    geom_size: Float[Array, "world geom 3"]
    geom_pos: Float[Array, "world geom 3"]
    """The object's part slots sit at its parts' poses (its frame); every other geom as built."""
    geom_quat: Float[Array, "world geom 4"]
    geom_rbound: Float[Array, "world geom"]
    geom_friction: Float[Array, "world geom 3"]
    body_mass: Float[Array, "world body"]
    body_inertia: Float[Array, "world body 3"]
    body_iquat: Float[Array, "world body 4"]
    """The object's principal axes of inertia (a compound's are turned)."""
    body_invweight0: Float[Array, "world body 2"]
    dof_invweight0: Float[Array, "world dof"]
    """MuJoCo's constraint scaling, recomputed (``mj_setConst``) for each object's mass."""
    object_qpos: Float[Array, "world 7"]
    """The object's free joint: centre (metres, world) and quaternion (w, x, y, z)."""
    mocap_pos: Float[Array, "world obstacle 3"]
    hidden: Bool[Array, "world obstacle"]
    """Obstacles present in the world but not in the planner's scene."""
    scene: gg.Scene
    """What the planner is told (world frame, table at TABLE_Z)."""
    true_scene: gg.Scene
    """The exact Gaussians of the target and every present obstacle."""
    object_index: Array
    """Index of the world's object in the list given to ``sample_worlds``."""
    object_triangles: Float[Array, "world triangle 3 3"]
    """A mesh object's hull triangles in its frame, padded (``sim.meshes``; none for parts)."""
    mesh_convex: tuple | None = None
    """A mesh object's MJX collision data (``sim.meshes.convex_arrays``, each with a world axis),
    which replaces the model's in each world; None for a model of part slots."""


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_rotation(rng, angle_deg: tuple[float, float]) -> np.ndarray:
    """A rotation about a random axis by an angle drawn uniformly from ``angle_deg`` (degrees):
    the camera calibration error."""
    axis = _unit(rng.normal(size=3))
    ang = math.radians(rng.uniform(*angle_deg))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def front_view_estimate(
    mean: np.ndarray,
    cov: np.ndarray,
    rng: np.random.Generator,
    opts: WorldOptions,
    R_cal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One object's Gaussian as a single front view with calibration error reports it."""
    if opts.perception == "exact":
        return mean, cov
    m = CAMERA_POS + R_cal @ (mean - CAMERA_POS)
    c = R_cal @ cov @ R_cal.T
    u = m - CAMERA_POS
    u[2] = 0.0
    u = _unit(u)
    var_u = float(u @ c @ u)
    half_depth = math.sqrt(3.0 * var_u)
    m = m - rng.uniform(*opts.depth_shift) * half_depth * u
    P = np.eye(3) - np.outer(u, u)
    c = P @ c @ P + rng.uniform(*opts.depth_variance) * var_u * np.outer(u, u)
    m = m + rng.normal(scale=opts.mean_noise, size=3)
    return m, c


def posed_covariance(spec: ObjectSpec, quat) -> np.ndarray:
    """The covariance of ``spec``'s solid turned by the unit quaternion ``quat`` (w, x, y, z; the
    rotation matrix from MuJoCo's ``mju_quat2Mat``)."""
    R = quat_matrix(quat)
    return R @ spec.covariance(0.0) @ R.T


PARKED_X = 5.0
"""Unused obstacles are parked at x >= this (metres): out of reach, out of view, not drawn."""


def obstacle_geoms(model: mujoco.MjModel, k: int) -> tuple[int, int]:
    """Obstacle ``k``'s geom ids: its cylinder and its solid capsule (-1 when the model has none:
    ``arm_hand_model(object_hits_obstacles=True)`` adds them)."""
    solid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{k}_solid")
    return model.geom(f"obstacle{k}").id, int(solid)


def place_obstacle(mocap_pos, geom_size, geom_rbound, gid, k: int, xy, radius, height):
    """Obstacle ``k`` (its geoms ``gid``: :func:`obstacle_geoms`, or the cylinder's id) as a
    cylinder of ``radius`` and ``height`` standing on the table at ``xy``; writes one world's
    ``mocap_pos (K, 3)``, ``geom_size``, ``geom_rbound``. Its solid capsule (if any) fills the
    cylinder's height (its half-length ``height / 2 - radius``, at least 1 mm)."""
    cyl, solid = (gid, -1) if np.ndim(gid) == 0 else gid
    mocap_pos[k] = [xy[0], xy[1], TABLE_Z + height / 2]
    geom_size[cyl] = [radius, height / 2, 0.0]
    geom_rbound[cyl] = math.sqrt(radius * radius + height * height / 4)
    if solid >= 0:
        half = max(height / 2 - radius, 0.001)
        geom_size[solid] = [radius, half, 0.0]
        geom_rbound[solid] = radius + half


def park_obstacle(mocap_pos, geom_size, geom_rbound, gid, k: int) -> None:
    """Obstacle ``k`` unused: shrunk and parked at ``x = PARKED_X + k`` (one world's arrays)."""
    cyl, solid = (gid, -1) if np.ndim(gid) == 0 else gid
    mocap_pos[k] = [PARKED_X + k, 5.0, TABLE_Z + 0.1]
    geom_size[cyl] = [0.01, 0.01, 0.0]
    geom_rbound[cyl] = 0.015
    if solid >= 0:
        geom_size[solid] = [0.005, 0.001, 0.0]
        geom_rbound[solid] = 0.006


def with_layout(
    worlds: Worlds, object_qpos, mocap_pos, geom_size, geom_rbound, true_scene: gg.Scene
) -> Worlds:
    """``worlds`` with the objects and obstacles moved (host arrays, one row per world) and
    ``true_scene`` as both what is true and what the planner is told (the camera's perception
    replaces ``scene`` where the loop is closed)."""
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return dataclasses.replace(
        worlds,
        object_qpos=f32(object_qpos),
        mocap_pos=f32(mocap_pos),
        geom_size=f32(geom_size),
        geom_rbound=f32(geom_rbound),
        true_scene=true_scene,
        scene=true_scene,
    )


def _place(rng, centre, r_target, r_obs, direction_range, gap, others, free=None):
    """A position for an obstacle of radius r_obs around the target, clear of ``others`` (and
    where ``free(xy)``, if given, says so)."""
    for _ in range(50):
        ang = rng.uniform(*direction_range)
        dist = r_target + r_obs + rng.uniform(*gap)
        p = centre[:2] + dist * np.array([math.cos(ang), math.sin(ang)])
        if all(np.linalg.norm(p - q) > r_obs + rq + 0.01 for q, rq in others) and (
            free is None or free(p)
        ):
            return p
    return None


def home_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The arm's 7 home joints (:func:`sim.control.start_configurations`' first: where every
    trial starts)."""
    return control.start_configurations(control.ArmKinematics.from_model(model))[0]


class HomeClearance:
    """Is a standing cylinder at least ``clearance`` from the arm and hand at home? MuJoCo C's
    exact geom distance (``mj_geomDistance``) between obstacle 0's cylinder, moved and sized to
    the candidate, and every geom of the arm's and hand's bodies that obstacles collide with, the
    joints at :func:`home_qpos`. On a copy of ``model`` (which is left as it is)."""

    def __init__(self, model: mujoco.MjModel, clearance: float):
        self.m = copy.copy(model)
        self.d = mujoco.MjData(self.m)
        self.d.qpos[:7] = home_qpos(model)
        self.clearance = float(clearance)
        self.cyl = g = obstacle_geoms(model, 0)[0]
        first_object = model.body("object").id
        ct, ca = model.geom_contype, model.geom_conaffinity
        self.robot = [  # those the obstacles collide with (the simulated arm's links do not)
            r
            for r in range(model.ngeom)
            if 0 < model.geom_bodyid[r] < first_object and (ct[r] & ca[g] or ct[g] & ca[r])
        ]

    def __call__(self, xy, radius: float, height: float) -> bool:
        m, d, g = self.m, self.d, self.cyl
        d.mocap_pos[0] = [xy[0], xy[1], TABLE_Z + height / 2]
        m.geom_size[g] = [radius, height / 2, 0.0]
        m.geom_rbound[g] = math.sqrt(radius * radius + height * height / 4)
        m.geom_aabb[g] = [0, 0, 0, radius, radius, height / 2]
        mujoco.mj_kinematics(m, d)
        c = self.clearance
        return all(mujoco.mj_geomDistance(m, d, g, r, c, None) >= c for r in self.robot)


def object_slot_ids(model: mujoco.MjModel) -> dict[str, list[int]]:
    """The object's part slots' geom ids by kind (``sim.models.ObjectSlots``: 'object_box',
    'object_box1', ...); ``{}`` for a mesh object's model."""
    out: dict[str, list[int]] = {}
    for kind in PART_KINDS:
        ids = []
        while (
            g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, slot_name(kind, len(ids)))
        ) >= 0:
            ids.append(int(g))
        out[kind] = ids
    return out if any(out.values()) else {}


def _check_obstacles(model: mujoco.MjModel, K: int) -> None:
    """A model with fewer than ``K`` obstacle geoms is an error."""
    have = sum(
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{k}") >= 0 for k in range(K)
    )
    if have < K:
        raise ValueError(
            f"WorldOptions.num_obstacles={K} but the model has {have} obstacle geoms: "
            f"build it with arm_hand_model(num_obstacles={K})"
        )


def _rbound(part: Part) -> float:
    s = part.size
    if part.kind == "box":
        return float(np.linalg.norm(s))
    if part.kind == "sphere":
        return float(s[0])
    if part.kind == "capsule":
        return float(s[0] + s[1])
    return float(math.hypot(s[0], s[1]))


def size_object(spec: ObjectSpec, slots: dict[str, list[int]], size, pos, quat, rbound) -> None:
    """One world's object slots (``size``, ``pos``, ``quat``, ``rbound``: that world's rows)
    sized and placed as ``spec``'s parts; the unused ones shrunk to 1 mm at the first part's
    centre (inside it). A spec with more parts of a kind than the model has slots is an error."""
    parts = spec.body_parts()
    counts = spec.slot_counts()
    short = {k: n for k, n in counts.items() if n > len(slots.get(k, []))}
    if short:
        have = {k: len(v) for k, v in slots.items()}
        raise ValueError(
            f"{spec.name}: its parts {counts} do not fit the model's object slots {have}: build "
            f"it with arm_hand_model(object_slots=ObjectSlots(...)) (sim.executor_for does)"
        )
    inside = parts[0].pos
    used = {k: 0 for k in slots}
    for part in parts:
        g = slots[part.kind][used[part.kind]]
        used[part.kind] += 1
        size[g] = [*part.size, *([0.0] * (3 - len(part.size)))]
        pos[g] = part.pos
        quat[g] = np.asarray(part.quat) / np.linalg.norm(part.quat)
        rbound[g] = _rbound(part)
    for kind, ids in slots.items():
        for g in ids[used[kind] :]:
            size[g] = [0.001, 0.001, 0.001 if kind == "box" else 0.0]
            pos[g] = inside
            quat[g] = [1.0, 0.0, 0.0, 0.0]
            rbound[g] = 0.0018 if kind == "box" else 0.0015


def _mesh_data(spec: ObjectSpec, model: mujoco.MjModel, g: int):
    """A mesh object's per-world data for the mesh model's geom ``g``: its hull's triangles, its
    MJX collision data in that geom's frame and its bounding radius."""
    verts, faces = spec.mesh
    convex = convex_arrays(verts, faces, model.geom_pos[g], model.geom_quat[g])
    return hull_triangles(verts, faces), convex, float(np.max(np.linalg.norm(verts, axis=1)))


def _draw_obstacles(
    rng, opts: WorldOptions, obs_gid, check, mocap, size, rbound, centre, r_t, R_cal
):
    """One world's obstacles (written into ``mocap``, ``size``, ``rbound``): one hidden behind
    the target (maybe), then visible ones around it. Returns their true and estimated Gaussians,
    which are hidden, and whether a draw was made again (``check``: :class:`HomeClearance` or
    None)."""
    K = opts.num_obstacles
    view = centre[:2] - CAMERA_POS[:2]
    view_ang = math.atan2(view[1], view[0])
    placed: list[tuple[np.ndarray, float]] = []
    true_m, true_c, est_m, est_c, hid = [], [], [], [], np.zeros(K, bool)
    redrawn = False
    n_vis = int(rng.integers(0, opts.max_visible + 1))
    want_hidden = rng.uniform() < opts.p_hidden
    for k in range(K):
        is_hidden = k == 0 and want_hidden
        active = is_hidden or (1 <= k <= n_vis)
        park_obstacle(mocap, size, rbound, obs_gid[k], k)
        if not active:
            continue
        r_o = rng.uniform(0.025, 0.045)
        h_o = rng.uniform(0.08, 0.22)
        if is_hidden:
            rng_dir = (view_ang - 0.9, view_ang + 0.9)
            gap = (0.005, 0.04)
        else:
            rng_dir = (view_ang + 1.0, view_ang + 2 * math.pi - 1.0)
            gap = (0.02, 0.10)
        p = _place(rng, centre, r_t, r_o, rng_dir, gap, placed)
        if p is not None and check is not None and not check(p, r_o, h_o):
            redrawn = True  # from a stream of its own (see sample_worlds)
            sub = np.random.default_rng(zlib.crc32(np.asarray(p).tobytes()))
            free = lambda xy, r_o=r_o, h_o=h_o: check(xy, r_o, h_o)  # noqa: E731
            p = _place(sub, centre, r_t, r_o, rng_dir, gap, placed, free)
        if p is None:
            continue  # stays parked
        placed.append((p, r_o))
        place_obstacle(mocap, size, rbound, obs_gid[k], k, p, r_o, h_o)
        m_true = mocap[k].copy()
        c_true = np.diag([r_o * r_o / 4, r_o * r_o / 4, h_o * h_o / 12])
        true_m.append(m_true)
        true_c.append(c_true)
        if is_hidden:
            hid[k] = True
        else:
            m_est, c_est = front_view_estimate(m_true, c_true, rng, opts, R_cal)
            est_m.append(m_est)
            est_c.append(c_est)
    return true_m, true_c, est_m, est_c, hid, redrawn


def _stack_scenes(targets, obstacles) -> gg.Scene:
    """``Scene.create`` of each world's ``(mean, cov)`` target and obstacle lists, stacked."""
    return gg.Scene.stack(
        [
            gg.Scene.create(tm, tc, np.reshape(om, (-1, 3)), np.reshape(oc, (-1, 3, 3)), TABLE_Z)
            for (tm, tc), (om, oc) in zip(targets, obstacles, strict=True)
        ]
    )


def sample_worlds(
    model: mujoco.MjModel,
    specs: list[ObjectSpec],
    object_index: np.ndarray,
    rng: np.random.Generator,
    opts: WorldOptions = WorldOptions(),
) -> Worlds:
    """One randomized world per entry of ``object_index`` (indices into ``specs``)."""
    n = len(object_index)
    K = opts.num_obstacles
    _check_obstacles(model, K)
    slots = object_slot_ids(model)
    mesh_gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_mesh")
    has_mesh = mesh_gid >= 0
    obj_geoms = [g for ids in slots.values() for g in ids] + ([mesh_gid] if has_mesh else [])
    obs_gid = [obstacle_geoms(model, k) for k in range(K)]
    home = HomeClearance(model, opts.home_clearance) if opts.home_clearance >= 0 else None
    bid = model.body("object").id
    per_world = lambda a: np.repeat(a[None], n, 0).astype(np.float64)  # noqa: E731
    geom_size, geom_rbound = per_world(model.geom_size), per_world(model.geom_rbound)
    geom_pos, geom_quat = per_world(model.geom_pos), per_world(model.geom_quat)
    body_iquat = per_world(model.body_iquat)
    geom_friction, body_mass = per_world(model.geom_friction), per_world(model.body_mass)
    body_inertia = per_world(model.body_inertia)
    body_invweight0, dof_invweight0 = (
        per_world(model.body_invweight0),
        per_world(model.dof_invweight0),
    )
    const_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    mesh_cache: dict[int, tuple] = {}
    tri = np.zeros((n, MESH_FACES if has_mesh else 0, 3, 3), np.float32)
    convex: list[tuple[np.ndarray, ...]] = []
    object_qpos = np.zeros((n, 7))
    mocap_pos = np.zeros((n, K, 3))
    hidden = np.zeros((n, K), bool)
    est_t, true_t, est_o, true_o = [], [], [], []
    for w in range(n):
        si = int(object_index[w])
        spec = specs[si]
        if spec.shape == "mesh" and not has_mesh:
            raise ValueError(f"{spec.name}: a mesh object needs a model built with its mesh")
        if spec.shape != "mesh" and not slots:
            raise ValueError(f"{spec.name}: a {spec.shape} object needs a model with part slots")
        x, y = rng.uniform(*opts.region_x), rng.uniform(*opts.region_y)
        yaw = rng.uniform(-math.pi, math.pi) if spec.shape != "cylinder" else 0.0
        centre = np.array([x, y, TABLE_Z + spec.rest_height + 0.0005])
        object_qpos[w] = [*centre, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        fr = spec.friction * rng.uniform(*opts.friction_scale)
        if slots:
            size_object(spec, slots, geom_size[w], geom_pos[w], geom_quat[w], geom_rbound[w])
        if has_mesh:
            if si not in mesh_cache:
                mesh_cache[si] = _mesh_data(spec, model, mesh_gid)
            tri[w], convex_w, geom_rbound[w, mesh_gid] = mesh_cache[si]
            convex.append(convex_w)
        for g in obj_geoms:
            geom_friction[w, g, 0] = fr
        body_mass[w, bid] = spec.mass
        body_inertia[w, bid] = spec.inertia()
        body_iquat[w, bid] = spec.inertia_quat()
        if si not in const_cache:
            m2 = copy.copy(model)
            m2.body_mass[bid] = spec.mass
            m2.body_inertia[bid] = spec.inertia()
            m2.body_iquat[bid] = spec.inertia_quat()
            mujoco.mj_setConst(m2, mujoco.MjData(m2))
            const_cache[si] = (m2.body_invweight0.copy(), m2.dof_invweight0.copy())
        body_invweight0[w], dof_invweight0[w] = const_cache[si]
        true_cov = spec.covariance(yaw)
        R_cal = random_rotation(rng, opts.calibration_deg)
        where = (centre, spec.radius, R_cal)
        state = copy.deepcopy(rng.bit_generator.state)
        obs_true_m, obs_true_c, obs_means, obs_covs, hidden[w], redrawn = _draw_obstacles(
            rng, opts, obs_gid, home, mocap_pos[w], geom_size[w], geom_rbound[w], *where
        )
        if redrawn:  # the stream goes on as if drawn unchecked: the other worlds stay the same
            rng.bit_generator.state = state
            unchecked = (mocap_pos[w].copy(), geom_size[w].copy(), geom_rbound[w].copy())
            _draw_obstacles(rng, opts, obs_gid, None, *unchecked, *where)
        m_est, c_est = front_view_estimate(centre, true_cov, rng, opts, R_cal)
        est_t.append((m_est, c_est))
        true_t.append((centre, true_cov))
        est_o.append((obs_means, obs_covs))
        true_o.append((obs_true_m, obs_true_c))
    true_scene = _stack_scenes(true_t, true_o)
    # 'exact' perception knows every object, the occluded one included
    scene = true_scene if opts.perception == "exact" else _stack_scenes(est_t, est_o)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return Worlds(
        geom_size=f32(geom_size),
        geom_pos=f32(geom_pos),
        geom_quat=f32(geom_quat),
        geom_rbound=f32(geom_rbound),
        geom_friction=f32(geom_friction),
        body_mass=f32(body_mass),
        body_inertia=f32(body_inertia),
        body_iquat=f32(body_iquat),
        body_invweight0=f32(body_invweight0),
        dof_invweight0=f32(dof_invweight0),
        object_qpos=f32(object_qpos),
        mocap_pos=f32(mocap_pos),
        hidden=jnp.asarray(hidden),
        scene=scene,
        true_scene=true_scene,
        object_index=jnp.asarray(np.asarray(object_index), jnp.int32),
        object_triangles=jnp.asarray(tri),
        mesh_convex=(
            tuple(jnp.asarray(np.stack(a)) for a in zip(*convex, strict=True)) if has_mesh else None
        ),
    )


MODEL_FIELDS = (
    "geom_size",
    "geom_pos",
    "geom_quat",
    "geom_rbound",
    "geom_friction",
    "body_mass",
    "body_inertia",
    "body_iquat",
    "body_invweight0",
    "dof_invweight0",
)
"""The MJX model fields that differ between worlds."""


def apply_to_model(model: mujoco.MjModel, worlds: Worlds, w: int) -> mujoco.MjModel:
    """Write world ``w``'s sizes, masses and friction into a MuJoCo C model (in place), with the
    geoms' bounding boxes that MuJoCo C's collision midphase reads (MJX reads the sizes only)."""
    for name in MODEL_FIELDS:
        getattr(model, name)[:] = np.asarray(getattr(worlds, name)[w])
    for g in range(model.ngeom):
        s = model.geom_size[g]
        t = model.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            model.geom_aabb[g] = [0, 0, 0, s[0], s[1], s[2]]
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            model.geom_aabb[g] = [0, 0, 0, s[0], s[0], s[1]]
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            model.geom_aabb[g] = [0, 0, 0, s[0], s[0], s[1] + s[0]]
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            model.geom_aabb[g] = [0, 0, 0, s[0], s[0], s[0]]
    # the object body's bounding volume hierarchy (every node: the union of its geoms' boxes,
    # each turned into the body's inertial frame, where MuJoCo C keeps the hierarchy)
    b = model.body("object").id
    geoms = range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
    Ri = quat_matrix(model.body_iquat[b])

    def reach(g):
        local = Ri.T @ quat_matrix(model.geom_quat[g])
        pos = Ri.T @ (model.geom_pos[g] - model.body_ipos[b])
        return np.abs(local) @ model.geom_aabb[g, 3:] + np.abs(pos)

    half = np.max([reach(g) for g in geoms], axis=0)
    adr, num = model.body_bvhadr[b], model.body_bvhnum[b]
    model.bvh_aabb[adr : adr + num] = np.concatenate([np.zeros(3), half])
    return model
