import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.frames import flying_pixels, perceive_frames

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


def test_flying_pixels_are_the_mixed_ranges_between_an_edge_and_its_background():
    """A block 20 cm in front of a wall, range noise of 3 mm, and on the block's upper edge a row
    of pixels that report blends of the two ranges (as a ToF pixel that sees both does): the
    blends more than the jump from both sides are flagged, nothing else."""
    rng = np.random.default_rng(0)
    H, W = 40, 50
    u, v = np.meshgrid((np.arange(W) - W / 2) / 200.0, (np.arange(H) - H / 2) / 200.0)
    rays = np.stack([u, v, np.ones_like(u)], -1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    r = np.full((H, W), 1.2)
    r[20:, 10:40] = 1.0  # the block: rows 20.., its upper edge row 20
    w = rng.uniform(0.0, 1.0, W)
    mixed_row = 1.0 * w + 1.2 * (1 - w)
    r[20, 10:40] = mixed_row[10:40]
    r = r + rng.normal(0.0, 0.003, r.shape)
    pts = (rays * r[..., None]).astype(np.float32)
    pts[0, 0] = np.nan  # an invalid pixel is no neighbour
    got = np.asarray(flying_pixels(jnp.asarray(pts), 0.02))
    expect = np.zeros((H, W), bool)
    between = (mixed_row - 1.0 > 0.03) & (1.2 - mixed_row > 0.03)  # clear of the noise
    expect[20, 10:40] = between[10:40]
    assert np.all(got[expect]), "a blend far from both sides was kept"
    unsure = np.zeros((H, W), bool)
    unsure[20, 10:40] = ~between[10:40]  # blends within 3 cm of a side: either way
    assert not np.any(got & ~expect & ~unsure), np.argwhere(got & ~expect & ~unsure)
    assert not np.any(np.asarray(flying_pixels(jnp.asarray(pts), 0.0)))


def test_flying_jump_must_be_a_non_negative_number():
    frame = np.zeros((8, 8, 3), np.float32)
    with pytest.raises(ValueError, match="flying_jump"):
        perceive_frames(frame, flying_jump=-0.01)
    with pytest.raises(ValueError, match="flying_jump"):
        perceive_frames(frame, flying_jump=float("nan"))
