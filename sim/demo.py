"""``gaussgrasp demo``: the paper's loop on one cluttered table, on whatever JAX device there is.

Four of the paper's Table I objects stand close together on the table. Each in turn is the target:
the SR4000 on the head sees the table (the arm out of view, a 1-2 degree calibration error),
``perceive_frames`` finds the objects, the one at the target's place becomes the target and the
others obstacles, the planner chooses a grasp, and the arm executes it in MJX with torque-sensed
collisions, re-plans and retries, the pinch, the lift and the hold. The other objects are
immovable upright cylinders that hold them (``ObjectSpec.footprint_radius``), at their places
(the simulated world has one free object).

Prints each object's outcome and writes ``sim_demo.png`` (the camera's frame, and a top view with
the perceived Gaussians, every attempt's grasp and every felt contact), a rendered clip of each
object's last round (``sim_demo_<object>.gif``, MuJoCo's offscreen renderer: :mod:`sim.clips`)
and the first world's camera frame as ``sim_demo_frame.npy`` (organized, camera frame), which
``gaussgrasp viz --cloud`` opens.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

import gaussgrasp as gg

from .camera import CameraOptions, perceive_worlds
from .clips import render_clip, shown_steps
from .config import check_seed, executor_for
from .episode import EpisodeConfig, EpisodeParams
from .objects import ObjectSpec, resolve_objects
from .rounds import next_round_worlds
from .world import (
    TABLE_Z,
    WorldOptions,
    Worlds,
    obstacle_geoms,
    place_obstacle,
    sample_worlds,
    with_layout,
)

__all__ = ["DEFAULT_OBJECTS", "DEFAULT_LAYOUT", "clutter_worlds", "run_sim_demo"]

DEFAULT_OBJECTS = ("Paper Towel", "Can of Peas", "Soup Box (Heisse Tasse)", "Nivea Shower gel")
DEFAULT_LAYOUT = ((-0.12, 0.06), (0.0, 0.02), (0.12, 0.05), (-0.01, 0.16))
"""Object centres (x, y), metres, world frame: three in a row, 4-5 cm apart, one behind the
middle one (its approaches pass the can in front; a tall one: a short one there is hidden)."""


def clutter_worlds(
    model, specs: Sequence[ObjectSpec], layout, rng: np.random.Generator, opts: WorldOptions
) -> Worlds:
    """One world per object of a table layout: that object is the free target at its place, the
    others are obstacle cylinders that hold them (their footprint radius and height) at theirs."""
    n = len(specs)
    K = opts.num_obstacles
    if n - 1 > K:
        raise ValueError(f"a layout of {n} objects needs a model with {n - 1} obstacles; has {K}")
    if len(layout) != n:
        raise ValueError(f"layout has {len(layout)} places for {n} objects")
    quiet = dataclasses.replace(opts, p_hidden=0.0, max_visible=0)
    w = sample_worlds(model, list(specs), np.arange(n), rng, quiet)
    obj_q = np.array(w.object_qpos)
    size, rbound = np.array(w.geom_size), np.array(w.geom_rbound)
    mocap = np.array(w.mocap_pos)
    obs_gid = [obstacle_geoms(model, k) for k in range(K)]
    true_scenes = []
    for i, spec in enumerate(specs):
        obj_q[i, :2] = layout[i]
        means, covs = [], []
        for k, j in enumerate(o for o in range(n) if o != i):
            r, h = specs[j].footprint_radius, specs[j].size_m[2]
            place_obstacle(mocap[i], size[i], rbound[i], obs_gid[k], k, layout[j], r, h)
            means.append(mocap[i, k])
            covs.append(np.diag([r * r / 4, r * r / 4, h * h / 12]))
        true_scenes.append(
            gg.Scene.create(obj_q[i, :3], spec.covariance(0.0), means, covs, TABLE_Z)
        )
    return with_layout(w, obj_q, mocap, size, rbound, gg.Scene.stack(true_scenes))


def _bar(i: int, n: int, label: str, t0: float) -> None:
    width = 24
    fill = int(width * i / n)
    sys.stdout.write(
        f"\r[{'#' * fill}{'.' * (width - fill)}] {i}/{n} {label:<38} {time.perf_counter() - t0:5.0f} s"
    )
    sys.stdout.flush()


def run_sim_demo(
    out: Path = Path("gaussgrasp_out"),
    seed: int = 0,
    objects: Sequence[str] = DEFAULT_OBJECTS,
    layout=DEFAULT_LAYOUT,
    retry: bool = True,
    progress: bool = True,
    rounds: int = 2,
    clips: bool = True,
    **config,
) -> list[dict]:
    """Grasp every object of one cluttered table in turn; returns one dict per object (name,
    success, attempts, collisions, perceived, rounds, clip) and writes ``out/sim_demo.png`` and,
    with ``clips``, a GIF of each object's last round (``clip``: its path; None where MuJoCo
    cannot render, which is said). A failed object is tried again, the whole action (capture,
    perception, plan, execution) from where it ended up, up to ``rounds`` times in all.
    ``config``: fields of :class:`sim.episode.EpisodeConfig` (hold_time, max_attempts, ...)."""
    if not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"rounds must be a positive integer; got {rounds!r}")
    check_seed(seed)
    t0 = time.perf_counter()
    specs = resolve_objects(list(objects))
    cfg = EpisodeConfig(**{"record": bool(clips), **config})
    K = max(3, len(specs) - 1)
    wopts = WorldOptions(perception="tof", num_obstacles=K)
    ex = executor_for(specs, cfg, "auto", K)
    rng = np.random.default_rng(seed)
    worlds = clutter_worlds(ex.model, specs, layout, rng, wopts)
    n = len(specs)
    params = EpisodeParams(retry=retry)
    key = jax.random.key(seed + 1)
    rows: list[dict] = [{} for _ in range(n)]
    outs: list = [None] * n
    last: list = [None] * n  # each object's last round: (its world, its outcome), for the clip
    first = None  # the first round's worlds and frame: the picture shows them
    steps, done_steps = n * rounds, 0
    for r in range(rounds):
        todo = [i for i in range(n) if not rows[i].get("success")]
        if not todo:
            break
        if r > 0:  # from where the failed objects ended up, seen anew
            final = np.stack([np.asarray(outs[i].object_qpos[0]) for i in range(n)])
            worlds = next_round_worlds(worlds, final, specs, wopts)
        if progress:
            _bar(done_steps, steps, f"round {r + 1}: camera + perception", t0)
        key, k_cam = jax.random.split(key)
        scene, found, extra = perceive_worlds(ex.model, worlds, k_cam, rng, CameraOptions())
        worlds = dataclasses.replace(worlds, scene=scene)
        if first is None:
            first = (worlds, np.asarray(extra["clouds"][0]))
        for i in todo:
            if progress:
                label = f"round {r + 1}: grasping {specs[i].name}"
                _bar(done_steps, steps, label + (" (compiling)" if done_steps == 0 else ""), t0)
            one = jax.tree_util.tree_map(lambda a, i=i: a[i : i + 1], worlds)
            key, sub = jax.random.split(key)
            o = jax.device_get(ex(one, params, sub))
            last[i] = (one, o)
            prev = rows[i]
            if r == 0:
                outs[i] = o  # the picture shows the first round's attempts
            else:
                outs[i] = dataclasses.replace(outs[i], object_qpos=o.object_qpos)
            rows[i] = dict(
                name=specs[i].name,
                success=bool(o.success[0]) and bool(found[i]),
                attempts=prev.get("attempts", 0) + int(o.attempts[0]),
                collisions=prev.get("collisions", 0) + int(o.collisions[0]),
                perceived=prev.get("perceived", False) or bool(found[i]),
                lifted_cm=round(100 * float(o.object_height[0]), 1),
                rounds=r + 1,
                clip=None,
            )
            done_steps += 1
        done_steps = (r + 1) * n
    if progress:
        _bar(steps, steps, "done", t0)
        print()
    worlds, frame = first
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sim_demo.png"
    _plot(worlds, specs, layout, outs, rows, frame, path)
    np.save(out / "sim_demo_frame.npy", frame)  # the camera's frame: gaussgrasp viz --cloud
    if clips and cfg.record:
        if progress:
            _bar(steps, steps, "rendering the clips", t0)
        try:
            _write_clips(ex, last, specs, rows, out)
        except RuntimeError as e:
            print(f"\nno clips: {e}")
        if progress:
            print()
    print(f"{'object':<26} {'result':<8} rounds  attempts  felt collisions")
    for r in rows:
        res = "lifted" if r["success"] else ("unseen" if not r["perceived"] else "failed")
        print(
            f"{r['name']:<26} {res:<8} {r['rounds']:>6}  {r['attempts']:>8}  {r['collisions']:>15}"
        )
    done = sum(r["success"] for r in rows)
    print(
        f"{done}/{n} grasped in {time.perf_counter() - t0:.0f} s ({jax.devices()[0].platform}, compile included)"
    )
    print(f"picture: {path}; the camera frame: {out / 'sim_demo_frame.npy'}")
    made = [str(r["clip"]) for r in rows if r["clip"] is not None]
    if made:
        print(f"clips: {', '.join(made)}")
    return rows


def _write_clips(ex, last, specs, rows, out: Path) -> None:
    """A GIF of each object's last round (``last``: its world and outcome, recorded) into
    ``out``, its path in its row's 'clip'."""
    for i, (one, o) in enumerate(last):
        row = rows[i]
        tr = o.traces
        keep = shown_steps(tr["phase"][0], tr["qpos"][0], ex.attempt_steps())
        slug = re.sub(r"[^a-z0-9]+", "_", specs[i].name.lower()).strip("_")
        row["clip"] = render_clip(
            ex.model,
            one,
            0,
            np.asarray(tr["qpos"][0])[keep],
            ex.dt,
            out / f"sim_demo_{slug}.gif",
            title=f"{specs[i].name}: {'lifted' if row['success'] else 'failed'}",
        )


def _plot(worlds, specs, layout, outs, rows, cloud, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Ellipse

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.5))
    depth = np.linalg.norm(cloud, axis=-1)
    ax0.imshow(depth, cmap="viridis")
    ax0.set_title("simulated SR4000 frame (range, m; NaN = no return)")
    ax0.axis("off")
    cmap = plt.get_cmap("tab10")
    for i, spec in enumerate(specs):
        c = cmap(i)
        ax1.add_patch(Circle(layout[i], spec.footprint_radius, fc=(*c[:3], 0.15), ec=c, lw=1))
        m = np.asarray(worlds.scene.target.mean[i])
        cov = np.asarray(worlds.scene.target.cov[i])[:2, :2]
        val, vec = np.linalg.eigh(cov)
        ang = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
        ax1.add_patch(
            Ellipse(
                m[:2],
                4 * math.sqrt(val[1]),
                4 * math.sqrt(val[0]),
                angle=ang,
                fc="none",
                ec=c,
                ls="--",
                lw=1.2,
            )
        )
        o = outs[i]
        att = int(o.attempts[0])
        gp = np.asarray(o.grasp_position[0])[:att]
        gr = np.asarray(o.grasp_rotation[0])[:att]
        for a in range(att):
            z = gr[a][:, 2]  # approach axis
            ax1.annotate(
                "",
                xy=gp[a, :2],
                xytext=gp[a, :2] - 0.06 * z[:2],
                arrowprops=dict(arrowstyle="->", color=c, lw=1.0 + a),
            )
        cp = np.asarray(o.contact_points[0])[:att]
        cp = cp[np.all(np.isfinite(cp), -1)]
        if len(cp):
            ax1.scatter(cp[:, 0], cp[:, 1], marker="x", color=c, s=40)
        r = rows[i]
        ax1.text(
            layout[i][0],
            layout[i][1] + spec.footprint_radius + 0.01,
            f"{spec.name}: {'lifted' if r['success'] else 'failed'} (round {r['rounds']}; "
            f"{att} att. in round 1)",
            ha="center",
            fontsize=8,
            color=c,
        )
    ax1.set_aspect("equal")
    ax1.set_xlim(-0.25, 0.25)
    ax1.set_ylim(-0.12, 0.25)
    ax1.set_xlabel("x (m)")
    ax1.set_ylabel("y (m), the robot stands at y = -0.65")
    ax1.set_title(
        "top view: objects, perceived 2-sigma (dashed), grasps (arrows), felt contacts (x)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
