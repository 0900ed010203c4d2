"""The paper's Table I objects (sim.paper_objects) and compounds of parts (sim.parts): the table
against the paper's as printed, mass properties against MuJoCo's own from the same geoms, resting
poses under MuJoCo C, and compounds and meshes through the camera: the ray cast against
mj_multiRay and the perceived Gaussians against the true visible surface's."""

import dataclasses
import math
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest
import trimesh

from sim import camera, paper_objects
from sim.config import object_slots
from sim.models import COMPOUND_SLOTS, PRIMITIVE_SLOTS, ObjectSlots, arm_hand_model
from sim.objects import ObjectSpec, stand_in_objects, table_i_objects
from sim.parts import Part
from sim.world import WorldOptions, sample_worlds
from tests.mujoco_c import reference_cast, rest

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT.parent / "shared" / "paper" / "table1.tsv"


@pytest.mark.skipif(not TABLE1.exists(), reason="../shared/paper/table1.tsv is not here")
def test_the_objects_are_table_i_as_printed():
    rows = [line.split("\t") for line in TABLE1.read_text().splitlines()[1:] if line.strip()]
    ours = [
        (p.name, p.printed_size, str(p.successes), str(p.trials))
        for p in paper_objects.PAPER_OBJECTS
    ]
    assert ours == [tuple(r) for r in rows]
    assert [s.name for s in table_i_objects()] == [r[0] for r in rows]


def test_the_docs_show_the_choices_table():
    assert paper_objects.choices_markdown() in (ROOT / "docs" / "objects.md").read_text()


def _mujoco_mass_properties(parts, density=1000.0):
    """MuJoCo's compiler's mass, centroid and principal inertia of a body made of ``parts``."""
    geoms = []
    for p in parts:
        size = " ".join(f"{v:.9g}" for v in p.size)
        pos = " ".join(f"{v:.9g}" for v in p.pos)
        quat = " ".join(f"{v:.9g}" for v in p.quat)
        geoms.append(f'<geom type="{p.kind}" size="{size}" pos="{pos}" quat="{quat}"/>')
    xml = f"""<mujoco><compiler inertiafromgeom="true"/><default><geom density="{density}"/>
      </default><worldbody><body><freejoint/>{"".join(geoms)}</body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    return m.body_mass[1], m.body_ipos[1], np.sort(m.body_inertia[1])


def test_compound_mass_properties_match_mujocos():
    # four parts apart from each other (MuJoCo sums its geoms; overlaps would count twice)
    parts = (
        Part.box(0.06, 0.04, 0.02, at=(0.0, 0.0, 0.01), yaw=0.4),
        Part.cylinder(0.03, 0.05, at=(0.08, 0.0, 0.025)),
        Part.capsule(0.02, (-0.06, 0.02, 0.02), (-0.06, 0.06, 0.05)),
        Part.sphere(0.03, at=(0.0, 0.07, 0.015)),
    )
    spec = ObjectSpec.compound(parts, mass=0.3, name="four parts")
    mass, centroid, inertia = _mujoco_mass_properties(parts)
    volume = mass / 1000.0
    spec_volume = spec._mass_properties.volume
    assert spec_volume == pytest.approx(volume, rel=0.02)
    # the spec's frame is the centroid: its parts moved by minus MuJoCo's centroid
    np.testing.assert_allclose(
        np.asarray(spec.parts[0].pos) - np.asarray(parts[0].pos), -centroid, atol=5e-4
    )
    np.testing.assert_allclose(np.sort(spec.inertia()), inertia * 0.3 / mass, rtol=0.03)
    lo = min(p.pos[2] - p.half_extent()[2] for p in spec.parts)
    assert spec.rest_height == pytest.approx(-lo)


def test_a_single_part_compound_is_its_primitive():
    box = ObjectSpec.box(0.07, 0.05, 0.11, mass=0.2)
    one = ObjectSpec.compound([Part.box(0.07, 0.05, 0.11, at=(1.0, 2.0, 3.0))], mass=0.2)
    np.testing.assert_allclose(one.covariance(0.3), box.covariance(0.3), rtol=0.02, atol=1e-7)
    np.testing.assert_allclose(np.sort(one.inertia()), np.sort(box.inertia()), rtol=0.02)
    assert one.rest_height == pytest.approx(0.055) and one.size_m == pytest.approx(box.size_m)
    assert one.radius == pytest.approx(box.radius, abs=1e-6)


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda: Part("cone", (0.1,)), "kind"),
        (lambda: Part.box(0.1, -0.1, 0.1), "size"),
        (lambda: Part.cylinder(0.05, 0.1, axis=(0, 0, 0)), "axis"),
        (lambda: Part.capsule(0.02, (0, 0, 0), (0, 0, 0)), "start != end"),
        (lambda: ObjectSpec.compound([], mass=0.1), "non-empty"),
        (lambda: ObjectSpec("x", "compound", (0.1, 0.1, 0.1), 0.1), "parts"),
    ],
)
def test_bad_parts_say_what_is_wrong(bad, match):
    with pytest.raises(ValueError, match=match):
        bad()


def test_the_slots_fit_the_objects():
    assert object_slots(stand_in_objects()) == PRIMITIVE_SLOTS
    assert object_slots(table_i_objects()) == COMPOUND_SLOTS
    many = ObjectSpec.compound([Part.sphere(0.02, at=(0.03 * k, 0, 0.01)) for k in range(3)], 0.1)
    assert object_slots([many]) == dataclasses.replace(COMPOUND_SLOTS, sphere=3)
    model = arm_hand_model(object_slots=ObjectSlots(box=1, cylinder=0))
    with pytest.raises(ValueError, match="do not fit"):
        sample_worlds(model, [table_i_objects()[0]], np.zeros(1, int), np.random.default_rng(0))


@pytest.fixture(scope="module")
def compound_worlds():
    model = arm_hand_model(object_slots=COMPOUND_SLOTS)
    specs = list(table_i_objects())
    worlds = sample_worlds(model, specs, np.arange(15), np.random.default_rng(2), WorldOptions())
    return model, specs, worlds


def test_the_paper_objects_rest_still_on_the_table(compound_worlds):
    """MuJoCo C, each world's model as sampled: one second after the start, every object is
    where it was put, upright (its base flat on the table)."""
    model, specs, worlds = compound_worlds
    for w, spec in enumerate(specs):
        start, end = rest(model, worlds, w)
        assert np.linalg.norm(end[:3] - start[:3]) < 3e-3, spec.name
        assert abs(np.dot(end[3:], start[3:])) > 0.999, spec.name


def _mesh_spec(tmp_path, seed=0):
    """An irregular convex solid: the hull of random points in a 6 x 5 x 10 cm box."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, (40, 3)) * [0.03, 0.025, 0.05]
    path = tmp_path / f"rock{seed}.stl"
    trimesh.convex.convex_hull(pts).export(path)
    return ObjectSpec.from_mesh(str(path), mass=0.2)


def _casts(model, worlds, seed=5):
    T_true, _ = camera.camera_poses(worlds.object_qpos.shape[0], np.random.default_rng(seed))
    g = camera.world_geometry(model, worlds)
    dist, gid = (np.asarray(a) for a in jax.jit(camera.cast_worlds)(g, T_true))
    for w in range(len(T_true)):
        yield w, dist[w], gid[w], *reference_cast(model, worlds, w, T_true[w]), g


def test_compound_casts_match_mujoco_c(compound_worlds):
    model, specs, worlds = compound_worlds
    for w, dist, gid, d_ref, g_ref, g in _casts(model, worlds):
        target = np.asarray(g.target_ids)
        # parts of one object may meet (then either id is the object's)
        same = (g_ref == gid) | (np.isin(g_ref, target) & np.isin(gid, target))
        assert np.mean(same) > 0.9995, specs[w].name
        hit = same & np.isfinite(d_ref)
        np.testing.assert_allclose(dist[hit], d_ref[hit], atol=5e-4, err_msg=specs[w].name)
        assert np.isin(g_ref, target).sum() > 50, specs[w].name  # the object is in view


def test_a_mesh_cast_matches_mujoco_c(tmp_path):
    spec = _mesh_spec(tmp_path)
    model = arm_hand_model(object_mesh=spec.mesh)
    worlds = sample_worlds(model, [spec], np.zeros(2, int), np.random.default_rng(0))
    for _, dist, gid, d_ref, g_ref, g in _casts(model, worlds):
        assert np.mean(g_ref == gid) > 0.9995
        hit = (g_ref == gid) & np.isfinite(d_ref)
        np.testing.assert_allclose(dist[hit], d_ref[hit], atol=5e-4)
        assert np.isin(g_ref, np.asarray(g.target_ids)).sum() > 80


def _visible_gaussian_errors(model, worlds, seed=1):
    """Per world: the perceived target's mean and principal spreads against those of the true
    visible surface (the noise-free cast's points on the target), metres; no calibration
    error, the plain Gaussians (no standing-object model, no view correction)."""
    opts = camera.CameraOptions(
        calibration_deg=(0.0, 0.0), support=False, view_correction=False, level=False
    )
    scene, found, extra = camera.perceive_worlds(
        model, worlds, jax.random.key(seed), np.random.default_rng(seed), opts
    )
    T = np.asarray(extra["T_true"])
    g = camera.world_geometry(model, worlds)
    dist, gid = (np.asarray(a) for a in camera.cast_worlds(g, T))
    rays = camera.tof.pixel_rays()
    out = []
    for w in range(len(T)):
        on = np.isin(gid[w], np.asarray(g.target_ids)) & np.isfinite(dist[w])
        pts = T[w, :3, 3] + (rays[on] @ T[w, :3, :3].T) * dist[w][on][:, None]
        mean_err = np.linalg.norm(np.asarray(scene.target.mean[w]) - pts.mean(0))
        spread = np.sqrt(np.linalg.eigvalsh(np.cov(pts.T)))
        spread_p = np.sqrt(np.linalg.eigvalsh(np.asarray(scene.target.cov[w], np.float64)))
        out.append((bool(found[w]), mean_err, np.max(np.abs(spread - spread_p))))
    return out


def test_compound_gaussians_lie_on_the_visible_surface(compound_worlds):
    model, specs, worlds = compound_worlds
    for spec, (found, mean_err, spread_err) in zip(
        specs, _visible_gaussian_errors(model, worlds), strict=True
    ):
        assert found, spec.name
        assert mean_err < 0.01 and spread_err < 0.01, (spec.name, mean_err, spread_err)


def test_a_mesh_gaussian_lies_on_the_visible_surface(tmp_path):
    spec = _mesh_spec(tmp_path, seed=3)
    model = arm_hand_model(object_mesh=spec.mesh)
    worlds = sample_worlds(model, [spec], np.zeros(3, int), np.random.default_rng(1))
    for found, mean_err, spread_err in _visible_gaussian_errors(model, worlds):
        assert found and mean_err < 0.01 and spread_err < 0.01, (mean_err, spread_err)


def test_different_meshes_share_one_program_and_collide_as_their_own_models(tmp_path):
    """Two different meshes in one batch: the shared mesh model's collision (each world's MJX
    model as the episode program builds it, ``Executor.world_model``, jitted) traces once, and
    each world collides as an MJX model compiled with its own mesh does: the same contacts.
    (The whole episode program of 24 meshes: ``benchmarks/meshes.py``.)"""
    from mujoco import mjx

    from sim.config import executor_for
    from sim.episode import EpisodeConfig

    specs = [_mesh_spec(tmp_path, seed) for seed in (4, 5)]
    ex = executor_for(specs, EpisodeConfig())
    worlds = sample_worlds(ex.model, specs, np.array([0, 1]), np.random.default_rng(0))

    def contacts(mx, q):
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=jax.numpy.asarray(q)))
            return mjx.collision(mx, d)._impl.contact.dist

    shared = jax.jit(lambda w, q: contacts(ex.world_model(w), q))
    for w, spec in enumerate(specs):
        one = jax.tree.map(lambda a, w=w: a[w], worlds)
        own = arm_hand_model(object_mesh=spec.mesh)
        q = np.zeros(own.nq, np.float32)
        adr = own.jnt_qposadr[own.joint("object").id]
        q[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
        q[adr : adr + 7] = np.asarray(one.object_qpos)
        q[adr + 2] -= 0.002  # 2 mm into the table: contacts
        q[adr + 3 : adr + 7] = [0.96, 0.1, 0.2, 0.1]  # tipped: its corners
        found = [np.asarray(shared(one, q)), np.asarray(contacts(mjx.put_model(own), q))]
        found = [np.sort(d[d < 0]) for d in found]
        assert len(found[0]) >= 1
        np.testing.assert_allclose(found[0], found[1], atol=2e-5)
    assert shared._cache_size() == 1  # the second mesh did not trace again
