"""The closed loop's camera: analytic ray casting of the grasping world against MuJoCo C's
mj_multiRay, the device front-view correction against the host one, and on-device perception
of simulated SR4000 frames against the worlds' true objects."""

import dataclasses

import jax
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp import single_view as sv
from gaussgrasp.perception import correct_front_view as correct_np
from sim import camera, tof
from sim.models import arm_hand_model
from sim.objects import stand_in_objects
from sim.world import CAMERA_POS, WorldOptions, sample_worlds
from tests.mujoco_c import reference_cast


@pytest.fixture(scope="module")
def setup():
    model = arm_hand_model()
    specs = list(stand_in_objects())
    rng = np.random.default_rng(3)
    n = 8
    worlds = sample_worlds(model, specs, (np.arange(n) * 2) % 15, rng, WorldOptions())
    return model, specs, worlds, rng


def test_cast_matches_mujoco_c(setup):
    model, _, worlds, rng = setup
    T_true, _ = camera.camera_poses(worlds.object_qpos.shape[0], rng)
    dist, gid = jax.jit(camera.cast_worlds)(camera.world_geometry(model, worlds), T_true)
    dist, gid = np.asarray(dist), np.asarray(gid)
    obj_ids = {model.geom("object_box").id, model.geom("object_cyl").id}
    for w in range(len(T_true)):
        d_ref, g_ref = reference_cast(model, worlds, w, T_true[w])
        assert np.mean(g_ref == gid[w]) > 0.999
        same = (g_ref == gid[w]) & np.isfinite(d_ref)
        np.testing.assert_allclose(dist[w][same], d_ref[same], atol=5e-4)
        assert np.isin(g_ref, list(obj_ids)).sum() > 80  # the object is in view


def test_front_view_correction_matches_host():
    rng = np.random.default_rng(0)
    mean = rng.uniform(-0.2, 0.2, (5, 3)) + [0, 0.1, 0.8]
    A = rng.normal(size=(5, 3, 3)) * 0.004
    # front faces seen from -y: thin along y (the view ray), one of them deep (left alone)
    cov = A @ np.swapaxes(A, -1, -2) + np.diag([4e-4, 1e-6, 1e-3])
    cov[4] += np.diag([0.0, 1e-3, 0.0])
    sensor, up = np.array([0.0, -0.95, 1.55]), np.array([0.01, 0.02, 1.0])
    m_ref, c_ref = correct_np(mean, cov, sensor, up)
    m, c = sv.correct_front_view(mean, cov, sensor, up)
    np.testing.assert_allclose(np.asarray(m), m_ref, atol=1e-6)
    np.testing.assert_allclose(np.asarray(c), c_ref, atol=1e-8)
    assert not np.allclose(m_ref[:4], mean[:4])  # the correction did something
    np.testing.assert_allclose(m_ref[4], mean[4])  # and nothing to a deep enough object


def test_perceive_worlds_finds_the_targets(setup):
    model, specs, worlds, _ = setup
    rng = np.random.default_rng(11)
    scene, found, extra = camera.perceive_worlds(model, worlds, jax.random.key(0), rng)
    found = np.asarray(found)
    assert found.all()
    err = np.linalg.norm(np.asarray(scene.target.mean - worlds.true_scene.target.mean), axis=-1)
    # a 1-2 degree calibration error about a camera 1.3 m away moves everything 2-5 cm
    assert np.all(err < 0.07), err
    assert np.all(np.abs(np.asarray(scene.table_z) - 0.75) < 0.05)
    # obstacles: never more than are present, and every visible one is seen
    n_obs = np.asarray(scene.obstacle_mask).sum(-1)
    present = np.asarray(worlds.true_scene.obstacle_mask).sum(-1)
    visible = present - np.asarray(worlds.hidden).sum(-1)
    assert np.all(n_obs <= present) and np.all(n_obs >= visible)
    # every cluster's covariance is symmetric to the bit, so that a host-side Scene.create (the
    # clutter-removal loop's) takes it: a GPU's matrix products once rounded the halves apart
    cov = np.asarray(extra["cluster_cov"])
    np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
    gg.Gaussian.create(np.asarray(extra["cluster_mean"]).reshape(-1, 3), cov.reshape(-1, 3, 3))
    # with no calibration error and no noise what is left of the plain Gaussians (support off)
    # is the single view's bias: the visible front and top faces put the mean 1-3 cm toward the
    # camera and above the solid's centre
    exact = camera.CameraOptions(
        noise=tof.ToFNoise.off(), calibration_deg=(0.0, 0.0), support=False
    )
    scene0, found0, _ = camera.perceive_worlds(model, worlds, jax.random.key(0), rng, exact)
    err0 = np.linalg.norm(np.asarray(scene0.target.mean - worlds.true_scene.target.mean), axis=-1)
    assert np.asarray(found0).all() and np.all(err0 < 0.045), err0
    # standing on the table: the height from the plane to the cluster's top fixes the height
    sup = camera.CameraOptions(noise=tof.ToFNoise.off(), calibration_deg=(0.0, 0.0), support=True)
    compiled = camera._perceive_jit._cache_size()
    scene1, _, _ = camera.perceive_worlds(model, worlds, jax.random.key(0), rng, sup)
    # the switches and the noise are arguments of the compiled program, not constants
    assert camera._perceive_jit._cache_size() == compiled
    dz0 = np.abs(np.asarray(scene0.target.mean - worlds.true_scene.target.mean)[:, 2])
    dz1 = np.abs(np.asarray(scene1.target.mean - worlds.true_scene.target.mean)[:, 2])
    assert np.all(dz1 < 0.012) and dz1.mean() < 0.5 * dz0.mean(), (dz0, dz1)
    # and the front face + half the width fix the depth: the whole error shrinks
    err1 = np.linalg.norm(np.asarray(scene1.target.mean - worlds.true_scene.target.mean), axis=-1)
    assert err1.mean() < 0.7 * err0.mean(), (err0, err1)


def test_worlds_perceived_in_chunks_are_perceived_as_together(setup, monkeypatch):
    """``perceive_worlds`` of more worlds than ``PERCEIVE_CHUNK`` (8 in chunks of 5, the last
    padded): every world's scene, found flag and frame as in one call of all 8 (each world
    keeps its own noise and RANSAC keys)."""
    model, specs, worlds, _ = setup
    whole = camera.perceive_worlds(model, worlds, jax.random.key(4), np.random.default_rng(5))
    monkeypatch.setattr(camera, "PERCEIVE_CHUNK", 5)
    parts = camera.perceive_worlds(model, worlds, jax.random.key(4), np.random.default_rng(5))
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(parts), strict=True):
        assert a.shape == b.shape and a.shape[0] == 8
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    assert np.asarray(whole[1]).sum() >= 7  # the targets were found: not a vacuous match


def test_a_cluster_taken_for_an_unseen_target_is_the_wrong_object(setup):
    """``extra['target_pixels']`` (the chosen cluster's pixels that truly saw the target) against
    MuJoCo C's ``mj_multiRay`` geom ids from the same camera poses; then the same world with its
    object sunk under the table and an obstacle 5 cm beside where it was: the obstacle's cluster
    is taken for the target (within ``target_radius``) with none of the target's pixels, the
    'wrong object' of ``sim.results.failure_reasons_of``."""
    from sim.results import failure_reasons_of
    from sim.world import TABLE_Z, place_obstacle

    model, _, worlds, _ = setup
    obj_ids = [model.geom("object_box").id, model.geom("object_cyl").id]
    rng = np.random.default_rng(5)
    _, found, extra = camera.perceive_worlds(model, worlds, jax.random.key(1), rng)
    labels, slot = np.asarray(extra["labels"]), np.asarray(extra["target_slot"])
    T_true = np.asarray(extra["T_true"])
    assert np.asarray(found).all()
    for w in range(3):
        _, g_ref = reference_cast(model, worlds, w, T_true[w])
        on = np.isin(g_ref, obj_ids)
        ref = int(np.sum(on & (labels[w] == slot[w] + 1)))
        assert ref > 40, ref  # the target's cluster holds what the camera saw of it
        assert abs(int(extra["target_pixels"][w]) - ref) <= 3, (extra["target_pixels"][w], ref)
        assert abs(int(extra["target_pixels_seen"][w]) - int(on.sum())) <= 3
    # world 0 again: its object under the table, an obstacle beside where it stood
    qpos = np.array(worlds.object_qpos)
    mocap, size, rbound = (
        np.array(a) for a in (worlds.mocap_pos, worlds.geom_size, worlds.geom_rbound)
    )
    xy = qpos[0, :2].copy()
    qpos[0, 2] = TABLE_Z - 0.3
    place_obstacle(
        mocap[0], size[0], rbound[0], model.geom("obstacle0").id, 0, xy + [0.05, 0.0], 0.03, 0.12
    )
    moved = dataclasses.replace(
        worlds, object_qpos=qpos, mocap_pos=mocap, geom_size=size, geom_rbound=rbound
    )
    scene, found2, extra2 = camera.perceive_worlds(model, moved, jax.random.key(1), rng)
    assert bool(found2[0]) and int(extra2["target_pixels_seen"][0]) == 0
    assert int(extra2["target_pixels"][0]) == 0
    d = np.linalg.norm(np.asarray(scene.target.mean)[0, :2] - (xy + [0.05, 0.0]))
    assert d < 0.03, d  # the "target" is the obstacle
    assert np.asarray(extra2["target_pixels"])[1:].min() > 40  # the other worlds as before
    wrong = np.asarray(found2) & (np.asarray(extra2["target_pixels"]) == 0)
    np.testing.assert_array_equal(np.asarray(extra2["wrong_object"]), wrong)
    n = len(wrong)
    reasons = failure_reasons_of(
        np.zeros(n, bool),
        np.ones(n, bool),
        np.zeros(n, bool),
        np.ones(n, bool),
        np.asarray(found2),
        wrong_object=wrong,
    )
    assert reasons[0] == "wrong object" and "wrong object" not in reasons[1:], reasons


def test_levelling_undoes_a_tilt_about_the_camera():
    """A scene and its table plane turned about the camera by a tilt (a rotation about a
    horizontal axis): levelling the plane's normal turns means, covariances and plane back."""
    rng = np.random.default_rng(4)
    t = np.array([0.0, -0.95, 1.55])
    for _ in range(5):
        axis = np.array([*rng.normal(size=2), 0.0])
        axis /= np.linalg.norm(axis)
        ang = np.radians(rng.uniform(1, 3))
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
        mean = rng.normal(size=(1, 4, 3)) * 0.1 + [0, 0.1, 0.85]
        A = rng.normal(size=(1, 4, 3, 3)) * 0.03
        cov = A @ np.swapaxes(A, -1, -2)
        n0, off0 = np.array([0.0, 0.0, 1.0]), -0.75  # the table z = 0.75
        mean_t = t + (mean - t) @ R.T
        cov_t = R @ cov @ R.T
        n_t = R @ n0
        p0 = t + R @ (np.array([0, 0, 0.75]) - t)
        off_t = -n_t @ p0
        f32 = lambda a: jax.numpy.asarray(a, jax.numpy.float32)  # noqa: E731
        with jax.numpy_rank_promotion("allow"):
            m2, c2, n2, o2 = sv.level(f32(mean_t), f32(cov_t), f32(n_t[None]), f32([off_t]), f32(t))
        np.testing.assert_allclose(np.asarray(m2), mean, atol=2e-5)
        np.testing.assert_allclose(np.asarray(c2), cov, atol=1e-6)
        np.testing.assert_allclose(np.asarray(n2[0]), n0, atol=1e-5)
        np.testing.assert_allclose(float(o2[0]), off0, atol=2e-5)


def test_front_strip_removes_the_range_noise_bias(setup):
    """With the SR4000's range noise and no calibration error, the 5% depth quantile puts the
    targets' centres about 1 cm toward the camera; the front strip's median does not."""
    model, specs, _, _ = setup
    rng = np.random.default_rng(8)
    opts = WorldOptions(p_hidden=0.0)  # no occluded obstacle merging with the target
    worlds = sample_worlds(model, specs, np.arange(30) % 15, rng, opts)
    true = np.asarray(worlds.true_scene.target.mean)
    bias = {}
    for strip in (False, True):
        o = camera.CameraOptions(calibration_deg=(0.0, 0.0), front_strip=strip)
        scene, found, _ = camera.perceive_worlds(model, worlds, jax.random.key(2), rng, o)
        f = np.asarray(found)
        assert f.mean() > 0.9
        # the depth error along the horizontal view ray from the camera
        v = true[:, :2] - CAMERA_POS[:2]
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        depth = np.sum((np.asarray(scene.target.mean)[:, :2] - true[:, :2]) * v, 1)
        bias[strip] = float(np.mean(depth[f]))
    assert bias[False] < -0.005 and abs(bias[True]) < 0.004, bias


def test_edge_yaw_recovers_a_turned_table_edge():
    """A grid of table points whose far edge (y = 0.45) is turned about a vertical axis by a known
    yaw, with range-like noise, a hole where an object hides the edge and a side edge in view:
    the fitted yaw matches the turn; a frame whose table points span too little is not measured."""
    rng = np.random.default_rng(6)
    H, W = 60, 176
    xs = np.linspace(-0.5, 0.62, W)  # the right-most columns see past the side edge x = 0.6
    ys = np.linspace(-0.2, 0.6, H)
    X, Y = np.meshgrid(xs, ys)
    on = (np.abs(X) <= 0.6) & (Y <= 0.45)
    on &= ~((X > -0.1) & (X < 0.0) & (Y > 0.3))  # an object in front of the edge
    P = np.stack([X, Y, np.full_like(X, 0.75)], -1)
    P = P + rng.normal(scale=0.003, size=P.shape) * [1, 1, 0]
    c = np.array([0.0, -0.95, 0.75])
    for yaw in (-0.03, 0.0, 0.02, 0.035):
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        Q = c + (P - c) @ Rz.T
        got, ok = sv.edge_yaw(jax.numpy.asarray(Q, jax.numpy.float32), jax.numpy.asarray(on))
        assert bool(ok)
        assert abs(float(got) - yaw) < np.radians(0.25), (yaw, float(got))
    narrow = on & (np.abs(X) < 0.1)
    _, ok = sv.edge_yaw(jax.numpy.asarray(P, jax.numpy.float32), jax.numpy.asarray(narrow))
    assert not bool(ok)


def test_table_edge_removes_the_calibration_yaw(setup):
    """With a 1-2 degree calibration error, turning the levelled scene by the table edge's yaw
    brings the targets' perceived centres closer to the true ones (on average, and the far ones
    most), and to about what they are without any calibration error."""
    model, specs, _, _ = setup
    rng = np.random.default_rng(12)
    worlds = sample_worlds(model, specs, np.arange(30) % 15, rng, WorldOptions())
    true = np.asarray(worlds.true_scene.target.mean)
    err = {}
    for name, edge, cal in (
        ("off", False, (1.0, 2.0)),
        ("on", True, (1.0, 2.0)),
        ("none", False, (0.0, 0.0)),
    ):
        o = camera.CameraOptions(table_edge=edge, calibration_deg=cal)
        r = np.random.default_rng(3)  # the same camera errors for "off" and "on"
        scene, found, extra = camera.perceive_worlds(model, worlds, jax.random.key(2), r, o)
        f = np.asarray(found)
        assert f.mean() > 0.9
        if edge:
            assert np.asarray(extra["edge_found"]).mean() > 0.9
        e = np.linalg.norm(np.asarray(scene.target.mean)[:, :2] - true[:, :2], axis=1)
        err[name] = (float(np.mean(e[f])), float(np.quantile(e[f], 0.9)))
    assert err["on"][0] < 0.85 * err["off"][0], err
    assert err["on"][1] < err["off"][1], err
    assert err["on"][0] < err["none"][0] + 0.004, err


def _major_axis_error_deg(cov_a, cov_b):
    """Angle between the horizontal major axes of two covariances, degrees (0..90)."""
    va = np.linalg.eigh(cov_a[:2, :2])[1][:, 1]
    vb = np.linalg.eigh(cov_b[:2, :2])[1][:, 1]
    return float(np.degrees(np.arccos(min(1.0, abs(float(va @ vb))))))


def test_top_depth_keeps_a_box_oblong(setup):
    """Boxes longer than deep, at random yaws: measured from the top face, the perceived
    Gaussian's horizontal major axis follows the box's long side; assumed as deep as wide, a box
    lying across the view looks square and the axis is a guess. Reference: the true Gaussians."""
    model, specs, _, _ = setup
    names = ["Sponge", "Butter box", "Iced Tea box", "Cereal box"]
    boxes = [i for i, s in enumerate(specs) if s.name in names]
    rng = np.random.default_rng(8)
    worlds = sample_worlds(model, specs, np.asarray(boxes)[np.arange(30) % 4], rng, WorldOptions())
    true_cov = np.asarray(worlds.true_scene.target.cov)
    errors = {}
    for top in (False, True):
        o = camera.CameraOptions(calibration_deg=(0.0, 0.0), front_strip=True, top_depth=top)
        scene, found, _ = camera.perceive_worlds(model, worlds, jax.random.key(2), rng, o)
        f = np.asarray(found)
        assert f.mean() > 0.9
        cov = np.asarray(scene.target.cov)
        errors[top] = np.array(
            [_major_axis_error_deg(cov[w], true_cov[w]) for w in np.flatnonzero(f)]
        )
    assert np.median(errors[True]) < 10.0 and np.mean(errors[True] > 30) < 0.15, errors[True]
    assert np.mean(errors[True]) < 0.7 * np.mean(errors[False]), errors
