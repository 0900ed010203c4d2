"""VGN in JAX (sim.peers): the TSDF fusion against Open3D's and against a flat table's distances,
the network against PyTorch's original where the weights are given, the detection on volumes
whose answer is known by construction, and the refusals."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from sim.peers import tsdf as T
from sim.peers import vgn

W, H = 160, 120
K = T.intrinsic_matrix(135.0, 135.0, W / 2 - 0.5, H / 2 - 0.5)  # GIGA's 540 px at a quarter
BOX = (np.array([0.10, 0.12, 0.05]), np.array([0.20, 0.18, 0.15]))
TABLE = 0.05  # VGN's table height in the workspace's frame


def _look_at(eye, centre):
    eye = np.asarray(eye, float)
    f = np.asarray(centre, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, (0, 0, 1.0))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    Twc = np.eye(4)
    Twc[:3, 0], Twc[:3, 1], Twc[:3, 2], Twc[:3, 3] = r, -u, f, eye
    return Twc


def _render(Twc):
    """Depth (along z) of the plane z = TABLE and the box BOX, by ray intersection."""
    v, u = np.mgrid[0:H, 0:W]
    dc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    dw, o = dc @ Twc[:3, :3].T, Twc[:3, 3]
    t = np.where((TABLE - o[2]) / dw[..., 2] > 0, (TABLE - o[2]) / dw[..., 2], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (BOX[0] - o) / dw, (BOX[1] - o) / dw
    tn, tf = np.max(np.minimum(t1, t2), -1), np.min(np.maximum(t1, t2), -1)
    t = np.where((tn <= tf) & (tn > 0) & (tn < t), tn, t)
    return np.where(np.isfinite(t), t, 0.0).astype(np.float32)  # z = t for rays with z = 1


def _views(n):
    c = np.array([0.15, 0.15, TABLE])
    out = []
    for phi in np.linspace(0.3, 0.3 + 2 * np.pi, n, endpoint=False):
        th = np.pi / 3
        eye = c + 0.6 * np.array([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)])
        Twc = _look_at(eye, c)
        out.append((_render(Twc), np.linalg.inv(Twc)))
    return np.stack([d for d, _ in out]), np.stack([e for _, e in out])


def test_tsdf_of_a_table_seen_from_above_is_the_distance_along_the_ray():
    """One camera 40 cm above the workspace's centre looking down: a voxel column under it reads
    (min(1, (table - z) / trunc) + 1) / 2 above the table down to trunc below it, 0 beyond."""
    Twc = np.eye(4)
    Twc[:3, :3] = np.diag([1.0, -1.0, -1.0])  # z down, y flipped: a right-handed camera
    Twc[:3, 3] = (0.15, 0.15, 0.40)
    depth = np.full((H, W), 0.40 - TABLE, np.float32)  # the plane everywhere
    grid = T.fuse(depth, K, np.linalg.inv(Twc))
    i = 20  # the column at x = y = (20 + 0.5) * 7.5 mm, near the image's centre
    z = (np.arange(40) + 0.5) * vgn.VOXEL
    p = np.stack([np.full(40, (i + 0.5) * vgn.VOXEL)] * 2 + [z], -1)
    pc = p @ np.linalg.inv(Twc)[:3, :3].T + np.linalg.inv(Twc)[:3, 3]
    u = np.floor(pc[:, 0] * K[0, 0] / pc[:, 2] + K[0, 2] + 0.5)
    v = np.floor(pc[:, 1] * K[1, 1] / pc[:, 2] + K[1, 2] + 0.5)
    ray = np.sqrt(((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2 + 1)
    trunc = 4 * vgn.VOXEL
    tsdf = np.minimum(1.0, (z - TABLE) * ray / trunc)
    want = np.where((tsdf > -1) & (np.abs(tsdf) < 0.98), (tsdf + 1) / 2, 0.0)
    np.testing.assert_allclose(grid[i, i], want, atol=1e-5)
    assert grid[i, i, 6] == pytest.approx(0.5 + (z[6] - TABLE) * ray[6] / trunc / 2, abs=1e-5)


def test_tsdf_equals_open3d_uniform_volume():
    o3d = pytest.importorskip("open3d")
    depth, ext = _views(3)
    for n in (1, 3):
        vol = o3d.pipelines.integration.UniformTSDFVolume(
            length=0.3,
            resolution=40,
            sdf_trunc=4 * vgn.VOXEL,
            color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor,
        )
        intr = o3d.camera.PinholeCameraIntrinsic(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        for d, e in zip(depth[:n], ext[:n], strict=True):
            rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
                o3d.geometry.Image(np.zeros_like(d)),
                o3d.geometry.Image(d),
                depth_scale=1.0,
                convert_rgb_to_intensity=False,
            )
            vol.integrate(rgbd, intr, e)
        cloud = vol.extract_voxel_point_cloud()  # VGN's map_cloud_to_grid
        ref = np.zeros((40, 40, 40), np.float32)
        ref[tuple((np.asarray(cloud.points) // vgn.VOXEL).astype(int).T)] = np.asarray(
            cloud.colors
        )[:, 0]
        ours = T.fuse(depth[:n], K, ext[:n])
        assert np.array_equal(ours > 0, ref > 0)
        assert (ref > 0).sum() > 2000
        diff = np.abs(ours - ref)
        assert np.mean(diff > 1e-4) < 1e-3 and diff.max() < 0.05, (n, diff.max())


def _random_weights(seed=0):
    rng = np.random.default_rng(seed)
    w = {}
    for name, (o, i, k), _ in vgn.LAYERS:
        w[f"{name}.weight"] = rng.normal(0, (i * k**3) ** -0.5, (o, i, k, k, k)).astype(np.float32)
        w[f"{name}.bias"] = rng.normal(0, 0.05, o).astype(np.float32)
    return w


def test_network_against_pytorch_original():
    """Optional: ``VGN_WEIGHTS`` (vgn_conv.pth) and ``VGN_NETWORKS_PY`` (ethz-asl/vgn's
    src/vgn/networks.py at b47ab53) name the released weights and the original network."""
    weights, source = os.environ.get("VGN_WEIGHTS"), os.environ.get("VGN_NETWORKS_PY")
    if not (weights and source and Path(weights).is_file() and Path(source).is_file()):
        pytest.skip("VGN_WEIGHTS and VGN_NETWORKS_PY are not set to VGN's weights and network")
    torch = pytest.importorskip("torch")
    spec = importlib.util.spec_from_file_location("vgn_networks", source)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    net = mod.ConvNet()
    net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    net.eval()
    depth, ext = _views(3)
    x = np.stack([T.fuse(depth[:1], K, ext[:1]), T.fuse(depth, K, ext)])
    x = np.concatenate([x, np.random.default_rng(1).uniform(0, 1, (1, 40, 40, 40))]).astype(
        np.float32
    )
    with torch.no_grad():
        q, r, w = (a.numpy() for a in net(torch.from_numpy(x)[:, None]))
    out = vgn.predict(vgn.load_weights(weights), x)
    np.testing.assert_allclose(out.qual, q[:, 0], atol=1e-4)
    np.testing.assert_allclose(out.rot, np.moveaxis(r, 1, -1), atol=1e-4)
    np.testing.assert_allclose(out.width, w[:, 0], atol=1e-3)


def test_network_shapes_and_heads():
    out = vgn.predict(_random_weights(), np.random.default_rng(2).uniform(0, 1, (40, 40, 40)))
    assert out.qual.shape == out.width.shape == (40, 40, 40) and out.rot.shape == (40, 40, 40, 4)
    assert np.all((out.qual > 0) & (out.qual < 1))
    np.testing.assert_allclose(np.linalg.norm(out.rot, axis=-1), 1.0, atol=1e-5)


def _bump(centre, peak=1.0, spread=4.0):
    g = np.stack(np.meshgrid(*(np.arange(40),) * 3, indexing="ij"), -1)
    return peak * np.exp(-np.sum((g - np.asarray(centre)) ** 2, -1) / (2 * spread**2))


def test_detect_finds_the_peaks_built_in():
    """Two broad bumps of quality in seen free space: after the one-voxel smoothing each peak
    stays above 0.9 and is its neighbourhood's only maximum, so exactly they are found, best
    first, with the rotation and width stored at their voxels."""
    free = np.ones((40, 40, 40), np.float32)
    qual = np.maximum(_bump((10, 12, 14)), _bump((28, 25, 20), peak=0.99))
    rot = np.zeros((40, 40, 40, 4))
    rot[..., 3] = 1.0
    rot[28, 25, 20] = (0.0, 0.0, np.sin(0.3), np.cos(0.3))
    width = np.full((40, 40, 40), 4.0)
    width[10, 12, 14] = 6.0
    out = vgn.VGNOutput(qual.astype(np.float32), rot.astype(np.float32), width)
    g = vgn.detect(free, out)
    np.testing.assert_array_equal(g.index, [[10, 12, 14], [28, 25, 20]])
    np.testing.assert_allclose(g.position, np.array([[10, 12, 14], [28, 25, 20]]) * vgn.VOXEL)
    np.testing.assert_allclose(g.width, [6 * vgn.VOXEL, 4 * vgn.VOXEL])
    np.testing.assert_allclose(g.quat[1], rot[28, 25, 20])
    assert g.quality[0] > g.quality[1] > 0.9
    T4 = g.matrices()
    assert T4.shape == (2, 4, 4)
    np.testing.assert_allclose(
        T4[1, :2, :2], [[np.cos(0.6), -np.sin(0.6)], [np.sin(0.6), np.cos(0.6)]]
    )
    # a width outside 1.33-9.33 voxels rejects its grasp; so does a voxel inside the surface
    out2 = vgn.VGNOutput(out.qual, out.rot, np.where(width == 6.0, 12.0, width))
    assert len(vgn.detect(free, out2)) == 1
    inside = free.copy()
    inside[24:33, 21:30, 16:25] = 0.2  # behind a surface: not a place for the fingers
    assert [list(i) for i in vgn.detect(inside, out).index] == [[10, 12, 14]]
    # nothing above 0.9: empty, unless forced (the single best maximum above 0.5)
    low = vgn.VGNOutput(out.qual * 0.8, out.rot, width)
    assert len(vgn.detect(free, low)) == 0
    forced = vgn.detect(free, low, force=True)
    np.testing.assert_array_equal(forced.index, [[10, 12, 14]])
    assert vgn.detect(free, out, order="random", rng=np.random.default_rng(0)).quality.size == 2


def test_weights_refusals(tmp_path):
    with pytest.raises(FileNotFoundError, match="vgn_conv.pth"):
        vgn.load_weights(tmp_path / "none.pth")
    good = _random_weights()
    np.savez(tmp_path / "ok.npz", **good)
    loaded = vgn.load_weights(tmp_path / "ok.npz")
    assert all(np.array_equal(loaded[k], good[k]) for k in good)
    bad = dict(good)
    bad["conv_rot.weight"] = bad["conv_rot.weight"][:3]
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(ValueError, match="conv_rot.weight has shape"):
        vgn.load_weights(tmp_path / "bad.npz")
    del bad["conv_rot.weight"]
    np.savez(tmp_path / "missing.npz", **bad)
    with pytest.raises(ValueError, match="missing \\['conv_rot.weight'\\]"):
        vgn.load_weights(tmp_path / "missing.npz")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    if importlib.util.find_spec("torch") is not None:
        with pytest.raises(ValueError, match="not a PyTorch state dict"):
            vgn.load_weights(junk)
    with pytest.raises(ValueError, match="shape \\(40, 40, 40\\)"):
        vgn.predict(good, np.zeros((32, 32, 32)))
    with pytest.raises(ValueError, match="NaN"):
        vgn.predict(good, np.full((40, 40, 40), np.nan))
    with pytest.raises(ValueError, match="not empty"):
        T.fuse(np.zeros((0, 4, 4)), K, np.eye(4))
    with pytest.raises(ValueError, match="focal"):
        T.fuse(np.zeros((4, 4)), np.zeros((3, 3)), np.eye(4))


def test_vgn_frame_becomes_the_hands_and_back():
    """``vgn_to_hand`` turns VGN's frame (y closing) into the hand's (x closing), and
    :meth:`gaussgrasp.Grasp.pose` with ``closing='y'`` (the library's documented VGN/GIGA
    convention) turns it back."""
    import jax.numpy as jnp
    from scipy.spatial.transform import Rotation

    import gaussgrasp as gg
    from sim.peers.planner import vgn_to_hand

    R_vgn = Rotation.from_euler("zyx", [0.7, -0.4, 0.2]).as_matrix()
    R_hand = vgn_to_hand(R_vgn)
    np.testing.assert_allclose(R_hand @ R_hand.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_hand) == pytest.approx(1.0)
    z = jnp.zeros(())
    g = gg.Grasp(
        alpha=z,
        beta=z,
        delta=z,
        cost=z,
        collision_cost=z,
        position=jnp.zeros(3),
        rotation=jnp.asarray(R_hand, jnp.float32),
        finger_points=jnp.zeros((10, 3)),
        feasible=jnp.bool_(True),
    )
    np.testing.assert_allclose(np.asarray(g.pose("y"))[:3, :3], R_vgn, atol=1e-6)


def test_vgn_planner_sees_the_table_where_vgn_puts_it(tmp_path):
    """The planner's side view of a packed round fused into the TSDF: the table's surface (the
    0.5 crossing) lies 5 cm above the grid's floor, as in VGN's
    frame (the median column within 1.5 mm); every grasp it returns (random weights here: the plumbing, not VGN's skill) lies
    inside the workspace with a proper rotation."""
    from sim.config import executor_for
    from sim.episode import EpisodeConfig
    from sim.objects import resolve_objects
    from sim.peers.planner import VGNOptions, VGNPlanner
    from sim.removal import RemovalOptions, _Placer, layout_worlds, packed_layout

    np.savez(tmp_path / "w.npz", **_random_weights(3))
    pool = resolve_objects(["Can of Peas", "Soup Box (Heisse Tasse)"])
    ex = executor_for(pool, EpisodeConfig(gripper="parallel"), "auto", 0, 2)
    opts = RemovalOptions(objects_per_round=2)
    lay = packed_layout(np.random.default_rng(0), pool, opts, _Placer(ex.model, 0.01))
    w = layout_worlds(ex.model, [lay], [0])
    pl = VGNPlanner(VGNOptions(weights=str(tmp_path / "w.npz"), resolution=0.25), opts.centre)
    depth = pl.depth(ex.model, w)
    assert (
        depth.shape == (1, 1, 120, 160) and (depth > 0).mean() > 0.7
    )  # the far rows: past the table
    grid = T.fuse(depth[0], pl.K, np.linalg.inv(pl.T_world_cam), origin=pl.origin)
    occupied = (grid > 0.4) & (grid < 0.6)
    # columns away from the objects (the workspace's corner cells, seen by the camera)
    cols = [
        (i, j) for i in range(8, 32, 4) for j in range(4, 36, 4) if not occupied[i, j, 8:].any()
    ]
    assert len(cols) > 10
    heights = []
    for i, j in cols:  # where the column crosses 0.5, linearly between voxel centres
        col = grid[i, j, 4:10]
        cross = (col[:-1] < 0.5) & (col[1:] >= 0.5) & (col[:-1] > 0)
        if not cross.any():  # in an object's shadow: not seen
            continue
        k = int(np.argmax(cross))
        heights.append((4 + k + 0.5 + (0.5 - col[k]) / (col[k + 1] - col[k])) * vgn.VOXEL)
    heights = np.array(heights)
    assert len(heights) > 10
    # a voxel reads its nearest pixel's depth: at 60 degrees a pixel's depth spans a few mm
    assert abs(np.median(heights) - 0.05) < 1.5e-3 and np.all(np.abs(heights - 0.05) < 6e-3), (
        heights
    )
    found, per_scene = pl.plan(ex.model, w, [0])
    assert per_scene > 0 and len(found) == 1
    g = found[0]
    if g is not None:
        lo, hi = pl.origin, pl.origin + vgn.SIZE
        assert g["position"].shape[1:] == (3,) and g["rotation"].shape[1:] == (3, 3)
        assert np.all(g["position"] >= lo) and np.all(g["position"] <= hi)
        np.testing.assert_allclose(np.linalg.det(g["rotation"]), 1.0, atol=1e-6)
        assert np.all(np.diff(g["quality"]) <= 0)  # best first
    with pytest.raises(ValueError, match="views"):
        VGNOptions(views="eight")
    with pytest.raises(FileNotFoundError):
        VGNPlanner(VGNOptions(weights=str(tmp_path / "none.pth")), opts.centre)
