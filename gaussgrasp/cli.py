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
    plan_only: bool = False,
    no_retry: bool = False,
    viser: bool = False,
    port: int = 8080,
) -> None:
    """The paper's loop on one cluttered table in simulation: the simulated ToF camera sees it,
    the objects are perceived, and each in turn is grasped by the MJX arm and hand with
    torque-sensed retries; prints each outcome and saves a picture (2-4 minutes on a
    2-core CPU, compile included). With --plan-only, plan a grasp for each of 15 kitchen
    objects and save a picture (seconds); with --cloud, perceive a point cloud file (.pcd, .ply,
    .npy, .npz) and plan for its objects.

    Args:
        out: folder for the outputs (created if missing).
        seed: seed of the camera's error, the sensor noise and the objects' yaw and friction.
        cloud: a point cloud file to perceive and plan on, instead of the simulated table.
        crop_depth: with --cloud, ignore points farther than this along the camera z, metres.
        plan_only: only plan (no simulation) for 15 objects on one table.
        no_retry: the blind grasp: a felt collision does not trigger a re-plan.
        viser: afterwards, open the interactive session (gaussgrasp viz) on the camera's frame.
        port: the interactive session's port.
    """
    import numpy as np

    from .demo import run_cloud_demo, run_demo
    from .io import CloudError, load_cloud

    if cloud is None and plan_only:
        run_demo(out, seed)
        return
    if cloud is None:
        from sim.demo import run_sim_demo

        run_sim_demo(out, seed, retry=not no_retry)
        if viser:
            viz(port=port, cloud=Path(out) / "sim_demo_frame.npy")
        return
    try:
        points = load_cloud(cloud)
        if crop_depth is not None:
            points = np.where(points[..., 2:3] < crop_depth, points, np.nan)
        run_cloud_demo(points, out, name=Path(cloud).stem)
    except (CloudError, FileNotFoundError) as e:
        print(f"gaussgrasp demo: {e}", file=sys.stderr)
        raise SystemExit(2) from e


def viz(
    port: int = 8080,
    cloud: Path | None = None,
    host: str = "127.0.0.1",
    seed: int = 0,
) -> None:
    """Open the interactive viser session: the point cloud, the objects' Gaussians, the cost
    landscape and the chosen grasp in the browser (a simulated Table I clutter by default).

    Args:
        port: the web server's port.
        cloud: a point cloud file (.pcd, .ply, .npy, .npz) instead of the simulated clutter.
        host: the address to listen on ('0.0.0.0' to be reachable from other machines).
        seed: seed of the simulated clutter.
    """
    from .viz import GraspViewer

    viewer = GraspViewer(cloud, port=port, host=host, seed=seed, verbose=True)
    print(f"gaussgrasp viz: open http://{host}:{port} in a browser (Ctrl-C stops)")
    try:
        viewer.server.sleep_forever()
    except KeyboardInterrupt:
        viewer.server.stop()


def entrypoint() -> None:
    tyro.extras.subcommand_cli_from_dict({"demo": demo, "viz": viz}, prog="gaussgrasp")


if __name__ == "__main__":
    entrypoint()
