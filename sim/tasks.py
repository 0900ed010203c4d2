"""Sec. VII's other scenes: the transport task's worlds and clearing a cluttered table.

Transport (``run_trials(..., task='transport')``, ``benchmarks/transport.py``): the object is
grasped as in Table I, then carried to a predefined place (``TransportParams.drop_position``) and put
down; one or two obstacle cylinders stand on the way between the object and the place
(:func:`transport_worlds`). The camera sees them; the vector field steers the palm, the fingers
and the carried object around them. Reported: put down at the place, and contact with an obstacle
on the way (the model lets the object and the obstacles collide).

Clearing (:func:`clear_tables`, ``benchmarks/clearing.py``): several of the paper's objects stand
close together; the robot picks them one after the other, front to back, capturing and perceiving
the table anew before each pick; a picked object leaves the table, a failed one stays where it
ended up. Every object is a free body (the clutter-removal loop, :mod:`sim.removal`): what a
grasp pushes stays pushed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

import gaussgrasp as gg

from .config import TrialConfig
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
    sample_worlds,
    with_layout,
)

__all__ = [
    "DROP_POSITION",
    "CLEARING_OBJECTS",
    "ClearingResults",
    "transport_worlds",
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


CLEARING_OBJECTS = "table1"
"""The objects a cleared table is drawn from: the paper's Table I set."""


@dataclasses.dataclass
class ClearingResults:
    """Per scene and object (in the scene's object order; a scene with fewer objects placed is
    padded with objects that are neither cleared nor lost nor picked): what happened."""

    objects: list[list[str]]
    cleared: np.ndarray
    """``(scene, object)``: picked and held (it leaves the table)."""
    lost: np.ndarray
    """``(scene, object)``: left the workspace or the table, or became non-finite."""
    picks: np.ndarray
    """``(scene, object)``: grasp actions (capture, perceive, plan, execute) spent on it."""
    pick_order: np.ndarray
    """``(scene, step)``: the object picked at each step (-1: none)."""
    passes: int
    seed: int
    wall_time_s: float
    device: str
    options: dict = dataclasses.field(default_factory=dict)

    def totals(self) -> dict[str, Any]:
        n_scenes, width = self.cleared.shape
        per_scene = self.cleared.sum(1)
        placed = [len(o) for o in self.objects]
        n_obj = int(sum(placed))
        return dict(
            scenes=int(n_scenes),
            objects_per_scene=int(width),
            objects=n_obj,
            cleared=int(self.cleared.sum()),
            lost=int(self.lost.sum()),
            mean_cleared_per_scene=float(per_scene.mean()) if n_scenes else 0.0,
            fully_cleared_scenes=int(sum(c == n for c, n in zip(per_scene, placed, strict=True))),
            cleared_histogram=[int((per_scene == k).sum()) for k in range(width + 1)],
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


def clear_tables(
    num_scenes: int,
    objects_per_scene: int = 4,
    *,
    seed: int,
    passes: int = 2,
    objects: str | Sequence[str | ObjectSpec] = CLEARING_OBJECTS,
    progress: bool = False,
    config: TrialConfig | None = None,
) -> ClearingResults:
    """Clear ``num_scenes`` random cluttered tables (Sec. VII-B) of ``objects_per_scene``
    objects each, drawn from ``objects`` at their own size, all scenes at once: the clutter
    removal loop (:func:`sim.removal.clutter_removal`, every object a free body) with the
    paper's order, the front-most reachable cluster first. Each step the head camera captures
    the table, ``perceive_frames`` finds the objects, and the arm executes the grasp (Sec. VI,
    with felt-contact re-plans); a held object leaves the table, a failed one stays where it
    ended up, and what the grasp pushed stays pushed. A scene ends when it is clear, when no
    reachable grasp is left, or after ``passes`` failed grasps in a row. ``config``: the
    episode's shape and numbers, the camera, ``vectorize`` and ``impl``."""
    from .removal import RemovalOptions, clutter_removal

    if not isinstance(num_scenes, (int, np.integer)) or num_scenes < 1:
        raise ValueError(f"num_scenes must be a positive integer; got {num_scenes!r}")
    if not isinstance(objects_per_scene, (int, np.integer)) or not 2 <= objects_per_scene <= 8:
        raise ValueError(
            f"objects_per_scene must be an integer from 2 to 8; got {objects_per_scene!r}"
        )
    if not isinstance(passes, (int, np.integer)) or passes < 1:
        raise ValueError(f"passes must be a positive integer; got {passes!r}")
    opts = RemovalOptions(
        objects_per_round=int(objects_per_scene),
        scale=(1.0, 1.0),
        pick="front",
        max_failures=passes,
    )
    res = clutter_removal(
        num_scenes, seed=seed, objects=objects, options=opts, config=config, progress=progress
    )
    n, width = len(res.objects), int(objects_per_scene)
    cleared = np.zeros((n, width), bool)
    lost = np.zeros((n, width), bool)
    picks = np.zeros((n, width), int)
    for s, status in enumerate(res.status):
        cleared[s, : len(status)] = [st == "cleared" for st in status]
        lost[s, : len(status)] = [st == "lost" for st in status]
    steps = 1 + max((g["step"] for g in res.grasps), default=-1)
    pick_order = np.full((n, steps), -1)
    for g in res.grasps:
        picks[g["round"], g["object"]] += 1
        pick_order[g["round"], g["step"]] = g["object"]
    return ClearingResults(
        objects=res.objects,
        cleared=cleared,
        lost=lost,
        picks=picks,
        pick_order=pick_order,
        passes=int(passes),
        seed=int(seed),
        wall_time_s=res.wall_time_s,
        device=res.device,
        options=res.options,
    )
