"""The support plane (Sec. IV): RANSAC in JAX with all hypotheses scored at once, and the table
frame a plane defines."""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "fit_plane",
    "table_frame",
    "object_candidates",
    "fit_plane_and_candidates",
    "ransac_samples",
    "plane_priors",
]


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


def table_frame(n: np.ndarray, d: float) -> np.ndarray:
    """``T_table_input`` (4x4): z along the plane normal ``n``, z = 0 on the plane ``n.p + d = 0``,
    x along the input x axis projected onto the plane (y if x is nearly normal to it)."""
    z = n / np.linalg.norm(n)
    x, y = table_axes(z, np)
    R = np.stack([x, y, z])
    origin = -d * z  # the input origin projected onto the plane
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ origin
    return T


def ransac_samples(num_points: int) -> int:
    """Random points that score the RANSAC hypotheses: enough to rank planes whose inlier
    fractions differ by a few percent, fewer for small clouds (an SR4000 frame)."""
    return 2048 if num_points < 50_000 else 8192


def table_axes(n, xp=jnp):
    """In-plane unit axes (x, y) of the table frame for a unit normal ``n``: x is the input x axis
    projected onto the plane (y if x is nearly normal to it), y = n x x. ``xp`` is ``jax.numpy``
    (traced, for the device path) or ``numpy`` (for :func:`table_frame`)."""
    ex = xp.asarray([1.0, 0.0, 0.0], n.dtype) - n[0] * n
    ey = xp.asarray([0.0, 1.0, 0.0], n.dtype) - n[1] * n
    x = xp.where(xp.linalg.norm(ex) < 1e-3, ey, ex)
    x = x / xp.linalg.norm(x)
    return x, xp.cross(n, x)


def object_candidates(points, valid, n, d, threshold, min_height, max_height):
    """Plane inliers and object points of ``points (N, 3)`` for the plane ``(n, d)``, in JAX.

    Object points lie between ``min_height`` and ``max_height`` above the plane and inside its
    extent: the bounding rectangle of the inliers in the table frame's (x, y). Returns
    ``(plane (N,), candidate (N,))`` booleans."""
    h = points @ n + d
    plane = valid & (jnp.abs(h) < threshold)
    x, y = table_axes(n)
    u, v = points @ x, points @ y
    big = jnp.asarray(1e9, points.dtype)
    inside = (
        (u >= jnp.min(jnp.where(plane, u, big)))
        & (u <= jnp.max(jnp.where(plane, u, -big)))
        & (v >= jnp.min(jnp.where(plane, v, big)))
        & (v <= jnp.max(jnp.where(plane, v, -big)))
    )
    return plane, valid & (h > min_height) & (h < max_height) & inside


@functools.partial(jax.jit, static_argnames=("num_hypotheses", "num_samples"))
def fit_plane_and_candidates(
    points,
    valid,
    key,
    threshold,
    up,
    toward_origin,
    cos_max_tilt,
    height_range,
    min_height,
    max_height,
    *,
    num_hypotheses=256,
    num_samples=8192,
):
    """:func:`fit_plane`, then :func:`object_candidates`, in one device call."""
    n, d, inliers = fit_plane(
        points,
        valid,
        key,
        threshold,
        up,
        toward_origin,
        cos_max_tilt,
        height_range,
        num_hypotheses=num_hypotheses,
        num_samples=num_samples,
    )
    plane, cand = object_candidates(points, valid, n, d, threshold, min_height, max_height)
    return n, d, inliers, plane, cand


def plane_priors(up: Any, max_tilt_deg: float | None, height_range: Any):
    """Validate the plane priors of ``perceive`` / ``perceive_frames`` (host side).

    Returns ``(up (3,), toward_origin, cos_max_tilt, (lo, hi))``: without ``up`` the normal is
    turned toward the sensor and no tilt or height prior is possible; with it the normal points
    along ``up`` and tilts at most ``max_tilt_deg`` (default 30) from it. Raises ``CloudError``.
    """
    from .io import CloudError

    if up is None:
        if max_tilt_deg is not None or height_range is not None:
            raise CloudError(
                "max_plane_tilt_deg and plane_height_range need an up direction "
                "(up= or camera_to_world=)"
            )
        return np.array([0.0, 0.0, 1.0]), True, -1.0, (-np.inf, np.inf)
    up_vec = np.asarray(up, np.float64)
    if up_vec.shape != (3,) or not np.all(np.isfinite(up_vec)) or np.linalg.norm(up_vec) == 0:
        raise CloudError(f"up must be a nonzero finite 3-vector; got {up!r}")
    cos_tilt = math.cos(math.radians(30.0 if max_tilt_deg is None else max_tilt_deg))
    if height_range is None:
        return up_vec / np.linalg.norm(up_vec), False, cos_tilt, (-np.inf, np.inf)
    try:
        hr = tuple(float(v) for v in height_range)
    except (TypeError, ValueError) as e:
        raise CloudError(f"plane_height_range must be (lo, hi) metres; got {height_range!r}") from e
    if len(hr) != 2 or not hr[0] < hr[1]:
        raise CloudError(f"plane_height_range must be (lo, hi) with lo < hi; got {height_range!r}")
    return up_vec / np.linalg.norm(up_vec), False, cos_tilt, hr
