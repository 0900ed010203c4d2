"""Perception of organized frames entirely on the JAX device, batched: ``perceive_frames``.

The same pipeline as :func:`gaussgrasp.perceive` (RANSAC plane, object points above it and inside
its extent, grid connected components, one Gaussian per cluster) written as one jitted function
of fixed shapes, vmapped over a batch of frames, so that thousands of simulated frames can be
perceived without returning to Python. Objects are padded to ``max_objects`` slots with a mask,
largest first, like ``perceive``'s numbering. ``split_touching`` cuts touching objects apart
along concave creases as ``perceive`` does (:func:`gaussgrasp.clusters.split_touching_jax`). Not
here (host-only in ``perceive``): the front-view correction.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .clusters import grid_components, split_touching_jax
from .devices import default_chunk, resolve_devices, run_split
from .plane import fit_plane_and_candidates, plane_priors, ransac_samples
from .types import MAX_COORDINATE, MIN_STD, check_count, check_number, pytree_dataclass

__all__ = ["FramePerception", "perceive_frames", "flying_pixels"]


@pytree_dataclass
class FramePerception:
    """``perceive_frames``' result for ``B`` frames (leading axis)."""

    plane_normal: Float[Array, "*batch 3"]
    plane_offset: Float[Array, "*batch"]
    plane_found: Bool[Array, "*batch"]
    """False where the plane had fewer than ``min_plane_points`` inliers (then nothing else holds)."""
    mean: Float[Array, "*batch object 3"]
    cov: Float[Array, "*batch object 3 3"]
    """Covariances floored to ``MIN_STD`` like :meth:`Gaussian.create`."""
    num_points: Int[Array, "*batch object"]
    object_mask: Bool[Array, "*batch object"]
    """True for found objects (at least ``min_points`` points), False for padding."""
    labels: Int[Array, "*batch H W"]
    """-1 invalid or unassigned, 0 plane, k for object slot k - 1."""


def _floor_cov(cov):
    val, vec = jnp.linalg.eigh(cov)
    val = jnp.maximum(val, MIN_STD**2)
    return jnp.einsum("...ij,...j,...kj->...ik", vec, val, vec, precision="highest")


def _perceive_frame(
    points,
    key,
    threshold,
    up,
    toward_origin,
    cos_tilt,
    height_range,
    min_height,
    max_height,
    tolerance,
    min_points,
    min_plane_points,
    flying_jump,
    cos_crease,
    fragment_fraction,
    *,
    max_objects,
    num_hypotheses,
    split,
):
    H, W, _ = points.shape
    N = H * W
    valid = _valid(points) & ~flying_pixels(points, flying_jump)
    valid = valid.reshape(N)
    clean = jnp.where(valid[:, None], points.reshape(N, 3), 0.0)
    n, d, inliers, plane, cand = fit_plane_and_candidates(
        clean,
        valid,
        key,
        threshold,
        up,
        toward_origin,
        cos_tilt,
        height_range,
        min_height,
        max_height,
        num_hypotheses=num_hypotheses,
        num_samples=ransac_samples(N),
    )
    found = inliers >= min_plane_points
    cand = cand & found
    grid, cand_hw = clean.reshape(H, W, 3), cand.reshape(H, W)
    if split:
        roots = split_touching_jax(
            grid, valid.reshape(H, W), cand_hw, tolerance, cos_crease, fragment_fraction
        ).reshape(N)
    else:
        roots = grid_components(grid, cand_hw, tolerance).reshape(N)
    seg = jnp.where(roots >= 0, roots, N)
    counts = jax.ops.segment_sum(jnp.ones(N, jnp.int32), seg, num_segments=N + 1)[:N]
    top_counts, top_roots = jax.lax.top_k(counts, max_objects)  # ties: lower root first
    ok = top_counts >= min_points
    slot_of_root = (
        jnp.full(N + 1, -1, jnp.int32)
        .at[top_roots]
        .set(jnp.where(ok, jnp.arange(max_objects, dtype=jnp.int32), -1))
    )
    slot = jnp.where(roots >= 0, slot_of_root[seg], -1)
    labels = jnp.where(slot >= 0, slot + 1, jnp.where(plane & found, 0, -1))
    # moments about a reference point (the candidates' mean) to keep float32 covariances accurate
    ref = jnp.sum(jnp.where(cand[:, None], clean, 0.0), 0) / jnp.maximum(jnp.sum(cand), 1).astype(
        clean.dtype
    )
    q = clean - ref[None]
    # per-object sums as one-hot matrix products (exact float32): scatter-adds of every pixel into
    # a few object slots would serialize on the GPU's atomics
    onehot = (slot[:, None] == jnp.arange(max_objects, dtype=jnp.int32)[None]).astype(
        q.dtype
    )  # (N, K)
    feats = jnp.concatenate(
        [jnp.ones((N, 1), q.dtype), q, (q[:, :, None] * q[:, None, :]).reshape(N, 9)], 1
    )
    sums = jnp.matmul(onehot.T, feats, precision="highest")  # (K, 13)
    cnt, s1, s2 = sums[:, 0], sums[:, 1:4], sums[:, 4:].reshape(max_objects, 3, 3)
    c = jnp.maximum(cnt, 1.0)
    m = s1 / c[:, None]
    cov = s2 / c[:, None, None] - m[:, :, None] * m[:, None, :]
    cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2))
    eye = jnp.broadcast_to(jnp.eye(3, dtype=cov.dtype), cov.shape)
    cov = _floor_cov(jnp.where(ok[:, None, None], cov, eye * MIN_STD**2))
    return FramePerception(
        plane_normal=n,
        plane_offset=d,
        plane_found=found,
        mean=jnp.where(ok[:, None], m + ref[None], 0.0),
        cov=cov,
        num_points=jnp.where(ok, top_counts, 0),
        object_mask=ok,
        labels=labels.reshape(H, W),
    )


MAX_RANGE = MAX_COORDINATE
"""Metres: a pixel farther than this from the camera along any axis is invalid, as a non-finite
one is (a driver's FLT_MAX "no return" marker; its square overflows float32 and once made a
real object's covariance NaN)."""


def _valid(points) -> Bool[Array, "H W"]:
    return jnp.all(jnp.isfinite(points) & (jnp.abs(points) <= MAX_RANGE), axis=-1)


def flying_pixels(points: Float[Array, "H W 3"], jump: Float[Array, ""]) -> Bool[Array, "H W"]:
    """Flying (mixed) pixels of one organized frame in its camera frame: a pixel whose range
    lies between its two neighbours' along a row or a column, more than ``jump`` metres from
    each. A time-of-flight pixel that sees both an object's edge and what lies behind it reports
    a blend of the two ranges: a point in mid-air on the ray, which can join the object and the
    background into one cluster. A point of a surface has a neighbour on each side within the
    noise, unless the surface runs within about ``atan(pixel spacing / jump)`` of the ray (some
    30 degrees for the SR4000's 5.6 mm spacing at 1.3 m and a 1 cm jump, i.e. seen at more than
    60 degrees from its normal), where range noise then takes some of its points too.
    ``jump <= 0``: none."""
    r = jnp.linalg.norm(jnp.where(_valid(points)[..., None], points, 0.0), axis=-1)
    r = jnp.where(_valid(points), r, jnp.nan)
    pad = jnp.pad(r, 1, constant_values=jnp.nan)
    out = jnp.zeros(r.shape, bool)
    for a, b in ((pad[:-2, 1:-1], pad[2:, 1:-1]), (pad[1:-1, :-2], pad[1:-1, 2:])):
        da, db = a - r, b - r  # NaN (a missing neighbour) compares False
        out = out | ((da > jump) & (db < -jump)) | ((da < -jump) & (db > jump))
    return out & (jump > 0)


@functools.lru_cache(maxsize=16)
def _batched(max_objects: int, num_hypotheses: int, split: bool):
    one = functools.partial(
        _perceive_frame, max_objects=max_objects, num_hypotheses=num_hypotheses, split=split
    )
    return jax.jit(jax.vmap(one, in_axes=(0, 0) + (None,) * 13))


def _frame_keys(key: jax.Array, n: int) -> jax.Array:
    """``n`` RANSAC keys: ``key`` split, or ``key`` itself where it already holds one per frame."""
    typed = jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
    if key.ndim == (0 if typed else 1):
        return jax.random.split(key, n)
    if key.ndim != (1 if typed else 2) or key.shape[0] != n:
        raise ValueError(f"key must be one PRNG key or one per frame ({n}); got shape {key.shape}")
    return key


def perceive_frames(
    frames: Any,
    key: Any = None,
    *,
    up: Any = None,
    plane_threshold: float = 0.01,
    max_plane_tilt_deg: float | None = None,
    plane_height_range: tuple[float, float] | None = None,
    min_height: float = 0.01,
    max_height: float = 0.6,
    cluster_tolerance: float = 0.015,
    min_points: int = 200,
    min_plane_points: int = 500,
    max_objects: int = 16,
    num_hypotheses: int = 256,
    flying_jump: float = 0.0,
    split_touching: bool = False,
    crease_angle_deg: float = 45.0,
    min_fragment_fraction: float = 0.1,
    devices: Any = None,
    chunk: int | None = None,
) -> FramePerception:
    """Perceive organized frames ``(B, H, W, 3)`` (or one ``(H, W, 3)``) on the JAX device.

    Frames are in their camera frames (non-finite where invalid); options as in
    :func:`gaussgrasp.perceive` (with ``up`` the normal points along it, else toward the sensor).
    ``key``: a PRNG key for RANSAC (default ``PRNGKey(0)``), split per frame, or one key per
    frame (``(B,)`` keys, as ``jax.random.split(key, B)`` gives them: frames perceived in parts
    then get what they would get together). The input may be a
    device array (a simulated batch); the result stays on the device. ``flying_jump`` (metres;
    0: off) drops the flying pixels of a time-of-flight camera first (:func:`flying_pixels`).
    ``split_touching``, ``crease_angle_deg``, ``min_fragment_fraction``: as in
    :func:`gaussgrasp.perceive` (the crease split, on the device; off by default).
    ``devices``, ``chunk``: the frames run in chunks of ``chunk`` (default
    :data:`FRAMES_CHUNK`: 16 on a CPU, 256 on a GPU) split over ``devices`` (default every
    device; ``1`` one; or a list), as :func:`gaussgrasp.plan_batch` does; inside a traced
    function the frames run as one batch where the caller's program runs.
    """
    if frames is None or np.iscomplexobj(frames):
        raise TypeError(
            f"frames must be real numbers of shape (B, H, W, 3); got {type(frames).__name__}"
        )
    arr = frames if isinstance(frames, jax.Array) else jnp.asarray(np.asarray(frames, np.float32))
    if arr.ndim not in (3, 4) or arr.shape[-1] != 3:
        raise ValueError(f"frames must have shape (B, H, W, 3) or (H, W, 3); got {arr.shape}")
    if 0 in arr.shape:
        raise ValueError(
            f"frames must hold at least one frame of at least one pixel; got {arr.shape}"
        )
    if not (np.isfinite(flying_jump) and flying_jump >= 0):
        raise ValueError(f"flying_jump must be a finite number >= 0 (metres); got {flying_jump!r}")
    pixels = arr.shape[-3] * arr.shape[-2]
    min_points = check_count("min_points", min_points, 1, 2**30)
    min_plane_points = check_count("min_plane_points", min_plane_points, 1, 2**30)
    max_objects = check_count("max_objects", max_objects, 1, 4096)
    if max_objects > pixels:
        raise ValueError(
            f"max_objects ({max_objects}) must be at most the frame's pixel count ({pixels})"
        )
    num_hypotheses = check_count("num_hypotheses", num_hypotheses, 1, 65536)
    for name, v in (
        ("plane_threshold", plane_threshold),
        ("min_height", min_height),
        ("max_height", max_height),
        ("cluster_tolerance", cluster_tolerance),
    ):
        if not (np.isfinite(check_number(name, v)) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0 (metres); got {v!r}")
    if not isinstance(split_touching, (bool, np.bool_)):
        raise TypeError(f"split_touching must be True or False; got {split_touching!r}")
    crease = check_number("crease_angle_deg", crease_angle_deg)
    if not (np.isfinite(crease) and 0 < crease < 180):
        raise ValueError(f"crease_angle_deg must lie in (0, 180) degrees; got {crease_angle_deg!r}")
    frac = check_number("min_fragment_fraction", min_fragment_fraction)
    if not (np.isfinite(frac) and 0 <= frac <= 1):
        raise ValueError(f"min_fragment_fraction must lie in [0, 1]; got {min_fragment_fraction!r}")
    if key is not None and not isinstance(key, jax.Array):
        raise TypeError(
            f"key must be a JAX PRNG key (jax.random.key(0) or jax.random.PRNGKey(0)); got {key!r}"
        )
    single = arr.ndim == 3
    arr = arr[None] if single else arr
    up_vec, toward, cos_tilt, hr = plane_priors(up, max_plane_tilt_deg, plane_height_range)
    keys = _frame_keys(jax.random.PRNGKey(0) if key is None else key, arr.shape[0])
    f32 = np.float32
    scalars = (
        f32(plane_threshold),
        np.asarray(up_vec, f32),
        np.asarray(toward),
        f32(cos_tilt),
        np.asarray(hr, f32),
        f32(min_height),
        f32(max_height),
        f32(cluster_tolerance),
        np.int32(min_points),
        np.int32(min_plane_points),
        f32(flying_jump),
        f32(np.cos(np.radians(crease))),
        f32(frac),
    )
    prog = _batched(max_objects, num_hypotheses, bool(split_touching))
    if isinstance(arr, jax.core.Tracer):  # inside the caller's jit: one batch, its device
        out = prog(arr.astype(jnp.float32), keys, *scalars)
    else:
        devs = resolve_devices(devices)
        chunk = check_count(
            "chunk", default_chunk(*FRAMES_CHUNK) if chunk is None else chunk, 1, 1 << 20
        )
        out = run_split(
            lambda rows: prog(rows[0], rows[1], *scalars),
            (arr.astype(jnp.float32), keys),
            arr.shape[0],
            chunk,
            devs,
        )
    return jax.tree.map(lambda x: x[0], out) if single else out


FRAMES_CHUNK = (16, 256)
"""Frames one compiled perception call takes by default, on a CPU and on a GPU
(``perceive_frames``' ``chunk``)."""
