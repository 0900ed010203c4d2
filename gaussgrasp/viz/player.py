"""The viewer's playback component: "Execute in MJX" runs the chosen grasp's execution
(:func:`sim.playback.execute_scene`: the world the scene stands for, the arm and hand with torque
sensing, re-plans, pinch, lift, hold) and plays it back on a timeline: the arm, hand, object and
obstacle meshes in the scene, the per-finger torques and the collision threshold in a plot."""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..types import Scene
from .cloud import CloudView, quat_from_matrix
from .page import Page
from .planner import PlannerPanel

__all__ = ["PlaybackPanel", "SIM_TARGET_XY"]

SIM_TARGET_XY = (0.0, 0.07)
"""Where an execution puts the target in the simulation's world (metres, on the table; the
middle of ``sim.world.WorldOptions``' region)."""


_NOT_EXECUTED = "Not executed yet."


def outcome_text(pb, run_s: float) -> str:
    """The panel's words for an execution: lifted or not, attempts, felt collisions, and how long
    the fingers pressed above the threshold while touching what the rule takes for the target
    (expected contacts, which are not collisions)."""
    sensing = pb.step_time < pb.final_start_s
    above = np.any(pb.finger_torque[sensing] > pb.threshold, axis=1)
    dt = float(pb.step_time[1] - pb.step_time[0]) if len(pb.step_time) > 1 else 0.0
    pressed = float(np.sum(above)) * dt
    touch = (
        f"; the fingers pressed above the threshold for {pressed:.1f} s on the way in, "
        f"{pb.collisions} of those felt as collisions (the rest touched the target or the "
        "table: expected contacts)"
        if pressed > 0
        else ""
    )
    return (
        f"**{'Lifted' if pb.success else 'Failed'}** ({pb.attempts} attempt(s), "
        f"{pb.collisions} felt collision(s), object {100 * pb.lifted_m:+.1f} cm{touch}); "
        f"{pb.duration:.1f} s of simulation"
        + (f" ({pb.cut_s:.1f} s of waiting cut)" if pb.cut_s > 0 else "")
        + f", run in {run_s:.0f} s."
    )


class PlaybackPanel:
    """Executes the planner's grasp in MJX and plays it back. State: ``playback`` (the last
    :class:`sim.playback.Playback`), ``T_sim_table`` (the table frame into the simulation's
    world), ``exec_config`` (a ``sim.episode.EpisodeConfig``; None: its defaults),
    ``rollout_handles`` (the recorded geoms' meshes), ``torque_data`` (the plot's series),
    ``shown_time`` / ``shown_phase`` (the frame on screen)."""

    def __init__(self, page: Page, cloud: CloudView, planner: PlannerPanel):
        self.page, self.cloud, self.planner = page, cloud, planner
        self.playback = None
        self.T_sim_table: np.ndarray | None = None
        self.exec_config = None
        self.rollout_handles: list = []
        self.torque_data = None
        self.shown_time = 0.0
        self.shown_phase = ""
        self._executing = threading.Lock()
        self._executed_obstacles: set[int] = set()  # obstacle counts executed (compiled)
        self._torque_plot = None
        self._rollout_frame = None
        self._ymax = 1.0
        self._build_gui()

    def _build_gui(self) -> None:
        gui = self.page.server.gui
        with gui.add_folder("Execution (MJX)"):
            self.execute_btn = gui.add_button("Execute in MJX")
            self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
            self.time_sl = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=1 / 30, initial_value=0.0, disabled=True
            )
            self.play_cb = gui.add_checkbox("Play", initial_value=False, disabled=True)
            self.show_cb = gui.add_checkbox("Show the execution", initial_value=True)
            self.clear_btn = gui.add_button("Clear the execution", disabled=True)
            self.exec_md = gui.add_markdown(_NOT_EXECUTED)
        self.execute_btn.on_click(lambda _event: self.execute(wait=False))
        self.clear_btn.on_click(lambda _event: self.clear())

        @self.show_cb.on_update
        def _(_event) -> None:
            if self._rollout_frame is not None:
                self._rollout_frame.visible = bool(self.show_cb.value)

        self.time_sl.on_update(lambda _event: self.show_frame(float(self.time_sl.value)))

        @self.play_cb.on_update
        def _(_event) -> None:
            if self.play_cb.value:
                threading.Thread(target=self._play, daemon=True).start()

    def clear(self) -> None:
        """Remove the last execution: its meshes, timeline, torque plot and outcome text (the
        scene it was run for has changed, or the user asked)."""
        with self.page.lock:
            if self._rollout_frame is not None:
                self.page.server.scene.remove_by_name("/rollout")
                self._rollout_frame = None
            if self._torque_plot is not None:
                self._torque_plot.remove()
                self._torque_plot = None
            self.playback, self.rollout_handles, self.torque_data = None, [], None
            self.play_cb.value = False
            self.play_cb.disabled = self.time_sl.disabled = self.clear_btn.disabled = True
            self.exec_md.content = _NOT_EXECUTED
            self.shown_time, self.shown_phase = 0.0, ""

    def sim_transform(self) -> np.ndarray:
        """``T_sim_table`` (4x4): the table frame into the simulation's world, where the arm
        stands: the target's footprint centre goes to :data:`SIM_TARGET_XY` on the table
        (``sim.world.TABLE_Z``), turned about the vertical so that the camera looks at it along +y
        as the robot's head camera does."""
        from sim.world import TABLE_Z

        per = self.cloud.perception
        cam = per.T_table_input[:3, :3] @ self.cloud.camera_input + per.T_table_input[:3, 3]
        m = self.cloud.means[self.planner.target]
        v = m[:2] - cam[:2]
        theta = math.pi / 2 - math.atan2(v[1], v[0]) if np.linalg.norm(v) > 1e-6 else 0.0
        c, s_ = math.cos(theta), math.sin(theta)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = np.array([*SIM_TARGET_XY, TABLE_Z]) - R @ np.array([m[0], m[1], 0.0])
        return T

    def sim_scene(self) -> Scene:
        """The current scene (target, the other objects, added obstacles) in the simulation's
        world (:meth:`sim_transform`)."""
        from sim.world import TABLE_Z

        sc = self.planner.current_scene()
        T = self.sim_transform()
        R, t = T[:3, :3], T[:3, 3]
        mask = np.asarray(sc.obstacle_mask)
        om = np.asarray(sc.obstacles.mean, np.float64)[mask]
        oc = np.asarray(sc.obstacles.cov, np.float64)[mask]
        return Scene.create(
            R @ np.asarray(sc.target.mean, np.float64) + t,
            R @ np.asarray(sc.target.cov, np.float64) @ R.T,
            om @ R.T + t if len(om) else (),
            np.einsum("ij,njk,lk->nil", R, oc, R) if len(oc) else (),
            TABLE_Z,
        )

    def execute(self, wait: bool = True):
        """The Execute button: run the grasp's execution in MJX for the current scene and load it
        onto the timeline. ``wait=False`` runs it in a thread (the page shows progress). Returns
        the :class:`sim.playback.Playback` (None when not waiting, busy, or after an error)."""
        if self.cloud.perception is None:
            self.page.fail("nothing to execute: no scene was perceived")
            return None
        if not self._executing.acquire(blocking=False):
            self.page.notify_all("MJX", "an execution is already running", "yellow")
            return None
        if wait:
            return self._execute_job()
        threading.Thread(target=self._execute_job, daemon=True).start()
        return None

    def _execute_job(self):
        from sim.playback import execute_scene, obstacle_slots, trust_caveats

        t0 = time.perf_counter()
        stop = threading.Event()
        notices: list = []
        try:
            with self.page.lock:
                scene = self.sim_scene()
                self.T_sim_table = self.sim_transform()
            slots = obstacle_slots(scene)
            first = slots not in self._executed_obstacles
            what = (
                "compiling the execution program and simulating (the first run compiles: a "
                "minute or more)"
                if first
                else "simulating"
            )
            self.execute_btn.disabled = True
            self.progress.visible = True
            self.progress.value = 10.0
            notices = self.page.loading("MJX", what + " ...")

            def tick() -> None:
                while not stop.wait(1.0):
                    el = time.perf_counter() - t0
                    for n in notices:
                        n.body = f"{what} ... {el:.0f} s"
                    self.progress.value = min(85.0, 10.0 + el)

            threading.Thread(target=tick, daemon=True).start()
            self.exec_md.content = f"Executing: {what} ..."
            pb = execute_scene(scene, config=self.exec_config)
            self._executed_obstacles.add(slots)
            self.progress.value = 90.0
            self._load(pb)
            text = outcome_text(pb, time.perf_counter() - t0)
            caveats = trust_caveats(scene, float(self.planner.grasp.alpha))
            if caveats:
                text += " **Not to be trusted:** " + "; ".join(caveats) + "."
            self.exec_md.content = text
            return pb
        except Exception as e:  # noqa: BLE001 - the page must say what went wrong
            self.page.fail(f"MJX execution failed: {type(e).__name__}: {e}")
            self.exec_md.content = f"**Execution failed:** {e}"
            return None
        finally:
            stop.set()
            for n in notices:
                n.remove()
            self.progress.visible = False
            self.execute_btn.disabled = False
            self._executing.release()

    def _load(self, pb) -> None:
        """Meshes for the recorded geoms under /rollout (in the table frame), the timeline and
        the torque plot."""
        sc = self.page.server.scene
        T = np.linalg.inv(self.T_sim_table)
        self._rollout_frame = sc.add_frame(
            "/rollout",
            wxyz=quat_from_matrix(T[:3, :3]),
            position=tuple(T[:3, 3]),
            show_axes=False,
            visible=bool(self.show_cb.value),
        )
        pos, wxyz = pb.geom_pos[0], pb.geom_wxyz[0]
        handles = []
        for j, (name, mesh) in enumerate(zip(pb.geom_names, pb.meshes, strict=True)):
            if mesh is None:
                handles.append(None)
                continue
            handles.append(
                sc.add_mesh_simple(
                    f"/rollout/{j}_{name}",
                    mesh[0],
                    mesh[1],
                    color=tuple(int(v) for v in pb.colours[j]),
                    opacity=0.35 if name == "table" else None,
                    position=tuple(pos[j]),
                    wxyz=tuple(wxyz[j]),
                )
            )
        self.rollout_handles = handles
        self.playback = pb
        self.time_sl.max = pb.duration
        self.time_sl.value = 0.0
        self.time_sl.disabled = False
        self.play_cb.disabled = False
        self.clear_btn.disabled = False
        self._show_torques(pb)

    def _show_torques(self, pb) -> None:
        stride = max(1, len(pb.step_time) // 800)
        n = len(pb.step_time) // stride * stride
        t = pb.step_time[:n].reshape(-1, stride)[:, -1]
        nf = pb.finger_torque.shape[1]
        tau = pb.finger_torque[:n].reshape(-1, stride, nf).max(axis=1)  # keep the peaks
        thr = np.full_like(t, pb.threshold)
        # the whole range: the pinch's and the hold's torques too (0.5-1 N m, 25-50 thresholds)
        self._ymax = 1.1 * max(3.0 * pb.threshold, float(np.max(pb.finger_torque, initial=0.0)))
        data = (t, *(tau[:, k] for k in range(nf)), thr, self._cursor(t, 0.0))
        names = ("thumb", "finger 1", "finger 2") if nf == 3 else ("left jaw", "right jaw")
        colours = ("#1f77b4", "#ff7f0e", "#2ca02c")
        series = (
            {"label": "time (s)"},
            *(
                {"label": n, "stroke": c, "width": 1.5}
                for n, c in zip(names, colours[:nf], strict=True)
            ),
            {"label": "threshold", "stroke": "#d62728", "width": 1.5, "dash": [6, 4]},
            {"label": "now", "stroke": "#555555", "width": 4},
        )
        scales = {"x": {"time": False}, "y": {"auto": False, "range": [0.0, self._ymax]}}
        if self._torque_plot is not None:
            self._torque_plot.remove()
        self._torque_plot = self.page.server.gui.add_uplot(
            data, series, title=self._plot_title(pb, 0.0), scales=scales, aspect=1.6
        )
        self.torque_data = data

    def _cursor(self, t: np.ndarray, now: float) -> np.ndarray:
        """The plot's time cursor: a bar along the top up to ``now`` seconds (NaN after)."""
        return np.where(t <= now, 0.97 * self._ymax, np.nan)

    @staticmethod
    def _plot_title(pb, now: float) -> str:
        return (
            f"|filtered finger torque| (N m) at {now:.2f} s: {pb.phase_at(now)}; the pinch "
            f"starts at {pb.final_start_s:.1f} s"
        )

    def show_frame(self, t: float) -> None:
        """Put the recorded geoms where they were ``t`` seconds into the execution."""
        pb = self.playback
        if pb is None:
            return
        pos, wxyz = pb.frame(t)
        with self.page.server.atomic():
            for j, h in enumerate(self.rollout_handles):
                if h is not None:
                    h.position = tuple(pos[j])
                    h.wxyz = tuple(wxyz[j])
        self.shown_time = float(pb.time[pb.frame_index(t)])
        self.shown_phase = pb.phase_at(t)
        if self._torque_plot is not None and self.torque_data is not None:
            data = self.torque_data[:-1] + (self._cursor(self.torque_data[0], t),)
            self.torque_data = data
            self._torque_plot.data = data
            self._torque_plot.title = self._plot_title(pb, t)

    def _play(self) -> None:
        pb = self.playback
        if pb is None:
            return
        t = float(self.time_sl.value)
        if t >= pb.duration - 1e-6:
            t = 0.0
        last = time.perf_counter()
        while self.play_cb.value and self.playback is pb:
            now = time.perf_counter()
            t += now - last
            last = now
            if t >= pb.duration:
                self.time_sl.value = pb.duration
                self.play_cb.value = False
                break
            self.time_sl.value = round(t * 30) / 30
            time.sleep(1 / 30)
