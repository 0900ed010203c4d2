"""Capture a table with the simulated SR4000, perceive it, and plan every object.

Builds a MuJoCo table with a box, a can and a carton (sim.tof.tabletop_model), casts the
time-of-flight camera's 176 x 144 rays with its noise model, perceives the cloud in the world
frame (with the front-view correction), compares each Gaussian's position with the true object,
and plans a grasp of each object with the others as obstacles.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import tyro

import gaussgrasp as gg
from sim.tof import TableObject, capture, look_at, tabletop_model


def main(seed: int = 0, backend: str = "cpu") -> None:
    """Args:
    seed: noise seed.
    backend: 'cpu' (MuJoCo C rays) or 'mjx' (mjx.ray).
    """
    objects = [
        TableObject("box", (0.095, 0.06, 0.195), (0.0, 0.0), 0.4),
        TableObject("cylinder", (0.066, 0.066, 0.122), (0.18, 0.06)),
        TableObject("box", (0.07, 0.07, 0.19), (-0.18, 0.05), -0.3, (0.9, 0.9, 0.9, 1)),
    ]
    T = look_at([0.0, -0.75, 1.35], [0.0, 0.05, 0.8])
    cloud = capture(tabletop_model(objects), T, jax.random.PRNGKey(seed), backend=backend)
    res = gg.perceive(cloud, camera_to_world=T, min_points=30, view_correction=True)
    print(
        f"{int(np.isfinite(cloud).all(-1).sum())} valid pixels, table at z = {-res.plane_offset:.3f} m, "
        f"{res.num_objects} objects"
    )
    means = np.asarray(res.objects.mean)
    for o in objects:
        k = int(np.argmin(np.linalg.norm(means[:, :2] - o.xy, axis=1)))
        grasp = gg.plan(res.scene(k))
        print(
            f"{o.shape:8s} at {o.xy}: perceived {np.round(means[k, :2], 3)} "
            f"({100 * np.linalg.norm(means[k, :2] - o.xy):.1f} cm off); "
            f"{'top' if float(grasp.alpha) > 1 else 'side'} grasp, beta "
            f"{math.degrees(float(grasp.beta)):.0f} deg, delta {100 * float(grasp.delta):.1f} cm"
        )


if __name__ == "__main__":
    tyro.cli(main)
