import jax
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.frames import perceive_frames

from .realdata import REAL, needs_real_data


@needs_real_data
def test_device_frames_agree_with_perceive():
    clouds = [gg.load_cloud(REAL / "mosd" / f"{n}.pcd") for n in ("test11", "test55")]
    out = perceive_frames(np.stack(clouds), jax.random.PRNGKey(0))
    assert out.labels.shape == (2, 480, 640) and out.mean.shape == (2, 16, 3)
    for i, cloud in enumerate(clouds):
        host = gg.perceive(cloud)
        k = host.num_objects
        assert int(out.object_mask[i].sum()) == k and bool(out.plane_found[i])
        assert (
            np.degrees(
                np.arccos(min(1.0, float(np.asarray(out.plane_normal[i]) @ host.plane_normal)))
            )
            < 0.2
        )
        assert np.mean(np.asarray(out.labels[i]) == host.labels) > 0.999
        np.testing.assert_allclose(
            np.asarray(out.mean[i, :k]), np.asarray(host.objects.mean), atol=1e-3
        )
        np.testing.assert_allclose(
            np.asarray(out.cov[i, :k]), np.asarray(host.objects.cov), atol=2e-5
        )
        np.testing.assert_allclose(np.asarray(out.num_points[i, :k]), host.num_points, rtol=1e-3)
    single = perceive_frames(clouds[0], jax.random.split(jax.random.PRNGKey(0), 2)[0])
    # the same frame alone and in a batch: XLA may compile the two differently (on this AMD
    # EPYC, one pixel of 307,200 at the clustering distance changes its label), so the labels
    # agree but for a handful of pixels, and the objects found are the same
    same = np.asarray(single.labels) == np.asarray(out.labels[0])
    assert np.sum(~same) <= 10, f"{np.sum(~same)} pixels labelled differently"
    assert int(single.object_mask.sum()) == int(out.object_mask[0].sum())
    np.testing.assert_allclose(np.asarray(single.mean), np.asarray(out.mean[0]), atol=1e-4)


def test_frame_without_a_plane_and_bad_shapes():
    rng = np.random.default_rng(0)
    noise = rng.uniform(0, 1, (24, 32, 3)).astype(np.float32)
    out = perceive_frames(noise)
    assert not bool(out.plane_found) and not bool(out.object_mask.any())
    assert np.all(np.asarray(out.labels) == -1)
    with pytest.raises(ValueError, match=r"\(B, H, W, 3\)"):
        perceive_frames(np.zeros((10, 3)))
