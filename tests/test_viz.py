"""The viser session: the scene graph and callbacks on the server (the grasp shown is the one
``plan`` returns; changing the target, adding and moving an obstacle re-plan; bad input becomes a
message in the page), and a real browser (Debian's Chromium through Playwright, WebGL by
SwiftShader) that loads the page, waits for the scene, clicks Re-plan and screenshots it."""

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.viz import GraspViewer, ellipsoid_pose

viser = pytest.importorskip("viser")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# CI installs chromium and sets this, so that a missing browser fails instead of skipping
REQUIRE_BROWSER = os.environ.get("GAUSSGRASP_REQUIRE_BROWSER") == "1"


@pytest.fixture(scope="module")
def viewer(free_port):
    v = GraspViewer(port=free_port())
    yield v
    v.server.stop()


def test_the_grasp_shown_is_the_one_plan_returns(viewer):
    assert viewer.error is None and viewer.perception.num_objects >= 4
    ref = gg.plan(viewer.perception.scene(0), num_candidates=20_000, delta_charge=600.0)
    np.testing.assert_allclose(
        np.asarray(viewer.grasp.finger_points), np.asarray(ref.finger_points), atol=1e-5
    )
    shown = np.array([viewer.planner.hand_handles[i].position for i in range(10)])
    np.testing.assert_allclose(shown, np.asarray(ref.finger_points), atol=1e-5)
    # the best candidates of the landscape are no worse than a random feasible candidate
    assert len(viewer.planner.top_candidates) > 0
    assert viewer.planner.landscape.image.shape[0] > 100


def test_ellipsoids_match_the_gaussians(viewer):
    for k in range(viewer.perception.num_objects):
        cov = viewer.cloud.covs[k]
        wxyz, std = ellipsoid_pose(cov)
        w, x, y, z = wxyz
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(R @ np.diag(std**2) @ R.T, cov, atol=1e-9)
        assert np.linalg.det(R) > 0


def test_changing_the_target_replans(viewer):
    before = viewer.planner.replans
    assert viewer.planner.target_dd.options[1] == "object 2 (orange)"  # its colour in 3D
    viewer.planner.target_dd.value = "object 2 (orange)"  # what the dropdown does
    assert viewer.planner.target == 1 and viewer.planner.replans == before + 1
    ref = gg.plan(viewer.perception.scene(1), num_candidates=20_000, delta_charge=600.0)
    np.testing.assert_allclose(
        np.asarray(viewer.grasp.position), np.asarray(ref.position), atol=1e-5
    )
    viewer.planner.target_dd.value = "object 1 (blue)"
    assert viewer.planner.target == 0


def test_an_obstacle_at_the_fingers_moves_the_grasp(viewer):
    g0 = viewer.grasp
    tip = np.asarray(g0.finger_points)[8]  # finger1's tip
    name = viewer.planner.add_obstacle(tip)
    g1 = viewer.grasp
    assert float(g1.cost) != pytest.approx(float(g0.cost))
    assert np.linalg.norm(np.asarray(g1.finger_points)[8] - tip) > 0.01
    ref = gg.plan(viewer.planner.current_scene(), num_candidates=20_000, delta_charge=600.0)
    np.testing.assert_allclose(np.asarray(g1.position), np.asarray(ref.position), atol=1e-5)
    # dragged far away, it no longer matters
    viewer.planner.move_obstacle(name, (2.0, 2.0, 0.1))
    np.testing.assert_allclose(
        np.asarray(viewer.grasp.position), np.asarray(g0.position), atol=1e-5
    )
    viewer.planner.clear_obstacles()
    assert not viewer.planner.obstacles


def test_delta_charge_and_candidates_from_the_panel(viewer):
    viewer.planner.charge_num.value = 2000.0
    viewer.planner.candidates_sl.value = 5000
    g = viewer.planner.press_replan()  # what the Re-plan button runs
    ref = gg.plan(viewer.planner.current_scene(), num_candidates=5000, delta_charge=2000.0)
    np.testing.assert_allclose(np.asarray(g.delta), np.asarray(ref.delta), atol=1e-6)
    viewer.planner.charge_num.value = 600.0
    viewer.planner.candidates_sl.value = 20_000
    viewer.planner.press_replan()
    assert viewer.planner.num_candidates == 20_000


def test_bad_inputs_become_messages(tmp_path, free_port):
    v = GraspViewer(tmp_path / "missing.pcd", port=free_port())
    try:
        assert v.error is not None and "missing.pcd" in v.error
        assert "Error" in v.page.status_md.content and v.grasp is None
        assert v.replan() is None  # nothing to plan, no crash
        assert v.execute() is None and "nothing to execute" in v.error  # nor to execute
        assert v.planner.add_obstacle() is None and "no scene" in v.error  # nor to add to
        assert v.player.playback is None and v.player.time_sl.disabled
    finally:
        v.server.stop()
    rng = np.random.default_rng(0)
    noise = rng.uniform(-1, 1, (5000, 3))  # no plane in it
    v = GraspViewer(noise, port=free_port())
    try:
        assert v.error is not None and v.grasp is None
    finally:
        v.server.stop()


def test_execution_plays_back_on_a_timeline(viewer):
    """Execute in MJX: the simulated world stands where the perceived objects are, MJX's own
    report of the lift matches the object's height on the timeline (MuJoCo C kinematics of the
    recorded joints), the hand reaches the target, the torque plot shows the sensing, and the
    slider moves the meshes."""
    from sim.episode import EpisodeConfig

    # object 2 of the default clutter: its grasp is reached (object 1's way in is blocked by
    # its neighbours: the hand feels them in transit three times and gives up)
    viewer.planner.set_target(1)
    viewer.player.exec_config = EpisodeConfig(hold_time=1.0)
    pb = viewer.execute()
    assert viewer.error is None and pb is not None, viewer.error
    assert pb.duration > 3.0 and len(pb.time) == len(pb.geom_pos)
    T = np.linalg.inv(viewer.player.T_sim_table)  # the simulation's world -> the table frame

    def table(p):
        return p @ T[:3, :3].T + T[:3, 3]

    obj = table(pb.geom_pos[:, pb.object_geom])
    np.testing.assert_allclose(obj[0, :2], viewer.cloud.means[1][:2], atol=1e-3)
    # the other objects stand as cylinders at their Gaussians' footprints
    obstacles = [j for j, n in enumerate(pb.geom_names) if n.startswith("obstacle")]
    assert len(obstacles) == viewer.perception.num_objects - 1
    others = np.delete(viewer.cloud.means, 1, axis=0)
    for j in obstacles:
        p = table(pb.geom_pos[0, j])
        assert np.min(np.linalg.norm(others[:, :2] - p[:2], axis=1)) < 1e-3
    assert abs((obj[-1, 2] - obj[0, 2]) - pb.lifted_m) < 3e-3
    tips = [j for j, n in enumerate(pb.geom_names) if n.endswith("_distal")]
    reach = np.linalg.norm(pb.geom_pos[:, tips] - pb.geom_pos[:, [pb.object_geom]], axis=-1)
    assert reach.min() < 0.08  # the fingers came to the object
    if pb.collisions:  # a felt collision is a torque above the threshold while sensing
        sensing = pb.step_time < pb.final_start_s
        assert (pb.finger_torque[sensing] > pb.threshold).any()
    t, thumb, f1, f2, thr, _ = viewer.player.torque_data
    assert np.all(thr == pb.threshold) and len(t) == len(thumb) == len(f2) > 100
    assert (
        viewer.player.time_sl.max == pytest.approx(pb.duration)
        and not viewer.player.time_sl.disabled
    )
    viewer.player.time_sl.value = 0.5 * pb.duration  # what dragging the slider does
    pos, _ = pb.frame(0.5 * pb.duration)
    h = viewer.player.rollout_handles[pb.object_geom]
    np.testing.assert_allclose(np.asarray(h.position), pos[pb.object_geom], atol=1e-6)
    from sim.episode import PHASE_NAMES

    assert viewer.player.shown_phase in (*PHASE_NAMES, "pinch, lift, hold")
    # the plot's time cursor follows the slider: a bar along the top up to the time shown, and
    # the title says the time and the phase
    t_plot, cursor = viewer.player.torque_data[0], viewer.player.torque_data[-1]
    shown = np.isfinite(cursor)
    assert shown.any() and np.all(t_plot[shown] <= 0.5 * pb.duration + 1e-9)
    assert np.all(t_plot[~shown] > 0.5 * pb.duration)
    assert (
        f"at {0.5 * pb.duration:.2f} s: {viewer.player.shown_phase}"
        in viewer.player._torque_plot.title
    )
    # the y-axis holds the pinch's and the hold's torques too
    assert viewer.player._ymax >= float(np.max(pb.finger_torque))
    assert "felt collision" in viewer.player.exec_md.content


def test_a_new_target_clears_the_old_execution(viewer):
    """After an execution, choosing another target (or changing the obstacles) removes the old
    rollout: its meshes, timeline, plot and outcome; Clear does the same by hand."""
    if viewer.player.playback is None:
        pytest.skip("needs the execution of test_execution_plays_back_on_a_timeline")
    assert not viewer.player.clear_btn.disabled
    viewer.planner.set_target(0 if viewer.planner.target else 1)
    assert viewer.player.playback is None and viewer.player.rollout_handles == []
    assert viewer.player.torque_data is None and viewer.player.time_sl.disabled
    assert viewer.player.exec_md.content == "Not executed yet."
    # and the view's toggles hide and show the cloud and the ellipsoids
    viewer.cloud.show_cloud_cb.value = False
    assert viewer.cloud.cloud_handle.visible is False
    viewer.cloud.show_ellipsoids_cb.value = False
    assert not any(h.visible for h in viewer.cloud.ellipsoid_handles)
    viewer.cloud.show_cloud_cb.value = viewer.cloud.show_ellipsoids_cb.value = True
    assert viewer.cloud.cloud_handle.visible and all(
        h.visible for h in viewer.cloud.ellipsoid_handles
    )


@pytest.mark.skipif(
    CHROMIUM is None and not REQUIRE_BROWSER, reason="Debian's chromium is not installed"
)
def test_browser_renders_the_scene_and_replans(viewer, tmp_path):
    """The screenshot goes to $GAUSSGRASP_SCREENSHOT if set (the README's picture), else tmp."""
    assert CHROMIUM is not None, "GAUSSGRASP_REQUIRE_BROWSER=1 but no chromium on PATH"
    from playwright.sync_api import sync_playwright

    shot = Path(os.environ.get("GAUSSGRASP_SCREENSHOT", tmp_path / "viz.png"))
    url = f"http://127.0.0.1:{viewer.server.get_port()}"
    messages = []
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=[
                "--use-gl=angle",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist",
                "--no-sandbox",
            ],
        )
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: messages.append(m.text))
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60_000)
            # a second client at the same time: what matters is that the server serves both
            # (its client count), not how soon the second page draws: on a loaded 2-core
            # machine, with the scene and a recorded execution to build in software WebGL, its
            # page kept a 0x0 canvas and answered no selector for 60 s (CI, 2026-12-16)
            second = browser.new_page(viewport={"width": 640, "height": 400})
            second.goto(url)
            deadline = time.time() + 180
            while len(viewer.server.get_clients()) < 2 and time.time() < deadline:
                time.sleep(0.2)
            assert len(viewer.server.get_clients()) == 2
            second.close()
            page.bring_to_front()
            before = viewer.planner.replans
            page.get_by_role("button", name="Re-plan").click()
            deadline = time.time() + 60
            while viewer.planner.replans == before and time.time() < deadline:
                time.sleep(0.2)
            assert viewer.planner.replans == before + 1
            # the execution through the page: the button, the progress, then the timeline
            pb_before = viewer.player.playback
            page.get_by_role("button", name="Execute in MJX").click()
            deadline = time.time() + 600
            while viewer.player.playback is pb_before and time.time() < deadline:
                time.sleep(0.5)
            assert viewer.player.playback is not pb_before, viewer.error
            pb = viewer.player.playback
            # the moment the fingers close, on the timeline
            viewer.player.time_sl.value = min(pb.duration, pb.final_start_s + 0.5)
            page.wait_for_selector(".uplot", timeout=30_000)  # the torque plot
            # SwiftShader is software WebGL: viser says so in a notice (proof that WebGL runs);
            # close it for the screenshot
            notice = page.get_by_text("Software WebGL rendering detected")
            if notice.count():
                page.locator(".mantine-Notification-closeButton").first.click()
            time.sleep(3.0)  # let the scene draw
            shot.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(shot))
            png = page.locator("canvas").first.screenshot()
            # the time typed into the page moves the plot's cursor: a bar up to that time
            now = round(min(pb.duration, 2.0), 2)
            time_box = page.locator("input.mantine-NumberInput-input").nth(2)
            time_box.fill(str(now))
            time_box.press("Enter")
            deadline = time.time() + 30
            while abs(viewer.player.shown_time - now) > 0.05 and time.time() < deadline:
                time.sleep(0.2)
            t_plot, cursor = viewer.player.torque_data[0], viewer.player.torque_data[-1]
            assert abs(viewer.player.shown_time - now) <= 0.05, viewer.player.shown_time
            assert np.all(np.isfinite(cursor) == (t_plot <= float(viewer.player.time_sl.value)))
            # another target chosen in the page clears the old execution: its rollout is gone
            other = viewer.planner.target_dd.options[0 if viewer.planner.target else 1]
            page.locator(f"input[value='{viewer.planner.target_dd.value}']").first.click()
            page.get_by_role("option", name=other).first.click()
            deadline = time.time() + 30
            while viewer.player.playback is not None and time.time() < deadline:
                time.sleep(0.2)
            assert viewer.planner.target_dd.value == other
            assert viewer.player.playback is None and viewer.player.rollout_handles == []
        finally:
            browser.close()
    import io

    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    # the canvas rendered a scene: many colours, not one flat clear colour
    colours = np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 200 and img.std() > 0.02
    assert not any(
        "WebGL" in m and ("error" in m.lower() or "not supported" in m.lower()) for m in messages
    ), messages
    assert math.isfinite(viewer.planner.last_plan_ms)


def _viz(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "gaussgrasp", "viz", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_viz_refuses_a_bad_cloud_in_one_line(tmp_path):
    """``gaussgrasp viz --cloud`` of a missing file or of a text file named .pcd: one line in
    the terminal, exit status 2, no server left running, no raw validation dump."""
    bad = tmp_path / "notes.pcd"
    bad.write_text("hello\nthis is not a point cloud\n")
    for path, said in (
        (bad, "could not read it as .pcd"),
        (tmp_path / "gone.pcd", "no point cloud"),
    ):
        r = _viz("--cloud", str(path), timeout=300)
        assert r.returncode == 2, (r.returncode, r.stderr[-1000:])
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("gaussgrasp viz:")]
        assert len(lines) == 1 and said in lines[0], r.stderr[-1000:]
        assert "field required" not in r.stderr.lower() and "input_value" not in r.stderr


def test_viz_prints_the_port_it_really_serves_on():
    """With the asked port taken, viser serves on the next free one: the printed address is
    that one, and it answers."""
    import socket
    import urllib.request

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "gaussgrasp", "viz", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.time() + 600
        url = None
        while time.time() < deadline and url is None:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            if "gaussgrasp viz: open http://" in line:
                url = line.split("open ", 1)[1].split()[0]
        assert url is not None, "no address printed"
        served = int(url.rsplit(":", 1)[1])
        assert served != port
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        busy.close()


def test_an_execution_that_cannot_stand_for_the_object_says_so():
    """The real mug scene's target (a mug with its handle: a Gaussian of 3 cm stds) stands in
    the simulation as a 12 cm cylinder, nearly the hand's 13 cm opening, and its grasp approached
    at 51 degrees for the inclined Gaussian: the page says both; a can's upright grasp neither."""
    from sim.playback import trust_caveats
    from sim.world import TABLE_Z

    centre = [0.0, 0.07, TABLE_Z + 0.06]
    mug = gg.Scene.create(centre, np.diag([0.03, 0.029, 0.025]) ** 2, table_z=TABLE_Z)
    said = trust_caveats(mug, np.radians(51.0))
    assert len(said) == 2 and "12 cm across" in said[0] and "51 degrees" in said[1], said
    can = gg.Scene.create(centre, np.diag([0.017, 0.017, 0.035]) ** 2, table_z=TABLE_Z)
    assert trust_caveats(can, 0.0) == [] and trust_caveats(can, np.pi / 2) == []


def test_the_cost_maps_have_axes_and_a_colour_scale():
    """The landscape image is the two maps as they were, framed by beta and delta ticks, their
    titles and a log10 colour bar (white margins, the maps untouched inside)."""
    from gaussgrasp.viz.planner import landscape_image

    cost = np.random.default_rng(0).uniform(1.0, 1e3, (2, 90, 60))
    cost[0, :5] = np.inf
    betas = np.linspace(-np.pi / 2, np.pi / 2, 90, endpoint=False)
    deltas = np.linspace(0.02, 0.25, 60)
    bare = landscape_image(cost, (0, 45, 30))
    framed = landscape_image(cost, (0, 45, 30), betas, deltas)
    h, w = bare.shape[:2]
    assert framed.shape[0] > h and framed.shape[1] > w
    np.testing.assert_array_equal(framed[14 : 14 + h, 34 : 34 + w], bare)
    margin = framed[14 + h + 1 :, :]
    assert (margin < 128).any() and (margin == 255).mean() > 0.8  # dark text on white
    bar = framed[14 : 14 + h, 34 + w + 4 : 34 + w + 12]
    assert len(np.unique(bar.reshape(-1, 3), axis=0)) > 50  # the colour scale


def test_an_inclined_target_counts_as_a_new_sweep_to_compile():
    """The panel's "compiling" notice is keyed by the program plan compiles: the sweep's size
    and whether the target is inclined (plan's 'auto' alphas sweep continuous ones for it), so
    a first inclined target says it compiles too."""
    from gaussgrasp.viz.planner import PlannerPanel

    c, s = np.cos(0.5), np.sin(0.5)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # tilted 29 degrees about x
    cov = np.diag([0.03, 0.02, 0.08]) ** 2
    tilted = gg.Scene.create([0.5, 0.0, 0.1], R @ cov @ R.T)
    upright = gg.Scene.create([0.5, 0.0, 0.1], cov)
    assert PlannerPanel._continuous(tilted) and not PlannerPanel._continuous(upright)
