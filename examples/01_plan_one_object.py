"""Plan one grasp: a tall box beside a can, as a researcher would call gaussgrasp.

Describes the target and one obstacle as Gaussians (mean and covariance of a solid box and a
cylinder), plans, and prints the grasp: approach steepness, rotation, palm distance, cost and the
palm pose in the world frame.
"""

from __future__ import annotations

import math

import numpy as np
import tyro

import gaussgrasp as gg
from gaussgrasp.objects import solid_covariance


def main(yaw_deg: float = 30.0, obstacle_x: float = 0.12) -> None:
    """Args:
    yaw_deg: rotation of the box about the vertical, degrees.
    obstacle_x: x offset of the can from the box, metres.
    """
    box = solid_covariance("box", (0.095, 0.06, 0.195), math.radians(yaw_deg))
    can = solid_covariance("cylinder", (0.066, 0.066, 0.122))
    scene = gg.Scene.create(
        target_mean=[0.5, 0.0, 0.0975],
        target_cov=box,
        obstacle_means=[[0.5 + obstacle_x, 0.0, 0.061]],
        obstacle_covs=[can],
        table_z=0.0,
    )
    grasp = gg.plan(scene)
    kind = "top" if float(grasp.alpha) > 1.0 else "side"
    print(
        f"{kind} grasp: alpha {math.degrees(float(grasp.alpha)):.1f} deg, beta "
        f"{math.degrees(float(grasp.beta)):.1f} deg, delta {100 * float(grasp.delta):.1f} cm"
    )
    print(f"cost {float(grasp.cost):.2f} (density sum {float(grasp.collision_cost):.2f})")
    print("palm position (m):", np.round(np.asarray(grasp.position), 3))
    print("R_world_hand:\n", np.round(np.asarray(grasp.rotation), 3))


if __name__ == "__main__":
    tyro.cli(main)
