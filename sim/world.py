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

Clutter (``WorldOptions.clutter``):

* 'dense' and 'sparse' (:data:`CLUTTER`): the target's neighbours are other objects of the set,
  free bodies that the hand, the target and one another can push, tip and knock off the table.
  With probability ``p_hidden`` one stands right behind the target, seen from the camera, and is
  occluded (absent from the planner's scene): the fingers meet it unexpectedly, as in the
  paper's experiments. The others stand around the target's sides and front, visible and
  estimated as above, their footprints ``spacing`` apart.
* 'fixed': up to ``num_obstacles`` static cylinders (mocap bodies that nothing can move and that
  touch only the hand; the transport task's obstacles), one hidden as above with probability
  ``p_hidden`` and 0..``max_visible`` visible.

Nothing stands within ``home_clearance`` of the arm and hand at home.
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
from .models import NEIGHBOUR_PARK, slot_name
from .objects import ObjectSpec
from .parts import PART_KINDS, Part, quat_matrix

__all__ = [
    "WorldOptions",
    "Worlds",
    "sample_worlds",
    "front_view_estimate",
    "apply_to_model",
    "geom_aabb",
    "CAMERA_POS",
    "HomeClearance",
    "home_qpos",
]

CAMERA_POS = np.array([0.0, -0.95, 1.55])
"""The ToF camera on the robot's head, world frame, metres (behind and above the arm's base)."""
TABLE_Z = 0.75


@dataclasses.dataclass(frozen=True)
class Clutter:
    """A preset of free neighbours around the target (:data:`CLUTTER`)."""

    visible: tuple[int, int]
    """Visible neighbours: uniformly from ``visible[0]`` to ``visible[1]``."""
    spacing: tuple[float, float]
    """Metres between the footprints (the smallest upright cylinders holding them) of a
    visible neighbour and the target, drawn uniformly; neighbours keep 1 cm between them."""
    hidden_spacing: tuple[float, float] = (0.005, 0.04)
    """The same for the hidden one, right behind the target."""

    @property
    def slots(self) -> int:
        """Neighbour bodies in the model: the most visible ones and the hidden one."""
        return self.visible[1] + 1


CLUTTER = {
    "sparse": Clutter(visible=(1, 2), spacing=(0.03, 0.10)),
    "dense": Clutter(visible=(2, 3), spacing=(0.005, 0.03)),
}
"""The clutter presets: 'sparse' (1-2 visible neighbours 3-10 cm off the target) and 'dense'
(2-3 visible neighbours 0.5-3 cm off it), each with a hidden one behind it with probability
``WorldOptions.p_hidden``."""


@dataclasses.dataclass(frozen=True)
class WorldOptions:
    """How trials are randomized (see the module docstring)."""

    clutter: str = "fixed"
    """'fixed' (static obstacle cylinders, ``num_obstacles`` and ``max_visible``), or 'dense' or
    'sparse' (free neighbours, :data:`CLUTTER`; Table I's run, ``benchmarks/table1.py``, is
    'dense'). Free neighbours cost MJX about twice the fixed obstacles' per step (one H100,
    with :mod:`sim.newton`); 'fixed' stays the default here for the CPU's sake."""
    num_visible: tuple[int, int] | None = None
    """Free neighbours: the visible ones' count range, instead of the preset's."""
    spacing: tuple[float, float] | None = None
    """Free neighbours: metres between the visible ones' and the target's footprints, instead
    of the preset's."""
    num_obstacles: int = 3
    """'fixed': the model's obstacle cylinders."""
    p_hidden: float = 0.5
    """Probability of an occluded neighbour (or obstacle) right behind the target."""
    min_target_visible: float = 0.5
    """Free neighbours: the share of the target's outline, as the camera sees it, that the
    visible neighbours standing nearer the camera leave uncovered at least
    (:func:`target_visible_fraction`); a draw that covers more is drawn again from a stream of
    its own (the other worlds stay the same), or the neighbour stays parked. 0: no check (the
    worlds before 2026-12-24's thirtieth session). A target the camera cannot see cannot be
    perceived: the paper's objects were 'often partially occluded' (its Fig. 3), not hidden.
    Over 240 dense Table I worlds (16 per object, seed 7, 2-core CPU): targets seen by fewer
    than 20 pixels 14 without the rule, 0 with it; neighbours per world 2.89 and 2.98."""
    max_visible: int = 1
    """'fixed': visible obstacles, 0..max_visible, uniformly."""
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
        if not 0 <= self.min_target_visible <= 1:
            raise ValueError(f"min_target_visible must be in [0, 1]; got {self.min_target_visible}")
        if self.clutter not in (*CLUTTER, "fixed"):
            raise ValueError(
                f"clutter must be one of {', '.join(map(repr, (*CLUTTER, 'fixed')))}; "
                f"got {self.clutter!r}"
            )
        if self.clutter == "fixed" and (
            self.num_obstacles < 1 or self.max_visible + 1 > self.num_obstacles
        ):
            raise ValueError("num_obstacles must be at least max_visible + 1 (one hidden slot)")
        if self.num_visible is not None:
            lo, hi = self.num_visible
            if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= 8):
                raise ValueError(
                    f"num_visible must be (lo, hi) with 0 <= lo <= hi <= 8; got {self.num_visible!r}"
                )
        if self.spacing is not None:
            lo, hi = self.spacing
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(
                    f"spacing must be metres (lo, hi) with 0 <= lo <= hi; got {self.spacing!r}"
                )

    @property
    def free(self) -> bool:
        """The neighbours are free bodies (not 'fixed' obstacles)."""
        return self.clutter != "fixed"

    def neighbours(self) -> Clutter | None:
        """The free neighbours' preset with this world's overrides (None for 'fixed')."""
        if not self.free:
            return None
        c = CLUTTER[self.clutter]
        if self.num_visible is not None:
            c = dataclasses.replace(c, visible=tuple(self.num_visible))
        if self.spacing is not None:
            c = dataclasses.replace(c, spacing=tuple(self.spacing))
        return c

    def model_counts(self) -> tuple[int, int]:
        """``(obstacles, neighbours)``: the bodies a model for these worlds needs."""
        return (0, self.neighbours().slots) if self.free else (self.num_obstacles, 0)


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
    body_gravcomp: Float[Array, "world body"]
    """1 for a neighbour waiting unused (weightless, off the table), else as built."""
    body_invweight0: Float[Array, "world body 2"]
    dof_invweight0: Float[Array, "world dof"]
    """MuJoCo's constraint scaling, recomputed (``mj_setConst``) for each object's mass."""
    object_qpos: Float[Array, "world 7"]
    """The object's free joint: centre (metres, world) and quaternion (w, x, y, z)."""
    mocap_pos: Float[Array, "world obstacle 3"]
    """'fixed' clutter's obstacle cylinders (none with free neighbours)."""
    neighbour_qpos: Float[Array, "world neighbour 7"]
    """Free neighbours' free joints (centre, quaternion w x y z); an unused one waits at
    ``sim.models.NEIGHBOUR_PARK``."""
    neighbour_index: Array
    """``(world, neighbour)``: each neighbour's object, an index into the list given to
    ``sample_worlds``; -1 where the neighbour is unused."""
    hidden: Bool[Array, "world clutter"]
    """Neighbours (or 'fixed' obstacles) present in the world but not in the planner's
    scene."""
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
    given_grasp: tuple | None = None
    """``(position (world, 3), rotation (world, 3, 3))``: a grasp per world chosen by another
    planner (the palm centre and ``R_world_hand``, :class:`gaussgrasp.Grasp`'s conventions),
    executed by the first attempt instead of the planner's; None: the planner plans."""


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


def _place_clear(rng, centre, r_target, r_obs, direction_range, gap, others, ok=None):
    """``(position or None, redrawn)``: :func:`_place`, and where ``ok(xy)`` (if given) rejects
    the draw, a draw again from a stream of its own (seeded by the rejected position) among
    the positions ``ok`` accepts."""
    p = _place(rng, centre, r_target, r_obs, direction_range, gap, others)
    if p is None or ok is None or ok(p):
        return p, False
    sub = np.random.default_rng(zlib.crc32(np.asarray(p).tobytes()))
    return _place(sub, centre, r_target, r_obs, direction_range, gap, others, ok), True


def home_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The arm's 7 home joints (:func:`sim.control.start_configurations`' first: where every
    trial starts)."""
    return control.start_configurations(control.ArmKinematics.from_model(model))[0]


def resting_qpos(spec: ObjectSpec, xy, yaw: float) -> np.ndarray:
    """The free joint of ``spec`` resting on the table at ``xy`` turned by ``yaw`` about the
    vertical (0.5 mm above its rest, so that it settles)."""
    z = TABLE_Z + spec.rest_height + 0.0005
    return np.array([xy[0], xy[1], z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _at_home(model: mujoco.MjModel, g: int) -> tuple[mujoco.MjModel, mujoco.MjData, list[int]]:
    """A copy of ``model`` with its arm at :func:`home_qpos`, its data, and the geoms of the
    arm's and hand's bodies that geom ``g`` collides with (the simulated arm's links: none)."""
    m = copy.copy(model)
    d = mujoco.MjData(m)
    d.qpos[:7] = home_qpos(model)
    first_object = model.body("object").id
    ct, ca = model.geom_contype, model.geom_conaffinity
    robot = [
        r
        for r in range(model.ngeom)
        if 0 < model.geom_bodyid[r] < first_object and (ct[r] & ca[g] or ct[g] & ca[r])
    ]
    return m, d, robot


class HomeClearance:
    """Is a standing cylinder at least ``clearance`` from the arm and hand at home? MuJoCo C's
    exact geom distance (``mj_geomDistance``) between obstacle 0's cylinder, moved and sized to
    the candidate, and every geom of the arm's and hand's bodies that obstacles collide with, the
    joints at :func:`home_qpos`. On a copy of ``model`` (which is left as it is)."""

    def __init__(self, model: mujoco.MjModel, clearance: float):
        self.cyl = obstacle_geoms(model, 0)[0]
        self.m, self.d, self.robot = _at_home(model, self.cyl)
        self.clearance = float(clearance)

    def __call__(self, xy, radius: float, height: float) -> bool:
        m, d, g = self.m, self.d, self.cyl
        d.mocap_pos[0] = [xy[0], xy[1], TABLE_Z + height / 2]
        m.geom_size[g] = [radius, height / 2, 0.0]
        m.geom_rbound[g] = math.sqrt(radius * radius + height * height / 4)
        m.geom_aabb[g] = [0, 0, 0, radius, radius, height / 2]
        mujoco.mj_kinematics(m, d)
        c = self.clearance
        return all(mujoco.mj_geomDistance(m, d, g, r, c, None) >= c for r in self.robot)


def object_slot_ids(model: mujoco.MjModel, body: str = "object") -> dict[str, list[int]]:
    """``body``'s part slots' geom ids by kind (``sim.models.ObjectSlots``: 'object_box',
    'object_box1', ...; a neighbour's 'neighbour0_box', ...); ``{}`` for a mesh object's
    model."""
    out: dict[str, list[int]] = {}
    for kind in PART_KINDS:
        ids = []
        while (
            g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, slot_name(kind, len(ids), body))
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


def size_object(
    spec: ObjectSpec | None, slots: dict[str, list[int]], size, pos, quat, rbound
) -> None:
    """One world's object slots (``size``, ``pos``, ``quat``, ``rbound``: that world's rows)
    sized and placed as ``spec``'s parts; the unused ones shrunk to 1 mm at the first part's
    centre (inside it; ``spec`` None: every slot, at the body's origin). A spec with more parts
    of a kind than the model has slots is an error."""
    parts = [] if spec is None else spec.body_parts()
    counts = {} if spec is None else spec.slot_counts()
    short = {k: n for k, n in counts.items() if n > len(slots.get(k, []))}
    if short:
        have = {k: len(v) for k, v in slots.items()}
        raise ValueError(
            f"{spec.name}: its parts {counts} do not fit the model's object slots {have}: build "
            f"it with arm_hand_model(object_slots=ObjectSlots(...)) (sim.executor_for does)"
        )
    inside = parts[0].pos if parts else np.zeros(3)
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
        ok = None if check is None else (lambda xy, r_o=r_o, h_o=h_o: check(xy, r_o, h_o))
        p, again = _place_clear(rng, centre, r_t, r_o, rng_dir, gap, placed, ok)
        redrawn |= again  # from a stream of its own (see sample_worlds)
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


def neighbour_bodies(model: mujoco.MjModel) -> list[dict]:
    """Per free neighbour ``k`` of the model (``arm_hand_model(num_neighbours=...)``): its body
    id ('body'), free joint's qpos and dof addresses ('qadr', 'dofadr') and part slots by kind
    ('slots', like :func:`object_slot_ids`)."""
    out = []
    k = 0
    while (b := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"neighbour{k}")) >= 0:
        j = model.joint(f"neighbour{k}").id
        out.append(
            dict(
                body=int(b),
                qadr=int(model.jnt_qposadr[j]),
                dofadr=int(model.jnt_dofadr[j]),
                slots=object_slot_ids(model, f"neighbour{k}"),
            )
        )
        k += 1
    return out


def parked_qpos(k: int) -> np.ndarray:
    """Neighbour ``k``'s free joint while it is unused (``sim.models.NEIGHBOUR_PARK``)."""
    x, y, z = NEIGHBOUR_PARK
    return np.array([x + k, y, z, 1.0, 0.0, 0.0, 0.0])


class NeighbourClearance:
    """Does an object standing at ``xy`` turned by ``yaw`` keep ``clearance`` from the arm and
    hand at home? MuJoCo C's exact geom distance between neighbour 0's slots, sized and placed
    as the object, and every geom of the arm's and hand's bodies, the joints at
    :func:`home_qpos` (as :class:`HomeClearance` for an obstacle cylinder)."""

    def __init__(self, model: mujoco.MjModel, clearance: float):
        self.nb = neighbour_bodies(model)[0]
        self.geoms = [g for ids in self.nb["slots"].values() for g in ids]
        self.m, self.d, self.robot = _at_home(model, self.geoms[0])
        self.clearance = float(clearance)

    def __call__(self, spec: ObjectSpec, xy, yaw: float) -> bool:
        m, d, nb = self.m, self.d, self.nb
        size_object(spec, nb["slots"], m.geom_size, m.geom_pos, m.geom_quat, m.geom_rbound)
        d.qpos[nb["qadr"] : nb["qadr"] + 7] = resting_qpos(spec, xy, yaw)
        mujoco.mj_kinematics(m, d)
        c = self.clearance
        return all(
            mujoco.mj_geomDistance(m, d, g, r, c, None) >= c for g in self.geoms for r in self.robot
        )


def _view_box(xy, radius: float, height: float, camera) -> tuple[float, float, float, float]:
    """``(azimuth lo, hi, elevation lo, hi)``, radians: the box about the image of an upright
    cylinder (``radius``, ``height`` on the table at ``xy``) from the camera at ``camera``,
    from the nearest point of its base to the farthest of its top."""
    v = np.asarray(xy, float) - camera[:2]
    d = float(np.hypot(*v))
    az = math.atan2(v[1], v[0])
    half = math.asin(min(1.0, radius / max(d, 1e-9)))
    lo = math.atan2(TABLE_Z - camera[2], max(d - radius, 1e-9))
    hi = math.atan2(TABLE_Z + height - camera[2], d + radius)
    return az - half, az + half, lo, max(lo, hi)


def target_visible_fraction(target, occluders, camera=None, n: int = 16) -> float:
    """The share of the target's image box (:func:`_view_box`) that no occluder nearer the
    camera covers. ``target`` and each of ``occluders``: ``(xy, radius, height)`` of an
    upright cylinder holding the object; an ``n x n`` grid of the target's box is tested
    against the occluders' boxes (their union), boxes for outlines: an estimate that errs
    towards covered."""
    cam = CAMERA_POS if camera is None else np.asarray(camera, float)
    t = _view_box(*target, cam)
    d_t = np.hypot(*(np.asarray(target[0], float) - cam[:2]))
    az = np.linspace(t[0], t[1], n)[:, None]
    el = np.linspace(t[2], t[3], n)[None, :]
    covered = np.zeros((n, n), bool)
    for xy, r, h in occluders:
        if np.hypot(*(np.asarray(xy, float) - cam[:2])) >= d_t:
            continue  # behind the target: it hides nothing of it
        o = _view_box(xy, r, h, cam)
        covered |= (az >= o[0]) & (az <= o[1]) & (el >= o[2]) & (el <= o[3])
    return float(1.0 - covered.mean())


@dataclasses.dataclass
class _NeighbourDraw:
    """One world's neighbours as drawn: per active one its slot, object index, free joint and
    yaw."""

    slot: list[int]
    index: list[int]
    qpos: list[np.ndarray]
    yaw: list[float]
    hidden: list[bool]


def _neighbour_ok(check, spec, yaw, min_visible: float, target, occluders):
    """The test a neighbour's draw at ``xy`` must pass (None: any): clear of the arm at home
    (``check``, a :class:`NeighbourClearance`) and leaving at least ``min_visible`` of the
    target in view with the neighbours placed before it (:func:`target_visible_fraction`)."""
    if check is None and min_visible <= 0:
        return None

    def ok(xy) -> bool:
        if check is not None and not check(spec, xy, yaw):
            return False
        if min_visible <= 0:
            return True
        occ = [*occluders, (xy, spec.footprint_radius, spec.height)]
        return target_visible_fraction(target, occ) >= min_visible

    return ok


def _draw_neighbours(rng, c: Clutter, opts: WorldOptions, pool, specs, si, check, centre, r_t):
    """One world's neighbours around its target (index ``si``; ``pool``: the indices of the
    objects that may stand beside it): the hidden one behind the target (maybe), then the
    visible ones around its sides and front. ``check``: :class:`NeighbourClearance` or None."""
    view = centre[:2] - CAMERA_POS[:2]
    view_ang = math.atan2(view[1], view[0])
    draw = _NeighbourDraw([], [], [], [], [])
    placed: list[tuple[np.ndarray, float]] = []
    target = (centre[:2], r_t, specs[si].height)
    occluders: list[tuple[np.ndarray, float, float]] = []
    n_vis = int(rng.integers(c.visible[0], c.visible[1] + 1))
    want_hidden = rng.uniform() < opts.p_hidden
    others = [i for i in pool if i != si] or list(pool)
    for k in range(c.slots):
        is_hidden = k == 0 and want_hidden
        if not (is_hidden or 1 <= k <= n_vis):
            continue
        ni = int(others[int(rng.integers(len(others)))])
        spec = specs[ni]
        yaw = rng.uniform(-math.pi, math.pi) if spec.shape != "cylinder" else 0.0
        r_o = spec.footprint_radius
        if is_hidden:
            rng_dir, gap = (view_ang - 0.9, view_ang + 0.9), c.hidden_spacing
        else:
            rng_dir, gap = (view_ang + 1.0, view_ang + 2 * math.pi - 1.0), c.spacing
        ok = _neighbour_ok(check, spec, yaw, opts.min_target_visible, target, occluders)
        p, _ = _place_clear(rng, centre, r_t, r_o, rng_dir, gap, placed, ok)
        if p is None:
            continue  # stays parked
        placed.append((p, r_o))
        occluders.append((p, r_o, spec.height))
        draw.slot.append(k)
        draw.index.append(ni)
        draw.qpos.append(resting_qpos(spec, p, yaw))
        draw.yaw.append(yaw)
        draw.hidden.append(is_hidden)
    return draw


def _stack_scenes(targets, obstacles) -> gg.Scene:
    """``Scene.create`` of each world's ``(mean, cov)`` target and obstacle lists, stacked."""
    return gg.Scene.stack(
        [
            gg.Scene.create(tm, tc, np.reshape(om, (-1, 3)), np.reshape(oc, (-1, 3, 3)), TABLE_Z)
            for (tm, tc), (om, oc) in zip(targets, obstacles, strict=True)
        ]
    )


def _free_body_rows(model: mujoco.MjModel, spec: ObjectSpec, const_cache: dict, key) -> tuple:
    """``(mass, inertia, iquat, body_invweight0, dof_invweight0 (6,))`` of ``spec`` as a free
    body (MuJoCo's constraint scaling from ``mj_setConst``, cached per ``key``: a free body's
    depends on its own mass and inertia only)."""
    if key not in const_cache:
        bid = model.body("object").id
        m2 = copy.copy(model)
        m2.body_mass[bid] = spec.mass
        m2.body_inertia[bid] = spec.inertia()
        m2.body_iquat[bid] = spec.inertia_quat()
        mujoco.mj_setConst(m2, mujoco.MjData(m2))
        dof = m2.jnt_dofadr[m2.joint("object").id]
        const_cache[key] = (m2.body_invweight0[bid].copy(), m2.dof_invweight0[dof : dof + 6].copy())
    return (spec.mass, spec.inertia(), spec.inertia_quat(), *const_cache[key])


def per_world_rows(model: mujoco.MjModel, n: int) -> dict[str, np.ndarray]:
    """:data:`MODEL_FIELDS` of ``model`` repeated for ``n`` worlds (float64, on the host), for
    each world's objects to be written into."""
    return {
        name: np.repeat(getattr(model, name)[None], n, 0).astype(np.float64)
        for name in MODEL_FIELDS
    }


SLOT_FIELDS = ("geom_size", "geom_pos", "geom_quat", "geom_rbound")
"""The rows :func:`size_object` writes, in its order."""


def set_free_body(
    model, rows: dict, w: int, body: int, dof: int, geoms, spec, friction, cache, key
):
    """World ``w``'s rows (:func:`per_world_rows`) of the free body ``body`` (its free joint's
    first dof ``dof``) as ``spec``: its geoms' friction (``geoms``: ids by kind), its mass
    properties and MuJoCo's constraint scaling (:func:`_free_body_rows`, cached per ``key``)."""
    for g in (g for ids in geoms.values() for g in ids):
        rows["geom_friction"][w, g, 0] = friction
    mass, inertia, iquat, biw, diw = _free_body_rows(model, spec, cache, key)
    rows["body_mass"][w, body], rows["body_inertia"][w, body] = mass, inertia
    rows["body_iquat"][w, body] = iquat
    rows["body_invweight0"][w, body], rows["dof_invweight0"][w, dof : dof + 6] = biw, diw


def sample_worlds(
    model: mujoco.MjModel,
    specs: list[ObjectSpec],
    object_index: np.ndarray,
    rng: np.random.Generator,
    opts: WorldOptions = WorldOptions(),
) -> Worlds:
    """One randomized world per entry of ``object_index`` (indices into ``specs``; with free
    neighbours, the other objects of ``specs`` made of parts stand around each target)."""
    n = len(object_index)
    clutter = opts.neighbours()
    K = 0 if clutter else opts.num_obstacles
    if K:
        _check_obstacles(model, K)
    nbs = neighbour_bodies(model)
    if clutter and len(nbs) < clutter.slots:
        raise ValueError(
            f"WorldOptions(clutter={opts.clutter!r}) needs {clutter.slots} neighbour bodies but "
            f"the model has {len(nbs)}: build it with arm_hand_model(num_neighbours="
            f"{clutter.slots}) (sim.executor_for does)"
        )
    nbs = nbs[: clutter.slots] if clutter else []
    pool = [i for i, sp in enumerate(specs) if sp.shape != "mesh"]
    if clutter and not pool:
        raise ValueError("free neighbours need objects of parts among the specs (no meshes)")
    slots = object_slot_ids(model)
    mesh_gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_mesh")
    has_mesh = mesh_gid >= 0
    obs_gid = [obstacle_geoms(model, k) for k in range(K)]
    home, near_home = None, None
    if opts.home_clearance >= 0:
        home = HomeClearance(model, opts.home_clearance) if K else None
        near_home = NeighbourClearance(model, opts.home_clearance) if nbs else None
    bid = model.body("object").id
    obj_dof = int(model.jnt_dofadr[model.joint("object").id])
    rows = per_world_rows(model, n)
    geom_size, geom_rbound = rows["geom_size"], rows["geom_rbound"]
    geom_pos, geom_quat = rows["geom_pos"], rows["geom_quat"]
    body_gravcomp = rows["body_gravcomp"]
    const_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    mesh_cache: dict[int, tuple] = {}
    tri = np.zeros((n, MESH_FACES if has_mesh else 0, 3, 3), np.float32)
    convex: list[tuple[np.ndarray, ...]] = []
    object_qpos = np.zeros((n, 7))
    mocap_pos = np.zeros((n, K, 3))
    nb_qpos = np.array([[parked_qpos(k) for k in range(len(nbs))] for _ in range(n)])
    nb_qpos = nb_qpos.reshape(n, len(nbs), 7)
    nb_index = np.full((n, len(nbs)), -1)
    hidden = np.zeros((n, len(nbs) if clutter else K), bool)
    est_t, true_t, est_o, true_o = [], [], [], []

    slot_rows = (geom_size, geom_pos, geom_quat, geom_rbound)

    def free_body(w, body, dof, geoms, spec, key, fr):
        set_free_body(model, rows, w, body, dof, geoms, spec, fr, const_cache, key)

    for w in range(n):
        si = int(object_index[w])
        spec = specs[si]
        if spec.shape == "mesh" and not has_mesh:
            raise ValueError(f"{spec.name}: a mesh object needs a model built with its mesh")
        if spec.shape != "mesh" and not slots:
            raise ValueError(f"{spec.name}: a {spec.shape} object needs a model with part slots")
        x, y = rng.uniform(*opts.region_x), rng.uniform(*opts.region_y)
        yaw = rng.uniform(-math.pi, math.pi) if spec.shape != "cylinder" else 0.0
        object_qpos[w] = resting_qpos(spec, (x, y), yaw)
        centre = object_qpos[w, :3].copy()
        fr = spec.friction * rng.uniform(*opts.friction_scale)
        if has_mesh:
            if si not in mesh_cache:
                mesh_cache[si] = _mesh_data(spec, model, mesh_gid)
            tri[w], convex_w, geom_rbound[w, mesh_gid] = mesh_cache[si]
            convex.append(convex_w)
        else:
            size_object(spec, slots, *(a[w] for a in slot_rows))
        free_body(w, bid, obj_dof, {"mesh": [mesh_gid]} if has_mesh else slots, spec, si, fr)
        true_cov = spec.covariance(yaw)
        R_cal = random_rotation(rng, opts.calibration_deg)
        if clutter:
            draw = _draw_neighbours(
                rng, clutter, opts, pool, specs, si, near_home, centre, spec.footprint_radius
            )
            obs_true_m, obs_true_c, obs_means, obs_covs = [], [], [], []
            for nb in nbs:  # the unused ones: weightless, shrunk, parked
                size_object(None, nb["slots"], *(a[w] for a in slot_rows))
                body_gravcomp[w, nb["body"]] = 1.0
            for k, ni, q, yw, hid in zip(
                draw.slot, draw.index, draw.qpos, draw.yaw, draw.hidden, strict=True
            ):
                nb, nspec = nbs[k], specs[ni]
                fr_n = nspec.friction * rng.uniform(*opts.friction_scale)
                size_object(nspec, nb["slots"], *(a[w] for a in slot_rows))
                free_body(w, nb["body"], nb["dofadr"], nb["slots"], nspec, ni, fr_n)
                body_gravcomp[w, nb["body"]] = 0.0
                nb_qpos[w, k] = q
                c = q[:3]
                nb_index[w, k] = ni
                hidden[w, k] = hid
                c_true = nspec.covariance(yw)
                obs_true_m.append(c)
                obs_true_c.append(c_true)
                if not hid:
                    m_est, c_est = front_view_estimate(c, c_true, rng, opts, R_cal)
                    obs_means.append(m_est)
                    obs_covs.append(c_est)
        else:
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
        **{name: f32(v) for name, v in rows.items()},
        object_qpos=f32(object_qpos),
        mocap_pos=f32(mocap_pos),
        neighbour_qpos=f32(nb_qpos),
        neighbour_index=jnp.asarray(nb_index, jnp.int32),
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
    "body_gravcomp",
    "body_invweight0",
    "dof_invweight0",
)
"""The MJX model fields that differ between worlds."""


def geom_aabb(model: mujoco.MjModel, geom_size, xp=jnp):
    """``(..., ngeom, 2, 3)``: each geom's axis-aligned box in its own frame (centre, half
    sizes), as MuJoCo compiles ``geom_aabb``, for geom sizes ``geom_size`` (``(..., ngeom,
    3)``) other than the model's. MuJoCo Warp's broadphase culls pairs by these boxes, and a
    world that resizes its geoms (the object's and neighbours' part slots) must resize them too,
    or pairs are culled by the template's sizes (a finger passes through a can). Planes,
    height fields and meshes keep the model's. ``xp``: ``jax.numpy`` (MuJoCo Warp's per-world
    model) or ``numpy`` (a MuJoCo C model, :func:`apply_to_model`)."""
    t = model.geom_type
    size = xp.asarray(geom_size)
    r, h = size[..., 0], size[..., 1]
    by_type = {
        mujoco.mjtGeom.mjGEOM_SPHERE: xp.stack([r, r, r], -1),
        mujoco.mjtGeom.mjGEOM_CAPSULE: xp.stack([r, r, r + h], -1),
        mujoco.mjtGeom.mjGEOM_ELLIPSOID: size,
        mujoco.mjtGeom.mjGEOM_CYLINDER: xp.stack([r, r, h], -1),
        mujoco.mjtGeom.mjGEOM_BOX: size,
    }
    dtype = np.float64 if xp is np else np.float32  # MuJoCo C's own, or MJX's
    aabb = np.asarray(model.geom_aabb, dtype).reshape(-1, 2, 3)
    half = xp.broadcast_to(aabb[:, 1], size.shape)
    for kind, extent in by_type.items():
        half = xp.where((t == kind)[:, None], extent, half)
    centre = xp.broadcast_to(aabb[:, 0], size.shape)
    return xp.stack([centre, half], axis=-2)


def apply_to_model(model: mujoco.MjModel, worlds: Worlds, w: int) -> mujoco.MjModel:
    """Write world ``w``'s sizes, masses and friction into a MuJoCo C model (in place), with the
    geoms' bounding boxes that MuJoCo C's collision midphase reads (MJX reads the sizes only)
    and the masses' constants that it keeps compiled (``body_subtreemass``, and ``dof_M0``,
    which is a simple body's mass matrix: with the template's, a lighter object fell at a
    fraction of g)."""
    for name in MODEL_FIELDS:
        getattr(model, name)[:] = np.asarray(getattr(worlds, name)[w])
    scratch = copy.copy(model)
    mujoco.mj_setConst(scratch, mujoco.MjData(scratch))
    model.body_subtreemass[:] = scratch.body_subtreemass
    model.dof_M0[:] = scratch.dof_M0
    model.geom_aabb[:] = geom_aabb(model, model.geom_size, np).reshape(model.ngeom, 6)
    # the object's and the neighbours' bounding volume hierarchies (every node: the union of
    # the body's geoms' boxes, each turned into its inertial frame, where MuJoCo C keeps it)
    for b in [model.body("object").id] + [nb["body"] for nb in neighbour_bodies(model)]:
        geoms = range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
        Ri = quat_matrix(model.body_iquat[b])

        def reach(g, b=b, Ri=Ri):
            local = Ri.T @ quat_matrix(model.geom_quat[g])
            pos = Ri.T @ (model.geom_pos[g] - model.body_ipos[b])
            return np.abs(local) @ model.geom_aabb[g, 3:] + np.abs(pos)

        half = np.max([reach(g) for g in geoms], axis=0)
        adr, num = model.body_bvhadr[b], model.body_bvhnum[b]
        model.bvh_aabb[adr : adr + num] = np.concatenate([np.zeros(3), half])
    return model


def set_world_qpos(model: mujoco.MjModel, data: mujoco.MjData, worlds: Worlds, w: int) -> None:
    """World ``w``'s start in MuJoCo C's ``data``: the object's and the free neighbours' free
    joints and the fixed obstacles' mocap positions (the arm as ``data`` has it)."""
    a = model.jnt_qposadr[model.joint("object").id]
    data.qpos[a : a + 7] = np.asarray(worlds.object_qpos[w])
    for k, nb in enumerate(neighbour_bodies(model)):
        data.qpos[nb["qadr"] : nb["qadr"] + 7] = np.asarray(worlds.neighbour_qpos[w, k])
    data.mocap_pos[:] = np.asarray(worlds.mocap_pos[w])
