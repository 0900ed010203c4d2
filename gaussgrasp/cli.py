"""Command line: ``gaussgrasp demo`` (also ``python -m gaussgrasp demo``) and ``gaussgrasp viz``.

Both keep JAX's compiled programs in a persistent cache (:func:`compilation_cache`), so that only
the first run on a machine pays for compiling the simulation (a minute or two on a small CPU)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import tyro


def compilation_cache(environ=os.environ) -> Path | None:
    """Turn on JAX's persistent compilation cache for this process and return its folder:
    ``$JAX_COMPILATION_CACHE_DIR`` if set (JAX reads it itself), else ``$GAUSSGRASP_CACHE``,
    else ``$XDG_CACHE_HOME/gaussgrasp/jax`` (``~/.cache/gaussgrasp/jax``). ``GAUSSGRASP_CACHE=off``
    (or ``0``, ``none``, empty) leaves it off; so does a folder that cannot be created (with a
    warning on stderr). Returns None when off. The library itself never changes JAX's
    configuration: only the command line calls this."""
    import jax

    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        path = Path(environ["JAX_COMPILATION_CACHE_DIR"])
        jax.config.update("jax_compilation_cache_dir", str(path))
        return path
    choice = environ.get("GAUSSGRASP_CACHE")
    if choice is not None and choice.strip().lower() in ("", "0", "off", "none", "false"):
        return None
    if choice:
        path = Path(choice).expanduser()
    else:
        base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        path = Path(base) / "gaussgrasp" / "jax"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"gaussgrasp: no compilation cache ({path}: {e})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    # the small programs compile faster than they load; the simulation's take a minute or more
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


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
    torque-sensed retries; prints each outcome and saves a picture (1.5-2 minutes on a
    2-core CPU the first time, most of it compiling the simulation; later runs read the compiled
    program from a cache, ~/.cache/gaussgrasp/jax: set GAUSSGRASP_CACHE to another folder, or to
    off). With --plan-only, plan a grasp for each of 15 kitchen objects and save a picture
    (seconds); with --cloud, perceive a point cloud file (.pcd, .ply, .npy, .npz) and plan for its
    objects.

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

    cache = compilation_cache()
    if cache is not None:
        print(f"compiled programs are cached in {cache}")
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
    crop_depth: float | None = None,
) -> None:
    """Open the interactive viser session: the point cloud, the objects' Gaussians, the cost
    landscape and the chosen grasp in the browser (a simulated Table I clutter by default).

    Args:
        port: the web server's port (the next free one if it is taken: the printed address says
            which).
        cloud: a point cloud file (.pcd, .ply, .npy, .npz) instead of the simulated clutter.
        host: the address to listen on ('0.0.0.0' to be reachable from other machines).
        seed: seed of the simulated clutter.
        crop_depth: with --cloud, ignore points farther than this along the camera z, metres.
    """
    import numpy as np

    from .io import CloudError, load_cloud
    from .viz import GraspViewer

    points = None
    if cloud is not None:  # a bad file stops here, with one line, before any server starts
        try:
            points = load_cloud(cloud)
        except (CloudError, FileNotFoundError) as e:
            print(f"gaussgrasp viz: {e}", file=sys.stderr)
            raise SystemExit(2) from e
        if crop_depth is not None:
            points = np.where(points[..., 2:3] < crop_depth, points, np.nan)
    compilation_cache()
    name = None if cloud is None else Path(cloud).name
    viewer = GraspViewer(points, port=port, host=host, seed=seed, verbose=True, name=name)
    if viewer.error is not None and cloud is not None:
        print(f"gaussgrasp viz: {viewer.error}", file=sys.stderr)
        viewer.server.stop()
        raise SystemExit(2)
    url = f"http://{host}:{viewer.server.get_port()}"
    print(f"gaussgrasp viz: open {url} in a browser (Ctrl-C stops)", flush=True)
    try:
        viewer.server.sleep_forever()
    except KeyboardInterrupt:
        viewer.server.stop()


def entrypoint() -> None:
    tyro.extras.subcommand_cli_from_dict({"demo": demo, "viz": viz}, prog="gaussgrasp")


if __name__ == "__main__":
    entrypoint()
