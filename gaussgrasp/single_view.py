"""Single-view perception on the device: what one depth view of objects standing on a table
needs beyond clusters and Gaussians, as a real camera would use it too. The standing objects'
extents (:func:`standing_extent`), the thin front-face Gaussian deepened (:func:`correct_front_view`),
the scene levelled by the fitted table plane (:func:`level`), and the yaw of the table's far edge
(:func:`edge_yaw`). Pure JAX, batched over frames."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "standing_extent",
    "correct_front_view",
    "level_rotation",
    "level",
    "edge_yaw",
    "yaw_rotation",
    "EDGE_QUANTILE",
    "TOP_EDGE_PIXELS",
    "TOP_BAND",
]


def correct_front_view(mean, cov, sensor, up):
    """The device twin of :func:`gaussgrasp.perception.correct_front_view` for ``mean (..., 3)``,
    ``cov (..., 3, 3)``: the variance along the horizontal view direction is raised to the one
    across it and the mean moves back by half the added depth (``sensor (3,)`` and the plane's
    ``up (..., 3)`` in the same frame)."""
    with jax.numpy_rank_promotion("allow"):
        return _correct_front_view(jnp.asarray(mean), jnp.asarray(cov), sensor, up)


def _correct_front_view(mean, cov, sensor, up):
    up = up / jnp.linalg.norm(up)
    ray = mean - sensor
    v = ray - jnp.sum(ray * up, -1, keepdims=True) * up
    vn = jnp.linalg.norm(v, axis=-1, keepdims=True)
    ok = vn[..., 0] > 1e-9
    v = v / jnp.where(vn > 1e-9, vn, 1.0)
    u = jnp.cross(jnp.broadcast_to(up, v.shape), v)
    var_v = jnp.einsum("...i,...ij,...j->...", v, cov, v)
    var_u = jnp.einsum("...i,...ij,...j->...", u, cov, u)
    do = ok & (var_v < var_u)
    add = jnp.where(do, var_u - var_v, 0.0)
    cov = cov + add[..., None, None] * v[..., :, None] * v[..., None, :]
    shift = 0.5 * (jnp.sqrt(12 * jnp.maximum(var_u, 0)) - jnp.sqrt(12 * jnp.maximum(var_v, 0)))
    mean = mean + jnp.where(do, shift, 0.0)[..., None] * v
    return mean, cov


EDGE_QUANTILE = 0.05
"""Extents are read as the 5% / 95% quantiles of a cluster's points, not min / max: the SR4000's
range noise (about 7 mm at 1.3 m) would pull the extremes out by two to three sigma."""


TOP_EDGE_PIXELS = 1.5
"""With ``top_depth``: the top face's far edge is put this many pixel footprints beyond its
farthest points (its 95% quantile). Measured over 60 worlds (the 15 objects, no calibration
error, noise on): the centre's mean error along the view -0.77 cm with 0, -0.33 with 1, -0.09
with 1.5 (flat objects +0.4 to +0.7)."""
TOP_BAND = 0.015
"""Metres: a cluster's points this close below its top are its top face (``top_depth``)."""


def standing_extent(clouds, per, K, front_strip=True, top_depth=True, pixel_angle=0.0):
    """Objects stand on the table and are about as deep as they are wide (the assumption of
    ``correct_front_view``), but measured with extents instead of variances, which a single
    view's top face does not fool. Per cluster, in the camera frame:

    * along the plane normal: from the plane to the cluster's highest point ``h``: the mean's
      height becomes ``h / 2``, the variance ``h^2 / 12``;
    * along the horizontal view direction ``v``: the nearest visible point is the front face, so
      the centre lies half the cluster's width (its extent across ``v``) behind it; the variance
      along ``v`` is raised to the one across it where smaller;
    * with ``top_depth``, the depth along ``v`` is the top face's extent (its points within
      :data:`TOP_BAND` of its top), from the front face to the top's far edge, put
      :data:`TOP_EDGE_PIXELS` pixel footprints (``pixel_angle``: radians between neighbouring
      pixel rows) beyond its farthest points.

    ``clouds (frame, H, W, 3)`` in the camera frame, ``per``: their
    :class:`gaussgrasp.frames.FramePerception`, ``K`` its cluster slots. Returns the corrected
    ``(mean, cov)`` per frame and cluster.
    """

    def one(cloud, labels, n, d, mean, cov):
        p = cloud.reshape(-1, 3)
        lab = labels.reshape(-1)
        ok = jnp.isfinite(p[:, 0])
        pz = jnp.where(ok[:, None], p, 0.0)
        onehot = (lab[:, None] == (jnp.arange(K) + 1)[None]) & ok[:, None]
        count = jnp.sum(onehot, 0)
        found = count > 0
        big = jnp.float32(1e9)

        def quantile(x, q, mask=onehot):  # per cluster, of x (N, K) over its pixels in mask
            xs = jnp.sort(jnp.where(mask, x, big), axis=0)
            cnt = jnp.sum(mask, 0)
            i = jnp.clip(
                jnp.floor(q * (cnt - 1).astype(x.dtype)).astype(jnp.int32), 0, x.shape[0] - 1
            )
            return jnp.where(found & (cnt > 0), jnp.take_along_axis(xs, i[None], 0)[0], 0.0)

        h = pz @ n + d
        top = quantile(jnp.broadcast_to(h[:, None], onehot.shape), 1 - EDGE_QUANTILE)
        h_mean = mean @ n + d
        mean = mean + (0.5 * top - h_mean)[:, None] * n
        P = jnp.eye(3) - jnp.outer(n, n)
        cov = P @ cov @ P + (top**2 / 12)[:, None, None] * jnp.outer(n, n)
        # horizontal: front face + half the width
        v = mean - (mean @ n)[:, None] * n  # the sensor is the camera frame's origin
        v = v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
        u = jnp.cross(jnp.broadcast_to(n, v.shape), v)
        pv = pz @ v.T  # (N, K)
        pu = pz @ u.T
        u_lo, u_hi = quantile(pu, EDGE_QUANTILE), quantile(pu, 1 - EDGE_QUANTILE)
        half = 0.5 * (u_hi - u_lo)

        def strip_front():
            # the front face: the median depth of the middle 30% of the width (a low quantile of
            # all points sits some 1.6 range-noise sigmas in front of it)
            strip = onehot & (jnp.abs(pu - 0.5 * (u_lo + u_hi)) < 0.3 * half)
            return jnp.where(
                jnp.sum(strip, 0) >= 5, quantile(pv, 0.5, strip), quantile(pv, EDGE_QUANTILE)
            )

        v_min = jax.lax.cond(front_strip, strip_front, lambda: quantile(pv, EDGE_QUANTILE))
        across = 2.0 * half  # as deep as wide

        def top_face_depth():  # the top face's far edge, where the top face was seen
            top_face = onehot & (h[:, None] > (top - TOP_BAND)[None])
            # the far edge's last row of pixels ends somewhere within its footprint on the top
            # face (about 1 cm at 1.3 m), the quantile short of that: the farthest points lie
            # short of the edge (TOP_EDGE_PIXELS)
            rng_c = jnp.linalg.norm(mean, axis=-1)
            sin_e = jnp.abs(jnp.sum(mean * n, -1)) / jnp.maximum(rng_c, 1e-9)
            footprint = rng_c * pixel_angle / jnp.maximum(sin_e, 0.2)
            v_back = quantile(pv, 1 - EDGE_QUANTILE, top_face) + TOP_EDGE_PIXELS * footprint
            return jnp.where(jnp.sum(top_face, 0) >= 10, jnp.maximum(v_back - v_min, 0.0), across)

        depth = jax.lax.cond(top_depth, top_face_depth, lambda: across)
        centre_v = v_min + 0.5 * depth
        shift = jnp.where(found, centre_v - jnp.sum(mean * v, -1), 0.0)
        mean = mean + shift[:, None] * v
        var_v = jnp.einsum("ki,kij,kj->k", v, cov, v)
        var_u = jnp.einsum("ki,kij,kj->k", u, cov, u)
        target = jnp.where(top_depth, depth**2 / 12, var_u)
        add = jnp.where(found, jnp.maximum(target - var_v, 0.0), 0.0)
        cov = cov + add[:, None, None] * v[:, :, None] * v[:, None, :]
        return mean, cov

    return jax.vmap(one)(clouds, per.labels, per.plane_normal, per.plane_offset, per.mean, per.cov)


def level_rotation(n_w):
    """``(world, 3, 3)``: the rotation that turns the plane normals ``n_w`` (world, 3) to +z."""
    n = n_w / jnp.maximum(jnp.linalg.norm(n_w, axis=-1, keepdims=True), 1e-9)
    n = jnp.where(n[:, 2:3] < 0, -n, n)
    z = jnp.array([0.0, 0.0, 1.0])
    v = jnp.cross(n, z)
    c = n[:, 2]
    V = jnp.zeros(n.shape[:1] + (3, 3))
    V = V.at[:, 0, 1].set(-v[:, 2]).at[:, 0, 2].set(v[:, 1]).at[:, 1, 0].set(v[:, 2])
    V = V.at[:, 1, 2].set(-v[:, 0]).at[:, 2, 0].set(-v[:, 1]).at[:, 2, 1].set(v[:, 0])
    return jnp.eye(3) + V + V @ V / (1.0 + jnp.maximum(c, 1e-3))[:, None, None]


def level(mean, cov, n_w, off_w, t, Rl=None):
    """Per world: the rotation about the camera position ``t`` that turns the fitted plane's
    normal ``n_w`` (world, 3) to +z, applied to the means (world, K, 3), covariances and plane.
    ``Rl`` (world, 3, 3): that rotation, if already known (default: :func:`level_rotation`), or
    it followed by a turn about the vertical."""
    Rl = level_rotation(n_w) if Rl is None else Rl
    mean = t + jnp.einsum("wij,wkj->wki", Rl, mean - t)
    cov = jnp.einsum("wij,wkjl,wml->wkim", Rl, cov, Rl, precision="highest")
    p0 = -off_w[:, None] * n_w  # the plane's point nearest the origin (n_w unit)
    p0 = t + jnp.einsum("wij,wj->wi", Rl, p0 - t)
    n_new = jnp.einsum("wij,wj->wi", Rl, n_w)
    return mean, cov, n_new, -jnp.sum(n_new * p0, -1)


def edge_yaw(points, mask, min_span: float = 0.3, max_yaw: float = 0.1):
    """The yaw of the table's far edge in one levelled world frame, and whether it was measured.

    ``points (H, W, 3)``: the frame's points in that frame; ``mask (H, W)``: the table's inliers.
    Per image column the table point farthest along +y is an edge point (columns whose table ends
    at a side edge or behind an object give outliers); a Theil-Sen line through every 4th column
    (median of pairwise slopes), then a least-squares refit through the points within 1 cm of it.
    Measured when at least 30 columns fit, they span ``min_span`` metres and the yaw is below
    ``max_yaw`` radians."""
    y = jnp.where(mask, points[..., 1], -jnp.inf)
    j = jnp.argmax(y, axis=0)  # (W,) the farthest table pixel of each column
    cols = jnp.arange(points.shape[1])
    ex, ey = points[j, cols, 0], points[j, cols, 1]
    ok = jnp.any(mask, axis=0) & jnp.isfinite(ex) & jnp.isfinite(ey)
    ex, ey = jnp.where(ok, ex, 0.0), jnp.where(ok, ey, 0.0)
    sx, sy, sok = ex[::4], ey[::4], ok[::4]
    dx = sx[None] - sx[:, None]
    pair = sok[None] & sok[:, None] & (dx > 0.05)
    slope = jnp.where(pair, (sy[None] - sy[:, None]) / jnp.where(pair, dx, 1.0), jnp.inf)
    flat = jnp.sort(slope.reshape(-1))
    npair = jnp.sum(pair)
    s0 = jnp.where(npair > 0, flat[npair // 2], 0.0)
    b0 = jnp.sort(jnp.where(ok, ey - s0 * ex, jnp.inf))[jnp.sum(ok) // 2]
    inl = ok & (jnp.abs(ey - s0 * ex - b0) < 0.01)
    w = inl.astype(ex.dtype)
    cnt = jnp.maximum(jnp.sum(w), 1.0)
    mx, my = jnp.sum(w * ex) / cnt, jnp.sum(w * ey) / cnt
    vx = jnp.sum(w * (ex - mx) ** 2)
    s = jnp.sum(w * (ex - mx) * (ey - my)) / jnp.maximum(vx, 1e-12)
    span = jnp.max(jnp.where(inl, ex, -jnp.inf)) - jnp.min(jnp.where(inl, ex, jnp.inf))
    yaw = jnp.arctan(s)
    good = (jnp.sum(inl) >= 30) & (span >= min_span) & (jnp.abs(yaw) < max_yaw) & (npair > 0)
    return jnp.where(good, yaw, 0.0), good


def yaw_rotation(angle):
    """``(world, 3, 3)``: rotations by ``angle`` (world,) about the vertical axis."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack(
        [
            jnp.stack([c, -s, zero], -1),
            jnp.stack([s, c, zero], -1),
            jnp.stack([zero, zero, one], -1),
        ],
        -2,
    )
