"""Shapes nobody designed: irregular meshes generated from a seed, each through the closed loop
(the simulated SR4000 casts the mesh's hull, perceive, plan, MJX execution with torque-sensed
retries), all in one compiled program; success per shape class.

    python benchmarks/meshes.py --per-class 4 --seed 0 --json benchmarks/results/meshes_cpu.json

Classes (every one with a flat base, so that it stands where it is put; sizes a 13 cm hand can
close around): 'rock' (the hull of random points), 'prism' (a random convex polygon extruded),
'frustum' (a random polygon tapering to a scaled, turned copy), and the non-convex 'L block',
'star' and 'tee' (grasped as their convex hulls: ``sim.ObjectSpec.from_mesh`` reduces a mesh to
its hull, which MJX collides and the camera sees).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CLASSES = ("rock", "prism", "frustum", "L block", "star", "tee")


def _polygon(rng, n, rx, ry):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(0.75, 1.0, n)
    return np.c_[rx * r * np.cos(ang), ry * r * np.sin(ang)]


def _extrude(poly, h):
    return np.concatenate([np.c_[poly, np.zeros(len(poly))], np.c_[poly, np.full(len(poly), h)]])


def shape(cls: str, rng: np.random.Generator) -> trimesh.Trimesh:
    """One random mesh of class ``cls`` (metres, base on z = 0)."""
    w, d, h = rng.uniform(0.04, 0.085), rng.uniform(0.03, 0.07), rng.uniform(0.06, 0.2)
    if cls == "rock":
        pts = rng.uniform(-0.5, 0.5, (50, 3)) * [w, d, h] + [0, 0, h / 2]
        low = pts[:, 2] < 0.2 * h
        pts[low, 2] = 0.0  # a flat base
        return trimesh.convex.convex_hull(pts)
    if cls == "prism":
        return trimesh.convex.convex_hull(
            _extrude(_polygon(rng, int(rng.integers(5, 9)), w / 2, d / 2), h)
        )
    if cls == "frustum":
        base = _polygon(rng, int(rng.integers(5, 9)), w / 2, d / 2)
        a, s = rng.uniform(-0.5, 0.5), rng.uniform(0.5, 0.9)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        top = s * base @ R.T
        return trimesh.convex.convex_hull(
            np.concatenate([np.c_[base, np.zeros(len(base))], np.c_[top, np.full(len(top), h)]])
        )
    if cls == "L block":
        a = trimesh.creation.box((w, d, h * 0.4))
        a.apply_translation((0, 0, h * 0.2))
        b = trimesh.creation.box((w * 0.4, d, h))
        b.apply_translation((-w * 0.3, 0, h / 2))
        return trimesh.util.concatenate([a, b])
    if cls == "star":
        k = int(rng.integers(5, 8))
        ang = np.arange(2 * k) * np.pi / k
        r = np.where(np.arange(2 * k) % 2 == 0, 1.0, rng.uniform(0.4, 0.6))
        poly = np.c_[w / 2 * r * np.cos(ang), w / 2 * r * np.sin(ang)]
        n = len(poly)  # star-shaped from its centre: fans for the caps, quads for the sides
        verts = np.concatenate([[[0, 0, 0], [0, 0, h]], _extrude(poly, h)])
        ring = np.arange(n)
        nxt = (ring + 1) % n
        faces = np.concatenate(
            [
                np.c_[np.zeros(n, int), 2 + nxt, 2 + ring],
                np.c_[np.ones(n, int), 2 + n + ring, 2 + n + nxt],
                np.c_[2 + ring, 2 + nxt, 2 + n + nxt],
                np.c_[2 + ring, 2 + n + nxt, 2 + n + ring],
            ]
        )
        return trimesh.Trimesh(verts, faces)
    if cls == "tee":
        stem = trimesh.creation.box((w * 0.35, d * 0.6, h * 0.8))
        stem.apply_translation((0, 0, h * 0.4))
        bar = trimesh.creation.box((w, d, h * 0.2))
        bar.apply_translation((0, 0, h * 0.9))
        return trimesh.util.concatenate([stem, bar])
    raise ValueError(f"unknown class {cls!r}; the classes are {CLASSES}")


def specs(per_class: int, seed: int, folder: Path):
    """``per_class`` meshes of every class written as STL files and loaded as specs."""
    import sim

    rng = np.random.default_rng(seed)
    out = []
    for cls in CLASSES:
        for k in range(per_class):
            path = folder / f"{cls.replace(' ', '_')}{k}.stl"
            shape(cls, rng).export(path)
            mass = float(rng.uniform(0.1, 0.35))
            out.append((cls, sim.ObjectSpec.from_mesh(str(path), mass, name=f"{cls} {k}")))
    return out


def main(
    per_class: int = 4,
    seed: int = 0,
    json_path: Path | None = None,
    rounds: int = 2,
    perception: Literal["tof", "front_view", "exact"] = "tof",
    clutter: Literal["fixed", "sparse", "dense"] = "fixed",
) -> None:
    """Run one closed-loop trial of each generated mesh (``per_class`` per class, ``seed``)
    with Table I's execution numbers (``benchmarks.common.table1_params``) and print the
    success per class with the wall time (compile included).

    Args:
        per_class: meshes of each class.
        seed: seed of the shapes and of the worlds.
        json_path: JSON output.
        rounds: rounds of the whole action at most (as Table I's).
        perception: ``'tof'``: the simulated SR4000 camera and ``perceive_frames`` (Table I's);
            ``'front_view'`` or ``'exact'``: the Gaussians from the geometry.
        clutter: the target's surroundings (``sim.world.WorldOptions.clutter``): fixed obstacle
            cylinders, or free neighbours drawn from the same meshes.
    """
    import jax

    import sim
    from benchmarks.common import compilation_cache, table1_params

    compilation_cache()
    config = sim.TrialConfig(
        world=sim.world.WorldOptions(perception=perception, clutter=clutter),
        rounds=rounds,
        params=table1_params(),
    )
    with tempfile.TemporaryDirectory() as tmp:
        made = specs(per_class, seed, Path(tmp))
        t0 = time.perf_counter()
        res = sim.run_trials([s for _, s in made], 1, seed=seed, config=config)
        wall = time.perf_counter() - t0
    reasons = res.failure_reasons()
    rows = {}
    for (cls, _), ok, why in zip(made, res.success, reasons, strict=True):
        r = rows.setdefault(cls, dict(trials=0, lifted=0, failures={}))
        r["trials"] += 1
        r["lifted"] += int(ok)
        if why:
            r["failures"][why] = r["failures"].get(why, 0) + 1
    total = int(np.sum(res.success))
    print("| class | lifted | failures |\n|---|---|---|")
    for cls, r in rows.items():
        print(f"| {cls} | {r['lifted']}/{r['trials']} | {r['failures'] or ''} |")
    print(f"| **all** | {total}/{len(made)} ({100 * total / len(made):.0f}%) | |")
    print(
        f"{len(made)} meshes, 1 trial each, {rounds} rounds at most: {wall:.0f} s on "
        f"{jax.devices()[0].device_kind} (compile included; {res.timings})"
    )
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(
            json.dumps(
                dict(
                    per_class=per_class,
                    seed=seed,
                    rounds=rounds,
                    perception=perception,
                    clutter=clutter,
                    device=jax.devices()[0].device_kind,
                    wall_time_s=round(wall, 1),
                    classes=rows,
                    lifted=total,
                    trials=len(made),
                    objects=res.object,
                    success=[bool(v) for v in res.success],
                    reasons=reasons,
                ),
                indent=1,
            )
        )


if __name__ == "__main__":
    tyro.cli(main)
