import subprocess
import sys

import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.demo import kitchen_table, run_demo, table_scenes
from gaussgrasp.objects import KITCHEN_OBJECTS, find_object, solid_covariance

from .cache import subprocess_env


def test_solid_covariances_match_sampled_points():
    rng = np.random.default_rng(0)
    box = rng.uniform(-0.5, 0.5, (200_000, 3)) * np.array([0.06, 0.035, 0.2])
    np.testing.assert_allclose(
        solid_covariance("box", (0.06, 0.035, 0.2)), np.cov(box.T), rtol=1e-2, atol=2e-6
    )
    r = 0.04 * np.sqrt(rng.uniform(0, 1, 200_000))
    th = rng.uniform(0, 2 * np.pi, 200_000)
    cyl = np.c_[r * np.cos(th), r * np.sin(th), rng.uniform(-0.06, 0.06, 200_000)]
    np.testing.assert_allclose(
        solid_covariance("cylinder", (0.08, 0.08, 0.12)), np.cov(cyl.T), rtol=1e-2, atol=2e-6
    )
    with pytest.raises(ValueError, match="shape must be"):
        solid_covariance("sphere", (0.1, 0.1, 0.1))


def test_find_object_ignores_case_spaces_underscores():
    assert find_object("nivea_shower_gel").name == "Nivea shower gel"
    assert find_object("Iced Tea box") is find_object("icedteabox")
    with pytest.raises(ValueError, match="unknown object"):
        find_object("teapot")
    assert len(KITCHEN_OBJECTS) == 15


def test_demo_plans_every_object_and_saves_a_picture(tmp_path, capsys):
    path = run_demo(tmp_path, seed=1)
    out = capsys.readouterr().out
    assert path.exists() and path.stat().st_size > 20_000
    for obj in KITCHEN_OBJECTS:
        assert obj.name in out
    # the low objects get top grasps, and every grasp is feasible
    layout = kitchen_table(1)
    grasps = gg.plan_batch(gg.Scene.stack(table_scenes(layout)))
    assert np.all(np.asarray(grasps.feasible))
    for k, (obj, _, _) in enumerate(layout):
        if obj.height < 0.05:
            assert float(grasps.alpha[k]) == pytest.approx(np.pi / 2)


def test_cli_help():
    res = subprocess.run(
        [sys.executable, "-m", "gaussgrasp", "demo", "--help"], capture_output=True, text=True
    )
    assert res.returncode == 0 and "--out" in res.stdout and "--plan-only" in res.stdout
    res = subprocess.run(
        [sys.executable, "-m", "gaussgrasp", "viz", "--help"], capture_output=True, text=True
    )
    assert res.returncode == 0 and "--port" in res.stdout and "--cloud" in res.stdout


def test_sim_demo_grasps_each_object_of_the_clutter_and_saves_a_picture(
    tmp_path, capsys, free_port
):
    """The default demo (the closed loop on one cluttered table), with the short hold of the
    execution tests so that CI compiles less."""
    from sim.demo import DEFAULT_OBJECTS, run_sim_demo

    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        run_sim_demo(tmp_path, seed=-1)
    rows = run_sim_demo(
        tmp_path, seed=0, progress=False, max_attempts=3, attempt_time=4.5, hold_time=1.0
    )
    out = capsys.readouterr().out
    assert [r["name"] for r in rows] == list(DEFAULT_OBJECTS)
    for r in rows:
        # up to 2 rounds of the whole action (perception included), each of 1-3 attempts
        assert r["name"] in out and 1 <= r["rounds"] <= 2
        assert r["rounds"] <= r["attempts"] <= 3 * r["rounds"]
        assert r["success"] <= r["perceived"]
        assert r["rounds"] == 2 or r["success"]  # a failure is tried again
        # every re-plan within a round followed a felt collision
        assert r["collisions"] >= r["attempts"] - r["rounds"]
    png = tmp_path / "sim_demo.png"
    assert png.exists() and png.stat().st_size > 20_000 and str(png) in out
    # a rendered clip of each object's last round (MuJoCo's offscreen renderer, EGL): the arm
    # moves in it, so its first and last frames differ
    from PIL import Image, ImageChops

    for r in rows:
        assert r["clip"] is not None and str(r["clip"]) in out, r["name"]
        with Image.open(r["clip"]) as im:
            assert im.format == "GIF" and im.size == (320, 240) and im.n_frames >= 10
            first = im.convert("RGB")
            im.seek(im.n_frames - 1)
            assert ImageChops.difference(first, im.convert("RGB")).getbbox() is not None
    # the camera's frame, for gaussgrasp viz --cloud: the viewer finds the four objects in it
    from gaussgrasp.viz import GraspViewer

    v = GraspViewer(tmp_path / "sim_demo_frame.npy", port=free_port())
    try:
        assert v.error is None and v.perception.num_objects == len(DEFAULT_OBJECTS)
    finally:
        v.server.stop()


@pytest.mark.skipif(
    not __import__("tests.realdata", fromlist=["REAL"]).REAL.is_dir(), reason="no real data"
)
def test_cli_demo_on_a_real_cloud(tmp_path):
    from tests.realdata import REAL

    cloud = REAL / "pcl" / "table_scene_mug_stereo_textured.pcd"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "gaussgrasp",
            "demo",
            "--cloud",
            str(cloud),
            "--crop-depth",
            "1.5",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        env=subprocess_env(),
    )
    assert res.returncode == 0, res.stderr
    assert "object 1" in res.stdout
    assert (tmp_path / "demo_table_scene_mug_stereo_textured.png").stat().st_size > 20_000
    bad = subprocess.run(
        [sys.executable, "-m", "gaussgrasp", "demo", "--cloud", str(tmp_path / "none.pcd")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no point cloud file" in bad.stderr


def test_compilation_cache_follows_the_environment(tmp_path, capsys):
    """The CLI's persistent compilation cache: JAX's own variable first, then GAUSSGRASP_CACHE
    (off turns it off), then the XDG cache folder; a folder that cannot be made turns it off
    with a warning instead of failing the demo."""
    import jax

    from gaussgrasp.cli import compilation_cache

    saved = (
        jax.config.jax_compilation_cache_dir,
        jax.config.jax_persistent_cache_min_compile_time_secs,
    )
    try:
        jax_dir = tmp_path / "jaxdir"
        got = compilation_cache(
            {"JAX_COMPILATION_CACHE_DIR": str(jax_dir), "GAUSSGRASP_CACHE": "x"}
        )
        assert got == jax_dir and jax.config.jax_compilation_cache_dir == str(jax_dir)

        mine = tmp_path / "mine"
        assert compilation_cache({"GAUSSGRASP_CACHE": str(mine)}) == mine
        assert mine.is_dir() and jax.config.jax_compilation_cache_dir == str(mine)
        assert jax.config.jax_persistent_cache_min_compile_time_secs == 1.0

        xdg = tmp_path / "xdg"
        assert compilation_cache({"XDG_CACHE_HOME": str(xdg)}) == xdg / "gaussgrasp" / "jax"
        assert (xdg / "gaussgrasp" / "jax").is_dir()

        before = jax.config.jax_compilation_cache_dir
        for off in ("off", "0", "None", "", " false "):
            assert compilation_cache({"GAUSSGRASP_CACHE": off}) is None
        assert jax.config.jax_compilation_cache_dir == before

        blocker = tmp_path / "a_file"
        blocker.write_text("not a folder")
        assert compilation_cache({"GAUSSGRASP_CACHE": str(blocker / "jax")}) is None
        assert "no compilation cache" in capsys.readouterr().err
        assert jax.config.jax_compilation_cache_dir == before
    finally:
        jax.config.update("jax_compilation_cache_dir", saved[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", saved[1])


# the 10 g cup: the pinch knocks it over or flings it off (issue 35's notes)
_NOT_YET_LIFTED = {"Paper cup"}


def test_every_paper_object_is_lifted_knowing_it_exactly():
    """Each of Table I's 15 objects, two worlds each, no obstacles, the exact Gaussian (the
    demo's program: after it in this file, nothing compiles again): each is lifted in at least
    one of its worlds, but the paper cup, which is not yet; mostly at the first attempt."""
    import sim
    from sim.episode import EpisodeConfig
    from sim.world import WorldOptions

    episode = EpisodeConfig(record=True, max_attempts=3, attempt_time=4.5, hold_time=1.0)
    world = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    res = sim.run_trials("table1", 2, seed=0, config=sim.TrialConfig(world=world, episode=episode))
    lifted = {name: False for name in res.object}
    for name, ok in zip(res.object, res.success, strict=True):
        lifted[name] |= bool(ok)
    assert {name for name, ok in lifted.items() if not ok} == _NOT_YET_LIFTED, res.failure_reasons()
    # the exact Gaussian seldom misleads the first attempt (a box's corners are not in it: a
    # finger may graze one and re-plan), and a lifted object is 10 cm up after the hold (a
    # heavy can slides down in the hand a little)
    assert np.mean(res.attempts == 1) >= 0.8, res.attempts
    assert np.all(res.final_height[res.success] > 0.07), res.final_height[res.success]
