"""VGN as the clutter-removal planner (issue 43): the simulated depth views of a round's table,
fused into VGN's TSDF, the network, the detection, and its best grasp in the world frame in
:class:`gaussgrasp.Grasp`'s conventions, ready for ``Worlds.given_grasp``.

The views (named as VGN's and GIGA's code names them):

- ``'side'``: GIGA's single side view, 60 cm (2 x the workspace) from the TSDF's origin point
  (the workspace's centre, 5 cm below the table, as VGN's frame puts the table at z = 5 cm) at
  60 degrees from the vertical, on the robot's side;
- ``'six'``: VGN's six views, 60 cm away at 30 degrees from the vertical, every 60 degrees round.

The camera is VGN's (640 x 480 pixels, 540 px focal length) at ``resolution`` times its pixel
count per side (default 0.5: 320 x 240, the same field of view; each pixel still spans under a
third of a voxel at 60 cm), noise-free as in VGN's and GIGA's simulations. Depth is the ray
cast of ``sim.camera.cast_worlds`` (the objects and the table as MuJoCo collides them).

VGN's grasp frame (z the approach, y the closing direction, origin between the fingers' roots:
its training grasps sit up to one finger depth outside the surface) becomes the hand's (x the
closing, y = -VGN's x, z the approach; origin the palm centre between the jaws' roots, as
``HandModel.parallel_jaw`` places it).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from .. import tof
from ..camera import cast_worlds, side_view, world_geometry
from ..world import TABLE_Z
from . import tsdf as T
from . import vgn

__all__ = ["VGNOptions", "VGNPlanner", "vgn_to_hand"]

TABLE_IN_GRID = 0.05
"""Where VGN's frame puts the table (metres above the TSDF's floor): the finger depth."""


@dataclasses.dataclass(frozen=True)
class VGNOptions:
    """VGN's settings for a clutter-removal run."""

    weights: str = ""
    """Path of ``vgn_conv.pth`` (or its ``.npz``, :func:`sim.peers.vgn.convert`)."""
    views: Literal["side", "six"] = "side"
    """'side' (GIGA's single side view) or 'six' (VGN's six views)."""
    resolution: float = 0.5
    """The camera's pixels per side as a fraction of VGN's 640 x 480."""
    threshold: float = 0.9
    """Grasp quality a detection needs (VGN's 0.9)."""
    force: bool = True
    """GIGA's ``--force``: with nothing above ``threshold``, the best local maximum above 0.5."""

    def __post_init__(self):
        if self.views not in ("side", "six"):
            raise ValueError(f"views must be 'side' or 'six'; got {self.views!r}")
        if not (isinstance(self.resolution, (int, float)) and 0.1 <= self.resolution <= 1.0):
            raise ValueError(f"resolution must lie in [0.1, 1]; got {self.resolution!r}")
        if not (0.0 < self.threshold < 1.0):
            raise ValueError(f"threshold must lie in (0, 1); got {self.threshold!r}")


def vgn_to_hand(R_vgn: np.ndarray) -> np.ndarray:
    """``R_world_hand`` (x closing, z approach) of VGN's grasp rotation (y closing, z approach):
    hand x = VGN y, hand y = -VGN x."""
    R = np.asarray(R_vgn, np.float64)
    return np.stack([R[..., :, 1], -R[..., :, 0], R[..., :, 2]], axis=-1)


class VGNPlanner:
    """VGN's best grasp for each of a batch of worlds (one round's table each)."""

    def __init__(self, opts: VGNOptions, centre, workspace: float = vgn.SIZE):
        if abs(workspace - vgn.SIZE) > 1e-9:
            raise ValueError(f"VGN's network takes a {vgn.SIZE} m workspace; got {workspace}")
        self.opts = opts
        # on the device once, not at every grasp
        self.weights = {k: jnp.asarray(v) for k, v in vgn.load_weights(Path(opts.weights)).items()}
        cx, cy = float(centre[0]), float(centre[1])
        self.origin = np.array([cx - vgn.SIZE / 2, cy - vgn.SIZE / 2, TABLE_Z - TABLE_IN_GRID])
        w, h = round(640 * opts.resolution), round(480 * opts.resolution)
        f = 540.0 * opts.resolution
        self.cam = tof.CameraIntrinsics(
            width=w,
            height=h,
            hfov_deg=math.degrees(2 * math.atan(w / 2 / f)),
            vfov_deg=math.degrees(2 * math.atan(h / 2 / f)),
        )
        self.K = T.intrinsic_matrix(f, f, w / 2 - 0.5, h / 2 - 0.5)  # tof.pixel_rays' centres
        self.ray_z = tof.pixel_rays(self.cam)[..., 2]
        aim_z = TABLE_Z - TABLE_IN_GRID
        if opts.views == "side":
            poses = [side_view((cx, cy), table_z=aim_z, distance=2 * vgn.SIZE)]
        else:
            poses = []
            for k in range(6):
                phi = 2 * math.pi * k / 6
                th = math.pi / 6
                aim = np.array([cx, cy, aim_z])
                eye = aim + 2 * vgn.SIZE * np.array(
                    [math.sin(th) * math.cos(phi), math.sin(th) * math.sin(phi), math.cos(th)]
                )
                poses.append(dict(position=tuple(eye), aim=tuple(aim)))
        self.T_world_cam = np.stack([tof.look_at(p["position"], p["aim"]) for p in poses])

    def depth(self, model, worlds) -> np.ndarray:
        """``(world, view, H, W)`` depth along each camera's z (0: no return)."""
        geometry = world_geometry(model, worlds)
        n = int(np.asarray(worlds.object_qpos).shape[0])
        out = []
        for T_wc in self.T_world_cam:
            dist, _ = cast_worlds(geometry, np.repeat(T_wc[None], n, 0), self.cam)
            d = np.asarray(dist) * self.ray_z[None]
            out.append(np.where(np.isfinite(d), d, 0.0))
        return np.stack(out, 1).astype(np.float32)

    def plan(self, model, worlds, rows, keep: int = 8) -> tuple[list[dict | None], float]:
        """For each world of ``rows``: VGN's ``keep`` best grasps, best first, as
        ``dict(position (k, 3), rotation (k, 3, 3), width (k,), quality (k,), detections)`` in
        the world frame (the hand's conventions), or None where it detects nothing; and the
        planning time per scene (TSDF, network and detection, seconds; the ray cast, the
        sensor's work, not counted)."""
        rows = np.asarray(rows)
        depth = self.depth(model, jax.tree.map(lambda x: x[rows], worlds))  # only those cast
        extrinsic = np.linalg.inv(self.T_world_cam)
        t0 = time.perf_counter()
        grids = np.stack([T.fuse(d, self.K, extrinsic, origin=self.origin) for d in depth])
        out = vgn.predict(self.weights, grids)
        found: list[dict | None] = []
        for i in range(len(grids)):
            one = vgn.VGNOutput(out.qual[i], out.rot[i], out.width[i])
            g = vgn.detect(grids[i], one, threshold=self.opts.threshold, force=self.opts.force)
            if len(g) == 0:
                found.append(None)
                continue
            k = min(keep, len(g))
            found.append(
                dict(
                    position=self.origin[None] + g.position[:k],
                    rotation=vgn_to_hand(g.matrices()[:k, :3, :3]),
                    width=g.width[:k],
                    quality=g.quality[:k],
                    detections=len(g),
                )
            )
        per_scene = (time.perf_counter() - t0) / max(1, len(grids))
        return found, per_scene
