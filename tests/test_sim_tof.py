import math

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import gaussgrasp as gg
from gaussgrasp.objects import solid_covariance
from sim.tof import (
    SR4000,
    CameraIntrinsics,
    TableObject,
    ToFNoise,
    capture,
    cast_cpu,
    cast_mjx,
    look_at,
    pixel_rays,
    tabletop_model,
)

OBJECTS = [
    TableObject("box", (0.06, 0.04, 0.20), (0.0, 0.0), 0.3),
    TableObject("cylinder", (0.07, 0.07, 0.12), (0.17, 0.05)),
    TableObject("box", (0.08, 0.08, 0.10), (-0.17, 0.08), 0.0, (0.2, 0.6, 0.2, 1)),
]
T_CAM = look_at([0.0, -0.7, 1.35], [0.0, 0.05, 0.78])


def test_pixel_rays_cover_the_sr4000_field_of_view():
    rays = pixel_rays(SR4000)
    assert rays.shape == (144, 176, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    left, right = rays[72, 0], rays[72, -1]
    span = math.degrees(math.acos(left @ right))
    assert span == pytest.approx(
        43.6 * (175 / 176), rel=0.02
    )  # pixel centres span (W-1)/W of the FOV


def test_ray_cast_ranges_are_exact():
    model = tabletop_model([TableObject("box", (0.1, 0.1, 0.2), (0.0, 0.0))], table_height=0.75)
    cam = CameraIntrinsics(9, 9, 20.0, 20.0)
    T = look_at([0.0, 0.0, 1.5], [0.0, 0.0, 0.0], up=(0, 1, 0))  # straight down on the box top
    dist, geomid = cast_cpu(model, T, cam)
    assert dist[4, 4] == pytest.approx(1.5 - 0.95, abs=1e-9)
    T = look_at([0.0, -1.0, 0.85], [0.0, 0.0, 0.85])  # level, at the box's front face
    dist, geomid = cast_cpu(model, T, cam)
    assert dist[4, 4] == pytest.approx(1.0 - 0.05, abs=1e-9)
    assert model.geom(int(geomid[4, 4])).type == mujoco.mjtGeom.mjGEOM_BOX


def test_mjx_ray_matches_mujoco_c():
    model = tabletop_model(OBJECTS)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = CameraIntrinsics(44, 36, 43.6, 34.6)
    d_c, g_c = cast_cpu(model, T_CAM, cam, data)
    d_j, g_j = jax.jit(cast_mjx, static_argnums=3)(
        mjx.put_model(model), mjx.put_data(model, data), T_CAM.astype(np.float32), cam
    )
    np.testing.assert_array_equal(np.asarray(g_j), g_c)
    hit = np.isfinite(d_c)
    assert hit.mean() > 0.9
    np.testing.assert_allclose(np.asarray(d_j)[hit], d_c[hit], atol=1e-4)


def test_noise_free_capture_is_the_ray_cast():
    model = tabletop_model(OBJECTS)
    dist, _ = cast_cpu(model, T_CAM)
    cloud = capture(model, T_CAM, jax.random.PRNGKey(0), ToFNoise.off())
    np.testing.assert_allclose(
        np.linalg.norm(cloud, axis=-1)[np.isfinite(dist)], dist[np.isfinite(dist)], rtol=1e-5
    )


def wall_model(rgb=0.8):
    xml = f"""<mujoco><asset><material name="m" rgba="1 1 1 1"/></asset><worldbody>
      <geom type="box" pos="0 3 0" size="5 0.01 5" rgba="{rgb} {rgb} {rgb} 1"/></worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def test_range_noise_grows_with_distance():
    model = wall_model()
    noise = ToFNoise(
        sigma0=0.002,
        sigma2=0.003,
        grazing_deg=90.0,
        dark_brightness=0.0,
        edge_jump=math.inf,
        mixed_probability=0.0,
    )
    for r in (0.8, 2.5):
        T = look_at([0.0, 2.99 - r, 0.0], [0.0, 3.0, 0.0])
        cloud = capture(model, T, jax.random.PRNGKey(1), noise)
        exact = capture(model, T, jax.random.PRNGKey(1), ToFNoise.off())
        rng_err = np.linalg.norm(cloud, axis=-1) - np.linalg.norm(exact, axis=-1)
        center = rng_err[60:84, 76:100]  # near the optical axis the range is about r
        assert np.std(center) == pytest.approx(0.002 + 0.003 * r * r, rel=0.2)


def test_grazing_dark_and_mixed_pixels():
    model = tabletop_model(
        [TableObject("box", (0.1, 0.1, 0.2), (0.0, 0.0), 0.0, (0.03, 0.03, 0.03, 1))]
    )
    cloud = capture(model, T_CAM, jax.random.PRNGKey(2))
    exact = capture(model, T_CAM, jax.random.PRNGKey(2), ToFNoise.off())
    _, geomid = cast_cpu(model, T_CAM)
    box = geomid == model.geom("table").id + 1
    assert box.sum() > 300
    assert np.mean(np.isnan(cloud[box][:, 0])) > 0.6  # a dark box is mostly lost
    # a far floor seen nearly edge-on beyond the table loses its pixels
    floor = geomid == model.geom("floor").id
    grazing = ToFNoise(
        sigma0=0.0,
        sigma2=0.0,
        grazing_deg=60.0,
        dark_brightness=0.0,
        edge_jump=math.inf,
        mixed_probability=0.0,
    )
    g = capture(model, T_CAM, jax.random.PRNGKey(3), grazing)
    assert np.mean(np.isnan(g[floor][:, 0])) > np.mean(np.isnan(exact[floor][:, 0])) + 0.2
    # mixed pixels: ranges between the table edge and the floor behind it
    bright = tabletop_model([TableObject("box", (0.1, 0.1, 0.2), (0.0, 0.0))])
    mixed = ToFNoise(
        sigma0=0.0,
        sigma2=0.0,
        grazing_deg=90.0,
        dark_brightness=0.0,
        edge_jump=0.04,
        mixed_probability=1.0,
    )
    m = np.linalg.norm(capture(bright, T_CAM, jax.random.PRNGKey(4), mixed), axis=-1)
    e = np.linalg.norm(capture(bright, T_CAM, jax.random.PRNGKey(4), ToFNoise.off()), axis=-1)
    changed = np.abs(m - e) > 0.01
    assert 50 < changed.sum() < 3000  # only at depth edges


def test_rendered_boxes_and_cylinders_come_back():
    model = tabletop_model(OBJECTS)
    cloud = capture(model, T_CAM, jax.random.PRNGKey(5))
    assert cloud.shape == (144, 176, 3)
    for correction in (False, True):
        res = gg.perceive(cloud, camera_to_world=T_CAM, min_points=30, view_correction=correction)
        assert res.plane_normal @ [0, 0, 1] > math.cos(math.radians(1.0))
        assert -res.plane_offset == pytest.approx(0.75, abs=0.005)
        assert res.num_objects == 3
        means = np.asarray(res.objects.mean)
        for o in OBJECTS:
            k = np.argmin(np.linalg.norm(means[:, :2] - o.xy, axis=1))
            pts = (
                cloud.reshape(-1, 3)[res.labels.reshape(-1) == k + 1] @ T_CAM[:3, :3].T
                + T_CAM[:3, 3]
            )
            assert np.percentile(pts[:, 2], 99) - 0.75 == pytest.approx(
                o.size[2], abs=0.015
            )  # height
            depth = min(o.size[:2])
            err = np.linalg.norm(means[k, :2] - o.xy)
            assert err < (0.03 if correction else depth / 2 + 0.01)


def test_view_correction_brings_the_means_closer_to_the_solids():
    rng = np.random.default_rng(0)
    err = {False: [], True: []}
    for trial in range(4):
        objs = [
            TableObject(
                "box",
                (rng.uniform(0.05, 0.09), rng.uniform(0.05, 0.09), rng.uniform(0.1, 0.2)),
                (-0.2 + 0.2 * i, rng.uniform(-0.05, 0.1)),
                rng.uniform(0, np.pi),
            )
            for i in range(3)
        ]
        T = look_at([rng.uniform(-0.3, 0.3), -0.75, 1.3], [0.0, 0.05, 0.8])
        cloud = capture(tabletop_model(objs), T, jax.random.PRNGKey(trial))
        for vc in (False, True):
            res = gg.perceive(cloud, camera_to_world=T, min_points=30, view_correction=vc)
            means, covs = np.asarray(res.objects.mean), np.asarray(res.objects.cov)
            for o in objs:
                k = np.argmin(np.linalg.norm(means[:, :2] - o.xy, axis=1))
                true_cov = solid_covariance(o.shape, o.size, o.yaw)
                err[vc].append(
                    (
                        np.linalg.norm(means[k, :2] - o.xy),
                        np.linalg.norm(covs[k][:2, :2] - true_cov[:2, :2])
                        / np.linalg.norm(true_cov[:2, :2]),
                    )
                )
    plain, corrected = np.mean(err[False], axis=0), np.mean(err[True], axis=0)
    # the horizontal position error falls by more than a third (measured: 2.6 -> 1.0 cm); the
    # covariance's horizontal block is not consistently better for boxes (see
    # benchmarks/results/tof_view_correction.md), so it is not asserted
    assert corrected[0] < 0.66 * plain[0]


def test_bad_scene_input():
    with pytest.raises(ValueError, match="shape must be"):
        tabletop_model([TableObject("cone", (0.1, 0.1, 0.1), (0, 0))])
    with pytest.raises(ValueError, match="parallel to up"):
        look_at([0, 0, 1], [0, 0, 0])
    with pytest.raises(ValueError, match="backend"):
        capture(tabletop_model([]), T_CAM, jax.random.PRNGKey(0), backend="gpu")
