"""The main job for now: plan a grasp for every built-in kitchen object on one cluttered table.

Each object in turn is the target and the other 14 are its obstacles; all 15 scenes are planned in
one ``plan_batch`` call. Prints each grasp and saves a picture (top and side views).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import jax
import numpy as np

from .objects import KITCHEN_OBJECTS, KitchenObject
from .plan import plan_batch
from .types import Grasp, Scene

__all__ = ["kitchen_table", "run_demo", "plot_grasps"]

# palm -> base -> middle -> tip for the thumb and the two fingers (indices into P0..P9)
_SKELETON = ((0, 1, 4, 7), (0, 2, 5, 8), (0, 3, 6, 9))


def kitchen_table(
    seed: int = 0, spacing: float = 0.22
) -> list[tuple[KitchenObject, np.ndarray, float]]:
    """The 15 objects on a jittered 5 x 3 grid on the table (z = 0), with random yaw.

    Returns (object, mean (3,) metres, yaw radians) per object; the robot stands on the -y side.
    """
    rng = np.random.default_rng(seed)
    out = []
    for i, obj in enumerate(KITCHEN_OBJECTS):
        row, col = divmod(i, 5)
        xy = np.array([(col - 2) * spacing, 0.45 + row * spacing]) + rng.uniform(-0.02, 0.02, 2)
        out.append((obj, np.array([xy[0], xy[1], obj.height / 2]), float(rng.uniform(0, math.pi))))
    return out


def table_scenes(layout) -> list[Scene]:
    """One scene per object: it is the target, the others are obstacles."""
    means = np.stack([m for _, m, _ in layout])
    covs = np.stack([o.covariance(yaw) for o, _, yaw in layout])
    scenes = []
    for i in range(len(layout)):
        others = np.arange(len(layout)) != i
        scenes.append(Scene.create(means[i], covs[i], means[others], covs[others], 0.0))
    return scenes


def plot_grasps(layout, grasps: Grasp, path: Path) -> None:
    """Top (x-y) and side (x-z) views: 2-sigma ellipses of the objects and each chosen hand."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    fig, axes = plt.subplots(1, 2, figsize=(14, 6.2))
    cmap = plt.get_cmap("tab20")
    pts = np.asarray(grasps.finger_points)
    for view, ax, (i, j) in (("top (x-y)", axes[0], (0, 1)), ("side (x-z)", axes[1], (0, 2))):
        for k, (obj, mean, yaw) in enumerate(layout):
            cov = obj.covariance(yaw)[np.ix_([i, j], [i, j])]
            val, vec = np.linalg.eigh(cov)
            ang = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
            ax.add_patch(
                Ellipse(
                    (mean[i], mean[j]),
                    4 * math.sqrt(val[1]),
                    4 * math.sqrt(val[0]),
                    angle=ang,
                    fc=(*cmap(k)[:3], 0.25),
                    ec=cmap(k),
                    lw=1.2,
                )
            )
            if view.startswith("top"):
                ax.annotate(obj.name, (mean[i], mean[j]), fontsize=7, ha="center", va="center")
            for chain in _SKELETON:
                ax.plot(pts[k, chain, i], pts[k, chain, j], "-", color=cmap(k), lw=1.5)
            ax.plot(pts[k, 0, i], pts[k, 0, j], "o", color=cmap(k), ms=4)
        if view.startswith("side"):
            ax.axhline(0.0, color="0.3", lw=2)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel(f"{'xyz'[i]} (m)")
        ax.set_ylabel(f"{'xyz'[j]} (m)")
        ax.set_title(f"{view}: objects as 2-sigma ellipses, hands at the chosen grasps")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demo(out: Path = Path("gaussgrasp_out"), seed: int = 0) -> Path:
    """Plan every object of the kitchen table, print the grasps, save ``out/demo_grasps.png``."""
    layout = kitchen_table(seed)
    scenes = Scene.stack(table_scenes(layout))
    print(
        f"gaussgrasp demo: {len(layout)} kitchen objects on a table, each the target with "
        f"{len(layout) - 1} obstacles; planning on {jax.devices()[0].platform} ...",
        flush=True,
    )
    t0 = time.perf_counter()
    grasps = jax.block_until_ready(plan_batch(scenes))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    grasps = jax.block_until_ready(plan_batch(scenes))
    warm = time.perf_counter() - t0
    header = f"{'object':<18} {'size cm (w x d x h)':<20} {'grasp':<5} {'beta deg':>8} {'delta cm':>8} {'cost':>9} {'collision':>9}"
    print(header)
    print("-" * len(header))
    g = jax.tree.map(np.asarray, grasps)
    for k, (obj, _, _) in enumerate(layout):
        kind = "top" if g.alpha[k] > 1.0 else ("side" if g.alpha[k] < 0.1 else "tilt")
        if not g.feasible[k]:
            kind = "none"
        size = " x ".join(f"{s:g}" for s in obj.size_cm)
        print(
            f"{obj.name:<18} {size:<20} {kind:<5} {math.degrees(g.beta[k]):8.1f} "
            f"{100 * g.delta[k]:8.1f} {g.cost[k]:9.1f} {g.collision_cost[k]:9.2f}"
        )
    print(
        f"planned {len(layout)} scenes x {scenes.obstacle_mask.shape[-1] + 1} Gaussians in one "
        f"plan_batch call: {first:.2f} s with compilation, {1e3 * warm:.1f} ms warm"
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "demo_grasps.png"
    plot_grasps(layout, grasps, path)
    print(f"picture of the scene and grasps (top and side views): {path.resolve()}")
    return path
