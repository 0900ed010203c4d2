"""Every input a clear answer: the reproducers of a seeded fuzz of the public API (values that
overflow float32, a driver's FLT_MAX pixel, unbounded sizes, wrong types, silently accepted
input), each a ``TypeError`` / ``ValueError`` that names the argument or a finite result; and a
property-based sweep (hypothesis) that any scene, hand and option either plans to a finite grasp
or is refused with one of those errors. The error list is docs/errors.md."""

import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gaussgrasp as gg
from gaussgrasp.frames import MAX_RANGE

BOX = np.diag([0.03, 0.02, 0.05]) ** 2
TM = [0.5, 0.0, 0.1]
OM = [[0.62, 0.0, 0.06]]
OC = [np.diag([0.03, 0.03, 0.06]) ** 2]


def _scene(**kw):
    return gg.Scene.create(TM, BOX, OM, OC, **kw)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: gg.Scene.create([1e39, 0, 0], BOX, OM, OC), "target_mean must lie within"),
        (lambda: gg.Scene.create(TM, BOX, OM, OC, table_z=1e39), "table_z must lie within"),
        (lambda: gg.Scene.create(TM, BOX * 1e39, OM, OC), "target_cov must lie within"),
        (lambda: gg.Scene.create(TM, BOX, [[1e37, 0, 0]], OC), "obstacle_means must lie within"),
        (lambda: _scene(min_std=float("nan")), "min_std must be a positive number"),
        (lambda: _scene(min_std=float("inf")), "min_std must be a positive number"),
        (lambda: _scene(min_std=1e20), "min_std must be a positive number"),
        (lambda: _scene(max_obstacles=10**9), "max_obstacles must be an integer from 1 to 4096"),
        (
            lambda: gg.HandModel.create(
                palm_width=1e39, finger_length=0.1, finger_spread=0.04, tip_opening=0.13
            ),
            "palm_width must be a positive number",
        ),
        (
            lambda: gg.HandModel.create(
                palm_width=1e37, finger_length=0.1, finger_spread=0.04, tip_opening=0.13
            ),
            "at most 10",
        ),
        (lambda: gg.plan(_scene(), delta_charge=1e38), "delta_charge must be at most 1e\\+09"),
        (lambda: gg.grasp_cost(_scene(), 0.0, 0.0, 3e38), "delta must lie within"),
        (lambda: gg.plan(_scene(), num_candidates=10**9), "num_candidates must be an integer"),
        (lambda: gg.plan_batch(_empty_batch()), "plan_batch needs at least one scene"),
    ],
)
def test_values_past_float32_or_any_sensible_size_are_refused_by_name(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _empty_batch():
    s = gg.Scene.stack([_scene()])
    return jax.tree.map(lambda x: x[:0], s)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: _scene(max_obstacles=2.5), "max_obstacles must be an integer"),
        (lambda: _scene(max_obstacles="16"), "max_obstacles must be an integer"),
        (lambda: _scene(min_std="a"), "min_std must be a number"),
        (lambda: gg.Scene.create(None, BOX), "target_mean must be an array of numbers; got None"),
        (lambda: gg.Scene.create(np.array(TM) + 1j, BOX), "target_mean must hold real numbers"),
        (lambda: gg.Scene.stack([None, None]), "item 0 is a NoneType, not a Scene"),
        (lambda: gg.Scene.stack(_scene()), "takes a list or tuple of Scenes; got Scene"),
        (lambda: gg.Scene.stack(s for s in [_scene()]), "takes a list or tuple of Scenes"),
        (lambda: gg.plan(_scene(), hand="default"), "hand must be a gaussgrasp.HandModel"),
        (lambda: gg.plan(_scene(), foo=1), "unknown option\\(s\\) \\['foo'\\]"),
        (
            lambda: gg.HandModel.create(
                palm_width="0.08", finger_length=0.1, finger_spread=0.04, tip_opening=0.13
            ),
            "palm_width must be a number",
        ),
        (
            lambda: gg.HandModel.create(
                palm_width=None, finger_length=0.1, finger_spread=0.04, tip_opening=0.13
            ),
            "palm_width must be a number",
        ),
        (
            lambda: gg.HandModel.create(
                palm_width=np.array([0.08, 0.1]),
                finger_length=0.1,
                finger_spread=0.04,
                tip_opening=0.13,
            ),
            "palm_width must be a number",
        ),
        (lambda: gg.load_cloud(None), "takes a file path"),
        (lambda: gg.load_cloud(3), "takes a file path"),
        (lambda: gg.load_cloud(b"scene.pcd"), "takes a file path"),
        (lambda: gg.load_cloud(np.zeros((4, 3))), "takes a file path"),
        (lambda: gg.perceive(np.zeros((10, 3)), max_objects=2.5), "max_objects must be an integer"),
        (lambda: gg.perceive_frames(np.zeros((1, 8, 8, 3)), key=0), "key must be a JAX PRNG key"),
        (
            lambda: gg.perceive_frames(np.zeros((1, 8, 8, 3)), split_touching="yes"),
            "split_touching must be True or False",
        ),
    ],
)
def test_wrong_types_are_a_type_error_that_names_the_argument(make, match):
    with pytest.raises(TypeError, match=match):
        make()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(seed=2**70), "seed must be an integer from 0"),
        (dict(num_hypotheses=-1), "num_hypotheses must be an integer from 1"),
        (dict(plane_threshold=float("nan")), "plane_threshold must be a finite number"),
        (dict(cluster_tolerance=-1.0), "cluster_tolerance must be a finite number"),
        (dict(min_height=0.5, max_height=0.1), "max_height .* must be above min_height"),
        (dict(min_points=0), "min_points must be an integer from 1"),
    ],
)
def test_perceive_options_are_checked_before_anything_runs(kw, match):
    with pytest.raises(ValueError, match=match):
        gg.perceive(np.zeros((10, 3)), **kw)


def test_frame_keys_one_per_frame_or_one_to_split():
    """``perceive_frames``' key: one key (split per frame) or exactly one per frame; a batch of
    another length is named before anything runs."""
    frames = np.zeros((3, 8, 8, 3))
    for bad in (jax.random.split(jax.random.key(0), 2), jax.random.split(jax.random.PRNGKey(0), 4)):
        with pytest.raises(ValueError, match=r"key must be one PRNG key or one per frame \(3\)"):
            gg.perceive_frames(frames, key=bad)


def _table_frame(h=60, w=80):
    """An organized frame in its camera frame: a table 1 m ahead, a box 8 cm proud of it."""
    v, u = np.mgrid[0:h, 0:w]
    pts = np.stack([(u - w / 2) * 0.01, (v - h / 2) * 0.01, np.ones((h, w))], -1)
    pts[20:35, 30:45, 2] = 0.92
    return pts.astype(np.float32)


def test_one_flt_max_pixel_does_not_poison_perceive_frames():
    """A driver's FLT_MAX "no return" marker in one pixel is an invalid pixel, as NaN is: the
    box's Gaussian is the one of the frame with that pixel NaN (it was NaN: the marker's square
    overflows float32)."""
    kw = dict(min_points=50, min_plane_points=500)
    ref = _table_frame()
    ref[0, 0] = np.nan
    want = gg.perceive_frames(ref, **kw)
    for bad in (np.finfo(np.float32).max, 2e19, -3e20, MAX_RANGE * 2):
        frame = _table_frame()
        frame[0, 0] = bad
        got = gg.perceive_frames(frame, **kw)
        assert int(got.object_mask.sum()) == 1 == int(want.object_mask.sum())
        np.testing.assert_array_equal(np.asarray(got.cov), np.asarray(want.cov))
        np.testing.assert_array_equal(np.asarray(got.mean), np.asarray(want.mean))
        assert int(got.labels[0, 0]) == -1


@pytest.mark.parametrize(
    "frames, kw, match",
    [
        (np.zeros((1, 0, 0, 3)), {}, "at least one frame of at least one pixel"),
        (np.ones((1, 1, 1, 3)), {}, "max_objects \\(16\\) must be at most the frame's pixel"),
        (np.zeros((1, 8, 8, 3)), dict(min_points=2**40), "min_points must be an integer"),
        (np.zeros((1, 8, 8, 3)), dict(min_points=-5), "min_points must be an integer"),
        (np.zeros((1, 8, 8, 3)), dict(cluster_tolerance=float("nan")), "cluster_tolerance"),
        (np.zeros((1, 8, 8, 3)), dict(crease_angle_deg=0.0), "crease_angle_deg must lie in"),
        (np.zeros((1, 8, 8, 3)), dict(min_fragment_fraction=2.0), "min_fragment_fraction"),
    ],
)
def test_perceive_frames_refuses_what_it_cannot_use(frames, kw, match):
    with pytest.raises(ValueError, match=match):
        gg.perceive_frames(frames, **kw)


def test_files_that_lie_about_their_contents_are_refused(tmp_path: Path):
    """Finite float64 values beyond float32 (they became inf); an ASCII PCD cut short, and one
    whose header claims a billion points: each a CloudError that names the file."""
    big = tmp_path / "big.npy"
    np.save(big, np.full((10, 3), 1e300))
    with pytest.raises(gg.CloudError, match="big.npy: coordinates up to 1e\\+300 do not fit"):
        gg.load_cloud(big)
    header = (
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
    )
    rows = "".join(f"{i * 0.01} 0 1\n" for i in range(5))
    for name, n in (("cut.pcd", 10), ("claims.pcd", 10**9)):
        path = tmp_path / name
        path.write_text(header.format(n=n) + rows)
        with pytest.raises(gg.CloudError, match=name):
            gg.load_cloud(path)
    whole = tmp_path / "whole.pcd"
    whole.write_text(header.format(n=5) + rows)
    assert gg.load_cloud(whole).shape == (5, 3)


def test_object_specs_name_a_wrong_argument(tmp_path: Path):
    import sim

    with pytest.raises(TypeError, match="width must be a number"):
        sim.ObjectSpec.box(None, 0.05, 0.1, 0.2)
    with pytest.raises(TypeError, match="mass must be a number"):
        sim.ObjectSpec.cylinder(0.06, 0.1, "heavy")
    mesh = tmp_path / "tetra.obj"
    mesh.write_text(
        "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    with pytest.raises(TypeError, match="scale must be a number"):
        sim.ObjectSpec.from_mesh(str(mesh), 0.2, scale="2")
    spec = sim.ObjectSpec.from_mesh(str(mesh), 0.2, scale=2.0)
    np.testing.assert_allclose(spec.size_m, (0.1, 0.1, 0.1))
    nan = tmp_path / "nan.obj"
    nan.write_text(mesh.read_text().replace("v 0 0 0.05", "v 0 0 nan"))
    with pytest.raises(ValueError, match="nan.obj'?: 1 of its 4 vertices are NaN or inf"):
        sim.ObjectSpec.from_mesh(str(nan), 0.2)


def test_a_grasp_cost_sweep_of_4m_candidates_stays_under_2_gb():
    """``grasp_cost`` over a 2000 x 2000 beta x delta grid (4M candidates) runs in chunks
    (``gaussgrasp.plan.COST_CHUNK``): the process's peak resident memory stays under 2 GB (it
    went past 16 GiB; with the default 16 obstacle slots it peaks at 583 MB and takes 42 s on the
    2-core CPU, with one slot, here, 445 MB and 6 s). In a subprocess, so that its peak is its own; the cost of a few
    candidates is the unchunked call's (to float32 rounding: a chunk compiles apart)."""
    code = (
        "import numpy as np, gaussgrasp as gg\n"
        "BOX = np.diag([0.03, 0.02, 0.05]) ** 2\n"
        "s = gg.Scene.create([0.5, 0, 0.1], BOX, [[0.62, 0, 0.06]], "
        "[np.diag([0.03, 0.03, 0.06]) ** 2], max_obstacles=1)\n"
        "b = np.linspace(-1.5, 1.5, 2000)[:, None]; d = np.linspace(0.02, 0.25, 2000)\n"
        "c = np.asarray(gg.grasp_cost(s, 0.0, b, d))\n"
        "few = np.asarray(gg.grasp_cost(s, 0.0, b[::400], d[::400]))\n"
        "assert c.shape == (2000, 2000)\n"
        "np.testing.assert_allclose(c[::400, ::400], few, rtol=1e-5)\n"
        # the peak of this process's own address space (ru_maxrss would carry over the peak of
        # the pytest worker it was forked from, which passes 2 GB after the planner's tests)
        "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    peak_kb = int(r.stdout.strip().splitlines()[-1])
    assert peak_kb < 2 * 1024 * 1024, f"peak {peak_kb / 1024:.0f} MB"


_NUM = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, 1e-9, 0.01, 0.3, 1e4, 1e5, 1e19, 1e38, 1e39, -1e39]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mean=st.lists(_NUM, min_size=3, max_size=3),
    stds=st.lists(st.floats(1e-6, 1e4), min_size=3, max_size=3),
    obstacle=st.lists(_NUM, min_size=3, max_size=3),
    table_z=_NUM,
    charge=st.sampled_from([0.0, 600.0, 1e9, 1e12, 1e38, -1.0, float("nan")]),
)
def test_any_scene_plans_to_a_finite_grasp_or_is_refused_by_name(
    mean, stds, obstacle, table_z, charge
):
    """Hypothesis: scenes of any numbers (NaN, inf, 1e39, tiny and huge covariances) and any
    delta charge either plan to a grasp whose numbers are finite (its cost may be inf only where
    it says infeasible) or are refused by ``Scene.create`` / ``plan`` with a ValueError."""
    try:
        scene = gg.Scene.create(mean, np.diag(np.square(stds)), [obstacle], OC, table_z)
        grasp = gg.plan(scene, num_candidates=2000, delta_charge=charge)
    except ValueError:
        return
    g = jax.device_get(grasp)
    for name in ("alpha", "beta", "delta", "position", "rotation", "finger_points"):
        assert np.all(np.isfinite(getattr(g, name))), (name, getattr(g, name))
    assert not np.isnan(g.cost) and not np.isnan(g.collision_cost)
    assert np.isfinite(g.cost) or not bool(g.feasible), (g.cost, g.feasible)


@settings(max_examples=40, deadline=None)
@given(
    dims=st.lists(st.one_of(_NUM, st.sampled_from(["0.08", None, (0.1,)])), min_size=4, max_size=4)
)
def test_any_hand_is_built_finite_or_refused_by_name(dims):
    """Hypothesis: ``HandModel.create`` of any four values gives finite points or a TypeError /
    ValueError naming the hand dimension."""
    names = ("palm_width", "finger_length", "finger_spread", "tip_opening")
    try:
        hand = gg.HandModel.create(**dict(zip(names, dims, strict=True)))
    except (TypeError, ValueError) as e:
        assert "hand " in str(e), e
        return
    assert np.all(np.isfinite(np.asarray(hand.points)))


def _box_surfaces(rng, n_per, centres, size=(0.06, 0.05, 0.12)):
    """Points on the surfaces of boxes standing at ``centres`` (x, y), z up from 0."""
    w, d, h = size
    out = []
    for cx, cy in centres:
        u = rng.uniform(size=(n_per, 3)) * [w, d, h] + [cx - w / 2, cy - d / 2, 0.0]
        face = rng.integers(0, 3, n_per)
        for ax, lo, hi in ((0, cx - w / 2, cx + w / 2), (1, cy - d / 2, cy + d / 2), (2, 0.0, h)):
            sel = face == ax
            u[sel, ax] = np.where(rng.uniform(size=sel.sum()) < 0.5, lo, hi)
        out.append(u)
    return np.concatenate(out)


def test_a_dense_cloud_is_clustered_on_voxels_as_the_exact_graph_parts_it(monkeypatch):
    """Where the radius graph would hold more than ``MAX_PAIRS`` pairs, ``radius_components``
    joins voxels instead of points: on boxes standing 5 cm apart (more than 2.7 tolerances) the
    partition is the exact graph's, label for label."""
    from gaussgrasp import clusters

    rng = np.random.default_rng(0)
    pts = _box_surfaces(rng, 4000, [(0.0, 0.0), (0.11, 0.0), (0.0, 0.10)])
    exact = clusters.radius_components(pts, 0.015)
    assert len(np.unique(exact)) == 3
    monkeypatch.setattr(clusters, "MAX_PAIRS", 1000)
    voxel = clusters.radius_components(pts, 0.015)
    np.testing.assert_array_equal(voxel, exact)


def test_perceive_of_20m_points_stays_under_4_gb():
    """A 1.2 x 0.9 m table and 20 boxes, 20M points, ``up=+z``: all 20 found, the process's
    peak resident memory under 4 GB (in a subprocess; it went past 16 GiB)."""
    code = (
        "import resource, sys, numpy as np, gaussgrasp as gg\n"
        "sys.path.insert(0, '.')\n"
        "from tests.test_inputs import _box_surfaces\n"
        "rng = np.random.default_rng(0); n = 10_000_000\n"
        "table = np.c_[rng.uniform(-0.6, 0.6, n), rng.uniform(-0.45, 0.45, n), "
        "rng.normal(0, 0.002, n)].astype(np.float32)\n"
        "centres = [(-0.5 + 0.25 * (k % 5), -0.35 + 0.23 * (k // 5)) for k in range(20)]\n"
        "boxes = _box_surfaces(rng, n // 20, centres).astype(np.float32)\n"
        "pts = np.concatenate([table, boxes]); del table, boxes\n"
        "res = gg.perceive(pts, up=[0, 0, 1])\n"
        "print(res.num_objects, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stderr[-2000:]
    found, peak_kb = (int(v) for v in r.stdout.split()[-2:])
    assert found == 20
    assert peak_kb < 4 * 1024 * 1024, f"peak {peak_kb / 1024:.0f} MB"


def test_the_backend_switch_refuses_what_it_cannot_run():
    """``impl`` names MJX's backend: a wrong name, Warp one world at a time, and (where
    warp-lang is absent, as in CI) Warp at all are refused by name, before anything compiles."""
    import importlib.util

    import sim
    from sim.episode import Executor
    from sim.models import arm_hand_model

    with pytest.raises(ValueError, match="impl must be 'jax' or 'warp'"):
        sim.TrialConfig(impl="cuda")
    with pytest.raises(ValueError, match="vectorize='map'"):
        sim.TrialConfig(impl="warp", vectorize="map")
    model = arm_hand_model()
    with pytest.raises(ValueError, match="impl must be 'jax' or 'warp'"):
        Executor(model, impl="torch")
    with pytest.raises(ValueError, match="one vmapped batch"):
        Executor(model, vectorize="map", impl="warp")
    if importlib.util.find_spec("warp") is None:
        with pytest.raises(ModuleNotFoundError, match=r"gaussgrasp\[warp\]"):
            Executor(model, impl="warp")


@pytest.mark.parametrize("name", ["attempt_time", "close_time", "lift_time", "hold_time"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_an_episode_stage_without_a_positive_duration_is_refused_by_name(name, value):
    """``EpisodeConfig``'s stage durations (``clutter_removal.py --hold-time``): zero, negative,
    NaN or infinite seconds are refused, naming the field, before anything is built."""
    from sim.episode import EpisodeConfig

    with pytest.raises(ValueError, match=f"{name} must be a positive number of seconds"):
        EpisodeConfig(**{name: value})
    assert getattr(EpisodeConfig(**{name: 0.5}), name) == 0.5


def test_a_gripper_that_cannot_be_built_is_refused_by_name():
    """``EpisodeConfig.gripper`` / ``jaw`` and ``ParallelJawDims``: a wrong name or dimension is
    refused before any model is built; a model without the config's gripper is named."""
    import sim
    from sim.episode import EpisodeConfig, Executor
    from sim.grippers import ParallelJawDims
    from sim.models import arm_hand_model

    with pytest.raises(ValueError, match="gripper must be 'pinch3' or 'parallel'"):
        EpisodeConfig(gripper="robotiq")
    with pytest.raises(TypeError, match="jaw must be a sim.grippers.ParallelJawDims"):
        EpisodeConfig(gripper="parallel", jaw=0.08)
    with pytest.raises(ValueError, match="ParallelJawDims.opening must be a positive number"):
        ParallelJawDims(opening=-0.08)
    with pytest.raises(ValueError, match="ParallelJawDims.finger_depth"):
        ParallelJawDims(finger_depth=float("nan"))
    with pytest.raises(ValueError, match="pad_width .* must be at least its jaw_thickness"):
        ParallelJawDims(pad_width=0.005)
    with pytest.raises(ValueError, match="charge_scale must be positive or None"):
        ParallelJawDims(charge_scale=0.0)
    with pytest.raises(ValueError, match="has no joints .* of the config's gripper 'parallel'"):
        Executor(arm_hand_model(), sim.EpisodeConfig(gripper="parallel"))
