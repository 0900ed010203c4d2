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

__all__ = ["kitchen_table", "run_demo", "run_cloud_demo", "plot_grasps"]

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


def plot_grasps(
    names, means, covs, grasps: Grasp, path: Path, points=None, point_labels=None
) -> None:
    """Top (x-y) and side (x-z) views: 2-sigma ellipses of the objects and each chosen hand, in
    the planner's frame; optionally the point cloud (subsampled, coloured by label) beneath."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    means, covs = np.asarray(means, np.float64), np.asarray(covs, np.float64)
    fig, axes = plt.subplots(1, 2, figsize=(14, 6.2))
    cmap = plt.get_cmap("tab20")
    pts = np.asarray(grasps.finger_points)
    feasible = np.asarray(grasps.feasible)
    if points is not None:
        keep = np.random.default_rng(0).permutation(len(points))[:30_000]
        p, lab = points[keep], point_labels[keep]
        grey = np.array([0.75, 0.75, 0.75, 0.3])
        colors = np.array([grey if v <= 0 else (*cmap((v - 1) % 20)[:3], 0.5) for v in lab])
    for view, ax, (i, j) in (("top (x-y)", axes[0], (0, 1)), ("side (x-z)", axes[1], (0, 2))):
        if points is not None:
            ax.scatter(p[:, i], p[:, j], s=0.3, c=colors, linewidths=0)
        for k, name in enumerate(names):
            c = cmap(k % 20)
            val, vec = np.linalg.eigh(covs[k][np.ix_([i, j], [i, j])])
            ang = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
            ax.add_patch(
                Ellipse(
                    (means[k, i], means[k, j]),
                    4 * math.sqrt(val[1]),
                    4 * math.sqrt(val[0]),
                    angle=ang,
                    fc=(*c[:3], 0.25),
                    ec=c,
                    lw=1.2,
                )
            )
            if view.startswith("top"):
                ax.annotate(name, (means[k, i], means[k, j]), fontsize=7, ha="center", va="center")
            if not feasible[k]:
                continue
            for chain in _SKELETON:
                ax.plot(pts[k, chain, i], pts[k, chain, j], "-", color=c, lw=1.5)
            ax.plot(pts[k, 0, i], pts[k, 0, j], "o", color=c, ms=4)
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


def print_grasps(names, sizes, grasps: Grasp) -> None:
    """One line per grasp: object, size, side/top, beta, delta, cost, density sum."""
    header = (
        f"{'object':<18} {'size cm':<26} {'grasp':<5} {'beta deg':>8} {'delta cm':>8} "
        f"{'cost':>9} {'collision':>9}"
    )
    print(header)
    print("-" * len(header))
    g = jax.tree.map(np.asarray, grasps)
    for k, name in enumerate(names):
        kind = "top" if g.alpha[k] > 1.0 else ("side" if g.alpha[k] < 0.1 else "tilt")
        if not g.feasible[k]:
            kind = "none"
        print(
            f"{name:<18} {sizes[k]:<26} {kind:<5} {math.degrees(g.beta[k]):8.1f} "
            f"{100 * g.delta[k]:8.1f} {g.cost[k]:9.1f} {g.collision_cost[k]:9.2f}"
        )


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
    names = [o.name for o, _, _ in layout]
    print_grasps(names, [" x ".join(f"{v:g}" for v in o.size_cm) for o, _, _ in layout], grasps)
    print(
        f"planned {len(layout)} scenes x {scenes.obstacle_mask.shape[-1] + 1} Gaussians in one "
        f"plan_batch call: {first:.2f} s with compilation, {1e3 * warm:.1f} ms warm"
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "demo_grasps.png"
    means = np.stack([m for _, m, _ in layout])
    covs = np.stack([o.covariance(yaw) for o, _, yaw in layout])
    plot_grasps(names, means, covs, grasps, path)
    print(f"picture of the scene and grasps (top and side views): {path.resolve()}")
    return path


def run_cloud_demo(
    points: np.ndarray, out: Path = Path("gaussgrasp_out"), name: str = "cloud", **perceive_options
) -> Path:
    """Perceive a cloud, plan a grasp for every object found (the others as obstacles), print
    them and save ``out/demo_<name>.png`` (table frame: the cloud, the Gaussians, the hands)."""
    from .perception import perceive

    t0 = time.perf_counter()
    res = perceive(points, **perceive_options)
    valid_count = int(np.isfinite(points).all(-1).sum())
    print(
        f"gaussgrasp demo on {name}: {valid_count} valid points, plane normal "
        f"{np.round(res.plane_normal, 3).tolist()}, {res.num_objects} objects "
        f"({1e3 * (time.perf_counter() - t0):.0f} ms with compilation)",
        flush=True,
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"demo_{name}.png"
    if res.num_objects == 0:
        print("no objects stand on the plane: nothing to grasp")
        return path
    scenes = Scene.stack([res.scene(k) for k in range(res.num_objects)])
    grasps = jax.block_until_ready(plan_batch(scenes))
    g = res.objects_in_table_frame()
    names = [f"object {k + 1}" for k in range(res.num_objects)]
    ext = 100 * np.sqrt(12 * np.diagonal(np.asarray(g.cov), axis1=1, axis2=2))  # as uniform boxes
    sizes = [
        " x ".join(f"{v:.0f}" for v in e) + f" ({n} pts)"
        for e, n in zip(ext, res.num_points, strict=True)
    ]
    print_grasps(names, sizes, grasps)
    flat = points.reshape(-1, 3)
    valid = np.all(np.isfinite(flat), axis=1)
    tab = flat[valid] @ res.T_table_input[:3, :3].T + res.T_table_input[:3, 3]
    near = tab[:, 2] < 0.6
    plot_grasps(names, g.mean, g.cov, grasps, path, tab[near], res.labels.reshape(-1)[valid][near])
    print(f"picture of the cloud, the objects and the grasps (table frame): {path.resolve()}")
    return path
