"""Command line: ``gaussgrasp demo`` (also ``python -m gaussgrasp demo``)."""

from __future__ import annotations

import sys
from pathlib import Path

import tyro


def demo(
    out: Path = Path("gaussgrasp_out"),
    seed: int = 0,
    cloud: Path | None = None,
    crop_depth: float | None = None,
) -> None:
    """Plan a grasp for each of 15 kitchen objects on one cluttered table and save a picture;
    with --cloud, perceive a point cloud file (.pcd, .ply, .npy, .npz) and grasp its objects.

    Args:
        out: folder for the outputs (created if missing).
        seed: seed of the objects' placement on the table.
        cloud: a point cloud file to perceive and plan on, instead of the built-in table.
        crop_depth: with --cloud, ignore points farther than this along the camera z, metres.
    """
    import numpy as np

    from .demo import run_cloud_demo, run_demo
    from .io import CloudError, load_cloud

    if cloud is None:
        run_demo(out, seed)
        return
    try:
        points = load_cloud(cloud)
        if crop_depth is not None:
            points = np.where(points[..., 2:3] < crop_depth, points, np.nan)
        run_cloud_demo(points, out, name=Path(cloud).stem)
    except (CloudError, FileNotFoundError) as e:
        print(f"gaussgrasp demo: {e}", file=sys.stderr)
        raise SystemExit(2) from e


def entrypoint() -> None:
    tyro.extras.subcommand_cli_from_dict({"demo": demo}, prog="gaussgrasp")


if __name__ == "__main__":
    entrypoint()
