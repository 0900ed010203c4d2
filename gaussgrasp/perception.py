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
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .io import CloudError
from .types import Gaussian, Scene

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
"""Largest cloud ``perceive`` accepts (memory stays bounded: about 100 bytes a point)."""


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


# ------------------------------------------------------------------------------------ plane


def _orient(n, d, up, toward_origin):
    """Flip (n, d) so that n points toward the origin (sensor) or along ``up``."""
    s = jnp.where(toward_origin, jnp.sign(d), jnp.sign(jnp.dot(n, up)))
    s = jnp.where(s == 0, 1.0, s)
    return n * s, d * s


def _refit(points, valid, n, d, threshold, up, toward_origin):
    """Least-squares plane through the inliers of (n, d): smallest principal axis of the inliers."""
    h = points @ n + d
    w = (valid & (jnp.abs(h) < threshold)).astype(points.dtype)
    cnt = jnp.maximum(jnp.sum(w), 1.0)
    p = jnp.where(valid[:, None], points, 0.0)
    c = jnp.sum(p * w[:, None], axis=0) / cnt
    q = (p - c[None]) * w[:, None]
    cov = q.T @ q / cnt
    _, vec = jnp.linalg.eigh(cov)
    n2 = vec[:, 0]
    n2, d2 = _orient(n2, -jnp.dot(n2, c), up, toward_origin)
    ok = jnp.sum(w) >= 3
    return jnp.where(ok, n2, n), jnp.where(ok, d2, d)


@functools.partial(jax.jit, static_argnames=("num_hypotheses", "num_samples"))
def fit_plane(
    points,
    valid,
    key,
    threshold,
    up,
    toward_origin,
    cos_max_tilt,
    height_range,
    *,
    num_hypotheses: int = 256,
    num_samples: int = 8192,
):
    """RANSAC plane fit of ``points (N, 3)`` (rows with ``valid`` False are ignored), in JAX.

    All ``num_hypotheses`` planes (from random triples of valid points) are scored at once by
    their inliers (|distance| < ``threshold``) among ``num_samples`` random valid points.
    Hypotheses whose normal is more than ``arccos(cos_max_tilt)`` from ``up``, or whose height
    ``-d`` along ``up`` lies outside ``height_range``, score -1 (priors; pass ``cos_max_tilt=-1``
    and an infinite range for none); with a height range, hypotheses and scoring samples are
    drawn only from points at those heights. The best is refit twice by least squares on all
    points.

    Returns ``(normal (3,), offset, inlier_count)`` with the normal oriented toward the origin
    (``toward_origin``) or along ``up``.
    """
    n_pts = points.shape[0]
    # a height prior also restricts which points hypotheses are drawn from (so that a table's
    # points are sampled even when the floor holds most of the cloud)
    along_up = points @ up
    eligible = (
        valid
        & (along_up >= height_range[0] - threshold)
        & (along_up <= height_range[1] + threshold)
    )
    count = jnp.sum(eligible)
    idx = jnp.nonzero(eligible, size=n_pts, fill_value=0)[0]
    k1, k2 = jax.random.split(key)
    hi = jnp.maximum(count, 1)
    sample = points[idx[jax.random.randint(k1, (num_samples,), 0, hi)]]
    tri = points[idx[jax.random.randint(k2, (num_hypotheses, 3), 0, hi)]]
    nrm = jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = jnp.linalg.norm(nrm, axis=-1)
    good = length > 1e-9
    nrm = nrm / jnp.where(good, length, 1.0)[:, None]
    d = -jnp.sum(nrm * tri[:, 0], axis=-1)
    nrm, d = jax.vmap(_orient, in_axes=(0, 0, None, None))(nrm, d, up, toward_origin)
    score = jnp.sum(jnp.abs(sample @ nrm.T + d[None]) < threshold, axis=0)
    height = -d * jnp.sign(nrm @ up)
    good &= (nrm @ up >= cos_max_tilt) & (height >= height_range[0]) & (height <= height_range[1])
    score = jnp.where(good & (count >= 3), score, -1)
    best = jnp.argmax(score)
    n, dd = nrm[best], d[best]
    for _ in range(2):
        n, dd = _refit(points, valid, n, dd, threshold, up, toward_origin)
    inliers = jnp.sum(valid & (jnp.abs(points @ n + dd) < threshold))
    return n, dd, jnp.where(score[best] >= 0, inliers, 0)


# ------------------------------------------------------------------------------- clustering


def _grid_joins(points, candidate, tolerance, dy, dx):
    """Whether each pixel joins the pixel (dy, dx) further on: both candidates and closer than
    ``tolerance``. Shape ``(H - dy, W - dx)``; slicing only, no gathers."""
    H, W = candidate.shape
    a, b = points[: H - dy, : W - dx], points[dy:, dx:]
    close = jnp.sum((a - b) ** 2, axis=-1) < tolerance * tolerance
    return close & candidate[: H - dy, : W - dx] & candidate[dy:, dx:]


@jax.jit
def grid_components(points, candidate, tolerance):
    """Connected components of ``candidate`` pixels of an organized cloud ``(H, W, 3)``.

    Neighbouring pixels (4-neighbours, and pixels two apart, which bridges single invalid pixels)
    join when their 3-D distance is under ``tolerance``. Union by label propagation with pointer
    jumping (hook each edge's roots to the smaller, then compress) in a bounded ``while_loop``,
    started from horizontal runs; every component ends labelled by its smallest flat pixel index.
    Batch frames with ``jax.vmap``. Returns ``(H, W)`` int32 roots, -1 off candidates.
    """
    H, W = candidate.shape
    N = H * W
    idx = jnp.arange(N, dtype=jnp.int32).reshape(H, W)
    src, dst = [], []
    for dy, dx in ((0, 1), (1, 0), (0, 2), (2, 0)):
        join = _grid_joins(points, candidate, tolerance, dy, dx).reshape(-1)
        src.append(jnp.where(join, idx[: H - dy, : W - dx].reshape(-1), 0))
        dst.append(jnp.where(join, idx[dy:, dx:].reshape(-1), 0))
    src, dst = jnp.concatenate(src), jnp.concatenate(dst)
    # start from horizontal runs: a pixel joined to its left neighbour takes the run's first index
    joined_left = jnp.pad(_grid_joins(points, candidate, tolerance, 0, 1), ((0, 0), (1, 0)))
    parent = jax.lax.cummax(jnp.where(joined_left, 0, idx), axis=1).reshape(N)

    def step(state):
        parent, _, it = state
        ps, pd = parent[src], parent[dst]
        lo = jnp.minimum(ps, pd)
        new = parent.at[ps].min(lo).at[pd].min(lo)
        new = new[new]
        new = new[new]
        return new, jnp.any(new != parent), it + 1

    parent, _, _ = jax.lax.while_loop(lambda s: s[1] & (s[2] < 10_000), step, (parent, True, 0))
    return jnp.where(candidate.reshape(N), parent, -1).reshape(H, W)


def _graph_components(m: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Components of the graph on nodes 0..m-1 with edges (a, b): labels = smallest node index."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    first = np.full(comp.max() + 1, m, np.int64)
    np.minimum.at(first, comp, np.arange(m))
    return first[comp]


def grid_components_host(points: np.ndarray, candidate: np.ndarray, tolerance: float) -> np.ndarray:
    """:func:`grid_components` on the host (NumPy + SciPy's connected components): the same grid
    graph and the same labels, faster than XLA's scatters on a CPU. ``(H, W)`` int64, -1 off
    candidates."""
    H, W = candidate.shape
    idx = np.arange(H * W).reshape(H, W)
    a_all, b_all = [], []
    for dy, dx in ((0, 1), (1, 0), (0, 2), (2, 0)):
        pa, pb = points[: H - dy, : W - dx], points[dy:, dx:]
        join = candidate[: H - dy, : W - dx] & candidate[dy:, dx:]
        join &= np.sum((pa - pb) ** 2, axis=-1) < tolerance * tolerance
        a_all.append(idx[: H - dy, : W - dx][join])
        b_all.append(idx[dy:, dx:][join])
    roots = np.full(H * W, -1, np.int64)
    nodes = idx[candidate]
    if len(nodes):
        local = np.full(H * W, -1, np.int64)
        local[nodes] = np.arange(len(nodes))
        comp = _graph_components(
            len(nodes), local[np.concatenate(a_all)], local[np.concatenate(b_all)]
        )
        roots[nodes] = nodes[comp]
    return roots.reshape(H, W)


def radius_components(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Connected components of the radius graph of ``points (M, 3)`` (host, SciPy KD-tree).

    Returns int labels (M,), each component labelled by its smallest point index."""
    from scipy.spatial import cKDTree

    m = len(points)
    if m == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(points).query_pairs(r=tolerance, output_type="ndarray")
    return _graph_components(m, pairs[:, 0], pairs[:, 1])


def _shift(a: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``out[y, x] = a[y + dy, x + dx]``, NaN outside the image."""
    H, W = a.shape[:2]
    out = np.full(a.shape, np.nan)
    out[max(-dy, 0) : H - max(dy, 0), max(-dx, 0) : W - max(dx, 0)] = a[
        max(dy, 0) : H + min(dy, 0), max(dx, 0) : W + min(dx, 0)
    ]
    return out


def concave_creases(
    grid: np.ndarray, valid: np.ndarray, angle_deg: float = 45.0, step: int = 4, smooth: int = 2
) -> np.ndarray:
    """Pixels of an organized cloud on a concave crease: where two surfaces meet in a valley, as
    where touching or stacked objects meet (a box's own edges are convex and stay).

    Points are smoothed by a ``(2 smooth + 1)``-pixel box filter (NaN-aware), normals found from
    central differences ``step`` pixels apart and turned toward the sensor. A pixel is on a crease
    when, along one of 4 image directions, the normals ``step`` pixels either side differ by more
    than ``angle_deg`` and the surface bends away from the sensor between them:
    ``(n_a - n_b) . (p_a - p_b) < 0`` (the convexity test of LCCP-style segmentation).
    """
    from scipy import ndimage

    v = valid.astype(np.float64)
    p = np.where(valid[..., None], grid, 0.0).astype(np.float64)
    size = 2 * smooth + 1
    cnt = ndimage.uniform_filter(v, size)
    sm = np.stack([ndimage.uniform_filter(p[..., c], size) for c in range(3)], -1)
    sm = np.where(valid[..., None], sm / np.maximum(cnt, 1e-9)[..., None], np.nan)
    k = step
    n = np.cross(_shift(sm, 0, k) - _shift(sm, 0, -k), _shift(sm, k, 0) - _shift(sm, -k, 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        n = np.where((np.sum(n * sm, -1) > 0)[..., None], -n, n)  # toward the sensor: n . p < 0
        crease = np.zeros(valid.shape, bool)
        cos_t = np.cos(np.radians(angle_deg))
        for a, b in (((0, k), (0, -k)), ((k, 0), (-k, 0)), ((k, k), (-k, -k)), ((k, -k), (-k, k))):
            n1, n2, p1, p2 = _shift(n, *a), _shift(n, *b), _shift(sm, *a), _shift(sm, *b)
            crease |= (np.sum(n1 * n2, -1) < cos_t) & (np.sum((n1 - n2) * (p1 - p2), -1) < 0)
    return crease & valid


def _reattach(
    grid: np.ndarray, roots: np.ndarray, pixels: np.ndarray, whole: np.ndarray, tolerance: float
) -> None:
    """Give each of ``pixels`` (H, W bool) the root of the nearest clustered pixel in the image if
    that pixel is within ``tolerance`` in 3-D and in the same unsplit cluster ``whole`` (in place
    on ``roots``, H x W)."""
    from scipy import ndimage

    clustered = roots >= 0
    if not clustered.any() or not pixels.any():
        return
    _, (iy, ix) = ndimage.distance_transform_edt(~clustered, return_indices=True)
    ys, xs = np.nonzero(pixels)
    ny, nx = iy[ys, xs], ix[ys, xs]
    close = np.sum((grid[ys, xs] - grid[ny, nx]) ** 2, axis=-1) < tolerance * tolerance
    close &= whole[ys, xs] == whole[ny, nx]
    roots[ys[close], xs[close]] = roots[ny[close], nx[close]]


def _merge_fragments(pieces: np.ndarray, whole: np.ndarray, fraction: float) -> None:
    """Merge each piece of ``pieces`` (roots after the split) holding less than ``fraction`` of
    the points of its unsplit cluster in ``whole`` into that cluster's largest piece (in place)."""
    sel = (pieces >= 0) & (whole >= 0)
    pairs, counts = np.unique(np.stack([whole[sel], pieces[sel]]), axis=1, return_counts=True)
    total = {}
    largest = {}
    for (w, p), c in zip(pairs.T, counts, strict=True):
        total[w] = total.get(w, 0) + c
        if c > largest.get(w, (0, -1))[0]:
            largest[w] = (c, p)
    remap = {
        p: largest[w][1]
        for (w, p), c in zip(pairs.T, counts, strict=True)
        if c < fraction * total[w]
    }
    if remap:
        flat = pieces.reshape(-1)
        uniq, inverse = np.unique(flat, return_inverse=True)
        flat[:] = np.array([remap.get(u, u) for u in uniq.tolist()], flat.dtype)[inverse]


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


def _table_frame(n: np.ndarray, d: float) -> np.ndarray:
    z = n / np.linalg.norm(n)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-3:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    origin = -d * z  # the input origin projected onto the plane
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ origin
    return T


def _bucket(n: int) -> int:
    size = 1024
    while size < n:
        size *= 2
    return size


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
        up: the expected up direction (default +z with ``camera_to_world``, none otherwise).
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
    toward_origin = up is None  # orient the normal toward the sensor unless an up is known
    if up is None:
        up_vec, cos_tilt = np.array([0.0, 0.0, 1.0]), -1.0
        if max_plane_tilt_deg is not None:
            raise CloudError("max_plane_tilt_deg needs an up direction (up= or camera_to_world=)")
    else:
        up_vec = np.asarray(up, np.float64)
        if up_vec.shape != (3,) or not np.all(np.isfinite(up_vec)) or np.linalg.norm(up_vec) == 0:
            raise CloudError(f"up must be a nonzero finite 3-vector; got {up!r}")
        up_vec = up_vec / np.linalg.norm(up_vec)
        cos_tilt = float(
            np.cos(np.radians(30.0 if max_plane_tilt_deg is None else max_plane_tilt_deg))
        )
    if plane_height_range is None:
        hr = (-np.inf, np.inf)
    else:
        if up is None:
            raise CloudError("plane_height_range needs an up direction (up= or camera_to_world=)")
        try:
            hr = tuple(float(v) for v in plane_height_range)
        except (TypeError, ValueError) as e:
            raise CloudError(
                f"plane_height_range must be (lo, hi) metres; got {plane_height_range!r}"
            ) from e
        if len(hr) != 2 or not hr[0] < hr[1]:
            raise CloudError(
                f"plane_height_range must be (lo, hi) with lo < hi; got {plane_height_range!r}"
            )
    clean = np.where(valid[:, None], flat, 0.0).astype(np.float32)

    # plane (an unorganized cloud is padded to a bucketed size, so that clouds of similar size
    # share one compilation; an organized one keeps its sensor's fixed size)
    size = len(clean) if organized else _bucket(len(clean))
    pts_pad = np.zeros((size, 3), np.float32)
    pts_pad[: len(clean)] = clean
    val_pad = np.zeros(size, bool)
    val_pad[: len(clean)] = valid
    f32 = np.float32
    n, d, inliers = jax.device_get(
        fit_plane(
            pts_pad,
            val_pad,
            jax.random.PRNGKey(seed),
            f32(plane_threshold),
            np.asarray(up_vec, f32),
            np.asarray(toward_origin),
            f32(cos_tilt),
            np.asarray(hr, f32),
            num_hypotheses=num_hypotheses,
            num_samples=4096 if size < 100_000 else 8192,  # scoring samples: enough either way
        )
    )
    if int(inliers) < min(min_plane_points, max(3, n_valid)) or int(inliers) < 3:
        raise CloudError(
            f"no plane found: the best plane has {int(inliers)} inliers within "
            f"{plane_threshold} m (min_plane_points={min_plane_points})"
        )
    n, d = np.asarray(n, np.float64), float(d)

    # object points: above the plane, inside its extent (the plane inliers' bounding rectangle in
    # plane coordinates)
    T_table = _table_frame(n, d)
    tab = clean @ T_table[:3, :3].T.astype(np.float32) + T_table[:3, 3].astype(np.float32)
    h = tab[:, 2]
    plane_pts = valid & (np.abs(h) < plane_threshold)
    uv = tab[:, :2]
    lo, hi = uv[plane_pts].min(axis=0), uv[plane_pts].max(axis=0)
    inside = np.all((uv >= lo) & (uv <= hi), axis=1)
    cand = valid & (h > min_height) & (h < max_height) & inside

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
            elif backend == "host":
                r = grid_components_host(grid, cand_hw, cluster_tolerance)
            else:
                raise ValueError(
                    f"grid_backend must be 'auto', 'jax' or 'host'; got {grid_backend!r}"
                )
            if split_touching:
                whole = grid_components_host(grid, cand.reshape(H, W), cluster_tolerance)
                _reattach(grid, r, crease, whole, cluster_tolerance)
                _merge_fragments(r, whole, min_fragment_fraction)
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
