"""Sec. VII's other scenes: the transport task's worlds and clearing a cluttered table.

Transport (``run_trials(..., task='transport')``, ``benchmarks/transport.py``): the object is
grasped as in Table I, then carried to a predefined place (``TransportParams.drop_position``) and put
down; one or two obstacle cylinders stand on the way between the object and the place
(:func:`transport_worlds`). The camera sees them; the vector field steers the palm, the fingers
and the carried object around them. Reported: put down at the place, and contact with an obstacle
on the way (the model lets the object and the obstacles collide).

Clearing (:func:`clear_tables`, ``benchmarks/clearing.py``): several cylindrical objects stand
close together; the robot picks them one after the other, front to back, capturing and perceiving
the table anew before each pick; a picked object leaves the table, a failed one stays where it
ended up and is tried again in the next pass. The simulated world has one free body: at each pick
the target is free and the others are immovable cylinders of their size where they stand.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import jax
import mujoco
import numpy as np

import gaussgrasp as gg

from .config import TrialConfig, check_seed, executor_for
from .episode import EpisodeConfig, EpisodeParams
from .objects import ObjectSpec
from .world import (
    TABLE_Z,
    HomeClearance,
    WorldOptions,
    Worlds,
    obstacle_geoms,
    park_obstacle,
    place_obstacle,
    posed_covariance,
    sample_worlds,
    with_layout,
)

__all__ = [
    "DROP_POSITION",
    "CLEARING_OBJECTS",
    "ClearingResults",
    "transport_worlds",
    "random_layouts",
    "clear_tables",
]

DROP_POSITION = (-0.25, -0.05, TABLE_Z)
"""The transport task's place, metres, world frame: left of the objects' region, toward the arm's
home (the arm reaches it holding a side grasp)."""


def transport_config(**changes: Any) -> TrialConfig:
    """The transport task's :class:`sim.TrialConfig`: 5 s of carrying to :data:`DROP_POSITION`
    (unless ``changes``, fields of the config, say otherwise)."""
    params = changes.pop("params", EpisodeParams())
    if params.transport.drop_position == EpisodeParams().transport.drop_position:
        params = params.replace(**{"transport.drop_position": tuple(DROP_POSITION)})
    episode = changes.pop("episode", EpisodeConfig(transport_time=5.0))
    return TrialConfig(task="transport", episode=episode, params=params, **changes)


def transport_worlds(
    model: mujoco.MjModel,
    specs: list[ObjectSpec],
    object_index: np.ndarray,
    rng: np.random.Generator,
    opts: WorldOptions,
    drop_position=DROP_POSITION,
    num_in_way: tuple[int, int] = (1, 2),
) -> Worlds:
    """Table I's worlds without their random obstacles, and ``num_in_way`` (a range) obstacle
    cylinders on the way from the object to ``drop_position``: at 35-70% of the way, up to 3 cm to
    its side, radius 2.5-4 cm, height 8-18 cm, clear of the object and the place by 1.5 cm and of
    the resting arm by ``opts.home_clearance`` (where
    50 draws find no such spot, a world has one obstacle fewer). They are visible ('tof'
    perception sees them; 'exact' is told them)."""
    if opts.perception not in ("tof", "exact"):
        raise ValueError("the transport task needs perception 'tof' or 'exact'")
    K = opts.num_obstacles
    if K < num_in_way[1]:
        raise ValueError(
            f"num_obstacles={K} is fewer than the {num_in_way[1]} obstacles in the way"
        )
    quiet = dataclasses.replace(opts, p_hidden=0.0, max_visible=0)
    w = sample_worlds(model, specs, object_index, rng, quiet)
    mocap, size, rbound = np.array(w.mocap_pos), np.array(w.geom_size), np.array(w.geom_rbound)
    gids = [obstacle_geoms(model, k) for k in range(K)]
    home = HomeClearance(model, opts.home_clearance) if opts.home_clearance >= 0 else None
    drop = np.asarray(drop_position, np.float64)[:2]
    obj_q = np.asarray(w.object_qpos)
    true_scenes = []
    for i in range(len(object_index)):
        spec = specs[int(object_index[i])]
        start = obj_q[i, :2]
        way = drop - start
        length = float(np.linalg.norm(way))
        side = np.array([-way[1], way[0]]) / max(length, 1e-9)
        n = int(rng.integers(num_in_way[0], num_in_way[1] + 1))
        placed: list[tuple[np.ndarray, float]] = []
        means, covs = [], []
        for k in range(K):
            park_obstacle(mocap[i], size[i], rbound[i], gids[k], k)
        for k in range(n):
            for _ in range(50):
                r = rng.uniform(0.025, 0.04)
                h = rng.uniform(0.08, 0.18)
                p = start + rng.uniform(0.35, 0.7) * way + rng.uniform(-0.03, 0.03) * side
                clear = (
                    np.linalg.norm(p - start) > spec.radius + r + 0.015
                    and np.linalg.norm(p - drop) > spec.radius + r + 0.015
                    and all(np.linalg.norm(p - q) > r + rq + 0.01 for q, rq in placed)
                    and (home is None or home(p, r, h))
                )
                if clear:
                    break
            else:
                continue
            placed.append((p, r))
            place_obstacle(mocap[i], size[i], rbound[i], gids[k], k, p, r, h)
            means.append(mocap[i, k].copy())
            covs.append(np.diag([r * r / 4, r * r / 4, h * h / 12]))
        t = w.true_scene.target
        true_scenes.append(
            gg.Scene.create(
                np.asarray(t.mean[i]),
                np.asarray(t.cov[i]),
                np.reshape(means, (-1, 3)),
                np.reshape(covs, (-1, 3, 3)),
                TABLE_Z,
            )
        )
    return with_layout(w, obj_q, mocap, size, rbound, gg.Scene.stack(true_scenes))


CLEARING_OBJECTS = (
    "Pringles can",
    "Coffee can",
    "Soda can",
    "Ketchup bottle",
    "Water bottle",
    "Mug",
    "Plastic cup",
    "Salt shaker",
)
"""Table I's cylindrical objects (a standing object is an obstacle cylinder while another is
picked)."""


@dataclasses.dataclass
class ClearingResults:
    """Per scene and object (in the scene's object order): what happened."""

    objects: list[list[str]]
    cleared: np.ndarray
    """``(scene, object)``: picked and held (it leaves the table)."""
    lost: np.ndarray
    """``(scene, object)``: fell off the table or became non-finite (not tried again)."""
    picks: np.ndarray
    """``(scene, object)``: grasp actions (capture, perceive, plan, execute) spent on it."""
    pick_order: np.ndarray
    """``(scene, step)``: the object picked at each step (-1: nothing left to try)."""
    passes: int
    seed: int
    wall_time_s: float
    device: str
    options: dict = dataclasses.field(default_factory=dict)

    def totals(self) -> dict[str, Any]:
        n_scenes, n_obj = self.cleared.shape
        per_scene = self.cleared.sum(1)
        return dict(
            scenes=int(n_scenes),
            objects_per_scene=int(n_obj),
            objects=int(n_scenes * n_obj),
            cleared=int(self.cleared.sum()),
            lost=int(self.lost.sum()),
            mean_cleared_per_scene=float(per_scene.mean()) if n_scenes else 0.0,
            fully_cleared_scenes=int((per_scene == n_obj).sum()),
            cleared_histogram=[int((per_scene == k).sum()) for k in range(n_obj + 1)],
            picks=int(self.picks.sum()),
            picks_per_cleared=float(self.picks.sum() / max(1, self.cleared.sum())),
        )

    def to_dict(self) -> dict[str, Any]:
        return dict(
            task="clearing",
            passes=self.passes,
            seed=self.seed,
            device=self.device,
            wall_time_s=self.wall_time_s,
            options=self.options,
            total=self.totals(),
            scenes=[
                dict(
                    objects=self.objects[s],
                    cleared=[bool(v) for v in self.cleared[s]],
                    lost=[bool(v) for v in self.lost[s]],
                    picks=[int(v) for v in self.picks[s]],
                    order=[int(v) for v in self.pick_order[s]],
                )
                for s in range(len(self.objects))
            ],
        )

    def to_markdown(self) -> str:
        t = self.totals()
        hist = " / ".join(f"{k}: {v}" for k, v in enumerate(t["cleared_histogram"]))
        return "\n".join(
            [
                "| scenes | objects each | cleared | mean per scene | all cleared | lost | picks |",
                "|---|---|---|---|---|---|---|",
                f"| {t['scenes']} | {t['objects_per_scene']} | {t['cleared']}/{t['objects']} | "
                f"{t['mean_cleared_per_scene']:.2f} | {t['fully_cleared_scenes']}/{t['scenes']} | "
                f"{t['lost']} | {t['picks']} |",
                "",
                f"Scenes by objects cleared ({hist}).",
            ]
        )


def random_layouts(
    rng: np.random.Generator,
    radii: np.ndarray,
    region_x=(-0.15, 0.15),
    region_y=(0.0, 0.16),
    gap=(0.015, 0.05),
) -> np.ndarray:
    """``(object, 2)`` centres on the table for footprints of ``radii``: inside the region, each
    footprint at least a random ``gap`` (drawn per object) from those placed before it. Objects
    are placed one by one (200 draws each); a layout that gets stuck starts again."""
    radii = np.asarray(radii, np.float64)
    for _ in range(200):
        xy: list[np.ndarray] = []
        for r in radii:
            g = rng.uniform(*gap)
            for _ in range(200):
                p = np.array([rng.uniform(*region_x), rng.uniform(*region_y)])
                if all(np.linalg.norm(p - q) >= r + radii[k] + g for k, q in enumerate(xy)):
                    xy.append(p)
                    break
            else:
                break
        if len(xy) == len(radii):
            return np.stack(xy)
    raise ValueError(f"could not lay out {len(radii)} objects in the region; use fewer")


def _clearing_worlds(model, specs, target, poses, present, rng, opts) -> Worlds:
    """One world per scene: object ``target[s]`` free at ``poses[s, target]``, every other
    present object an immovable upright cylinder of its footprint and height where it stands."""
    n_scenes, n_obj = present.shape
    K = opts.num_obstacles
    flat = [spec for row in specs for spec in row]
    index = np.array([s * n_obj + int(target[s]) for s in range(n_scenes)])
    quiet = dataclasses.replace(opts, p_hidden=0.0, max_visible=0)
    w = sample_worlds(model, flat, index, rng, quiet)
    mocap, size, rbound = np.array(w.mocap_pos), np.array(w.geom_size), np.array(w.geom_rbound)
    gids = [obstacle_geoms(model, k) for k in range(K)]
    q = np.array(w.object_qpos, np.float64)
    scenes = []
    for s in range(n_scenes):
        i = int(target[s])
        q[s] = poses[s, i]
        t_cov = posed_covariance(specs[s][i], q[s, 3:])
        means, covs = [], []
        others = [j for j in range(n_obj) if j != i and present[s, j]]
        for k in range(K):
            park_obstacle(mocap[s], size[s], rbound[s], gids[k], k)
        for k, j in enumerate(others):
            r, h = specs[s][j].size_m[0] / 2, specs[s][j].size_m[2]
            place_obstacle(mocap[s], size[s], rbound[s], gids[k], k, poses[s, j, :2], r, h)
            means.append(mocap[s, k].copy())
            covs.append(np.diag([r * r / 4, r * r / 4, h * h / 12]))
        scenes.append(
            gg.Scene.create(
                q[s, :3], t_cov, np.reshape(means, (-1, 3)), np.reshape(covs, (-1, 3, 3)), TABLE_Z
            )
        )
    return with_layout(w, q, mocap, size, rbound, gg.Scene.stack(scenes))


def _clearing_args(num_scenes, objects_per_scene, seed, passes, objects, config):
    """:func:`clear_tables`' arguments checked: ``(pool of ObjectSpec, TrialConfig)``."""
    from .objects import resolve_objects

    check_seed(seed)
    if not isinstance(num_scenes, (int, np.integer)) or num_scenes < 1:
        raise ValueError(f"num_scenes must be a positive integer; got {num_scenes!r}")
    if not isinstance(objects_per_scene, (int, np.integer)) or objects_per_scene < 2:
        raise ValueError(f"objects_per_scene must be an integer >= 2; got {objects_per_scene!r}")
    if not isinstance(passes, (int, np.integer)) or passes < 1:
        raise ValueError(f"passes must be a positive integer; got {passes!r}")
    pool = resolve_objects(list(objects))
    if any(s.shape != "cylinder" for s in pool):
        bad = [s.name for s in pool if s.shape != "cylinder"]
        raise ValueError(f"clearing needs cylindrical objects (obstacles are cylinders); got {bad}")
    if objects_per_scene > len(pool):
        raise ValueError(
            f"objects_per_scene={objects_per_scene} > {len(pool)} objects to draw from"
        )
    cfg = TrialConfig() if config is None else config
    if not isinstance(cfg, TrialConfig):
        raise TypeError(f"config must be a sim.TrialConfig; got {type(cfg).__name__}")
    return pool, cfg


def clear_tables(
    num_scenes: int,
    objects_per_scene: int = 4,
    *,
    seed: int,
    passes: int = 2,
    objects: Sequence[str] = CLEARING_OBJECTS,
    progress: bool = False,
    config: TrialConfig | None = None,
) -> ClearingResults:
    """Clear ``num_scenes`` random cluttered tables of ``objects_per_scene`` objects each (drawn
    from ``objects``, cylinders only), all scenes at once on the device.

    Each step, every scene picks its front-most object (nearest the robot) that is still on the
    table and has been tried fewer than ``passes`` times: the head camera captures the table,
    ``perceive_frames`` finds the objects, the one at that object's place is the target and the
    rest obstacles, the planner plans and the arm executes (Sec. VI, with felt-contact re-plans).
    A held object leaves the table; a failed one stays where it ended up (a knocked-over object
    is, while another is picked, an upright cylinder of its footprint there). Steps go on until no
    scene has an object left to try. ``config``: the episode's shape and numbers, the camera
    ``vectorize`` and ``impl`` of a :class:`sim.TrialConfig` (its world options are the clearing's own:
    the closed loop, an obstacle slot for every other object)."""
    from .camera import perceive_worlds

    pool, cfg = _clearing_args(num_scenes, objects_per_scene, seed, passes, objects, config)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    K = max(3, objects_per_scene - 1)
    wopts = WorldOptions(perception="tof", num_obstacles=K)
    camera_opts = cfg.camera_options(wopts)
    params = cfg.params
    ex = executor_for(pool, cfg.episode, cfg.vectorize, K, impl=cfg.impl)
    n, m = int(num_scenes), int(objects_per_scene)
    specs = [[pool[j] for j in rng.choice(len(pool), m, replace=False)] for _ in range(n)]
    poses = np.zeros((n, m, 7))
    for s in range(n):
        radii = np.array([sp.radius for sp in specs[s]])
        xy = random_layouts(rng, radii)
        for j, sp in enumerate(specs[s]):
            poses[s, j] = [*xy[j], TABLE_Z + sp.rest_height + 0.0005, 1.0, 0.0, 0.0, 0.0]
    present = np.ones((n, m), bool)
    cleared = np.zeros((n, m), bool)
    lost = np.zeros((n, m), bool)
    picks = np.zeros((n, m), int)
    order = []
    for step in range(m * passes):
        eligible = present & (picks < passes)
        if not eligible.any():
            break
        # front first: the smallest y (nearest the robot and the camera)
        target = np.argmin(np.where(eligible, poses[:, :, 1], np.inf), axis=1)
        active = eligible.any(axis=1)
        order.append(np.where(active, target, -1))
        if progress:
            print(f"step {step + 1}: {int(active.sum())} scenes picking", flush=True)
        worlds = _clearing_worlds(ex.model, specs, target, poses, present, rng, wopts)
        key, k_cam, k_ex = jax.random.split(key, 3)
        scene, found, _ = perceive_worlds(ex.model, worlds, k_cam, rng, camera_opts)
        worlds = dataclasses.replace(worlds, scene=scene)
        out = jax.device_get(ex(worlds, params, k_ex))
        ok = np.asarray(out.success) & np.asarray(found)
        final = np.asarray(out.object_qpos, np.float64)
        for s in np.where(active)[0]:
            i = int(target[s])
            picks[s, i] += 1
            if ok[s]:
                cleared[s, i], present[s, i] = True, False
                continue
            q = final[s]
            # off the table (1.2 x 0.9 m at the origin) or not finite: not tried again
            off_table = (
                not np.all(np.isfinite(q)) or q[2] < TABLE_Z or abs(q[0]) > 0.6 or abs(q[1]) > 0.45
            )
            if off_table:
                lost[s, i], present[s, i] = True, False
            else:
                poses[s, i] = q
    pick_order = np.stack(order, 1) if order else np.zeros((n, 0), int)
    return ClearingResults(
        objects=[[sp.name for sp in row] for row in specs],
        cleared=cleared,
        lost=lost,
        picks=picks,
        pick_order=pick_order,
        passes=int(passes),
        seed=int(seed),
        wall_time_s=time.perf_counter() - t0,
        device=str(jax.devices()[0].device_kind),
        options=dataclasses.asdict(cfg.episode),
    )
