"""Perceive a real point cloud and plan a grasp for its largest object.

Reads a PCD/PLY/NPY cloud (by default the shared mOSD scene test11, a Kinect view of three boxes),
finds the table plane and the objects with gaussgrasp.perceive, and plans a grasp of the largest
one with the others as obstacles, in the table frame; prints the grasp and where its palm is in
the camera frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import tyro

import gaussgrasp as gg


def main(
    cloud: Path = Path("../shared/data/real/mosd/test11.pcd"),
    target: int = 0,
    split_touching: bool = False,
) -> None:
    """Args:
    cloud: the point cloud file.
    target: which object to grasp (0 = the largest).
    split_touching: separate touching objects along concave creases.
    """
    res = gg.perceive(gg.load_cloud(cloud), split_touching=split_touching)
    print(
        f"plane normal {np.round(res.plane_normal, 3)}, offset {res.plane_offset:.3f} m, "
        f"{res.num_objects} objects with {res.num_points.tolist()} points"
    )
    grasp = gg.plan(res.scene(target))
    kind = "top" if float(grasp.alpha) > 1.0 else "side"
    print(
        f"{kind} grasp of object {target + 1}: beta {math.degrees(float(grasp.beta)):.1f} deg, "
        f"delta {100 * float(grasp.delta):.1f} cm, cost {float(grasp.cost):.1f}"
    )
    T_input_table = np.linalg.inv(res.T_table_input)
    palm = T_input_table[:3, :3] @ np.asarray(grasp.position, np.float64) + T_input_table[:3, 3]
    print("palm in the camera frame (m):", np.round(palm, 3))


if __name__ == "__main__":
    tyro.cli(main)
