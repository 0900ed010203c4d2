"""Euclidean clusters of object points (Sec. IV): connected components on the image grid of an
organized cloud (in JAX, and the same graph on the host through SciPy), a KD-tree radius graph for
unorganized clouds, and the concave-crease split of touching objects (beyond the paper), on the
host (SciPy) and in JAX (:func:`split_touching_jax`, for ``perceive_frames``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "grid_components",
    "grid_components_host",
    "radius_components",
    "concave_creases",
    "reattach",
    "merge_fragments",
    "concave_creases_jax",
    "split_touching_jax",
]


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
        a = idx[: H - dy, : W - dx].reshape(-1)
        # an edge that does not join becomes a self-loop of its own pixel (pointing them all at one
        # pixel would serialize the scatters on that address)
        src.append(a)
        dst.append(jnp.where(join, idx[dy:, dx:].reshape(-1), a))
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


MAX_PAIRS = 20_000_000
"""The most point pairs :func:`radius_components` builds (about 320 MB of indices): a denser
cloud is clustered on a voxel grid instead (a 1M-point surface of boxes holds some 1e9 pairs
within 1.5 cm; its radius graph went past 16 GiB)."""


def radius_components(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Connected components of the radius graph of ``points (M, 3)`` (host, SciPy KD-tree).

    Returns int labels (M,), each component labelled by its smallest point index. Where the
    graph would hold more than :data:`MAX_PAIRS` pairs (estimated from 2000 sampled points), it
    is the graph of the occupied voxels of side ``tolerance / 2`` instead (their points'
    centroids within ``tolerance`` are joined; a voxel's points share its label), so memory
    grows with the voxels, not the pairs. A point lies within 0.87 tolerances of its voxel's
    centroid: two points closer than the tolerance may part where their voxels' centroids are
    farther, two up to 2.7 tolerances apart may join; objects standing farther apart stay
    apart."""
    from scipy.spatial import cKDTree

    m = len(points)
    if m == 0:
        return np.zeros(0, np.int64)
    tree = cKDTree(points)
    sample = np.random.default_rng(0).choice(m, min(m, 2000), replace=False)
    near = tree.query_ball_point(points[sample], r=tolerance, return_length=True)
    if m * (float(np.mean(near)) - 1.0) / 2.0 > MAX_PAIRS:
        del tree
        return _voxel_components(points, tolerance)
    pairs = tree.query_pairs(r=tolerance, output_type="ndarray")
    return _graph_components(m, pairs[:, 0], pairs[:, 1])


def _voxel_components(points: np.ndarray, tolerance: float) -> np.ndarray:
    """:func:`radius_components` on the occupied voxels of side ``tolerance / 2``."""
    from scipy.spatial import cKDTree

    p = np.asarray(points, np.float64)
    m = len(p)
    cell = np.floor((p - p.min(0)) / (0.5 * tolerance)).astype(np.int64)
    span = cell.max(0) + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, voxel, count = np.unique(key, return_inverse=True, return_counts=True)
    voxel = voxel.reshape(-1)
    n = len(count)
    centroid = np.zeros((n, 3))
    for k in range(3):
        centroid[:, k] = np.bincount(voxel, weights=p[:, k], minlength=n) / count
    pairs = cKDTree(centroid).query_pairs(r=tolerance, output_type="ndarray")
    comp = _graph_components(n, pairs[:, 0], pairs[:, 1])  # labelled by a voxel index
    # each component by its smallest point index, as the exact graph's
    first = np.full(n, m, np.int64)
    np.minimum.at(first, voxel, np.arange(m))
    smallest = np.full(n, m, np.int64)
    np.minimum.at(smallest, comp, first)
    return smallest[comp[voxel]]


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


def reattach(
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


def merge_fragments(pieces: np.ndarray, whole: np.ndarray, fraction: float) -> None:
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


def _shift_jax(a, dy: int, dx: int):
    """:func:`_shift` in JAX: ``out[y, x] = a[y + dy, x + dx]``, NaN outside the image."""
    H, W = a.shape[:2]
    pad = [(max(-dy, 0), max(dy, 0)), (max(-dx, 0), max(dx, 0))] + [(0, 0)] * (a.ndim - 2)
    big = jnp.pad(a, pad, constant_values=jnp.nan)
    y0, x0 = max(dy, 0), max(dx, 0)
    return big[y0 : y0 + H, x0 : x0 + W]


def _box_mean(a, size: int):
    """SciPy's ``ndimage.uniform_filter(a, size)`` over the two image axes (its default 'reflect'
    border, which is NumPy's 'symmetric' padding)."""
    r = size // 2
    pad = [(r, r), (r, r)] + [(0, 0)] * (a.ndim - 2)
    big = jnp.pad(a, pad, mode="symmetric")
    H, W = a.shape[:2]
    rows = sum(big[i : i + H] for i in range(size))
    return sum(rows[:, j : j + W] for j in range(size)) / (size * size)


def concave_creases_jax(grid, valid, cos_angle, step: int = 4, smooth: int = 2):
    """:func:`concave_creases` in JAX (float32), for one organized frame: ``grid (H, W, 3)``,
    ``valid (H, W)``, ``cos_angle`` the cosine of the crease angle. The same filter, normals and
    convexity test; pixels where float32 and float64 fall on either side of a threshold may
    differ."""
    v = valid.astype(grid.dtype)
    p = jnp.where(valid[..., None], grid, 0.0)
    size = 2 * smooth + 1
    cnt = _box_mean(v, size)
    sm = _box_mean(p, size)
    sm = jnp.where(valid[..., None], sm / jnp.maximum(cnt, 1e-9)[..., None], jnp.nan)
    k = step
    n = jnp.cross(
        _shift_jax(sm, 0, k) - _shift_jax(sm, 0, -k), _shift_jax(sm, k, 0) - _shift_jax(sm, -k, 0)
    )
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    n = jnp.where((jnp.sum(n * sm, -1) > 0)[..., None], -n, n)  # toward the sensor
    crease = jnp.zeros(valid.shape, bool)
    for a, b in (((0, k), (0, -k)), ((k, 0), (-k, 0)), ((k, k), (-k, -k)), ((k, -k), (-k, k))):
        n1, n2 = _shift_jax(n, *a), _shift_jax(n, *b)
        p1, p2 = _shift_jax(sm, *a), _shift_jax(sm, *b)
        crease |= (jnp.sum(n1 * n2, -1) < cos_angle) & (jnp.sum((n1 - n2) * (p1 - p2), -1) < 0)
    return crease & valid


REATTACH_ROUNDS = 12
"""Rounds of 8-neighbour propagation that find a crease pixel's nearest clustered pixel on the
device (:func:`split_touching_jax`): a pixel up to this many pixels (chessboard) from the
nearest piece finds it; the creases of ``concave_creases``' default 4-pixel step are narrower."""


def split_touching_jax(grid, valid, candidate, tolerance, cos_angle, fraction):
    """The crease split of ``perceive(split_touching=True)`` in JAX for one organized frame:
    cut the ``candidate`` pixels along :func:`concave_creases_jax`, take the grid components of
    the rest (:func:`grid_components`), give each crease pixel the piece of its nearest clustered
    pixel if that lies within ``tolerance`` in 3-D and in the same unsplit cluster (the host's
    :func:`reattach`, the nearest found by propagation over :data:`REATTACH_ROUNDS` rounds
    instead of an exact distance transform), and merge each piece holding less than
    ``fraction`` of its unsplit cluster's points into that cluster's largest piece
    (:func:`merge_fragments`). Returns ``(H, W)`` int32 roots, -1 off the pieces."""
    H, W = candidate.shape
    N = H * W
    crease = concave_creases_jax(grid, valid, cos_angle) & candidate
    pieces = grid_components(grid, candidate & ~crease, tolerance)
    whole = grid_components(grid, candidate, tolerance)
    # each pixel's nearest clustered pixel (flat index), spread outward one ring per round
    idx = jnp.arange(N, dtype=jnp.int32).reshape(H, W)
    src = jnp.where(pieces >= 0, idx, -1)
    rings = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]

    def spread(src, _):
        for dy, dx in rings:
            nb = jnp.pad(src, 1, constant_values=-1)[1 + dy : 1 + dy + H, 1 + dx : 1 + dx + W]
            src = jnp.where(src < 0, nb, src)
        return src, None

    src, _ = jax.lax.scan(spread, src, None, length=REATTACH_ROUNDS)
    at = jnp.maximum(src, 0).reshape(-1)
    near = grid.reshape(N, 3)[at].reshape(H, W, 3)
    close = jnp.sum((grid - near) ** 2, axis=-1) < tolerance * tolerance
    same = whole == whole.reshape(-1)[at].reshape(H, W)
    take = crease & (src >= 0) & close & same
    pieces = jnp.where(take, pieces.reshape(-1)[at].reshape(H, W), pieces)
    # slivers rejoin their cluster's largest piece
    flat, wflat = pieces.reshape(-1), whole.reshape(-1)
    seg = jnp.where(flat >= 0, flat, N)
    count = jax.ops.segment_sum(jnp.ones(N, jnp.int32), seg, num_segments=N + 1)[:N]
    wseg = jnp.where(wflat >= 0, wflat, N)
    total = jax.ops.segment_sum((flat >= 0).astype(jnp.int32), wseg, num_segments=N + 1)[:N]
    is_piece = count > 0  # a piece's root: a pixel index that labels some pixel
    whole_of = jnp.where(is_piece, wflat, N)  # the root pixel lies in its piece, so in its cluster
    best = jax.ops.segment_max(jnp.where(is_piece, count, 0), whole_of, num_segments=N + 1)
    top = is_piece & (count == best[whole_of])
    largest = jax.ops.segment_min(
        jnp.where(top, jnp.arange(N, dtype=jnp.int32), N), whole_of, num_segments=N + 1
    )
    share = fraction * total[jnp.minimum(whole_of, N - 1)].astype(jnp.float32)
    small = is_piece & (count.astype(jnp.float32) < share)
    target = jnp.where(small, largest[whole_of], jnp.arange(N, dtype=jnp.int32))
    out = jnp.where(flat >= 0, target[jnp.maximum(flat, 0)], -1)
    return out.reshape(H, W)
