"""Clutter removal, the protocol on which learned grasp detectors report (VGN, Breyer et al.,
CoRL 2020; GIGA, Jiang et al., RSS 2021), run with the paper's loop: :func:`clutter_removal`.

A round: a few objects stand on the table in a 30 x 30 cm workspace ('packed': upright at a
random yaw, each scaled by a factor drawn from 0.7-0.9, a placement that touches an object already
placed or the arm at home drawn again; 'pile': scaled 0.8-1.0, dropped one by one at random
orientations into a box around the workspace, which is then taken away). Until the workspace is empty, no grasp is found, or two
grasps in a row fail, each grasp is the whole action: the head camera captures the table,
``perceive_frames`` finds the clusters, the planner plans a grasp of each cluster with the
others as obstacles, and the cluster whose best reachable grasp costs least is the target; the
arm executes that grasp (Sec. VI, felt contacts re-planned). A lifted object leaves the table.
Every object is a free body: the others stay where the grasp left them, and one whose centre
left the workspace (or the table) is gone, not cleared.

Metrics (over a run's rounds): grasp success rate GSR = successes / grasps executed, declutter
rate DR = successes / objects placed.

Where this differs from VGN's and GIGA's protocol (to say beside their numbers): the objects are
the paper's (or any made of parts), scaled as theirs, not their 40 test meshes; the gripper
(the paper's 3-finger hand, or with ``EpisodeConfig(gripper='parallel')`` a Franka Hand sized
parallel jaw, :class:`sim.grippers.ParallelJawDims`) is on the arm and approaches from its home
pose (a failed approach is a failed grasp), not free-floating and spawned 5 cm back along the
approach; the camera is the robot's
head camera (the simulated SR4000, about 1.3 m from the workspace at about 50 degrees from the
vertical), not a view 60 cm away at 60 degrees; success is the paper's (lifted and held for the
hold time), not "an object between the fingers and the opening above 10% after a 10 cm lift".

With ``peer=sim.peers.planner.VGNOptions(weights=...)`` VGN chooses every grasp instead (its own
views, TSDF, network and detection; :mod:`sim.peers`), executed blind by the same arm and jaw.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
import weakref
from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import gaussgrasp as gg
from gaussgrasp.devices import resolve_devices

from .camera import perceive_worlds, side_view
from .config import TrialConfig, check_seed, checked_config, executor_for
from .episode.params import as_arrays
from .episode.replan import choose, reach_pose
from .grippers import Gripper
from .models import PINCH_HAND
from .objects import ObjectSpec, resolve_objects
from .parts import Part
from .results import failure_reasons_of
from .world import (
    SLOT_FIELDS,
    TABLE_Z,
    Worlds,
    _at_home,
    _stack_scenes,
    neighbour_bodies,
    object_slot_ids,
    parked_qpos,
    per_world_rows,
    posed_covariance,
    resting_qpos,
    set_free_body,
    set_world_qpos,
    size_object,
)

__all__ = [
    "RemovalOptions",
    "RemovalResults",
    "clutter_removal",
    "packed_layout",
    "pile_layout",
    "layout_worlds",
    "scaled",
    "PROTOCOL_SCALE",
]

PROTOCOL_SCALE = {"packed": (0.7, 0.9), "pile": (0.8, 1.0)}
"""The objects' scale factors of VGN's scene generation, by scene."""


@dataclasses.dataclass(frozen=True)
class RemovalOptions:
    """A clutter-removal run's scenes and rules (the defaults are VGN's and GIGA's)."""

    scene: Literal["packed", "pile"] = "packed"
    """'packed': upright objects at random yaw, none touching (VGN's "packed" scenes); 'pile':
    objects dropped one by one at random orientations into a box around the workspace, which
    is then taken away (:func:`pile_layout`)."""
    objects_per_round: int = 5
    """Objects drawn per round (with replacement from the set); one that finds no place is
    left out, so a round may hold fewer (:attr:`RemovalResults.objects`)."""
    workspace: float = 0.30
    """Side of the square workspace, metres."""
    centre: tuple[float, float] = (0.0, 0.07)
    """Its centre on the table (world x, y; Table I's region's centre, in the arm's reach)."""
    place_margin: float = 0.08
    """Objects' centres are drawn this far in from the workspace's edges (VGN: 8 cm)."""
    scale: tuple[float, float] | None = None
    """Each object's size factor, drawn uniformly (default: :data:`PROTOCOL_SCALE`'s)."""
    gap: float = 0.002
    """Metres a placed object keeps from the others (MuJoCo C's exact distance)."""
    place_tries: int = 20
    """Placements drawn for an object before it is left out."""
    max_failures: int = 2
    """A round ends after this many failed grasps in a row."""
    pick: Literal["cost", "front"] = "cost"
    """Which cluster is grasped: 'cost' (the cheapest reachable grasp, the planner's own
    measure) or 'front' (the reachable cluster nearest the robot)."""
    home_clearance: float = 0.01
    """Metres every placed object keeps from the arm and hand at home."""
    clusters: int = 8
    """The clusters considered per grasp (largest first, as ``perceive_frames`` orders them)."""
    view: Literal["head", "side"] = "head"
    """The camera: 'head' (the robot's head camera, the config's ``CameraOptions``) or 'side'
    (GIGA's single side view: 60 cm from the workspace's centre at 60 degrees from the
    vertical, on the robot's side; :func:`sim.camera.side_view`)."""

    def __post_init__(self):
        if self.view not in ("head", "side"):
            raise ValueError(f"view must be 'head' or 'side'; got {self.view!r}")
        if self.scene not in PROTOCOL_SCALE:
            raise ValueError(f"scene must be one of {sorted(PROTOCOL_SCALE)}; got {self.scene!r}")
        if not isinstance(self.objects_per_round, (int, np.integer)) or not (
            1 <= self.objects_per_round <= 8
        ):
            raise ValueError(
                f"objects_per_round must be an integer from 1 to 8; got {self.objects_per_round!r}"
            )
        for name in ("workspace", "place_margin", "gap", "home_clearance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number of metres; got {v!r}")
        if not self.workspace > 2 * self.place_margin:
            raise ValueError(
                f"workspace ({self.workspace}) must exceed twice place_margin ({self.place_margin})"
            )
        lo, hi = self.scale_range()
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.2 <= lo <= hi <= 1.5):
            raise ValueError(
                f"scale must be (lo, hi) with 0.2 <= lo <= hi <= 1.5; got {self.scale}"
            )
        for name, lo_ in (("place_tries", 1), ("max_failures", 1), ("clusters", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < lo_:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
        if self.pick not in ("cost", "front"):
            raise ValueError(f"pick must be 'cost' or 'front'; got {self.pick!r}")

    def scale_range(self) -> tuple[float, float]:
        lo, hi = PROTOCOL_SCALE[self.scene] if self.scale is None else self.scale
        return float(lo), float(hi)

    def contains(self, xy) -> bool:
        """Whether a point (world x, y) lies in the workspace."""
        d = np.abs(np.asarray(xy, float)[:2] - np.asarray(self.centre, float))
        return bool(np.all(d <= self.workspace / 2))


def scaled(spec: ObjectSpec, s: float) -> ObjectSpec:
    """``spec`` with every length times ``s`` and its mass times ``s**3`` (the same density);
    objects of parts only."""
    if spec.shape == "mesh":
        raise ValueError(f"{spec.name}: clutter removal takes objects of parts, not meshes")
    if s == 1.0:
        return spec
    size = tuple(float(v) * s for v in spec.size_m)
    parts = None
    if spec.parts is not None:
        parts = tuple(
            Part(p.kind, tuple(v * s for v in p.size), tuple(v * s for v in p.pos), p.quat)
            for p in spec.parts
        )
    return dataclasses.replace(spec, size_m=size, mass=spec.mass * s**3, parts=parts)


@dataclasses.dataclass
class Placed:
    """One object of a round: its scaled solid, where it is, its friction and what became of it
    ('on' the table, 'cleared' by a grasp, 'lost': out of the workspace or non-finite)."""

    spec: ObjectSpec
    qpos: np.ndarray
    friction: float
    status: str = "on"


class _Placer:
    """Does an object at a pose keep ``gap`` from those placed before it and ``clearance``
    from the arm and hand at home? MuJoCo C's exact geom distances, on a copy of the model: the
    candidate in the object body's slots, the placed ones in the neighbours'."""

    def __init__(self, model: mujoco.MjModel, clearance: float):
        self.obj = object_slot_ids(model)
        self.nbs = neighbour_bodies(model)
        first = self.obj[next(k for k, v in self.obj.items() if v)][0]
        self.m, self.d, self.robot = _at_home(model, first)
        self.qadr = int(model.jnt_qposadr[model.joint("object").id])
        self.clearance = float(clearance)

    def _put(self, spec, slots, qadr, qpos):
        m = self.m
        size_object(spec, slots, m.geom_size, m.geom_pos, m.geom_quat, m.geom_rbound)
        self.d.qpos[qadr : qadr + 7] = qpos

    def clear_of_arm(self, spec: ObjectSpec, qpos) -> bool:
        """The object at ``qpos`` keeps ``clearance`` from the arm and hand at home."""
        return self.fits(spec, qpos, [], 0.0)

    def fits(self, spec: ObjectSpec, qpos, placed: Sequence[Placed], gap: float) -> bool:
        if len(placed) > len(self.nbs):
            raise ValueError(f"the model holds {len(self.nbs) + 1} objects; got {len(placed) + 1}")
        self._put(spec, self.obj, self.qadr, qpos)
        for k, nb in enumerate(self.nbs):
            if k < len(placed):
                self._put(placed[k].spec, nb["slots"], nb["qadr"], placed[k].qpos)
            else:
                self._put(None, nb["slots"], nb["qadr"], parked_qpos(k))
        mujoco.mj_kinematics(self.m, self.d)
        mine = [g for ids in self.obj.values() for g in ids]
        dist = lambda a, b, cap: mujoco.mj_geomDistance(self.m, self.d, a, b, cap, None)  # noqa: E731
        c = self.clearance
        if any(dist(g, r, c) < c for g in mine for r in self.robot):
            return False
        for k in range(len(placed)):
            theirs = [g for ids in self.nbs[k]["slots"].values() for g in ids]
            if any(dist(g, h, gap + 1e-3) < gap for g in mine for h in theirs):
                return False
        return True


def packed_layout(
    rng: np.random.Generator, pool: Sequence[ObjectSpec], opts: RemovalOptions, placer: _Placer
) -> list[Placed]:
    """One packed round: ``opts.objects_per_round`` objects drawn from ``pool`` (with
    replacement), each scaled, upright at a random yaw with its centre in the workspace's inner
    square, drawn again where it would touch one placed before it or the arm at home (up to
    ``opts.place_tries`` times, then left out). Friction: the object's times 0.85-1.15."""
    lo, hi = opts.scale_range()
    half = opts.workspace / 2 - opts.place_margin
    centre = np.asarray(opts.centre, float)
    placed: list[Placed] = []
    for _ in range(opts.objects_per_round):
        spec = scaled(pool[int(rng.integers(len(pool)))], float(rng.uniform(lo, hi)))
        friction = spec.friction * float(rng.uniform(0.85, 1.15))
        for _ in range(opts.place_tries):
            xy = centre + rng.uniform(-half, half, 2)
            yaw = float(rng.uniform(-math.pi, math.pi)) if spec.shape != "cylinder" else 0.0
            q = resting_qpos(spec, xy, yaw)
            if placer.fits(spec, q, placed, opts.gap):
                placed.append(Placed(spec, q, friction))
                break
    return placed


PILE_DROP_HEIGHT = 0.20
"""Metres above the table from which a pile's objects are dropped (VGN: 20 cm)."""
PILE_WALL_HEIGHT = 0.15
"""Metres: the walls of the box that holds a pile while it forms."""


def _walls_xml(opts: RemovalOptions) -> str:
    """Four thin walls around the workspace (the pile's box), named ``pile_wall{k}``."""
    cx, cy = opts.centre
    h, t, H = opts.workspace / 2, 0.005, PILE_WALL_HEIGHT
    z = TABLE_Z + H / 2
    walls = [
        (cx, cy + h + t, h + 2 * t, t),
        (cx, cy - h - t, h + 2 * t, t),
        (cx + h + t, cy, t, h),
        (cx - h - t, cy, t, h),
    ]
    return "\n".join(
        f'<geom name="pile_wall{k}" type="box" pos="{x:g} {y:g} {z:g}" size="{sx:g} {sy:g} {H / 2:g}" '
        'class="env" rgba="0.8 0.8 0.8 0.3"/>'
        for k, (x, y, sx, sy) in enumerate(walls)
    )


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    """A rotation drawn uniformly (w, x, y, z): a normalized 4D Gaussian."""
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


class _Dropper:
    """MuJoCo C's physics of a pile forming: the grasping world (arm up out of the way) with
    the pile's box around the workspace; the objects in the object body and the neighbours'."""

    def __init__(self, model: mujoco.MjModel, opts: RemovalOptions, hand: Gripper = PINCH_HAND):
        from .models import arm_hand_model

        self.opts = opts
        n_nb = len(neighbour_bodies(model))
        slots = _slots_of(model)
        self.model = arm_hand_model(
            hand=hand,
            object_slots=slots,
            num_obstacles=0,
            num_neighbours=n_nb,
            extra_worldbody=_walls_xml(opts),
        )
        self.walls = [self.model.geom(f"pile_wall{k}").id for k in range(4)]
        self.nbs = neighbour_bodies(self.model)
        self.clear = _Placer(model, opts.home_clearance)

    def drop(self, rng: np.random.Generator, objects: list[Placed]) -> list[Placed]:
        """``objects`` dropped one after the other (1 s each) from :data:`PILE_DROP_HEIGHT` at
        random orientations over the workspace's middle third, then 1 s more without the box;
        returns those that came to rest in the workspace, on the table and clear of the arm
        at home, at their poses."""
        if not objects:
            return []
        from .world import apply_to_model

        m = copy.deepcopy(self.model)
        w = layout_worlds(m, [objects], [0])
        apply_to_model(m, w, 0)
        d = mujoco.MjData(m)
        d.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
        d.ctrl[:7] = d.qpos[:7]
        set_world_qpos(m, d, w, 0)
        bodies = [m.body("object").id] + [nb["body"] for nb in self.nbs]
        qadr = [int(m.jnt_qposadr[m.joint("object").id])] + [nb["qadr"] for nb in self.nbs]
        dadr = [int(m.jnt_dofadr[m.joint("object").id])] + [nb["dofadr"] for nb in self.nbs]
        for b in bodies[1 : len(objects)]:  # the later ones wait weightless, parked
            m.body_gravcomp[b] = 1.0
        third = self.opts.workspace / 6
        steps = round(1.0 / m.opt.timestep)
        for i in range(len(objects)):
            xy = np.asarray(self.opts.centre) + rng.uniform(-third, third, 2)
            d.qpos[qadr[i] : qadr[i] + 7] = [*xy, TABLE_Z + PILE_DROP_HEIGHT, *_random_quat(rng)]
            d.qvel[dadr[i] : dadr[i] + 6] = 0.0
            m.body_gravcomp[bodies[i]] = 0.0
            for _ in range(steps):
                mujoco.mj_step(m, d)
        m.geom_contype[self.walls] = 0
        m.geom_conaffinity[self.walls] = 0
        for _ in range(steps):
            mujoco.mj_step(m, d)
        out = []
        for i, p in enumerate(objects):
            q = d.qpos[qadr[i] : qadr[i] + 7].copy()
            q[3:] /= np.linalg.norm(q[3:])
            if np.all(np.isfinite(q)) and q[2] > TABLE_Z and self.opts.contains(q[:2]):
                out.append(Placed(p.spec, q, p.friction))
        return [p for p in out if self.clear.clear_of_arm(p.spec, p.qpos)]


def _slots_of(model: mujoco.MjModel):
    """The :class:`sim.models.ObjectSlots` that ``model``'s object body was built with."""
    from .models import ObjectSlots

    ids = object_slot_ids(model)
    return ObjectSlots(**{k: len(v) for k, v in ids.items()})


def pile_layout(
    rng: np.random.Generator, pool: Sequence[ObjectSpec], opts: RemovalOptions, dropper: _Dropper
) -> list[Placed]:
    """One pile round: ``opts.objects_per_round`` objects drawn from ``pool`` (with
    replacement), each scaled, dropped into the box (:meth:`_Dropper.drop`, MuJoCo C); those
    that end outside the workspace (or too near the arm at home) are left out, as VGN removes
    them."""
    lo, hi = opts.scale_range()
    objects = []
    for _ in range(opts.objects_per_round):
        spec = scaled(pool[int(rng.integers(len(pool)))], float(rng.uniform(lo, hi)))
        parked = parked_qpos(len(objects))
        objects.append(Placed(spec, parked, spec.friction * float(rng.uniform(0.85, 1.15))))
    return dropper.drop(rng, objects)


def layout_worlds(
    model: mujoco.MjModel, layouts: Sequence[Sequence[Placed]], targets: Sequence[int]
) -> Worlds:
    """One world per layout: its object ``targets[w]`` in the model's object body, every other
    object of it still on the table a free neighbour (in layout order), the model's other
    neighbours unused (weightless, shrunk, parked). ``scene`` and ``true_scene`` both hold the
    true Gaussians (the camera's perception replaces ``scene``)."""
    n = len(layouts)
    nbs = neighbour_bodies(model)
    slots = object_slot_ids(model)
    bid = model.body("object").id
    obj_dof = int(model.jnt_dofadr[model.joint("object").id])
    rows = per_world_rows(model, n)
    cache: dict = {}
    object_qpos = np.zeros((n, 7))
    nb_qpos = np.array([[parked_qpos(k) for k in range(len(nbs))] for _ in range(n)])
    nb_qpos = nb_qpos.reshape(n, len(nbs), 7)
    nb_index = np.full((n, len(nbs)), -1)
    object_index = np.zeros(n, int)
    targets_g, obstacles_g = [], []

    def put(w, body, dof, geoms, p: Placed):
        size_object(p.spec, geoms, *(rows[k][w] for k in SLOT_FIELDS))
        set_free_body(model, rows, w, body, dof, geoms, p.spec, p.friction, cache, id(p.spec))

    for w, (layout, t) in enumerate(zip(layouts, targets, strict=True)):
        t = int(t)
        if not (0 <= t < len(layout)):
            raise IndexError(f"world {w}: target {t} is not one of its {len(layout)} objects")
        others = [i for i, p in enumerate(layout) if i != t and p.status == "on"]
        if len(others) > len(nbs):
            raise ValueError(
                f"world {w}: {len(others) + 1} objects but the model holds {len(nbs) + 1}"
            )
        put(w, bid, obj_dof, slots, layout[t])
        object_qpos[w], object_index[w] = layout[t].qpos, t
        targets_g.append((layout[t].qpos[:3], posed_covariance(layout[t].spec, layout[t].qpos[3:])))
        means, covs = [], []
        for k, nb in enumerate(nbs):
            if k < len(others):
                p = layout[others[k]]
                put(w, nb["body"], nb["dofadr"], nb["slots"], p)
                rows["body_gravcomp"][w, nb["body"]] = 0.0
                nb_qpos[w, k], nb_index[w, k] = p.qpos, others[k]
                means.append(p.qpos[:3])
                covs.append(posed_covariance(p.spec, p.qpos[3:]))
            else:
                size_object(None, nb["slots"], *(rows[k][w] for k in SLOT_FIELDS))
                rows["body_gravcomp"][w, nb["body"]] = 1.0
        obstacles_g.append((means, covs))
    true_scene = _stack_scenes(targets_g, obstacles_g)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return Worlds(
        **{k: f32(v) for k, v in rows.items()},
        object_qpos=f32(object_qpos),
        mocap_pos=f32(np.zeros((n, 0, 3))),
        neighbour_qpos=f32(nb_qpos),
        neighbour_index=jnp.asarray(nb_index, jnp.int32),
        hidden=jnp.zeros((n, len(nbs)), bool),
        scene=true_scene,
        true_scene=true_scene,
        object_index=jnp.asarray(object_index, jnp.int32),
        object_triangles=jnp.zeros((n, 0, 3, 3), jnp.float32),
    )


@dataclasses.dataclass
class RemovalResults:
    """One run of rounds: per round its objects and what became of them, every grasp in order,
    and why each round ended."""

    objects: list[list[str]]
    """Per round, the objects placed (names; scaled copies of the set's)."""
    status: list[list[str]]
    """Per round and object at the end: 'cleared', 'lost' (left the workspace or the table, or
    non-finite) or 'on' (still there)."""
    grasps: list[dict]
    """Every grasp executed: ``round``, ``step``, ``object`` (index in the round), ``name``,
    ``success``, ``reason`` (why it failed, :data:`sim.results.FAILURE_REASONS`; '' for a
    success), ``cost`` (the chosen grasp's), ``miss`` (metres, the chosen cluster's centre to
    the object taken for it, horizontally), ``attempts``."""
    end: list[str]
    """Per round: 'cleared' (nothing left), 'no grasp' (no cluster, or none reachable),
    'failures' (``max_failures`` in a row) or 'steps' (the step limit)."""
    seed: int
    wall_time_s: float
    device: str
    options: dict = dataclasses.field(default_factory=dict)
    timings: dict = dataclasses.field(default_factory=dict)

    def totals(self) -> dict[str, Any]:
        n_obj = sum(len(o) for o in self.objects)
        n_grasps = len(self.grasps)
        ok = sum(bool(g["success"]) for g in self.grasps)
        reasons: dict[str, int] = {}
        for g in self.grasps:
            if not g["success"]:
                reasons[g["reason"]] = reasons.get(g["reason"], 0) + 1
        ends = {e: self.end.count(e) for e in ("cleared", "no grasp", "failures", "steps")}
        return dict(
            rounds=len(self.objects),
            objects=n_obj,
            grasps=n_grasps,
            successes=ok,
            gsr=ok / n_grasps if n_grasps else 0.0,
            dr=ok / n_obj if n_obj else 0.0,
            lost=sum(s.count("lost") for s in self.status),
            round_ends=ends,
            failure_reasons=reasons,
        )

    def to_dict(self) -> dict[str, Any]:
        return dict(
            task="clutter_removal",
            seed=self.seed,
            device=self.device,
            wall_time_s=self.wall_time_s,
            options=self.options,
            timings=self.timings,
            total=self.totals(),
            rounds=[
                dict(objects=o, status=s, end=e)
                for o, s, e in zip(self.objects, self.status, self.end, strict=True)
            ],
            grasps=self.grasps,
        )


_CHOOSERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""The compiled choice per executor (:func:`_chooser`)."""


def _chooser(ex):
    """The compiled choice of a grasp for a batch of scenes (``choose``: the planner's seeds,
    the best whose grasp and pre-grasp poses IK reaches from home): ``(cost, reachable)``."""
    if ex not in _CHOOSERS:
        rig = ex.rig

        def f(p, scenes):
            with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
                q = jnp.asarray(rig.q_home, jnp.float32)
                g, ok, _, _ = jax.vmap(lambda sc: choose(p, rig, sc, q))(scenes)
            return g.cost, ok & g.feasible & jnp.isfinite(g.cost)

        _CHOOSERS[ex] = jax.jit(f)
    return _CHOOSERS[ex]


def _cluster_scenes(extra, rounds: np.ndarray, C: int, slots: int):
    """Per round of ``rounds`` and cluster ``c < C``: the planner's scene with cluster ``c`` the
    target and the others obstacles (host ``Scene`` s stacked, ``rounds x C``), whether the
    cluster is real, and its centre."""
    mean = np.asarray(extra["cluster_mean"], np.float64)
    cov = np.asarray(extra["cluster_cov"], np.float64)
    mask = np.asarray(extra["found_objects"], bool)
    n_w, off = np.asarray(extra["plane_normal"], np.float64), np.asarray(extra["plane_offset"])
    scenes, real, centres = [], np.zeros((len(rounds), C), bool), np.zeros((len(rounds), C, 3))
    for i, w in enumerate(rounds):
        ids = np.flatnonzero(mask[w])[:C]
        for c in range(C):
            k = ids[c] if c < len(ids) else (ids[0] if len(ids) else 0)
            real[i, c] = c < len(ids)
            others = [j for j in np.flatnonzero(mask[w]) if j != k]
            nz = n_w[w, 2] if abs(n_w[w, 2]) > 1e-6 else 1.0
            tz = -(off[w] + n_w[w, 0] * mean[w, k, 0] + n_w[w, 1] * mean[w, k, 1]) / nz
            tz = float(tz) if real[i, c] and math.isfinite(tz) else TABLE_Z
            m_k = mean[w, k] if real[i, c] else np.array([0.0, 0.07, TABLE_Z + 0.05])
            c_k = cov[w, k] if real[i, c] else 1e-4 * np.eye(3)
            centres[i, c] = m_k
            o_m = mean[w, others] if real[i, c] else np.zeros((0, 3))
            o_c = cov[w, others] if real[i, c] else np.zeros((0, 3, 3))
            scenes.append(gg.Scene.create(m_k, c_k, o_m, o_c, tz, max_obstacles=slots))
    return gg.Scene.stack(scenes), real, centres


def _nearest_on(layout: Sequence[Placed], point, axes: int = 2) -> tuple[int, float]:
    """The object still on the table whose centre lies nearest ``point`` (horizontally; in 3-D
    with ``axes=3``), and how far."""
    best, dist = -1, math.inf
    for i, p in enumerate(layout):
        if p.status == "on":
            d = float(np.linalg.norm(p.qpos[:axes] - np.asarray(point)[:axes]))
            if d < dist:
                best, dist = i, d
    return best, dist


def _choose_targets(opts, layouts, idx, ok, cost, centres, end) -> dict:
    """Per round ``r`` of ``idx`` (row ``i``): the cluster grasped, the cheapest reachable
    (``pick='cost'``) or the reachable one nearest the robot ('front'), and the object on the
    table nearest it: ``{r: (flat scene index i * C + c, object, miss in metres, cost)}``. A
    round with no reachable cluster ends ('no grasp', in ``end``)."""
    C = ok.shape[1]
    chosen = {}
    for i, r in enumerate(idx):
        if not ok[i].any():
            end[r] = "no grasp"
            continue
        key = cost[i] if opts.pick == "cost" else centres[i, :, 1]
        c = int(np.argmin(np.where(ok[i], key, np.inf)))
        obj, miss = _nearest_on(layouts[r], centres[i, c])
        chosen[r] = (i * C + c, obj, miss, float(cost[i, c]))
    return chosen


def _settle(layout: list[Placed], obj: int, success: bool, object_qpos, neighbour_qpos, opts):
    """A round's objects after a grasp of ``obj``: a success leaves the table, every other
    object on it (the target too if it failed) is where the grasp left it (the neighbours in
    :func:`layout_worlds`' order), and one that left the workspace or the table, or became
    non-finite, is lost."""
    if success:
        layout[obj].status = "cleared"
    else:
        layout[obj].qpos = np.asarray(object_qpos, np.float64)
    others = [i for i, p in enumerate(layout) if i != obj and p.status == "on"]
    for k, i in enumerate(others):
        layout[i].qpos = np.asarray(neighbour_qpos[k], np.float64)
    for p in layout:
        q = p.qpos
        if p.status == "on" and (
            not np.all(np.isfinite(q)) or q[2] < TABLE_Z or not opts.contains(q[:2])
        ):
            p.status = "lost"


def _filled(layouts: list[list[Placed]]) -> list[list[Placed]]:
    """``layouts`` with an empty round (nothing could be placed; it never runs) holding the
    first non-empty round's objects, so that every world of the batch can be built."""
    filler = next((lay for lay in layouts if lay), None)
    if filler is None:
        raise ValueError("no object could be placed in any round: the workspace is too small")
    return [lay if lay else filler for lay in layouts]


def clutter_removal(
    rounds: int,
    *,
    seed: int,
    objects: str | ObjectSpec | Sequence[str | ObjectSpec] = "table1",
    options: RemovalOptions | None = None,
    config: TrialConfig | None = None,
    progress: bool = False,
    peer=None,
    devices=None,
) -> RemovalResults:
    """Run ``rounds`` rounds of clutter removal (see the module docstring), all at once: each
    step captures, perceives, chooses and executes one grasp in every round still going (one
    compiled perception, choice and episode program for the batch).

    ``objects``: the set the rounds draw from ('table1', names, :class:`sim.ObjectSpec` s of
    parts). ``config``: the episode's shape and numbers, the camera, ``vectorize`` and ``impl``
    (its world options are the protocol's own). ``peer``: a :class:`sim.peers.planner.VGNOptions`
    to let VGN choose every grasp (its own views and TSDF; the grasp executed blind through the
    same arm, gripper and MJX program, :attr:`Worlds.given_grasp`) instead of gaussgrasp's
    perception and planner. ``devices``: where each step's episodes and the camera's chunks of
    worlds run, split over them (:func:`gaussgrasp.devices.resolve_devices`: default every
    device of this process, ``1``: one; the choice runs on the first). Returns
    :class:`RemovalResults`."""
    opts, cfg, pool, devs = _checked_removal(rounds, seed, objects, options, config, devices)
    t0 = time.perf_counter()
    timings = dict(layout=0.0, perception=0.0, choice=0.0, execution=0.0)
    n_nb = opts.objects_per_round - 1
    ex = executor_for(pool, cfg.episode, cfg.vectorize, 0, max(1, n_nb), impl=cfg.impl)
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    layouts = _draw_layouts(ex, rng, pool, opts, int(rounds))
    timings["layout"] += time.perf_counter() - t0
    n = int(rounds)
    end = ["" for _ in range(n)]
    for r in range(n):
        if not layouts[r]:
            end[r] = "cleared"  # nothing could be placed: nothing to clear
    fails = np.zeros(n, int)
    grasps: list[dict] = []
    last_target = np.zeros(n, int)
    camera_opts = cfg.camera_options()
    if opts.view == "side":
        camera_opts = dataclasses.replace(camera_opts, **side_view(opts.centre))
    params = as_arrays(cfg.params)
    planner = _peer_planner(peer, opts, timings)
    slots = 16
    C = int(opts.clusters)
    max_steps = 3 * opts.objects_per_round + 2
    for step in range(max_steps):
        active = np.array([end[r] == "" for r in range(n)])
        if not active.any():
            break
        if progress:
            print(f"step {step + 1}: {int(active.sum())} rounds grasping", flush=True)
        t_part = time.perf_counter()
        _first_standing(layouts, active, last_target)
        worlds = layout_worlds(ex.model, _filled(layouts), last_target)
        timings["layout"] += time.perf_counter() - t_part
        key, k_cam, k_ex = jax.random.split(key, 3)
        if planner is not None:
            t_part = time.perf_counter()
            chosen, worlds = _peer_step(
                planner, ex, worlds, layouts, active, last_target, end, timings, params
            )
            timings["choice"] += time.perf_counter() - t_part
            params_run = cfg.params.replace(retry=False)  # VGN's grasp, executed blind
        else:
            chosen, worlds = _gaussgrasp_step(
                ex, worlds, layouts, active, last_target, end, opts, camera_opts, params, C,
                slots, k_cam, rng, timings, progress, devs,
            )  # fmt: skip
            params_run = cfg.params
        if not chosen:
            continue
        run = np.array(sorted(chosen))
        t_part = time.perf_counter()
        out = jax.device_get(ex(worlds, params_run, k_ex, only=run, devices=devs))
        timings["execution"] += time.perf_counter() - t_part
        reasons = _grasp_failures(out, chosen, run, layouts)
        _book(grasps, chosen, run, out, reasons, layouts, opts, fails, end, step)
    end = [e or "steps" for e in end]
    if planner is not None:
        per = timings.pop("planning_per_scene")
        timings["planning_per_scene_mean"] = float(np.mean(per)) if per else 0.0
    return RemovalResults(
        objects=[[p.spec.name for p in lay] for lay in layouts],
        status=[[p.status for p in lay] for lay in layouts],
        grasps=grasps,
        end=end,
        seed=int(seed),
        wall_time_s=time.perf_counter() - t0,
        device=str(jax.devices()[0].device_kind),
        options=dict(removal=dataclasses.asdict(opts), episode=dataclasses.asdict(cfg.episode)),
        timings=timings,
    )


def _peer_planner(peer, opts: RemovalOptions, timings: dict):
    """VGN's planner on the workspace where ``peer`` asks for it (and a list in ``timings`` for
    its planning time per scene), else None: gaussgrasp chooses."""
    if peer is None:
        return None
    from .peers.planner import VGNPlanner

    timings["planning_per_scene"] = []
    return VGNPlanner(peer, opts.centre, opts.workspace)


def _first_standing(layouts: list[list[Placed]], active: np.ndarray, last_target: np.ndarray):
    """In each active round, ``last_target`` := its first object still on the table (the world's
    target slot; the rest are its neighbours), in place."""
    for r in np.flatnonzero(active):
        last_target[r] = next(i for i, p in enumerate(layouts[r]) if p.status == "on")


def _checked_removal(rounds, seed, objects, options, config, devices):
    """:func:`clutter_removal`'s arguments checked before anything runs: ``(options, config,
    the object pool, the devices)``."""
    check_seed(seed)
    devs = resolve_devices(devices)  # a bad choice is named before anything runs
    if not isinstance(rounds, (int, np.integer)) or rounds < 1:
        raise ValueError(f"rounds must be a positive integer; got {rounds!r}")
    opts = RemovalOptions() if options is None else options
    if not isinstance(opts, RemovalOptions):
        raise TypeError(f"options must be a sim.RemovalOptions; got {type(opts).__name__}")
    cfg = checked_config(config)
    pool = resolve_objects(objects)
    meshes = [s.name for s in pool if s.shape == "mesh"]
    if meshes:
        raise ValueError(
            f"clutter removal takes objects of parts (free neighbours); got meshes {meshes}"
        )
    return opts, cfg, pool, devs


def _draw_layouts(ex, rng, pool, opts: RemovalOptions, rounds: int) -> list:
    """Every round's objects and their poses, drawn from ``rng`` round after round: dropped
    into a box and settled (``'pile'``) or placed upright apart (``'packed'``)."""
    if opts.scene == "pile":
        dropper = _Dropper(ex.model, opts, ex.rig.gripper)
        return [pile_layout(rng, pool, opts, dropper) for _ in range(rounds)]
    placer = _Placer(ex.model, opts.home_clearance)
    return [packed_layout(rng, pool, opts, placer) for _ in range(rounds)]


def _grasp_failures(out, chosen, run, layouts) -> np.ndarray:
    """Why each grasp of ``run`` failed ('' where it lifted), its object's tilt counted from
    where it stood (a pile's objects start tilted)."""
    start = np.array([layouts[r][chosen[r][1]].qpos for r in run])
    return failure_reasons_of(
        out.success,
        out.finite,
        out.reached,
        out.unreachable,
        None,
        out.held_up,
        out.object_qpos,
        start_qpos=start,
    )


def _gaussgrasp_step(
    ex,
    worlds,
    layouts,
    active,
    last_target,
    end,
    opts,
    camera_opts,
    params,
    C,
    slots,
    k_cam,
    rng,
    timings,
    progress,
    devices=None,
):
    """gaussgrasp's choice for every active round: the camera (its chunks of worlds split over
    ``devices``), the clusters, the planner's cheapest reachable grasp of each
    (:func:`_choose_targets`). Returns ``(chosen, worlds)``, the worlds with the chosen
    clusters' scenes."""
    n = len(layouts)
    t_part = time.perf_counter()
    _, _, extra = perceive_worlds(ex.model, worlds, k_cam, rng, camera_opts, devices=devices)
    timings["perception"] += time.perf_counter() - t_part
    t_part = time.perf_counter()
    idx = np.flatnonzero(active)
    scenes, real, centres = _cluster_scenes(extra, idx, C, slots)
    cost, ok = jax.device_get(_chooser(ex)(params, scenes))
    cost = np.asarray(cost).reshape(len(idx), C)
    ok = np.asarray(ok).reshape(len(idx), C) & real
    timings["choice"] += time.perf_counter() - t_part
    if progress:
        print(
            "  clusters found / reachable per round: "
            + " ".join(f"{int(real[i].sum())}/{int(ok[i].sum())}" for i in range(len(idx))),
            flush=True,
        )
    chosen = _choose_targets(opts, layouts, idx, ok, cost, centres, end)
    for r, (_, obj, _, _) in chosen.items():
        last_target[r] = obj
    if not chosen:
        return chosen, worlds
    worlds = layout_worlds(ex.model, _filled(layouts), last_target)
    take = np.array([chosen.get(r, (0,))[0] for r in range(n)])
    picked = jax.tree.map(lambda x, take=take: x[take], scenes)
    return chosen, dataclasses.replace(worlds, scene=picked)


_REACHERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""The compiled reach check of given poses per executor (:func:`_reacher`)."""


def _reacher(ex):
    """The compiled check of a batch of grasp poses ``(pos (n, 3), R (n, 3, 3))``: whether IK
    reaches each and its pre-grasp pose from the home joints themselves (``reach_pose``'s
    ``ok_here``). A pose that IK reaches only from another start configuration is refused: the
    controller moves locally from home, and on such poses it stalls short of the pre-grasp
    ('grasp pose not reached')."""
    if ex not in _REACHERS:
        rig = ex.rig

        def f(p, pos, R):
            with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
                q = jnp.asarray(rig.q_home, jnp.float32)
                return jax.vmap(lambda a, b: reach_pose(p, rig, a, b, q)["ok_here"])(pos, R)

        _REACHERS[ex] = jax.jit(f)
    return _REACHERS[ex]


def _peer_step(planner, ex, worlds, layouts, active, last_target, end, timings, params):
    """VGN's choice for every active round (:class:`sim.peers.planner.VGNPlanner`): of its
    detections, best first, the first whose grasp and pre-grasp poses IK reaches from the home
    joints (:func:`_reacher`), and the object on the table nearest the
    middle of its jaws the target. A round where it detects nothing reachable ends ('no
    grasp'). Returns ``(chosen, worlds)`` (``chosen`` as :func:`_choose_targets`' with the
    negated quality as the cost), the worlds carrying the grasps (``given_grasp``) and, as the
    planner's scene, a small Gaussian at the jaws' middle with no obstacles (VGN knows no
    objects)."""
    n = len(layouts)
    idx = np.flatnonzero(active)
    found, per_scene = planner.plan(ex.model, worlds, idx)
    timings["planning_per_scene"].append(per_scene)
    depth = float(ex.rig.hand.points[7][2])  # the palm centre to a fingertip, along z
    cand = [(i, k) for i, g in enumerate(found) if g is not None for k in range(len(g["quality"]))]
    ok = np.zeros(0, bool)
    if cand:
        P = np.stack([found[i]["position"][k] for i, k in cand])
        Rs = np.stack([found[i]["rotation"][k] for i, k in cand])
        ok = np.asarray(
            _reacher(ex)(params, jnp.asarray(P, jnp.float32), jnp.asarray(Rs, jnp.float32))
        )
    pos = np.tile(np.array([0.0, 0.07, TABLE_Z + 0.1]), (n, 1))
    rot = np.tile(np.eye(3), (n, 1, 1))
    mid = pos.copy()
    chosen = {}
    for i, r in enumerate(idx):
        first = next((k for (j, k), good in zip(cand, ok, strict=True) if j == i and good), None)
        if first is None:
            end[r] = "no grasp"
            continue
        g = found[i]
        pos[r], rot[r] = g["position"][first], g["rotation"][first]
        mid[r] = pos[r] + 0.5 * depth * rot[r][:, 2]
        best, dist = _nearest_on(layouts[r], mid[r], axes=3)
        chosen[r] = (i, best, dist, -float(g["quality"][first]))
        last_target[r] = best
    if not chosen:
        return chosen, worlds
    worlds = layout_worlds(ex.model, _filled(layouts), last_target)
    slots = int(worlds.scene.obstacle_mask.shape[-1])
    none3, none33 = np.zeros((0, 3)), np.zeros((0, 3, 3))
    scenes = [
        gg.Scene.create(mid[r], (0.02**2) * np.eye(3), none3, none33, TABLE_Z, max_obstacles=slots)
        for r in range(n)
    ]
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    worlds = dataclasses.replace(
        worlds, scene=gg.Scene.stack(scenes), given_grasp=(f32(pos), f32(rot))
    )
    return chosen, worlds


def _book(grasps, chosen, run, out, reasons, layouts, opts, fails, end, step):
    """Each executed grasp's record, the round's objects settled, its end decided."""
    for j, r in enumerate(run):
        _, obj, miss, c_cost = chosen[r]
        success = bool(out.success[j])
        layout = layouts[r]
        _settle(layout, obj, success, out.object_qpos[j], out.neighbour_qpos[j], opts)
        grasps.append(
            dict(
                round=int(r),
                step=step,
                object=int(obj),
                name=layout[obj].spec.name,
                success=success,
                reason=reasons[j],
                cost=c_cost,
                miss=miss,
                attempts=int(out.attempts[j]),
            )
        )
        fails[r] = 0 if success else fails[r] + 1
        if not any(p.status == "on" for p in layout):
            end[r] = "cleared"
        elif fails[r] >= opts.max_failures:
            end[r] = "failures"
