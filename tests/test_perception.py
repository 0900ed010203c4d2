import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.io import CloudError, load_cloud
from gaussgrasp.perception import grid_components, grid_components_host, perceive

from .realdata import REAL, mosd_labels, mosd_stats, needs_real_data, object_recall

SEPARATE = ["learn0", "learn13", "test0", "test11", "test36", "test39"]  # objects = clusters


def angle_deg(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


@needs_real_data
@pytest.mark.parametrize("split", [False, True])
@pytest.mark.parametrize("name", SEPARATE)
def test_mosd_plane_and_objects(name, split):
    stats = mosd_stats()[name]
    pts = load_cloud(REAL / "mosd" / f"{name}.pcd")
    labels = mosd_labels(name)
    res = perceive(pts, split_touching=split)
    listed = [float(stats[k]) for k in ("plane_nx", "plane_ny", "plane_nz")]
    assert angle_deg(res.plane_normal, listed) <= 2.0
    assert res.plane_normal @ listed > 0  # both toward the sensor
    assert res.plane_offset == pytest.approx(float(stats["plane_d"]), abs=0.01)
    truth = sorted({int(v) // 10 for v in labels[labels >= 20].ravel()})
    assert res.num_objects == int(stats["n_objects_gt"]) == len(truth)
    found = set()
    for obj in truth:
        mask = labels // 10 == obj
        ours = res.labels[mask]
        k = np.bincount(ours[ours > 0]).argmax()  # the cluster holding most of its points
        assert np.mean(ours == k) > (
            0.85 if split else 0.9
        )  # the split leaves some crease pixels out
        found.add(k)
        err = np.linalg.norm(np.asarray(res.objects.mean[k - 1]) - pts[mask].mean(0))
        assert err < 0.01, f"object {obj}: mean off by {100 * err:.2f} cm"
    assert len(found) == len(truth)  # each object found once
    # most true table points are labelled plane
    assert np.mean(res.labels[(labels >= 1) & (labels <= 9)] == 0) > 0.9


@needs_real_data
@pytest.mark.parametrize(
    "name, plain, split", [("test16", 0, 2), ("test31", 2, 3), ("test45", 4, 6)]
)
def test_touching_objects_separate_with_the_crease_split(name, plain, split):
    # touching or stacked objects merge into one Euclidean cluster (scene_stats.tsv); cutting
    # along concave creases separates them. The counts are the measured recall (IoU >= 0.5).
    pts = load_cloud(REAL / "mosd" / f"{name}.pcd")
    truth = mosd_labels(name)
    assert object_recall(truth, perceive(pts).labels)[0] == plain
    assert object_recall(truth, perceive(pts, split_touching=True).labels)[0] >= split


@needs_real_data
@pytest.mark.parametrize(
    "name, normal, crop",
    [
        ("table_scene_mug_stereo_textured", (0.015, -0.838, -0.546), 1.5),
        ("milk_cartoon_all_small_clorox", (0.003, -0.820, -0.573), None),
    ],
)
def test_pcl_scenes(name, normal, crop):
    pts = load_cloud(REAL / "pcl" / f"{name}.pcd")
    assert pts.shape == (480, 640, 3)
    if crop:
        pts = np.where(pts[..., 2:3] < crop, pts, np.nan)
    res = perceive(pts)
    assert angle_deg(res.plane_normal, normal) <= 2.0
    g = res.objects_in_table_frame()
    height = np.asarray(g.mean)[:, 2] * 2  # an upright object's mean is at half its height
    if "mug" in name:
        assert 0.07 < height[0] < 0.14  # the mug, about 10 cm tall, is the largest object
    else:
        assert np.all((height[:3] > 0.15) & (height[:3] < 0.3))  # the three 21-26 cm objects


@needs_real_data
def test_unorganized_world_frame_cloud():
    pts = load_cloud(REAL / "pcl" / "rosi_table.pcd")
    assert pts.ndim == 2
    res = perceive(pts, camera_to_world=np.eye(4))  # already z-up: the normal points up
    assert angle_deg(res.plane_normal, (-0.012, 0.024, 1.0)) <= 2.0
    assert res.plane_normal[2] > 0
    assert -res.plane_offset == pytest.approx(0.034, abs=0.005)
    assert 4 <= res.num_objects <= 9


@needs_real_data
def test_grid_and_radius_clustering_agree_on_the_same_cloud():
    pts = load_cloud(REAL / "mosd" / "test11.pcd")
    org = perceive(pts)
    unorg = perceive(pts.reshape(-1, 3), organized=False)
    assert org.num_objects == unorg.num_objects == 3
    a, b = org.labels.reshape(-1), unorg.labels
    for k in range(1, 4):
        inter = np.bincount(b[a == k][b[a == k] > 0], minlength=4)
        j = inter.argmax()
        iou = inter[j] / np.sum((a == k) | (b == j))
        assert iou > 0.95
    np.testing.assert_allclose(
        np.asarray(org.objects.mean), np.asarray(unorg.objects.mean), atol=2e-3
    )


@needs_real_data
def test_jax_grid_components_equal_host_and_batch():
    pts = load_cloud(REAL / "mosd" / "test55.pcd")
    res = perceive(pts)
    grid = np.nan_to_num(pts)
    cand = res.labels > 0
    host = grid_components_host(grid, cand, 0.015)
    dev = np.asarray(grid_components(jnp.asarray(grid), jnp.asarray(cand), jnp.float32(0.015)))
    np.testing.assert_array_equal(dev, host)
    batched = jax.vmap(grid_components, in_axes=(0, 0, None))(
        jnp.stack([jnp.asarray(grid)] * 2),
        jnp.stack([jnp.asarray(cand), jnp.asarray(cand[::-1])]),
        jnp.float32(0.015),
    )
    np.testing.assert_array_equal(np.asarray(batched[0]), host)
    np.testing.assert_array_equal(np.asarray(perceive(pts, grid_backend="jax").labels), res.labels)


def synthetic_table(rng, n_plane=20_000, boxes=((0.0, 0.0, 0.06, 0.04, 0.2),), noise=0.001):
    """A z-up world cloud: a 1 x 0.8 m table at z = 0.7 and solid boxes (x, y, w, d, h) on it,
    sampled on their surfaces."""
    plane = np.c_[
        rng.uniform(-0.5, 0.5, n_plane), rng.uniform(-0.4, 0.4, n_plane), np.full(n_plane, 0.7)
    ]
    parts = [plane]
    for x, y, w, d, h in boxes:
        m = 6000
        face = rng.integers(0, 5, m)
        u, v = rng.uniform(-0.5, 0.5, m), rng.uniform(-0.5, 0.5, m)
        p = np.zeros((m, 3))
        p[:, 0], p[:, 1], p[:, 2] = u * w, v * d, (rng.uniform(0, 1, m)) * h
        p[face == 0, 0] = -w / 2
        p[face == 1, 0] = w / 2
        p[face == 2, 1] = -d / 2
        p[face == 3, 1] = d / 2
        p[face == 4, 2] = h
        parts.append(p + [x, y, 0.7])
    pts = np.concatenate(parts)
    return pts + rng.normal(scale=noise, size=pts.shape)


def test_synthetic_boxes_found_with_their_means():
    rng = np.random.default_rng(0)
    boxes = ((0.0, 0.0, 0.06, 0.04, 0.2), (0.25, 0.1, 0.08, 0.08, 0.1))
    pts = synthetic_table(rng, boxes=boxes)
    res = perceive(pts, camera_to_world=np.eye(4))
    assert res.num_objects == 2
    assert -res.plane_offset == pytest.approx(0.7, abs=0.003)
    means = np.asarray(res.objects.mean)
    for x, y, _, _, _ in boxes:
        d = np.linalg.norm(means[:, :2] - [x, y], axis=1)
        assert d.min() < 0.005
    scene = res.scene(0)
    assert float(scene.table_z) == 0.0
    assert float(scene.target.mean[2]) > 0
    g = gg.plan(scene)
    assert bool(g.feasible)
    R = res.T_table_input[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


def test_table_frame_maps_the_plane_to_z0():
    rng = np.random.default_rng(1)
    pts = synthetic_table(rng)
    c, s = math.cos(0.4), math.sin(0.4)
    T = np.array([[1, 0, 0, 0.1], [0, c, -s, 0.2], [0, s, c, -0.5], [0, 0, 0, 1.0]])
    cam = (pts - T[:3, 3]) @ T[:3, :3]  # the same cloud seen from a tilted camera frame
    res = perceive(cam)
    plane = cam[res.labels == 0]
    z = plane @ res.T_table_input[:3, :3].T + res.T_table_input[:3, 3]
    assert np.abs(z[:, 2]).max() < 0.01
    assert res.plane_offset > 0  # the normal points toward the sensor at the origin


def test_floor_is_not_taken_with_a_height_prior():
    rng = np.random.default_rng(2)
    table = synthetic_table(rng, n_plane=8000)
    floor = np.c_[
        rng.uniform(-2, 2, 60_000), rng.uniform(-2, 2, 60_000), rng.normal(0, 0.001, 60_000)
    ]
    pts = np.concatenate([table, floor])
    largest = perceive(pts, camera_to_world=np.eye(4))
    assert abs(largest.plane_offset) < 0.01  # the floor is the largest plane
    res = perceive(pts, camera_to_world=np.eye(4), plane_height_range=(0.4, 1.2))
    assert -res.plane_offset == pytest.approx(0.7, abs=0.005)
    assert res.num_objects == 1


def test_nothing_on_the_plane_is_an_empty_result():
    rng = np.random.default_rng(3)
    res = perceive(synthetic_table(rng, boxes=()), camera_to_world=np.eye(4))
    assert res.num_objects == 0 and res.objects.mean.shape == (0, 3)
    assert np.all(res.labels <= 0)
    with pytest.raises(ValueError, match="no objects"):
        res.scene()


def test_small_clusters_are_dropped():
    rng = np.random.default_rng(4)
    pts = synthetic_table(rng)
    speck = np.array([0.3, -0.2, 0.75]) + rng.normal(scale=0.003, size=(50, 3))
    res = perceive(np.concatenate([pts, speck]), camera_to_world=np.eye(4))
    assert res.num_objects == 1
    assert np.all(res.labels[-50:] == -1)
    assert (
        perceive(np.concatenate([pts, speck]), camera_to_world=np.eye(4), min_points=20).num_objects
        == 2
    )


@pytest.mark.parametrize(
    "points, match",
    [
        (np.zeros((0, 3)), "empty"),
        (np.full((100, 3), np.nan), "no valid"),
        (np.full((10, 10, 3), np.inf), "no valid"),
        (np.zeros((10, 2)), r"shape \(N, 3\)"),
        ("abc", "array of numbers"),
        (np.random.default_rng(0).uniform(0, 1, (3000, 3)), "no plane found"),
    ],
)
def test_bad_clouds_give_clear_errors(points, match):
    with pytest.raises(CloudError, match=match):
        perceive(points)


def test_two_million_points():
    rng = np.random.default_rng(5)
    pts = synthetic_table(rng, n_plane=2_000_000)
    res = perceive(pts, camera_to_world=np.eye(4))
    assert res.num_objects == 1
    assert res.labels.shape == (len(pts),)


def test_bad_priors():
    pts = synthetic_table(np.random.default_rng(6))
    with pytest.raises(CloudError, match="need an up direction"):
        perceive(pts, plane_height_range=(0.5, 1.0))
    with pytest.raises(CloudError, match="lo < hi"):
        perceive(pts, camera_to_world=np.eye(4), plane_height_range=(1.0, 0.5))
    with pytest.raises(CloudError, match="camera_to_world must be"):
        perceive(pts, camera_to_world=np.eye(3))
    with pytest.raises(CloudError, match="up must be"):
        perceive(pts, up=(0, 0, 0))


def test_bad_backend_is_named():
    with pytest.raises(ValueError, match="grid_backend"):
        perceive(synthetic_table(np.random.default_rng(7)), grid_backend="gpu")


@needs_real_data
@pytest.mark.parametrize("name, split", [("test16", 2), ("test31", 3), ("test45", 6)])
def test_the_crease_split_on_the_device_finds_what_the_host_finds(name, split):
    """``perceive_frames(split_touching=True)`` (the split in JAX) separates the touching objects
    of the merged mOSD scenes as ``perceive``'s host split does (the same recall), on creases
    equal to the host's SciPy filter's; without the split it finds fewer."""
    from gaussgrasp.clusters import concave_creases, concave_creases_jax

    pts = load_cloud(REAL / "mosd" / f"{name}.pcd")
    truth = mosd_labels(name)
    valid = np.all(np.isfinite(pts), -1)
    grid = np.where(valid[..., None], pts, 0.0)
    host = concave_creases(grid, valid)
    dev = np.asarray(
        concave_creases_jax(
            jnp.asarray(grid, jnp.float32), jnp.asarray(valid), math.cos(math.pi / 4)
        )
    )
    assert host.sum() > 1000 and np.mean(host != dev) < 1e-4
    split_labels = np.asarray(gg.perceive_frames(pts, split_touching=True).labels)
    plain_labels = np.asarray(gg.perceive_frames(pts).labels)
    host_labels = perceive(pts, split_touching=True).labels
    found = object_recall(truth, split_labels)[0]
    assert found == object_recall(truth, host_labels)[0] >= split
    assert object_recall(truth, plain_labels)[0] < found
    # the same pieces, pixel for pixel (the crease pixels rejoined, the slivers merged), both ways
    assert _agreement(host_labels, split_labels) > 0.99
    assert _agreement(split_labels, host_labels) > 0.99


def _agreement(a, b):
    """The share of ``a``'s object pixels that lie in the ``b`` object holding most of their
    ``a`` object (1: every ``a`` object within one ``b`` object)."""
    held = 0
    for k in np.unique(a[a > 0]):
        v = b[(a == k) & (b > 0)]
        held += np.bincount(v).max() if len(v) else 0
    return held / np.sum(a > 0)
