"""The closed loop's eyes: the simulated SR4000 on the robot's head sees each world, and
``gaussgrasp.perceive_frames`` turns the frames into the planner's scenes, all on the device.

Per world (Sec. VI-B, steps 1-3 of the paper's high-level controller):

1. the arm is out of the camera's view (the robot's geoms are not rendered);
2. the pan-tilt head points the camera at the table region; its pose as the robot believes it
   (``T_world_camera_nominal``) differs from the true one by a random 1-2 degree rotation about
   the camera (the calibration error); the frame is cast from the true pose and interpreted
   with the believed one;
3. the world's table (its plane geom's extent), object (box or cylinder, at its pose) and
   obstacle cylinders are ray cast analytically (:func:`cast_worlds`, equal to MuJoCo C's
   ``mj_multiRay`` on the same model: tested), the SR4000 noise model of :mod:`sim.tof` is
   applied, and ``perceive_frames`` finds the table and one Gaussian per cluster;
4. with ``support`` each Gaussian's vertical extent runs from the fitted plane to its cluster's
   highest point (objects stand on the table; a single view's points sit too high) and its
   centre lies half its width behind its front face (``front_strip``: the median depth of the
   cluster's middle); without it, ``view_correction`` deepens each Gaussian along the horizontal
   view ray (:func:`gaussgrasp.single_view.correct_front_view`, the device twin of
   ``gaussgrasp.perception.correct_front_view``); with ``level`` the scene is turned about the
   camera so that the fitted table plane is level (the tilt part of the calibration error);
5. the target is the cluster whose mean is nearest (horizontally) to where the task says the
   target is (the true centre; within ``target_radius``); the other clusters are obstacles; the
   table height is the fitted plane's height under the target. A world where no cluster lies
   within ``target_radius`` has ``found = False``: its trial fails as a perception failure.
   Where the target was not clustered but another object's cluster lies within the radius,
   that cluster is taken for the target and grasped (as a real robot would); the ray cast's
   geom ids tell it afterwards (``extra['wrong_object']``: the failure reason 'wrong object'
   of ``sim.trials``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import gaussgrasp as gg
from gaussgrasp import single_view as sv
from gaussgrasp.devices import resolve_devices
from gaussgrasp.types import MIN_STD, Gaussian, check_count

from . import tof
from .world import (
    CAMERA_POS,
    TABLE_Z,
    Worlds,
    neighbour_bodies,
    object_slot_ids,
    random_rotation,
)

__all__ = [
    "CameraOptions",
    "WorldGeometry",
    "world_geometry",
    "camera_poses",
    "side_view",
    "cast_worlds",
    "perceive_worlds",
    "TABLE_AIM",
]

TABLE_AIM = np.array([0.0, 0.07, TABLE_Z])
"""Where the pan-tilt head points the camera: the middle of the objects' region on the table."""


@dataclasses.dataclass(frozen=True)
class CameraOptions:
    """Options of the simulated capture and of the on-device perception. The switches, the
    noise, the calibration error and ``target_radius`` are arguments of the compiled perception:
    one program serves every setting of them (for one batch size); the clustering's parameters
    (``min_points``, ``flying_jump``, ``cluster_tolerance``, ``plane_threshold``,
    ``split_touching``) compile their own."""

    noise: tof.ToFNoise = tof.ToFNoise()
    calibration_deg: tuple[float, float] = (1.0, 2.0)
    """Range of the rotation between the true and the believed camera pose, degrees."""
    position: tuple[float, float, float] = tuple(float(v) for v in CAMERA_POS)
    """World position of the camera (default: the robot's head camera, ``CAMERA_POS``, about
    1.3 m from Table I's region at about 50 degrees from the vertical; :func:`side_view` gives
    GIGA's view of a workspace)."""
    aim: tuple[float, float, float] = tuple(float(v) for v in TABLE_AIM)
    """The point on the table the camera looks at (default :data:`TABLE_AIM`)."""
    view_correction: bool = True
    support: bool = True
    """Objects stand on the table: each Gaussian's vertical extent is from the fitted plane to
    the cluster's highest point, its centre half its width behind its front face (see
    :func:`gaussgrasp.single_view.standing_extent`). Over 120 simulated worlds it cuts the target's error from 3.5 to 1.8 cm
    without calibration error (4.3 to 3.1 cm with it); on Table I it adds a few points of success
    (benchmarks/results/table1_*.md: the 'no support' rows). False: the plain Gaussians, then
    ``view_correction``."""
    front_strip: bool = True
    """With ``support``: the front face is the median depth of the cluster's middle 30% (False:
    the 5% depth quantile of all its points, which range noise pulls ~1 cm toward the camera)."""
    level: bool = True
    """The table is level: rotate the perceived scene about the (believed) camera so that the
    fitted plane's normal is vertical. Removes the tilt part of the calibration error (its part
    about the vertical axis stays). Over 120 Table I worlds (1-2 degree calibration error, noise
    on) the target's horizontal error falls from 2.4 to 1.7 cm (with ``front_strip``), its height
    error from 1.4 to 0.3 cm; Table I on the 2-core CPU (15 x 3, seed 5): 35/45 vs 32/45."""
    table_edge: bool = True
    """With ``level``: the table's far edge runs along the world x axis (the table's pose is
    known, as from the robot's map): its yaw in the levelled frame, fitted to the farthest table
    point of each image column (:func:`gaussgrasp.single_view.edge_yaw`), is undone by a turn about the camera's
    vertical. This removes the part of the calibration error that levelling cannot see. A world
    whose edge is not measured (too few columns, too short, or more than 0.1 rad) is not turned
    (``extra['edge_found']``). Over 120 Table I worlds (1-2 degree calibration error, noise on)
    the target's horizontal error falls from 1.97 to 1.41 cm (median 1.47 to 0.85 cm; 1.33 cm
    with no calibration error at all), the edge measured in all 120; Table I on the 2-core CPU
    (15 x 3, seed 5): 36/45, first attempt 34/45, vs 35/45 and 30/45."""
    target_radius: float = 0.10
    """The target is the nearest cluster within this horizontal distance of the true centre."""
    min_points: int = 20
    """Smallest cluster, pixels (an 8 cm object at 1.3 m covers ~200 SR4000 pixels; a 4 cm cup
    half hidden by a neighbour, 30-40 above the table). Over 240 dense Table I worlds (16 per
    object, seed 7, 2-core CPU, every target at least half in view): the target not found or
    another object taken for it in 11 worlds with 40, 1 with 20; perceived obstacles per world
    2.60 and 2.87 (2.98 neighbours stood there)."""
    flying_jump: float = 0.01
    """Metres: drop the flying (mixed) pixels first (``gaussgrasp.frames.flying_pixels``: a
    range between its two neighbours', this far from each); 0: keep them. The SR4000's mixed
    pixels at an object's edge otherwise join it to an obstacle close behind it (a 4 cm sponge
    with an obstacle 11 cm behind it: one cluster)."""
    top_depth: bool = True
    """With ``support``: the object's depth along the view is measured as the extent of its top
    face (its points within 1.5 cm of its top), from the front face to the top's far edge
    (the camera looks down on every object), and its centre is half that behind the front face;
    False: an object is assumed as deep as it is wide (a flat box lying across the view then
    looks square: the planner cannot tell which way to close on it).

    Measured with ``flying_jump`` over 360 Table I worlds (24 per object, seed 3, 1-2 degree
    calibration error, noise on; 2-core CPU), both on vs both off: the target found in 98.6% vs
    96.9%; its horizontal error median 0.58 vs 0.89 cm, mean 0.81 vs 1.14 cm, above 3 cm in
    2.8% vs 4.3%; for oblong targets the angle between the perceived and the true horizontal
    major axis median 7 vs 15 degrees, above 30 degrees in 4% vs 25%. (``flying_jump`` 0.02
    alone changed nothing; 0.006 found a little less than 0.01.)"""
    cluster_tolerance: float = 0.015
    """Metres: neighbouring pixels this close join one cluster (``perceive_frames``'). An
    obstacle hidden 0.5-4 cm behind the target shows its top above the target's: with 2 cm the
    two joined more often. Over 360 Table I worlds (24 per object, seed 3, 2-core CPU): target
    found 98.6% with 0.02, 98.9% with 0.015, 98.6% with 0.012; its horizontal centre more than
    3 cm off in 3.7%, 2.0%, 2.0% (worlds with a hidden obstacle: 5.7%, 2.3%, 2.3%); median error
    0.51, 0.53, 0.60 cm."""
    plane_threshold: float = 0.01
    split_touching: bool = False
    """Cut clusters along concave creases (``perceive_frames(split_touching=True)``), so that a
    neighbour touching the target is not taken with it."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WorldGeometry:
    """What the camera can see in each world (leading axis: world), world frame, metres. The
    object's parts are in its body's frame (``obj_pos``, ``obj_rot``): per kind, their centres,
    rotations and MuJoCo sizes (box: half extents; cylinder and capsule: radius, half length;
    sphere: radius); a mesh object's hull as triangles."""

    table_centre: jax.Array  # (3,) the table plane geom's centre
    table_half: jax.Array  # (2,) its half extents in x and y
    obj_pos: jax.Array  # (world, 3) the target's frame (its mesh's triangles are in it)
    obj_rot: jax.Array  # (world, 3, 3)
    # every part slot of the target and the free neighbours, world frame
    box_pos: jax.Array  # (world, B, 3)
    box_rot: jax.Array  # (world, B, 3, 3)
    box_half: jax.Array  # (world, B, 3)
    cyl_pos: jax.Array  # (world, C, 3)
    cyl_rot: jax.Array  # (world, C, 3, 3)
    cyl_half: jax.Array  # (world, C, 2)
    cap_pos: jax.Array  # (world, P, 3)
    cap_rot: jax.Array  # (world, P, 3, 3)
    cap_half: jax.Array  # (world, P, 2)
    sph_pos: jax.Array  # (world, S, 3)
    sph_radius: jax.Array  # (world, S)
    triangles: jax.Array  # (world, T, 3, 3) a mesh object's hull (T = 0 for parts)
    obs_pos: jax.Array  # (world, K, 3) vertical cylinders
    obs_half: jax.Array  # (world, K, 2)
    geom_ids: jax.Array  # (1 + B + C + P + S + (1 if T) + K,) table, parts by kind, mesh, obstacles
    target_ids: jax.Array  # the object's geom ids (the cast's answer where it sees the target)


def _quat_to_mat(q):
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _body_pose(qpos):
    """``(pos (world, 3), rot (world, 3, 3))`` of free joints ``qpos (world, 7)``."""
    q = jnp.asarray(qpos)
    return q[:, :3], _quat_to_mat(q[:, 3:] / jnp.linalg.norm(q[:, 3:], axis=-1, keepdims=True))


def world_geometry(model: mujoco.MjModel, worlds: Worlds) -> WorldGeometry:
    """The visible geometry of each world of ``worlds`` (built for ``model``)."""
    gid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
    K = worlds.mocap_pos.shape[1]
    obs = [gid(f"obstacle{k}") for k in range(K)]
    table = gid("table")
    slots = object_slot_ids(model)
    size = jnp.asarray(worlds.geom_size)
    pos = jnp.asarray(worlds.geom_pos)
    rot = _quat_to_mat(jnp.asarray(worlds.geom_quat))
    # each body with part slots (the target, then the free neighbours) and its pose
    bodies = [(slots, _body_pose(worlds.object_qpos))]
    for k, nb in enumerate(neighbour_bodies(model)):
        bodies.append((nb["slots"], _body_pose(worlds.neighbour_qpos[:, k])))

    def kind(k, n_size):
        out = []
        for body_slots, (b_pos, b_rot) in bodies:
            ids = np.asarray(body_slots.get(k, []), int)
            p = b_pos[:, None] + jnp.einsum("wij,wgj->wgi", b_rot, pos[:, ids])
            R = jnp.einsum("wij,wgjk->wgik", b_rot, rot[:, ids])
            out.append((p, R, size[:, ids, :n_size], ids))
        return tuple(jnp.concatenate([o[i] for o in out], 1) for i in range(3)), np.concatenate(
            [o[3] for o in out]
        )

    (box, box_ids), (cyl, cyl_ids) = kind("box", 3), kind("cylinder", 2)
    (cap, cap_ids), (sph, sph_ids) = kind("capsule", 2), kind("sphere", 1)
    tri = jnp.asarray(worlds.object_triangles)
    mesh_ids = [gid("object_mesh")] if tri.shape[1] else []
    target = [g for k in ("box", "cylinder", "capsule", "sphere") for g in slots.get(k, [])]
    target += mesh_ids
    parts = [int(g) for g in (*box_ids, *cyl_ids, *cap_ids, *sph_ids)]
    obj_pos, obj_rot = _body_pose(worlds.object_qpos)
    return WorldGeometry(
        table_centre=jnp.asarray(model.geom_pos[table], jnp.float32),
        table_half=jnp.asarray(model.geom_size[table, :2], jnp.float32),
        obj_pos=obj_pos,
        obj_rot=obj_rot,
        box_pos=box[0],
        box_rot=box[1],
        box_half=box[2],
        cyl_pos=cyl[0],
        cyl_rot=cyl[1],
        cyl_half=cyl[2],
        cap_pos=cap[0],
        cap_rot=cap[1],
        cap_half=cap[2],
        sph_pos=sph[0],
        sph_radius=sph[2][..., 0],
        triangles=tri,
        obs_pos=jnp.asarray(worlds.mocap_pos),
        obs_half=size[:, np.array(obs, int), :2],
        geom_ids=jnp.asarray([table, *parts, *mesh_ids, *obs], jnp.int32),
        target_ids=jnp.asarray(target, jnp.int32),
    )


def side_view(
    centre, table_z: float = TABLE_Z, distance: float = 0.6, theta_deg: float = 60.0
) -> dict[str, tuple[float, float, float]]:
    """GIGA's single side view of a workspace centred at ``centre`` (x, y) on the table: the
    camera ``distance`` from it (GIGA: r = 2 x 30 cm), ``theta_deg`` from the vertical (pi / 3),
    on the robot's side (-y), looking at it. Returns ``position`` and ``aim`` for
    :class:`CameraOptions`."""
    th = np.radians(theta_deg)
    aim = np.array([centre[0], centre[1], table_z], float)
    pos = aim + distance * np.array([0.0, -np.sin(th), np.cos(th)])
    return dict(position=tuple(float(v) for v in pos), aim=tuple(float(v) for v in aim))


def camera_poses(
    n: int,
    rng: np.random.Generator,
    calibration_deg=(1.0, 2.0),
    position=CAMERA_POS,
    aim=TABLE_AIM,
):
    """``(T_true (n, 4, 4), T_nominal (4, 4))``: the believed pose points the camera from
    ``position`` (default ``CAMERA_POS``) at ``aim`` (default :data:`TABLE_AIM`); each true pose
    is it rotated about the camera centre by a random axis and an angle drawn uniformly from
    ``calibration_deg``."""
    T_nom = tof.look_at(np.asarray(position, float), np.asarray(aim, float))
    T_true = np.repeat(T_nom[None], n, 0)
    for i in range(n):
        T_true[i, :3, :3] = random_rotation(rng, calibration_deg) @ T_nom[:3, :3]
    return T_true, T_nom


_BIG = 1e6


def _ray_box(o, d, half):
    """Entry distance of rays (o, d: (..., 3), box frame) into an axis-aligned box, else BIG."""
    inv = 1.0 / jnp.where(jnp.abs(d) < 1e-12, 1e-12, d)
    t1, t2 = (-half - o) * inv, (half - o) * inv
    tn = jnp.max(jnp.minimum(t1, t2), -1)
    tf = jnp.min(jnp.maximum(t1, t2), -1)
    hit = (tf >= jnp.maximum(tn, 0.0)) & (tn > 0)
    return jnp.where(hit, tn, _BIG)


def _ray_cylinder(o, d, r, h):
    """Entry distance of rays into a z-axis cylinder (radius r, half height h), else BIG."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1])
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r * r
    disc = b * b - 4 * a * c
    ts = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / (2 * jnp.where(a > 1e-12, a, 1.0))
    z_side = o[..., 2] + ts * d[..., 2]
    side = (disc >= 0) & (a > 1e-12) & (ts > 0) & (jnp.abs(z_side) <= h)
    t_side = jnp.where(side, ts, _BIG)
    dz = jnp.where(jnp.abs(d[..., 2]) < 1e-12, 1e-12, d[..., 2])
    t_cap = jnp.where(o[..., 2] > 0, h - o[..., 2], -h - o[..., 2]) / dz
    pc = o + t_cap[..., None] * d
    cap = (t_cap > 0) & (pc[..., 0] ** 2 + pc[..., 1] ** 2 <= r * r) & (jnp.abs(o[..., 2]) > h)
    return jnp.minimum(t_side, jnp.where(cap, t_cap, _BIG))


def _ray_sphere(o, d, r):
    """Entry distance of unit rays into a sphere of radius r at the origin, else BIG."""
    b = jnp.sum(o * d, -1)
    c = jnp.sum(o * o, -1) - r * r
    disc = b * b - c
    t = -b - jnp.sqrt(jnp.maximum(disc, 0.0))
    return jnp.where((disc >= 0) & (t > 0), t, _BIG)


def _ray_capsule(o, d, r, h):
    """Entry distance of unit rays into a z-axis capsule (radius r, half length h), else BIG."""
    side = _ray_cylinder(o, d, r, h)
    side = jnp.where(jnp.abs(o[..., 2] + side * d[..., 2]) <= h, side, _BIG)
    up = jnp.stack([jnp.zeros_like(h), jnp.zeros_like(h), h])
    caps = jnp.minimum(_ray_sphere(o - up, d, r), _ray_sphere(o + up, d, r))
    return jnp.minimum(side, caps)


def _ray_triangles(o, d, tri):
    """Entry distance of rays from one origin ``o (3,)`` along ``d (N, 3)`` into the nearest of
    triangles ``(T, 3, 3)`` (Moller and Trumbore; a degenerate triangle is never hit), else
    BIG: ``(N,)``."""

    def one(t):
        e1, e2 = t[1] - t[0], t[2] - t[0]
        p = jnp.cross(d, e2)
        det = p @ e1
        ok = jnp.abs(det) > 1e-12
        inv = 1.0 / jnp.where(ok, det, 1.0)
        s = o - t[0]
        u = (p @ s) * inv
        qv = jnp.cross(s, e1)
        v = (d @ qv) * inv
        dist = (e2 @ qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (dist > 0)
        return jnp.where(hit, dist, _BIG)

    return jnp.min(jax.vmap(one)(tri), 0)


def _cast_one(g: WorldGeometry, origin, dirs):
    """Ranges (inf: no hit) and geom ids (-1) of rays ``dirs (N, 3)`` from ``origin``."""
    # table: the plane's top face, bounded by its extent
    dz = jnp.where(jnp.abs(dirs[:, 2]) < 1e-12, -1e-12, dirs[:, 2])
    t_tab = (g.table_centre[2] - origin[2]) / dz
    p = origin + t_tab[:, None] * dirs
    on = jnp.all(jnp.abs(p[:, :2] - g.table_centre[:2]) <= g.table_half, -1) & (t_tab > 0)
    t_tab = jnp.where(on, t_tab, _BIG)

    # every part (the target's and the neighbours'), each in its own frame
    def parts(pos, rot, fn, *size):
        return jax.vmap(lambda p, R, *s: fn((origin - p) @ R, dirs @ R, *s))(pos, rot, *size)

    t_box = parts(g.box_pos, g.box_rot, _ray_box, g.box_half)
    t_cyl = parts(g.cyl_pos, g.cyl_rot, _ray_cylinder, g.cyl_half[..., 0], g.cyl_half[..., 1])
    t_cap = parts(g.cap_pos, g.cap_rot, _ray_capsule, g.cap_half[..., 0], g.cap_half[..., 1])
    t_sph = jax.vmap(lambda p, r: _ray_sphere(origin - p, dirs, r))(g.sph_pos, g.sph_radius)
    # a mesh target's hull, in its body's frame
    o_b = (origin - g.obj_pos) @ g.obj_rot
    d_b = dirs @ g.obj_rot
    t_mesh = [_ray_triangles(o_b, d_b, g.triangles)[None]] if g.triangles.shape[0] else []
    # obstacles: vertical cylinders (K of them)
    t_obs = jax.vmap(lambda pos, hh: _ray_cylinder(origin - pos, dirs, hh[0], hh[1]))(
        g.obs_pos, g.obs_half
    )
    t_all = jnp.concatenate([t_tab[None], t_box, t_cyl, t_cap, t_sph, *t_mesh, t_obs], 0)
    k = jnp.argmin(t_all, 0)
    t = jnp.min(t_all, 0)
    hit = t < _BIG
    return jnp.where(hit, t, jnp.inf), jnp.where(hit, g.geom_ids[k], -1)


_SHARED = ("table_centre", "table_half", "geom_ids", "target_ids")


def cast_worlds(geometry: WorldGeometry, T_world_camera, cam: tof.CameraIntrinsics = tof.SR4000):
    """Ray cast every world from its camera pose ``T_world_camera (world, 4, 4)``: ranges
    ``(world, H, W)`` (inf for no hit) and MuJoCo geom ids (-1), like :func:`sim.tof.cast_cpu`."""
    rays = jnp.asarray(tof.pixel_rays(cam), jnp.float32).reshape(-1, 3)
    T = jnp.asarray(T_world_camera, jnp.float32)

    def one(g, T):
        dist, gid = _cast_one(g, T[:3, 3], rays @ T[:3, :3].T)
        return dist.reshape(cam.height, cam.width), gid.reshape(cam.height, cam.width)

    axes = WorldGeometry(
        **{f.name: None if f.name in _SHARED else 0 for f in dataclasses.fields(WorldGeometry)}
    )
    with jax.numpy_rank_promotion("allow"):  # (3,) against (pixels, 3) throughout
        return jax.vmap(one, in_axes=(axes, 0))(geometry, T)


def perceive_worlds(
    model: mujoco.MjModel,
    worlds: Worlds,
    key,
    rng: np.random.Generator,
    opts: CameraOptions = CameraOptions(),
    devices=None,
    chunk: int | None = None,
):
    """Capture and perceive every world; returns ``(scene, found, extra)``: the planner's scenes
    (world frame, obstacles padded to the worlds' slot count), ``found (world,)`` and a dict with
    the frames' clouds, labels (-1 none, 0 table, k: cluster k - 1), camera poses, the
    target's cluster slot (``target_slot``, -1 where none was found), how many of that
    cluster's pixels the camera truly saw on the target (``target_pixels``, 0 where none was
    found), whether a found target is another object taken for it (``wrong_object``: none of
    its cluster's pixels saw the target), how many pixels saw the target in all
    (``target_pixels_seen``), and every cluster as the planner is told it (world frame:
    ``cluster_mean (world, slot + 1, 3)``, ``cluster_cov``; real where ``found_objects``) with
    the fitted table plane, ``plane_normal . x + plane_offset = 0``; device arrays. More than
    ``chunk`` worlds (default :data:`PERCEIVE_CHUNK`) go in chunks, each world as in one call;
    the chunks are split evenly over ``devices`` in order
    (:func:`gaussgrasp.devices.resolve_devices`: default every device of this process, ``1``:
    one), each world computed as on one device, and gathered on the first."""
    chunk = check_count("chunk", PERCEIVE_CHUNK if chunk is None else chunk, 1, 1 << 20)
    devs = resolve_devices(devices)
    n = worlds.object_qpos.shape[0]
    T_true, T_nom = camera_poses(n, rng, opts.calibration_deg, opts.position, opts.aim)
    slots = worlds.scene.obstacle_mask.shape[-1]
    k_noise, k_ransac = jax.random.split(key)
    per_world = dict(
        geometry=world_geometry(model, worlds),
        T_true=jnp.asarray(T_true, jnp.float32),
        target_true=jnp.asarray(worlds.object_qpos)[:, :3],
        noise_keys=jax.random.split(k_noise, n),
        ransac_keys=jax.random.split(k_ransac, n),
    )

    T_nom_j = jnp.asarray(T_nom, jnp.float32)
    brightness = jnp.asarray(tof.geom_brightness(model), jnp.float32)
    traced = _traced_options(opts)
    clustering = (
        opts.plane_threshold,
        opts.cluster_tolerance,
        opts.min_points,
        opts.flying_jump,
        opts.split_touching,
    )
    up_cam = tuple(float(v) for v in T_nom[2, :3])  # world z in the believed camera frame

    def run(a):
        return _perceive_jit(
            a["geometry"],
            a["T_true"],
            T_nom_j,
            a["target_true"],
            brightness,
            a["noise_keys"],
            a["ransac_keys"],
            traced,
            clustering,
            slots,
            up_cam,
        )

    if n <= chunk:
        return run(per_world)
    starts = range(0, n, chunk)
    per_dev = -(-len(starts) // len(devs))  # chunks per device, the last device's may be fewer
    parts = []
    for i, start in enumerate(starts):  # the last chunk padded with its last world
        rows = _chunk(per_world, np.minimum(np.arange(start, start + chunk), n - 1))
        if len(devs) > 1:
            rows = jax.device_put(rows, devs[i // per_dev])
        parts.append(run(rows))
    if len(devs) > 1:
        parts = jax.device_put(parts, devs[0])
    return jax.tree.map(lambda *xs: jnp.concatenate(xs)[:n], *parts)


PERCEIVE_CHUNK = 256
"""Worlds perceived by one compiled call: more go in chunks of this many, each world as it would
be in one call (its own noise and RANSAC keys). The ray cast holds about 30 MB a world among
dense free neighbours: 1500 worlds at once asked an 80 GB H100 for a 43 GiB buffer."""

_SHARED = ("table_centre", "table_half", "geom_ids", "target_ids")
"""``WorldGeometry``'s fields without a world axis."""


def _chunk(per_world: dict, take: np.ndarray) -> dict:
    """The worlds ``take`` of :func:`perceive_worlds`' per-world inputs."""
    g = per_world["geometry"]
    fields = {
        f.name: getattr(g, f.name)[take] for f in dataclasses.fields(g) if f.name not in _SHARED
    }
    out = {k: v[take] for k, v in per_world.items() if k != "geometry"}
    return dict(out, geometry=dataclasses.replace(g, **fields))


_SWITCHES = ("view_correction", "support", "front_strip", "level", "table_edge", "top_depth")


def _traced_options(opts: CameraOptions) -> dict:
    """The options that are arguments of the compiled perception, not constants of it: the
    switches, the noise and the target radius (one program serves every setting of them; the
    clustering's parameters and the slot count still compile their own)."""
    out = {k: jnp.asarray(bool(getattr(opts, k))) for k in _SWITCHES}
    out["noise"] = tuple(jnp.float32(v) for v in dataclasses.astuple(opts.noise))
    out["target_radius"] = jnp.float32(opts.target_radius)
    return out


@functools.partial(jax.jit, static_argnums=(8, 9, 10))
def _perceive_jit(*args):
    """:func:`_perceive` compiled, its ``clustering``, ``slots`` and ``up_cam`` static."""
    with jax.numpy_rank_promotion("allow"):
        return _perceive(*args)


PIXEL_ANGLE = float(np.radians(tof.SR4000.vfov_deg / tof.SR4000.height))
"""Radians: the SR4000's angle between neighbouring pixel rows (the standing extent's top-face
footprint, :func:`gaussgrasp.single_view.standing_extent`)."""


def _perceive(
    geometry,
    T_true,
    T_nom,
    target_true,
    brightness,
    noise_keys,
    ransac_keys,
    opts,
    clustering,
    slots,
    up_cam,
):
    """``noise_keys``, ``ransac_keys``: one key per world; ``opts``: :func:`_traced_options`'
    dict (traced); ``clustering``: ``(plane_threshold, cluster_tolerance, min_points,
    flying_jump, split_touching)`` (static)."""
    plane_threshold, cluster_tolerance, min_points, flying_jump, split = clustering
    noise = tof.ToFNoise(*opts["noise"])
    dist, gid = cast_worlds(geometry, T_true)
    clouds = jax.vmap(lambda k, d, g: tof.apply_noise(k, d, g, brightness, noise))(
        noise_keys, dist, gid
    )
    per = gg.perceive_frames(
        clouds,
        ransac_keys,
        up=up_cam,
        plane_threshold=plane_threshold,
        cluster_tolerance=cluster_tolerance,
        min_points=min_points,
        max_objects=slots + 1,
        flying_jump=flying_jump,
        split_touching=split,
    )
    support = opts["support"]
    mean_c, cov_c = jax.lax.cond(
        support,
        lambda: sv.standing_extent(
            clouds, per, slots + 1, opts["front_strip"], opts["top_depth"], PIXEL_ANGLE
        ),
        lambda: (per.mean, per.cov),
    )
    R, t = T_nom[:3, :3], T_nom[:3, 3]
    mean = mean_c @ R.T + t
    cov = jnp.einsum("ij,...jk,lk->...il", R, cov_c, R, precision="highest")
    n_w = per.plane_normal @ R.T  # plane n.x + offset = 0 in the camera frame
    off_w = per.plane_offset - jnp.sum(n_w * t, -1)
    no_yaw = jnp.zeros(mean.shape[:1], bool)

    def levelled():
        Rl = sv.level_rotation(n_w)

        def edge():  # the edge runs along world x: undo its yaw in the levelled frame
            pts = t + jnp.einsum("wij,whvj->whvi", Rl @ R, clouds)
            yaw, found = jax.vmap(sv.edge_yaw)(pts, per.labels == 0)
            return sv.yaw_rotation(-yaw) @ Rl, found  # a turn about the camera's vertical

        Rl2, found = jax.lax.cond(opts["table_edge"], edge, lambda: (Rl, no_yaw))
        return (*sv.level(mean, cov, n_w, off_w, t, Rl2), found)

    mean, cov, n_w, off_w, yaw_found = jax.lax.cond(
        opts["level"], levelled, lambda: (mean, cov, n_w, off_w, no_yaw)
    )
    # support includes its own view model
    mean, cov = jax.lax.cond(
        opts["view_correction"] & ~support,
        lambda: sv.correct_front_view(mean, cov, t, n_w[:, None, :]),
        lambda: (mean, cov),
    )
    # symmetric to float32's rounding: a GPU's matrix products round the two halves apart
    cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2))
    d_h = jnp.linalg.norm(mean[..., :2] - target_true[:, None, :2], axis=-1)
    d_h = jnp.where(per.object_mask, d_h, jnp.inf)
    ti = jnp.argmin(d_h, -1)
    found = per.plane_found & (jnp.min(d_h, -1) <= opts["target_radius"])
    # what the chosen cluster truly is: its pixels that the ray cast saw on the target
    on_target = jnp.isin(gid, geometry.target_ids)
    in_chosen = on_target & (per.labels == (ti + 1)[:, None, None])
    target_pixels = jnp.where(found, jnp.sum(in_chosen, (-2, -1)), 0)
    t_mean = jnp.take_along_axis(mean, ti[:, None, None], 1)[:, 0]
    t_cov = jnp.take_along_axis(cov, ti[:, None, None, None], 1)[:, 0]
    # obstacles: every other found cluster, in order, into the first slots
    others = per.object_mask & (jnp.arange(mean.shape[1])[None] != ti[:, None])
    order = jnp.argsort(~others, axis=-1, stable=True)[:, :slots]
    o_mask = jnp.take_along_axis(others, order, 1)
    o_mean = jnp.take_along_axis(mean, order[..., None], 1)
    o_cov = jnp.take_along_axis(cov, order[..., None, None], 1)
    o_mean = jnp.where(o_mask[..., None], o_mean, 0.0)
    o_cov = jnp.where(o_mask[..., None, None], o_cov, jnp.eye(3))
    # table height under the target, from the fitted plane
    nz = jnp.where(jnp.abs(n_w[:, 2]) > 1e-6, n_w[:, 2], 1.0)
    table_z = -(off_w + n_w[:, 0] * t_mean[:, 0] + n_w[:, 1] * t_mean[:, 1]) / nz
    # a world where nothing was found keeps a harmless scene (its trial is failed by the caller)
    t_mean = jnp.where(found[:, None], t_mean, target_true)
    t_cov = jnp.where(found[:, None, None], t_cov, (MIN_STD**2) * jnp.eye(3) * 100)
    table_z = jnp.where(found, table_z, TABLE_Z)
    scene = gg.Scene(
        target=Gaussian(t_mean, t_cov),
        obstacles=Gaussian(o_mean, o_cov),
        obstacle_mask=o_mask & found[:, None],
        table_z=table_z,
    )
    extra = dict(
        clouds=clouds,
        labels=per.labels,
        T_true=T_true,
        found_objects=per.object_mask,
        edge_found=yaw_found,
        target_slot=jnp.where(found, ti, -1),
        target_pixels=target_pixels,
        target_pixels_seen=jnp.sum(on_target, (-2, -1)),
        wrong_object=found & (target_pixels == 0),
        cluster_mean=mean,
        cluster_cov=cov,
        plane_normal=n_w,
        plane_offset=off_w,
    )
    return scene, found, extra
