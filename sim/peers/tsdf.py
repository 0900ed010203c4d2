"""A TSDF of a cubic workspace fused from depth images in JAX, as VGN builds its network's input:
Open3D's ``UniformTSDFVolume`` integration (``length=0.3``, ``resolution=40``, ``sdf_trunc`` four
voxels) read out by ``extract_voxel_point_cloud`` into VGN's grid (``vgn.utils.map_cloud_to_grid``).

Per voxel and view: the voxel's centre ``((i, j, k) + 1/2) * voxel + origin`` goes into the
camera (``extrinsic``, world to camera: x right, y down, z forward), is projected to the pixel
``floor(f x / z + c + 1/2)``, and where that pixel's depth ``d`` is valid (inside the image,
``0 < d <= depth_trunc``) the signed distance along the pixel's ray is ``(d - z) * |(u', v', 1)|``
(``u' = (u - cx) / fx``). Within ``-trunc`` of the surface or in front of it, the view adds
``min(1, sdf / trunc)`` to the voxel's mean. The grid holds ``(tsdf + 1) / 2`` where a view saw
the voxel and ``|tsdf| < 0.98``, else 0: about 1 in seen free space near a surface, 0.5 on it,
about 0 just behind it, and 0 where nothing was seen or far from every surface.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .vgn import RESOLUTION, SIZE

__all__ = ["fuse", "intrinsic_matrix"]


def intrinsic_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3x3 pinhole matrix."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@partial(jax.jit, static_argnames=("resolution",))
def _fuse(depth, K, extrinsic, origin, voxel, trunc, depth_trunc, resolution: int):
    n = resolution
    idx = jnp.stack(jnp.meshgrid(*(jnp.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
    centres = (idx.astype(depth.dtype) + 0.5) * voxel + origin[None]  # (n^3, 3)

    def one(d_img, k, T):
        p = centres @ T[:3, :3].T + T[None, :3, 3]
        z = p[:, 2]
        zs = jnp.where(z > 0, z, 1.0)
        u_f = p[:, 0] * k[0, 0] / zs + k[0, 2] + 0.5
        v_f = p[:, 1] * k[1, 1] / zs + k[1, 2] + 0.5
        h, w = d_img.shape
        inside = (z > 0) & (u_f >= 1e-4) & (u_f < w - 1e-4) & (v_f >= 1e-4) & (v_f < h - 1e-4)
        u = jnp.clip(jnp.floor(u_f).astype(jnp.int32), 0, w - 1)
        v = jnp.clip(jnp.floor(v_f).astype(jnp.int32), 0, h - 1)
        d = d_img[v, u]
        d = jnp.where(d > depth_trunc, 0.0, d)
        uf, vf = u.astype(p.dtype), v.astype(p.dtype)
        ray = jnp.sqrt(((uf - k[0, 2]) / k[0, 0]) ** 2 + ((vf - k[1, 2]) / k[1, 1]) ** 2 + 1.0)
        sdf = (d - z) * ray
        seen = inside & (d > 0) & (sdf > -trunc)
        return jnp.where(seen, jnp.minimum(1.0, sdf / trunc), 0.0), seen

    tsdf, seen = jax.vmap(one)(depth, K, extrinsic)
    count = jnp.sum(seen, 0)
    mean = jnp.sum(tsdf, 0) / jnp.maximum(count, 1).astype(tsdf.dtype)
    keep = (count > 0) & (mean < 0.98) & (mean >= -0.98)
    return jnp.where(keep, (mean + 1.0) * 0.5, 0.0).reshape(n, n, n)


def fuse(
    depth,
    intrinsic,
    extrinsic,
    *,
    origin=(0.0, 0.0, 0.0),
    size: float = SIZE,
    resolution: int = RESOLUTION,
    trunc_voxels: float = 4.0,
    depth_trunc: float = 3.0,
) -> np.ndarray:
    """VGN's TSDF grid ``(resolution,) * 3`` from depth images (see the module's text).

    ``depth (H, W)`` or ``(views, H, W)`` metres along the camera's z (0 or NaN: no return);
    ``intrinsic (3, 3)`` or one per view; ``extrinsic (4, 4)`` world to camera, or one per view;
    ``origin``: the world position of the workspace's corner (the grid's axes are the world's).
    """
    d = np.asarray(depth, np.float32)
    if d.ndim == 2:
        d = d[None]
    if d.ndim != 3 or d.shape[0] == 0 or min(d.shape[1:]) == 0:
        raise ValueError(f"depth must be (H, W) or (views, H, W) and not empty; got {d.shape}")
    d = np.where(np.isfinite(d), d, 0.0).astype(np.float32)
    K = np.broadcast_to(np.asarray(intrinsic, np.float32), (d.shape[0], 3, 3))
    T = np.broadcast_to(np.asarray(extrinsic, np.float32), (d.shape[0], 4, 4))
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
        raise ValueError("intrinsic and extrinsic must be finite")
    if np.any(K[:, 0, 0] <= 0) or np.any(K[:, 1, 1] <= 0):
        raise ValueError("the intrinsic matrix's focal lengths must be positive")
    o = np.asarray(origin, np.float32)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin must be 3 finite numbers; got {origin!r}")
    if not (size > 0 and resolution > 0 and trunc_voxels > 0):
        raise ValueError("size, resolution and trunc_voxels must be positive")
    voxel = size / resolution
    grid = _fuse(
        jnp.asarray(d),
        jnp.asarray(K),
        jnp.asarray(T),
        jnp.asarray(o),
        voxel,
        trunc_voxels * voxel,
        depth_trunc,
        resolution=int(resolution),
    )
    return np.asarray(grid)
