"""sim.objects and sim.world: names, specs, meshes, inertia against MuJoCo's own, the front-view
degradation model, and randomized worlds that stand still on the table."""

import copy
import dataclasses

import mujoco
import numpy as np
import pytest
import trimesh

import sim
from sim import world as sw
from sim.models import arm_hand_model
from sim.objects import ObjectSpec, resolve_objects, stand_in_objects
from tests.mujoco_c import rest


def test_names_match_ignoring_case_spaces_and_punctuation():
    a = resolve_objects("nivea_shower_gel")
    b = resolve_objects(["NIVEA shower-gel"])
    assert a == b and a[0].name == "Nivea Shower gel" and a[0].shape == "compound"
    soup = resolve_objects("soup box heisse tasse")[0]
    assert soup.name == "Soup Box (Heisse Tasse)"
    # the paper's names win; the stand-in of the same name is the set's
    stand_in = resolve_objects("stand-ins/Nivea shower gel")[0]
    assert stand_in.name == "Nivea shower gel" and stand_in.shape == "box"
    assert [s.name for s in resolve_objects("table1")] == sim.object_names()["table1"]
    assert len(resolve_objects("Stand-ins")) == 15
    mix = resolve_objects(["Tape roll", ObjectSpec.box(0.05, 0.05, 0.1, 0.2), "Soda can"])
    assert [s.name for s in mix] == ["Tape roll", "box", "Soda can"]
    with pytest.raises(ValueError, match="did you mean 'Green Teapot'"):
        resolve_objects("green teapott")
    with pytest.raises(TypeError, match="ObjectSpec"):
        resolve_objects([3.0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(width=-0.1, depth=0.05, height=0.1, mass=0.2), "size_m"),
        (dict(width=0.05, depth=0.05, height=0.1, mass=0.0), "mass"),
        (dict(width=0.05, depth=0.05, height=float("nan"), mass=0.2), "size_m"),
        (dict(width=0.05, depth=0.05, height=0.1, mass=0.2, friction=-1.0), "friction"),
    ],
)
def test_bad_specs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ObjectSpec.box(**kwargs)


@pytest.mark.parametrize(
    "spec", [ObjectSpec.box(0.06, 0.04, 0.2, 0.3), ObjectSpec.cylinder(0.07, 0.12, 0.35)]
)
def test_inertia_matches_mujocos_for_the_same_solid(spec):
    w, d, h = spec.size_m
    geom = (
        f'type="box" size="{w / 2} {d / 2} {h / 2}"'
        if spec.shape == "box"
        else f'type="cylinder" size="{w / 2} {h / 2}"'
    )
    m = mujoco.MjModel.from_xml_string(
        f'<mujoco><worldbody><body><freejoint/><geom {geom} mass="{spec.mass}"/></body></worldbody></mujoco>'
    )
    np.testing.assert_allclose(np.sort(spec.inertia()), np.sort(m.body_inertia[1]), rtol=1e-6)


def test_mesh_objects_load_as_convex_hulls(tmp_path):
    path = tmp_path / "bottle.stl"
    trimesh.creation.cylinder(radius=0.03, height=0.18, sections=24).export(path)
    spec = ObjectSpec.from_mesh(str(path), mass=0.3)
    np.testing.assert_allclose(spec.size_m, (0.06, 0.06, 0.18), atol=2e-3)
    model = arm_hand_model(object_mesh=spec.mesh)
    assert model.geom("object_mesh").type == mujoco.mjtGeom.mjGEOM_MESH
    bad = tmp_path / "bad.stl"
    bad.write_text("not a mesh")
    with pytest.raises(ValueError, match="bad.stl"):
        ObjectSpec.from_mesh(str(bad), mass=0.3)


def test_front_view_estimate_thins_along_the_view_and_moves_toward_the_camera():
    rng = np.random.default_rng(0)
    opts = sw.WorldOptions()
    spec = ObjectSpec.box(0.08, 0.08, 0.2, 0.3)
    mean = np.array([0.0, 0.05, 0.85])
    cov = spec.covariance()
    u = mean - sw.CAMERA_POS
    u[2] = 0
    u /= np.linalg.norm(u)
    for _ in range(20):
        m, c = sw.front_view_estimate(mean, cov, rng, opts, np.eye(3))
        assert (m - mean) @ u < -0.6 * 0.04 + 0.01  # toward the camera by >= 60% of the half depth
        assert u @ c @ u < 0.31 * (u @ cov @ u)
        assert np.all(np.linalg.eigvalsh(c) > 0)
    exact = sw.WorldOptions(perception="exact")
    m, c = sw.front_view_estimate(mean, cov, rng, exact, np.eye(3))
    np.testing.assert_array_equal(m, mean)
    with pytest.raises(ValueError, match="perception"):
        sw.WorldOptions(perception="psychic")


def test_sampled_worlds_rest_on_the_table_and_hide_occluded_obstacles():
    model = arm_hand_model()
    specs = list(stand_in_objects())
    worlds = sw.sample_worlds(
        model, specs, np.arange(15), np.random.default_rng(1), sw.WorldOptions(p_hidden=1.0)
    )
    hidden = np.asarray(worlds.hidden)
    assert hidden[:, 0].sum() >= 12  # nearly always placeable behind the target
    est_n = np.asarray(worlds.scene.obstacle_mask).sum(1)
    true_n = np.asarray(worlds.true_scene.obstacle_mask).sum(1)
    np.testing.assert_array_equal(true_n - est_n, hidden.sum(1))
    for w in (0, 5, 13):  # a box, a cylinder, a flat box: each stands still on the table
        start, end = rest(model, worlds, w)
        assert np.linalg.norm(end[:3] - start[:3]) < 3e-3, specs[w].name


def _near_the_resting_arm(model, worlds, margin):
    """Per world: does MuJoCo C's collision pipeline (the whole world's model, every obstacle,
    geom margins of ``margin``) report a contact between the arm or hand at home and an
    obstacle?"""
    m = copy.copy(model)
    obstacle = np.array([m.geom(g).name.startswith("obstacle") for g in range(m.ngeom)])
    robot = (m.geom_bodyid > 0) & (m.geom_bodyid < m.body("object").id)
    m.geom_margin[obstacle] = margin
    d = mujoco.MjData(m)
    out = []
    for w in range(worlds.object_qpos.shape[0]):
        sw.apply_to_model(m, worlds, w)
        mujoco.mj_resetData(m, d)
        d.qpos[:7] = sw.home_qpos(model)
        d.mocap_pos[:] = np.asarray(worlds.mocap_pos[w])
        mujoco.mj_forward(m, d)
        g1, g2 = d.contact.geom[: d.ncon, 0], d.contact.geom[: d.ncon, 1]
        pair = (obstacle[g1] & robot[g2]) | (obstacle[g2] & robot[g1])
        out.append(bool(np.any(pair & (d.contact.dist[: d.ncon] < margin))))
    return np.array(out)


def test_no_obstacle_stands_in_the_resting_hand_and_the_other_worlds_stay():
    model = arm_hand_model()
    spec = resolve_objects("Butter box")
    n, opts = 120, sw.WorldOptions(max_visible=2)
    unchecked = dataclasses.replace(opts, home_clearance=-1.0)
    before = sw.sample_worlds(model, spec, np.zeros(n, int), np.random.default_rng(4), unchecked)
    after = sw.sample_worlds(model, spec, np.zeros(n, int), np.random.default_rng(4), opts)
    near = _near_the_resting_arm(model, before, 0.01)
    assert near.sum() >= 2  # without the check some obstacles stand in or at the resting hand
    assert not _near_the_resting_arm(model, after, 0.0099).any()
    # a world whose draws were all clear is the same world
    np.testing.assert_array_equal(
        np.asarray(before.mocap_pos)[~near], np.asarray(after.mocap_pos)[~near]
    )
    np.testing.assert_array_equal(np.asarray(before.object_qpos), np.asarray(after.object_qpos))
    with pytest.raises(ValueError, match="home_clearance"):
        sw.WorldOptions(home_clearance=float("nan"))


def test_each_worlds_geom_boxes_are_those_mujoco_compiles_for_its_sizes():
    """``sim.world.geom_aabb`` (the boxes MuJoCo Warp's broadphase culls pairs by, which a world
    that resizes its part slots must resize too, and that ``apply_to_model`` writes into a MuJoCo C
    model): for two dense Table I worlds, the boxes of their geom sizes are those MuJoCo's
    compiler gives a model built with those sizes, in JAX and in NumPy."""
    from sim.config import object_slots
    from sim.models import arm_hand_xml

    specs = resolve_objects("table1")
    opts = sw.WorldOptions(clutter="dense", perception="exact")
    k, nb = opts.model_counts()
    kw = dict(object_slots=object_slots(specs), num_obstacles=k, num_neighbours=nb)
    model = arm_hand_model(**kw)
    worlds = sw.sample_worlds(model, specs, np.array([0, 9]), np.random.default_rng(1), opts)
    for w in range(2):
        size = np.asarray(worlds.geom_size[w], np.float64)
        spec = mujoco.MjSpec.from_string(arm_hand_xml(**kw))
        for g, geom in enumerate(spec.geoms):
            if geom.type != mujoco.mjtGeom.mjGEOM_PLANE:
                geom.size = size[g]
        want = spec.compile().geom_aabb.reshape(-1, 2, 3)
        got = np.asarray(sw.geom_aabb(model, size))
        assert np.abs(size - model.geom_size).max() > 0.01  # the world resized its slots
        np.testing.assert_allclose(got, want, atol=1e-6)
        c_model = sw.apply_to_model(copy.copy(model), worlds, w)
        np.testing.assert_allclose(c_model.geom_aabb.reshape(-1, 2, 3), want, atol=1e-6)


def test_a_lighter_or_heavier_object_falls_at_g_in_mujoco_c_and_warps_subtree_masses():
    """A world's object of another mass than the template's, lifted clear of the table, falls
    at exactly g in the MuJoCo C model that ``apply_to_model`` writes (its mass matrix of a
    simple body is the compiled ``dof_M0``), and ``sim.episode.executor.subtree_mass`` (which
    MuJoCo Warp reads as compiled) is MuJoCo's own ``mj_setConst`` of the world's masses."""
    from sim.episode.executor import subtree_mass

    specs = resolve_objects(["Salt shaker", "Butter box"])
    model = arm_hand_model()
    worlds = sw.sample_worlds(model, specs, np.array([0, 1]), np.random.default_rng(2))
    obj = model.body("object").id
    for w in range(2):
        m = sw.apply_to_model(copy.copy(model), worlds, w)
        assert (
            abs(m.body_mass[obj] - model.body_mass[obj]) > 0.04
        )  # another mass than the template's
        d = mujoco.MjData(m)
        sw.set_world_qpos(m, d, worlds, w)
        d.qpos[m.jnt_qposadr[m.joint("object").id] + 2] += 0.5  # in the air
        mujoco.mj_forward(m, d)
        dof = m.jnt_dofadr[m.joint("object").id]
        np.testing.assert_allclose(d.qacc[dof : dof + 6], [0, 0, -9.81, 0, 0, 0], atol=1e-6)
        ref = copy.copy(m)
        mujoco.mj_setConst(ref, mujoco.MjData(ref))
        got = np.asarray(subtree_mass(model, np.asarray(worlds.body_mass[w])))
        np.testing.assert_allclose(got, ref.body_subtreemass, rtol=1e-5)


def test_dense_neighbours_leave_the_target_in_the_cameras_view():
    """``WorldOptions.min_target_visible``: among dense neighbours, small Table I targets drawn
    with the rule are seen by MuJoCo C's ``mj_multiRay`` from the camera (at least half of the
    pixels that see the target with no neighbour in the world), where the same seed without
    the rule hides some; the worlds whose first draws passed are the same with and without
    it."""
    from sim.camera import camera_poses
    from sim.config import object_slots
    from tests.mujoco_c import reference_cast

    specs = resolve_objects("table1")
    small = [
        i for i, s in enumerate(specs) if s.name in ("Tape roll", "Paper cup", "Blue Porcelain cup")
    ]
    index = np.repeat(small, 6)
    base = sw.WorldOptions(clutter="dense", perception="exact", p_hidden=0.0)
    k, nb = base.model_counts()
    model = arm_hand_model(object_slots=object_slots(specs), num_obstacles=k, num_neighbours=nb)
    _, T = camera_poses(1, np.random.default_rng(0), (0.0, 0.0))
    target = model.body("object").id

    def seen(worlds, w, alone=False):
        if alone:  # every neighbour far off the table
            q = np.array(worlds.neighbour_qpos)
            q[w, :, :3] = [5.0, 5.0, 0.1]
            worlds = dataclasses.replace(worlds, neighbour_qpos=q)
        _, gid = reference_cast(model, worlds, w, T)
        return int(np.isin(gid, np.flatnonzero(model.geom_bodyid == target)).sum())

    shares = {}
    for m in (0.0, 0.5):
        opts = dataclasses.replace(base, min_target_visible=m)
        worlds = sw.sample_worlds(model, specs, index, np.random.default_rng(2), opts)
        shares[m] = worlds, [seen(worlds, w) / seen(worlds, w, True) for w in range(len(index))]
    (w0, s0), (w5, s5) = shares[0.0], shares[0.5]
    assert min(s0) < 0.2, s0  # without the rule some target is (nearly) hidden
    assert min(s5) >= 0.5, s5
    same = np.all(np.asarray(w0.neighbour_qpos) == np.asarray(w5.neighbour_qpos), axis=(1, 2))
    assert same.sum() >= len(index) // 2, same
    np.testing.assert_array_equal(np.asarray(w0.object_qpos), np.asarray(w5.object_qpos))
