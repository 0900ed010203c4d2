import numpy as np
import pytest

from gaussgrasp.io import CloudError, load_cloud

from .realdata import REAL, needs_real_data


@needs_real_data
def test_pcd_keeps_the_organized_shape_and_nans():
    pts = load_cloud(REAL / "mosd" / "test0.pcd")
    assert pts.shape == (480, 640, 3) and pts.dtype == np.float32
    valid = np.all(np.isfinite(pts), axis=-1)
    assert valid.sum() == 189198  # scene_stats.tsv
    assert load_cloud(REAL / "pcl" / "rosi_table.pcd").shape == (23239, 3)


def test_pcd_encodings_roundtrip(tmp_path):
    import pypcd4

    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(4, 5, 3)).astype(np.float32)
    xyz[0, 0] = np.nan
    for enc in ("ascii", "binary", "binary_compressed"):
        pc = pypcd4.PointCloud.from_xyz_points(xyz.reshape(-1, 3))
        pc.metadata.width, pc.metadata.height = 5, 4
        path = tmp_path / f"c_{enc}.pcd"
        pc.save(path, encoding=pypcd4.Encoding(enc))
        back = load_cloud(path)
        assert back.shape == (4, 5, 3)
        np.testing.assert_allclose(back, xyz, rtol=1e-6, equal_nan=True)


def test_numpy_and_ply(tmp_path):
    import trimesh

    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(100, 3)).astype(np.float32)
    np.save(tmp_path / "a.npy", xyz.reshape(10, 10, 3))
    assert load_cloud(tmp_path / "a.npy").shape == (10, 10, 3)
    np.savez(tmp_path / "b.npz", points=xyz, other=np.zeros(3))
    np.testing.assert_array_equal(load_cloud(tmp_path / "b.npz"), xyz)
    trimesh.PointCloud(xyz).export(tmp_path / "c.ply")
    np.testing.assert_allclose(load_cloud(tmp_path / "c.ply"), xyz, rtol=1e-6)


def test_unreadable_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no point cloud file"):
        load_cloud(tmp_path / "missing.pcd")
    bad = tmp_path / "bad.pcd"
    bad.write_bytes(b"this is not a point cloud\x00\x01")
    with pytest.raises(CloudError, match="could not read"):
        load_cloud(bad)
    (tmp_path / "x.txt").write_text("1 2 3")
    with pytest.raises(CloudError, match="unsupported suffix"):
        load_cloud(tmp_path / "x.txt")
    np.save(tmp_path / "wrong.npy", np.zeros((5, 2)))
    with pytest.raises(CloudError, match=r"shape \(N, 3\)"):
        load_cloud(tmp_path / "wrong.npy")
    np.savez(tmp_path / "two.npz", a=np.zeros((2, 3)), b=np.zeros((2, 3)))
    with pytest.raises(CloudError, match="'points' array"):
        load_cloud(tmp_path / "two.npz")
