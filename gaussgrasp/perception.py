"""Perception (Sec. IV): point cloud -> support plane -> Euclidean clusters -> one Gaussian each.

``perceive(points)`` takes what a time-of-flight or RGB-D camera gives, metres:

- an organized cloud ``(H, W, 3)`` (NaN, or any non-finite value, where the sensor gave nothing),
  clustered by connected components on the image grid, in JAX;
- or an unorganized cloud ``(N, 3)``, clustered through a KD-tree radius graph (SciPy).

Frames. Without ``camera_to_world`` everything is in the input (camera) frame and the plane normal
points toward the sensor (the origin). With ``camera_to_world`` (4x4, ``p_world = T @ p_cam``)
the points are first moved to the world frame and the normal points along ``up`` (default +z).
:meth:`Perception.scene` builds a planner :class:`~gaussgrasp.types.Scene` in the *table frame*:
z along the plane normal, z = 0 on the plane, x along the input x axis projected onto the plane;
``Perception.T_table_input`` maps input-frame points into it.

Steps: (1) RANSAC in JAX: many plane hypotheses from random point triples, all scored at once
against a random subsample, the best refit by least squares on all its inliers (twice); optional
priors on the plane's tilt from ``up`` and on its height, so that the support plane need not be the
largest plane (a room's floor). (2) Object points: higher than ``min_height`` above the plane, lower
than ``max_height``, and inside the plane's extent (the 0.5-99.5 percentile rectangle of its
inliers in plane coordinates). (3) Euclidean clusters with ``cluster_tolerance`` (on the image grid for organized clouds,
through a radius graph otherwise); clusters with
fewer than ``min_points`` points are dropped. (4) Mean and covariance of each cluster.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .clusters import concave_creases as concave_creases
from .clusters import grid_components as grid_components
from .clusters import grid_components_host as grid_components_host
from .clusters import merge_fragments, reattach
from .clusters import radius_components as radius_components
from .io import CloudError
from .plane import fit_plane as fit_plane
from .plane import fit_plane_and_candidates, plane_priors, ransac_samples, table_frame
from .types import Gaussian, Scene, check_count, check_number

__all__ = [
    "perceive",
    "Perception",
    "fit_plane",
    "grid_components",
    "grid_components_host",
    "radius_components",
    "concave_creases",
    "correct_front_view",
]

MAX_POINTS = 20_000_000
"""Largest cloud ``perceive`` accepts. Its memory stays bounded: a dense unorganized cloud is
clustered on voxels (:data:`gaussgrasp.clusters.MAX_PAIRS`); 20M points of a table with 20
boxes peaked at 2.8 GB, the cloud included (2-core CPU, 18 s)."""


@dataclasses.dataclass(frozen=True)
class Perception:
    """What ``perceive`` found. Objects are numbered 1..K by decreasing point count."""

    plane_normal: np.ndarray
    """(3,) unit normal of the support plane, toward the sensor (or along ``up`` in the world)."""
    plane_offset: float
    """``n . p + plane_offset`` is the height of ``p`` above the plane, metres."""
    objects: Gaussian
    """K stacked Gaussians (mean (K, 3), cov (K, 3, 3)) in the input (or world) frame."""
    labels: np.ndarray
    """int32, the input's leading shape: -1 invalid or unassigned, 0 plane, k for object k."""
    num_points: np.ndarray
    """(K,) points in each object."""
    T_table_input: np.ndarray
    """(4, 4) maps input-frame points to the table frame (z up from the plane, z = 0 on it)."""

    @property
    def num_objects(self) -> int:
        return int(self.num_points.shape[0])

    def objects_in_table_frame(self) -> Gaussian:
        """The objects' Gaussians in the table frame."""
        R, t = self.T_table_input[:3, :3], self.T_table_input[:3, 3]
        mean = np.asarray(self.objects.mean, np.float64) @ R.T + t
        cov = R @ np.asarray(self.objects.cov, np.float64) @ R.T
        return Gaussian(jnp.asarray(mean, jnp.float32), jnp.asarray(cov, jnp.float32))

    def scene(self, target_index: int = 0, **create_kwargs: Any) -> Scene:
        """A planner Scene in the table frame: object ``target_index`` (0-based, largest first) is
        the target, the others are obstacles, the table is z = 0. ``create_kwargs`` go to
        :meth:`Scene.create` (e.g. ``max_obstacles``)."""
        k = self.num_objects
        if k == 0:
            raise ValueError("perception found no objects on the plane; there is nothing to grasp")
        if not (0 <= target_index < k):
            raise ValueError(f"target_index must be in [0, {k}); got {target_index}")
        g = self.objects_in_table_frame()
        mean, cov = np.asarray(g.mean, np.float64), np.asarray(g.cov, np.float64)
        others = np.arange(k) != target_index
        return Scene.create(
            mean[target_index], cov[target_index], mean[others], cov[others], 0.0, **create_kwargs
        )


def correct_front_view(mean: np.ndarray, cov: np.ndarray, sensor: np.ndarray, up: np.ndarray):
    """Undo the thinness of a Gaussian fitted to the front face that a single view sees.

    A ToF camera sees only the side of an object that faces it, so the fitted Gaussian is too thin
    along the (horizontal) view direction and its mean sits on the front face (the paper's Iced
    Tea box). Assuming the object is as deep as it is wide, the variance along the horizontal view
    direction ``v`` is raised to the variance along the horizontal direction across it, and the
    mean moves along ``v`` by half the added depth (a uniform solid of variance s^2 is
    ``sqrt(12 s^2)`` deep). ``mean (K, 3)``, ``cov (K, 3, 3)``, ``sensor (3,)`` and the plane's
    ``up (3,)`` in the same frame; returns corrected copies.
    """
    mean, cov = np.array(mean, np.float64), np.array(cov, np.float64)
    up = up / np.linalg.norm(up)
    for k in range(len(mean)):
        ray = mean[k] - sensor
        v = ray - (ray @ up) * up
        if np.linalg.norm(v) < 1e-9:
            continue  # seen from straight above: nothing to correct
        v /= np.linalg.norm(v)
        u = np.cross(up, v)
        var_v, var_u = v @ cov[k] @ v, u @ cov[k] @ u
        if var_v >= var_u:
            continue
        add = var_u - var_v
        cov[k] += add * np.outer(v, v)
        mean[k] += 0.5 * (np.sqrt(12 * var_u) - np.sqrt(12 * var_v)) * v
    return mean, cov


# ---------------------------------------------------------------------------------- driver


def _bucket(n: int) -> int:
    size = 1024
    while size < n:
        size *= 2
    return size


def _check_perceive_options(**values: float) -> None:
    """:func:`perceive`'s distances and angles: finite numbers >= 0 (``max_height`` above
    ``min_height``, ``min_fragment_fraction`` at most 1); a ``ValueError`` names the first that
    is not."""
    for name, v in values.items():
        v = check_number(name, v)
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0; got {v!r}")
    if values["max_height"] <= values["min_height"]:
        raise ValueError(
            f"max_height ({values['max_height']}) must be above min_height ({values['min_height']})"
        )
    if values["min_fragment_fraction"] > 1:
        raise ValueError(
            f"min_fragment_fraction must be at most 1; got {values['min_fragment_fraction']!r}"
        )
    if values["cluster_tolerance"] == 0 or values["plane_threshold"] == 0:
        raise ValueError("cluster_tolerance and plane_threshold must be positive (metres)")


def perceive(
    points: Any,
    *,
    camera_to_world: Any = None,
    up: Any = None,
    plane_threshold: float = 0.01,
    max_plane_tilt_deg: float | None = None,
    plane_height_range: tuple[float, float] | None = None,
    min_height: float = 0.01,
    max_height: float = 0.6,
    cluster_tolerance: float = 0.015,
    min_points: int = 200,
    max_objects: int = 64,
    min_plane_points: int = 500,
    num_hypotheses: int = 256,
    seed: int = 0,
    organized: bool | None = None,
    grid_backend: str = "auto",
    split_touching: bool = False,
    crease_angle_deg: float = 45.0,
    min_fragment_fraction: float = 0.1,
    view_correction: bool = False,
) -> Perception:
    """Find the support plane and the objects on it; one Gaussian per object.

    Args:
        points: ``(H, W, 3)`` organized or ``(N, 3)`` cloud, metres; non-finite rows are invalid.
        camera_to_world: optional 4x4 transform applied first; then the normal points along ``up``.
        up: the expected up direction (default +z with ``camera_to_world``, none otherwise;
            without one the plane's normal is turned toward the input frame's origin, the
            sensor, so a cloud whose origin lies on the table itself gives 0 objects: give
            ``up`` for such a cloud).
        plane_threshold: RANSAC inlier distance, metres.
        max_plane_tilt_deg: reject planes tilted more than this from ``up`` (default 30 when an
            ``up`` is known, no limit otherwise).
        plane_height_range: (lo, hi) allowed height of the plane along ``up`` (e.g. a table at
            0.6-1.0 m in a room, so the floor is not taken); default any height.
        min_height, max_height: object points lie this far above the plane, metres.
        cluster_tolerance: Euclidean clustering distance, metres.
        min_points: smaller clusters are dropped (their points get label -1).
        max_objects: keep at most this many objects (the largest).
        min_plane_points: fewer inliers than this means "no plane found".
        num_hypotheses: RANSAC hypotheses scored at once.
        seed: RANSAC's random seed (results are deterministic for a seed).
        organized: cluster on the image grid; default: True for ``(H, W, 3)`` input.
        grid_backend: the grid clustering: 'jax' (:func:`grid_components`, for device batches),
            'host' (:func:`grid_components_host`, the same graph through SciPy, faster on a CPU),
            or 'auto' ('host' when JAX runs on the CPU, else 'jax').
        split_touching: (organized clouds) cut clusters along concave creases
            (:func:`concave_creases`), so that touching or stacked objects separate; the crease
            pixels then rejoin the nearest piece. Beyond the paper; off by default.
        crease_angle_deg: the normal change that makes a concave crease.
        min_fragment_fraction: a piece of a split cluster holding less than this fraction of the
            cluster's points is a sliver cut by noise, and rejoins the cluster's largest piece.
        view_correction: deepen each object's Gaussian along the horizontal view direction and
            move its mean back, as if the object were as deep as wide (:func:`correct_front_view`);
            the sensor is the origin of the input frame (or camera_to_world's translation).

    Returns a :class:`Perception`; with nothing on the plane it has K = 0 objects.

    Raises:
        CloudError (a ValueError): wrong shape or type, an empty cloud, no valid point, more than
        :data:`MAX_POINTS` points, or no plane found.
    """
    _check_perceive_options(
        plane_threshold=plane_threshold,
        min_height=min_height,
        max_height=max_height,
        cluster_tolerance=cluster_tolerance,
        crease_angle_deg=crease_angle_deg,
        min_fragment_fraction=min_fragment_fraction,
    )
    min_points = check_count("min_points", min_points, 1, 2**30)
    max_objects = check_count("max_objects", max_objects, 1, 4096)
    min_plane_points = check_count("min_plane_points", min_plane_points, 1, 2**30)
    num_hypotheses = check_count("num_hypotheses", num_hypotheses, 1, 65536)
    seed = check_count("seed", seed, 0, 2**32 - 1)
    if points is None or np.iscomplexobj(points):
        raise CloudError(f"points must be real numbers; got {type(points).__name__}")
    try:
        arr = np.asarray(points, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise CloudError(f"points must be an array of numbers; got {type(points).__name__}") from e
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        raise CloudError(f"points must have shape (N, 3) or (H, W, 3); got {arr.shape}")
    lead = arr.shape[:-1]
    flat = arr.reshape(-1, 3)
    if flat.shape[0] == 0:
        raise CloudError("the point cloud is empty")
    if flat.shape[0] > MAX_POINTS:
        raise CloudError(
            f"the point cloud has {flat.shape[0]} points; at most {MAX_POINTS} are accepted "
            "(downsample it first)"
        )
    if grid_backend not in ("auto", "jax", "host"):
        raise ValueError(f"grid_backend must be 'auto', 'jax' or 'host'; got {grid_backend!r}")
    if organized is None:
        organized = arr.ndim == 3
    if organized and arr.ndim != 3:
        raise CloudError("organized=True needs an (H, W, 3) cloud")
    valid = np.all(np.isfinite(flat), axis=1)
    n_valid = int(valid.sum())
    if n_valid == 0:
        raise CloudError("the point cloud has no valid (finite) point")
    if camera_to_world is not None:
        T = np.asarray(camera_to_world, np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CloudError(f"camera_to_world must be a finite 4x4 matrix; got shape {T.shape}")
        flat = (flat.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        up = np.array([0.0, 0.0, 1.0]) if up is None else up
    up_vec, toward_origin, cos_tilt, hr = plane_priors(up, max_plane_tilt_deg, plane_height_range)
    clean = np.where(valid[:, None], flat, 0.0).astype(np.float32)

    # plane (an unorganized cloud is padded to a bucketed size, so that clouds of similar size
    # share one compilation; an organized one keeps its sensor's fixed size)
    size = len(clean) if organized else _bucket(len(clean))
    pts_pad, val_pad = clean, valid
    if size > len(clean):
        pts_pad = np.concatenate([clean, np.zeros((size - len(clean), 3), np.float32)])
        val_pad = np.concatenate([valid, np.zeros(size - len(clean), bool)])
    f32 = np.float32
    n, d, inliers, plane_pts, cand = jax.device_get(
        fit_plane_and_candidates(
            pts_pad,
            val_pad,
            jax.random.PRNGKey(seed),
            f32(plane_threshold),
            np.asarray(up_vec, f32),
            np.asarray(toward_origin),
            f32(cos_tilt),
            np.asarray(hr, f32),
            f32(min_height),
            f32(max_height),
            num_hypotheses=num_hypotheses,
            num_samples=ransac_samples(size),
        )
    )
    if int(inliers) < min(min_plane_points, max(3, n_valid)) or int(inliers) < 3:
        raise CloudError(
            f"no plane found: the best plane has {int(inliers)} inliers within "
            f"{plane_threshold} m (min_plane_points={min_plane_points})"
        )
    n, d = np.asarray(n, np.float64), float(d)
    T_table = table_frame(n, d)
    plane_pts, cand = plane_pts[: len(clean)], cand[: len(clean)]

    # clusters
    roots = np.full(len(clean), -1, np.int64)
    if cand.any():
        if organized:
            H, W = lead
            backend = (
                grid_backend
                if grid_backend != "auto"
                else ("host" if jax.default_backend() == "cpu" else "jax")
            )
            grid = clean.reshape(H, W, 3)
            cand_hw = cand.reshape(H, W)
            if split_touching:
                crease = concave_creases(grid, valid.reshape(H, W), crease_angle_deg) & cand_hw
                cand_hw = cand_hw & ~crease
            if backend == "jax":
                r = np.asarray(
                    grid_components(
                        jnp.asarray(grid), jnp.asarray(cand_hw), jnp.float32(cluster_tolerance)
                    )
                ).astype(np.int64)
            else:
                r = grid_components_host(grid, cand_hw, cluster_tolerance)
            if split_touching:
                whole = grid_components_host(grid, cand.reshape(H, W), cluster_tolerance)
                reattach(grid, r, crease, whole, cluster_tolerance)
                merge_fragments(r, whole, min_fragment_fraction)
            roots[cand] = r.reshape(-1)[cand]
        else:
            if split_touching:
                raise CloudError("split_touching needs an organized (H, W, 3) cloud")
            ci = np.nonzero(cand)[0]
            roots[ci] = ci[radius_components(clean[ci], cluster_tolerance)]
    labels = np.where(plane_pts, 0, -1).astype(np.int32)
    clustered = roots >= 0  # candidates left unassigned by a split keep -1
    ids, inverse, counts = np.unique(roots[clustered], return_inverse=True, return_counts=True)
    order = np.lexsort((ids, -counts))
    order = order[counts[order] >= min_points][:max_objects]
    means, covs = np.zeros((len(order), 3)), np.zeros((len(order), 3, 3))
    ci = np.nonzero(clustered)[0]
    for k, j in enumerate(order):
        members = ci[inverse == j]
        labels[members] = k + 1
        p = clean[members].astype(np.float64)
        means[k] = p.mean(0)
        covs[k] = np.cov(p.T, bias=True)
    if view_correction and len(order):
        sensor = (
            np.zeros(3)
            if camera_to_world is None
            else np.asarray(camera_to_world, np.float64)[:3, 3]
        )
        means, covs = correct_front_view(means, covs, sensor, n)
    objects = (
        Gaussian.create(means, covs, name="object")
        if len(order)
        else Gaussian(jnp.zeros((0, 3), jnp.float32), jnp.zeros((0, 3, 3), jnp.float32))
    )
    return Perception(
        plane_normal=n,
        plane_offset=d,
        objects=objects,
        labels=labels.reshape(lead),
        num_points=counts[order].astype(np.int64),
        T_table_input=T_table,
    )
