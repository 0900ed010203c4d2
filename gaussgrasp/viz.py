"""``gaussgrasp viz``: an interactive viser session of what the planner saw and chose.

The browser shows, in the table frame (z up from the table, z = 0 on it): the point cloud
coloured by cluster, the table plane, each object's Gaussian as 1-sigma and 2-sigma ellipsoids,
the hand at the chosen grasp (its 10 points P0..P9 and the fingers' skeleton), the best
candidates of the sweep as small frames, and in the panel the cost landscape over beta x delta
for alpha = 0 (side) and alpha = pi/2 (top). The panel chooses the target, the sweep's size and
the delta charge, re-plans, and adds obstacles as draggable gizmos (each a Gaussian of
``OBSTACLE_STD``; dragging re-plans). "Execute in MJX" runs the grasp's execution
(:func:`sim.playback.execute_scene`: the world the scene stands for, the arm and hand with torque
sensing, re-plans, pinch, lift, hold) and plays it back on a timeline: the arm, hand, object and
obstacle meshes in the scene, the per-finger torques and the collision threshold in a plot.

    viewer = GraspViewer(cloud="scene.pcd", port=8080)   # or cloud=None: a simulated clutter
    viewer.grasp                                         # the grasp shown (gaussgrasp.plan's)
    viewer.server.sleep_forever()

Errors (an unreadable file, a cloud without a table, no objects) do not stop the server: they
are shown in the page (a notification to every client and the status text).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from .hand import hand_rotation
from .plan import grasp_cost, plan
from .types import Grasp, Scene

__all__ = [
    "GraspViewer",
    "simulated_clutter",
    "ellipsoid_pose",
    "cost_landscape",
    "OBSTACLE_STD",
    "SIM_TARGET_XY",
]

SIM_TARGET_XY = (0.0, 0.07)
"""Where an execution puts the target in the simulation's world (metres, on the table; the
middle of ``sim.world.WorldOptions``' region)."""
OBSTACLE_STD = 0.03
"""Standard deviation of an obstacle added with a gizmo, metres (isotropic)."""
CLUSTER_COLOURS = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
        [23, 190, 207],
    ],
    np.uint8,
)


def simulated_clutter(seed: int = 0):
    """A Table I clutter seen by the simulated SR4000: ``(cloud (H, W, 3) camera frame,
    T_world_camera)``. Five objects of Table I on a table, ray cast with MuJoCo C."""
    import jax

    from sim.tof import TableObject, capture, look_at, tabletop_model

    rng = np.random.default_rng(seed)
    objs = [
        TableObject("box", (0.06, 0.035, 0.20), (-0.20, 0.02), rng.uniform(-0.5, 0.5)),
        TableObject("box", (0.095, 0.06, 0.195), (-0.05, 0.08), rng.uniform(-0.5, 0.5)),
        TableObject("cylinder", (0.066, 0.066, 0.122), (0.08, 0.0), 0.0, (0.3, 0.5, 0.8, 1)),
        TableObject("cylinder", (0.08, 0.08, 0.095), (0.20, 0.10), 0.0, (0.9, 0.9, 0.9, 1)),
        TableObject("box", (0.09, 0.06, 0.04), (0.02, 0.20), rng.uniform(-0.5, 0.5)),
    ]
    T = look_at([0.0, -0.75, 1.35], [0.0, 0.05, 0.8])
    cloud = capture(tabletop_model(objs), T, jax.random.PRNGKey(seed))
    return cloud, T


def ellipsoid_pose(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(wxyz, std (3,))``: the rotation (a proper one) and the axis lengths of a covariance."""
    val, vec = np.linalg.eigh(np.asarray(cov, np.float64))
    if np.linalg.det(vec) < 0:
        vec[:, 0] = -vec[:, 0]
    return _quat_from_matrix(vec), np.sqrt(np.maximum(val, 0.0))


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """``wxyz`` of a rotation matrix (MuJoCo's ``mju_mat2Quat``)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, np.float64).reshape(9))
    return q


def cost_landscape(scene: Scene, num_beta: int = 90, num_delta: int = 60, **cost_options):
    """The total cost over beta x delta for alpha in (0, pi/2): ``(betas, deltas, cost (2, B, D))``
    (inf where infeasible), one :func:`gaussgrasp.grasp_cost` call."""
    betas = np.linspace(-math.pi / 2, math.pi / 2, num_beta, endpoint=False)
    deltas = np.linspace(0.02, 0.25, num_delta)
    alphas = np.array([0.0, math.pi / 2])
    cost = grasp_cost(
        scene, alphas[:, None, None], betas[None, :, None], deltas[None, None, :], **cost_options
    )
    return betas, deltas, np.asarray(cost)


def _landscape_image(cost: np.ndarray, best=None) -> np.ndarray:
    """Two panels (alpha = 0 | alpha = pi/2), beta down, delta across, log cost, grey where
    infeasible; the chosen grasp as a white cross."""
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    finite = np.isfinite(cost)
    logc = np.log10(np.where(finite, cost, 1.0) + 1e-9)
    lo, hi = np.percentile(logc[finite], [2, 98]) if finite.any() else (0.0, 1.0)
    t = np.clip((logc - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = (cmap(t)[..., :3] * 255).astype(np.uint8)
    rgb[~finite] = 90
    if best is not None:
        a, bi, di = best
        rgb[a, max(bi - 2, 0) : bi + 3, di] = 255
        rgb[a, bi, max(di - 2, 0) : di + 3] = 255
    gap = np.full((rgb.shape[1], 3, 3), 255, np.uint8)
    img = np.concatenate([rgb[0], gap, rgb[1]], axis=1)
    return np.repeat(np.repeat(img, 3, 0), 3, 1)  # crisp pixels at panel size


class GraspViewer:
    """The viser session. ``cloud``: a file path, an (H, W, 3) / (N, 3) array, or None for
    :func:`simulated_clutter`; ``T_world_camera`` for an array given in its camera frame."""

    def __init__(
        self,
        cloud: str | Path | np.ndarray | None = None,
        *,
        port: int = 8080,
        host: str = "127.0.0.1",
        T_world_camera: np.ndarray | None = None,
        seed: int = 0,
        verbose: bool = False,
    ):
        import viser

        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self._lock = threading.RLock()
        self.error: str | None = None
        self.grasp: Grasp | None = None
        self.scene: Scene | None = None
        self.perception = None
        self.target = 0
        self.num_candidates = 20_000
        self.delta_charge = 600.0
        self.obstacles: dict[str, np.ndarray] = {}
        self.replans = 0
        self.last_plan_ms = float("nan")
        self._compiled: set[int] = set()  # sweep sizes planned so far (compiled)
        self.playback = None  # sim.playback.Playback of the last execution
        self.T_sim_table: np.ndarray | None = None  # table frame -> the simulation's world
        self._executing = threading.Lock()
        self._executed_obstacles: set[int] = set()  # obstacle counts executed (compiled)
        self._rollout_handles: list = []
        self._torque_plot = None
        self.exec_config = None  # sim.execute.ExecConfig for executions (None: its defaults)
        self._camera_input = np.zeros(3)
        self._build_gui()
        self.server.on_client_connect(self._on_connect)
        self._load(cloud, T_world_camera, seed)
        if self.error is None:
            self.replan()

    # ---------------------------------------------------------------- loading and perception

    def _load(self, cloud, T_world_camera, seed) -> None:
        from .io import CloudError, load_cloud
        from .perception import perceive

        try:
            if cloud is None:
                points, T = simulated_clutter(seed)
                self.source = "simulated SR4000 clutter"
            elif isinstance(cloud, (str, Path)):
                points, T = load_cloud(cloud), T_world_camera
                self.source = str(cloud)
            else:
                points, T = np.asarray(cloud, np.float32), T_world_camera
                self.source = "array"
            kwargs: dict[str, Any] = dict(min_points=30)
            if T is not None:
                kwargs["camera_to_world"] = T
                self._camera_input = np.asarray(T, np.float64)[:3, 3]
            self.perception = perceive(points, **kwargs)
            if self.perception.num_objects == 0:
                raise ValueError("perception found no objects on the table")
        except (CloudError, FileNotFoundError, ValueError, OSError) as e:
            self._fail(f"cannot use {cloud if cloud is not None else 'the simulated scene'}: {e}")
            return
        per = self.perception
        R, t = per.T_table_input[:3, :3], per.T_table_input[:3, 3]
        flat = np.asarray(points, np.float64).reshape(-1, 3)
        if T is not None:
            flat = flat @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
        labels = np.asarray(per.labels).reshape(-1)
        ok = np.all(np.isfinite(flat), axis=1)
        pts = flat[ok] @ R.T + t
        lab = labels[ok]
        keep = pts[:, 2] > -0.03  # the table and what stands on it, not the floor below
        pts, lab = pts[keep], lab[keep]
        colours = np.where(
            (lab > 0)[:, None],
            CLUSTER_COLOURS[(np.maximum(lab, 1) - 1) % len(CLUSTER_COLOURS)],
            np.where((lab == 0)[:, None], np.uint8(150), np.uint8(210)),
        ).astype(np.uint8)
        self.server.scene.add_point_cloud(
            "/cloud", pts.astype(np.float32), colours, point_size=0.004, point_shape="circle"
        )
        lo, hi = pts[lab == 0].min(0), pts[lab == 0].max(0)
        centre = (lo + hi) / 2
        self.server.scene.add_box(
            "/table",
            dimensions=(float(hi[0] - lo[0]), float(hi[1] - lo[1]), 0.004),
            position=(float(centre[0]), float(centre[1]), -0.002),
            color=(170, 140, 110),
            opacity=0.5,
        )
        cam = self.server.initial_camera
        cam.look_at = (float(centre[0]), float(centre[1]), 0.05)
        cam.position = (float(centre[0]) + 0.35, float(centre[1]) - 0.75, 0.6)
        cam.up = (0.0, 0.0, 1.0)
        g = per.objects_in_table_frame()
        self.means, self.covs = np.asarray(g.mean, np.float64), np.asarray(g.cov, np.float64)
        for k in range(per.num_objects):
            wxyz, std = ellipsoid_pose(self.covs[k])
            c = tuple(int(v) for v in CLUSTER_COLOURS[k % len(CLUSTER_COLOURS)])
            for n_sigma, opacity in ((1, 0.55), (2, 0.18)):
                self.server.scene.add_icosphere(
                    f"/objects/{k}/sigma{n_sigma}",
                    radius=1.0,
                    scale=tuple(float(n_sigma * s) for s in std),
                    wxyz=wxyz,
                    position=tuple(self.means[k]),
                    color=c,
                    opacity=opacity,
                    subdivisions=3,
                )
        self.target_dd.options = tuple(f"object {k + 1}" for k in range(per.num_objects))
        self.target_dd.value = "object 1"
        self._status(f"{self.source}: {per.num_objects} objects")

    # ---------------------------------------------------------------- GUI

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**gaussgrasp**: Gaussians of a single depth view, grasps by sweep")
        self.status_md = gui.add_markdown("loading ...")
        self.target_dd = gui.add_dropdown("Target", ("object 1",), initial_value="object 1")
        self.candidates_sl = gui.add_slider(
            "Candidates", min=1_000, max=100_000, step=1_000, initial_value=self.num_candidates
        )
        self.charge_num = gui.add_number("Delta charge", initial_value=self.delta_charge, min=0.0)
        self.replan_btn = gui.add_button("Re-plan")
        self.obstacle_btn = gui.add_button("Add obstacle")
        self.clear_btn = gui.add_button("Clear obstacles")
        self.landscape = gui.add_image(
            np.zeros((8, 8, 3), np.uint8),
            label="cost over beta (down) x delta (across): side | top",
        )
        with gui.add_folder("Execution (MJX)"):
            self.execute_btn = gui.add_button("Execute in MJX")
            self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
            self.time_sl = gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=1 / 30, initial_value=0.0, disabled=True
            )
            self.play_cb = gui.add_checkbox("Play", initial_value=False, disabled=True)
            self.exec_md = gui.add_markdown("Not executed yet.")

        @self.execute_btn.on_click
        def _(_event) -> None:
            self.execute(wait=False)

        @self.time_sl.on_update
        def _(_event) -> None:
            self.show_frame(float(self.time_sl.value))

        @self.play_cb.on_update
        def _(_event) -> None:
            if self.play_cb.value:
                threading.Thread(target=self._play, daemon=True).start()

        @self.target_dd.on_update
        def _(_event) -> None:
            if self.perception is None:
                return
            k = int(self.target_dd.value.split()[-1]) - 1
            if k != self.target or self.grasp is None:
                self.set_target(k)

        @self.replan_btn.on_click
        def _(_event) -> None:
            self.press_replan()

        @self.obstacle_btn.on_click
        def _(_event) -> None:
            self.add_obstacle()

        @self.clear_btn.on_click
        def _(_event) -> None:
            self.clear_obstacles()

    def _on_connect(self, client) -> None:
        if self.error is not None:
            client.add_notification("gaussgrasp", self.error, color="red", with_close_button=True)

    def _status(self, text: str) -> None:
        self.status_md.content = text

    def _fail(self, message: str) -> None:
        self.error = message
        self._status(f"**Error:** {message}")
        for client in self.server.get_clients().values():
            client.add_notification("gaussgrasp", message, color="red", with_close_button=True)

    # ---------------------------------------------------------------- actions

    def press_replan(self) -> Grasp | None:
        """The Re-plan button: take the panel's sweep size and delta charge, plan again."""
        self.num_candidates = int(self.candidates_sl.value)
        self.delta_charge = float(self.charge_num.value)
        return self.replan()

    def set_target(self, k: int) -> Grasp | None:
        if self.perception is None or not 0 <= k < self.perception.num_objects:
            self._fail(f"no object {k + 1} to choose")
            return None
        self.target = k
        label = f"object {k + 1}"
        if self.target_dd.value != label:
            self.target_dd.value = label  # its callback comes back here with the same k
        return self.replan()

    def add_obstacle(self, position=None) -> str:
        """A draggable obstacle Gaussian (isotropic, :data:`OBSTACLE_STD`), by default beside the
        target; dragging it re-plans."""
        with self._lock:
            name = f"/obstacles/{len(self.obstacles)}"
            if position is None:
                m = self.means[self.target]
                position = (m[0] + 0.08, m[1] - 0.08, m[2])
            position = np.asarray(position, np.float64)
            self.obstacles[name] = position
            gizmo = self.server.scene.add_transform_controls(
                name, scale=0.12, position=tuple(position), disable_rotations=True
            )
            self.server.scene.add_icosphere(
                name + "/sphere", radius=2 * OBSTACLE_STD, color=(200, 60, 60), opacity=0.3
            )

            @gizmo.on_update
            def _(_event) -> None:
                self.obstacles[name] = np.asarray(gizmo.position, np.float64)
                self.replan()

        self.replan()
        return name

    def move_obstacle(self, name: str, position) -> None:
        """Move an added obstacle (what dragging its gizmo does) and re-plan."""
        with self._lock:
            if name not in self.obstacles:
                raise KeyError(f"no obstacle {name!r}")
            self.obstacles[name] = np.asarray(position, np.float64)
        self.replan()

    def clear_obstacles(self) -> None:
        with self._lock:
            for name in self.obstacles:
                self.server.scene.remove_by_name(name)
            self.obstacles.clear()
        self.replan()

    def current_scene(self) -> Scene:
        scene = self.perception.scene(self.target)
        for pos in self.obstacles.values():
            scene = scene.add_obstacle(pos, np.eye(3) * OBSTACLE_STD**2)
        return scene

    def replan(self) -> Grasp | None:
        """Plan for the current target, obstacles and options; update the hand, the candidates
        and the landscape. Returns the grasp (None after an error, which the page shows)."""
        if self.perception is None:
            return None
        with self._lock:
            # a sweep size not planned before compiles (seconds): say so in the page meanwhile
            notices = []
            if self.num_candidates not in self._compiled:
                notices = [
                    c.add_notification(
                        "Planning",
                        f"compiling the sweep of {self.num_candidates} candidates ...",
                        loading=True,
                        with_close_button=False,
                    )
                    for c in self.server.get_clients().values()
                ]
            try:
                scene = self.current_scene()
                t0 = time.perf_counter()
                grasp = plan(
                    scene, num_candidates=self.num_candidates, delta_charge=self.delta_charge
                )
                grasp.cost.block_until_ready()
                self.last_plan_ms = 1e3 * (time.perf_counter() - t0)
                betas, deltas, cost = cost_landscape(scene, delta_charge=self.delta_charge)
            except ValueError as e:
                self._fail(str(e))
                return None
            finally:
                for n in notices:
                    n.remove()
            self._compiled.add(self.num_candidates)
            self.error = None
            self.scene, self.grasp = scene, grasp
            self.replans += 1
            self._show_grasp(grasp)
            self._show_candidates(scene, betas, deltas, cost)
            best = (
                int(round(float(grasp.alpha) / (math.pi / 2))),
                int(np.argmin(np.abs(betas - float(grasp.beta)))),
                int(np.argmin(np.abs(deltas - float(grasp.delta)))),
            )
            self.landscape.image = _landscape_image(cost, best)
            feas = "feasible" if bool(grasp.feasible) else "INFEASIBLE"
            self._status(
                f"{self.source}: {self.perception.num_objects} objects, target "
                f"{self.target + 1}, {len(self.obstacles)} added obstacles; grasp {feas}: "
                f"alpha {math.degrees(float(grasp.alpha)):.0f} deg, beta "
                f"{math.degrees(float(grasp.beta)):.0f} deg, delta "
                f"{100 * float(grasp.delta):.1f} cm, cost {float(grasp.cost):.3g} "
                f"({self.last_plan_ms:.0f} ms)"
            )
            return grasp

    def _show_grasp(self, grasp: Grasp) -> None:
        pts = np.asarray(grasp.finger_points, np.float64)
        sc = self.server.scene
        self._hand_handles = [
            sc.add_icosphere(
                f"/hand/P{i}", radius=0.006, color=(250, 200, 0), position=tuple(p), subdivisions=2
            )
            for i, p in enumerate(pts)
        ]
        chains = ((0, 1, 4, 7), (0, 2, 5, 8), (0, 3, 6, 9))
        segs = np.array([[pts[c[j]], pts[c[j + 1]]] for c in chains for j in range(3)])
        sc.add_line_segments(
            "/hand/skeleton", segs.astype(np.float32), (60, 60, 60), thickness=0.004
        )
        sc.add_frame(
            "/hand/palm",
            wxyz=_quat_from_matrix(np.asarray(grasp.rotation, np.float64)),
            position=tuple(np.asarray(grasp.position, np.float64)),
            axes_length=0.05,
            axes_radius=0.003,
        )

    def _show_candidates(self, scene, betas, deltas, cost, top: int = 12) -> None:
        flat = np.where(np.isfinite(cost), cost, np.inf).reshape(-1)
        order = np.argsort(flat)[:top]
        order = order[np.isfinite(flat[order])]
        a_i, b_i, d_i = np.unravel_index(order, cost.shape)
        target = np.asarray(scene.target.mean, np.float64)
        wxyzs, positions = [], []
        for a, b, d in zip(a_i, b_i, d_i, strict=True):
            alpha = a * math.pi / 2
            R = np.asarray(hand_rotation(jnp.float32(alpha), jnp.float32(betas[b])), np.float64)
            wxyzs.append(_quat_from_matrix(R))
            positions.append(target - deltas[d] * R[:, 2])
        if positions:
            self.server.scene.add_batched_axes(
                "/candidates",
                np.array(wxyzs, np.float32),
                np.array(positions, np.float32),
                axes_length=0.025,
                axes_radius=0.0015,
            )
        self.top_candidates = [
            (float(a * math.pi / 2), float(betas[b]), float(deltas[d]))
            for a, b, d in zip(a_i, b_i, d_i, strict=True)
        ]

    # ---------------------------------------------------------------- MJX execution

    def sim_transform(self) -> np.ndarray:
        """``T_sim_table`` (4x4): the table frame into the simulation's world, where the arm
        stands: the target's footprint centre goes to :data:`SIM_TARGET_XY` on the table
        (``sim.world.TABLE_Z``), turned about the vertical so that the camera looks at it along +y
        as the robot's head camera does."""
        from sim.world import TABLE_Z

        per = self.perception
        cam = per.T_table_input[:3, :3] @ self._camera_input + per.T_table_input[:3, 3]
        m = self.means[self.target]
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

        sc = self.current_scene()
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
        if self.perception is None:
            self._fail("nothing to execute: no scene was perceived")
            return None
        if not self._executing.acquire(blocking=False):
            self._notify_all("MJX", "an execution is already running", "yellow")
            return None
        if wait:
            return self._execute_job()
        threading.Thread(target=self._execute_job, daemon=True).start()
        return None

    def _notify_all(self, title: str, body: str, color: str) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, with_close_button=True)

    def _execute_job(self):
        from sim.playback import execute_scene, obstacle_slots

        t0 = time.perf_counter()
        stop = threading.Event()
        notices: list = []
        try:
            with self._lock:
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
            notices = [
                c.add_notification("MJX", what + " ...", loading=True, with_close_button=False)
                for c in self.server.get_clients().values()
            ]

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
            self._load_playback(pb)
            self.exec_md.content = (
                f"**{'Lifted' if pb.success else 'Failed'}** ({pb.attempts} attempt(s), "
                f"{pb.collisions} felt collision(s), object {100 * pb.lifted_m:+.1f} cm); "
                f"{pb.duration:.1f} s of simulation"
                + (f" ({pb.cut_s:.1f} s of waiting cut)" if pb.cut_s > 0 else "")
                + f", run in {time.perf_counter() - t0:.0f} s."
            )
            return pb
        except Exception as e:  # noqa: BLE001 - the page must say what went wrong
            self._fail(f"MJX execution failed: {type(e).__name__}: {e}")
            self.exec_md.content = f"**Execution failed:** {e}"
            return None
        finally:
            stop.set()
            for n in notices:
                n.remove()
            self.progress.visible = False
            self.execute_btn.disabled = False
            self._executing.release()

    def _load_playback(self, pb) -> None:
        """Meshes for the recorded geoms under /rollout (in the table frame), the timeline and
        the torque plot."""
        sc = self.server.scene
        T = np.linalg.inv(self.T_sim_table)
        sc.add_frame(
            "/rollout",
            wxyz=_quat_from_matrix(T[:3, :3]),
            position=tuple(T[:3, 3]),
            show_axes=False,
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
        self._rollout_handles = handles
        self.playback = pb
        self.time_sl.max = pb.duration
        self.time_sl.value = 0.0
        self.time_sl.disabled = False
        self.play_cb.disabled = False
        self._show_torques(pb)

    def _show_torques(self, pb) -> None:
        stride = max(1, len(pb.step_time) // 800)
        n = len(pb.step_time) // stride * stride
        t = pb.step_time[:n].reshape(-1, stride)[:, -1]
        tau = pb.finger_torque[:n].reshape(-1, stride, 3).max(axis=1)  # keep the peaks
        thr = np.full_like(t, pb.threshold)
        sensing = pb.step_time < pb.final_start_s
        top = float(np.max(pb.finger_torque[sensing], initial=0.0))
        ymax = max(3.0 * pb.threshold, min(1.2 * top, 10.0 * pb.threshold))
        data = (t, tau[:, 0], tau[:, 1], tau[:, 2], thr)
        series = (
            {"label": "time (s)"},
            {"label": "thumb", "stroke": "#1f77b4", "width": 1.5},
            {"label": "finger 1", "stroke": "#ff7f0e", "width": 1.5},
            {"label": "finger 2", "stroke": "#2ca02c", "width": 1.5},
            {"label": "threshold", "stroke": "#d62728", "width": 1.5, "dash": [6, 4]},
        )
        scales = {"x": {"time": False}, "y": {"auto": False, "range": [0.0, ymax]}}
        title = f"|filtered finger torque| (N m); the pinch starts at {pb.final_start_s:.1f} s"
        if self._torque_plot is not None:
            self._torque_plot.remove()
        self._torque_plot = self.server.gui.add_uplot(
            data, series, title=title, scales=scales, aspect=1.6
        )
        self.torque_data = data

    def show_frame(self, t: float) -> None:
        """Put the recorded geoms where they were ``t`` seconds into the execution."""
        pb = self.playback
        if pb is None:
            return
        pos, wxyz = pb.frame(t)
        with self.server.atomic():
            for j, h in enumerate(self._rollout_handles):
                if h is not None:
                    h.position = tuple(pos[j])
                    h.wxyz = tuple(wxyz[j])
        self.shown_time = float(pb.time[pb.frame_index(t)])
        self.shown_phase = pb.phase_at(t)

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
