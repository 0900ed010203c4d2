"""The viewer's planner component: the panel's target, sweep size, delta charge, Re-plan and
obstacle buttons and cost landscape, and in the scene the hand at the chosen grasp, the best
candidates of the sweep and the added obstacles (draggable gizmos; dragging re-plans)."""

from __future__ import annotations

import math
import time

import jax.numpy as jnp
import numpy as np

from ..cost import vertical_tilt
from ..hand import hand_rotation
from ..plan import grasp_cost, plan
from ..types import Grasp, Scene
from .cloud import CloudView, object_label, quat_from_matrix
from .page import Page

__all__ = ["PlannerPanel", "cost_landscape", "landscape_image", "OBSTACLE_STD"]

OBSTACLE_STD = 0.03
"""Standard deviation of an obstacle added with a gizmo, metres (isotropic)."""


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


def landscape_image(cost: np.ndarray, best=None, betas=None, deltas=None) -> np.ndarray:
    """Two panels (alpha = 0 | alpha = pi/2), beta down, delta across, log cost, grey where
    infeasible; the chosen grasp as a white cross; with ``betas`` / ``deltas`` (radians,
    metres) the axes are labelled, and a colour bar gives the log10 cost's range."""
    import matplotlib
    from PIL import Image, ImageDraw, ImageFont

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
    maps = np.concatenate([rgb[0], gap, rgb[1]], axis=1)
    maps = np.repeat(np.repeat(maps, 3, 0), 3, 1)  # crisp pixels at panel size
    if betas is None or deltas is None:
        return maps
    # axes, titles and a colour bar around the maps
    left, top, bottom, right = 34, 14, 26, 46
    h, w = maps.shape[:2]
    img = Image.new("RGB", (left + w + right, top + h + bottom), (255, 255, 255))
    img.paste(Image.fromarray(maps), (left, top))
    draw, font = ImageDraw.Draw(img), ImageFont.load_default()
    half = (w - 9) // 2  # one map's width (the gap is 9 pixels)
    for x0, title in ((left, "side (alpha 0)"), (left + half + 9, "top (alpha 90)")):
        draw.text((x0 + 2, 1), title, fill=(0, 0, 0), font=font)
        for frac, d in ((0.0, deltas[0]), (1.0, deltas[-1])):
            x = x0 + frac * (half - 1)
            draw.line([(x, top + h), (x, top + h + 3)], fill=(0, 0, 0))
            draw.text(
                (x - 8 if frac else x, top + h + 4), f"{100 * d:.0f}", fill=(0, 0, 0), font=font
            )
    draw.text(
        (left + 30, top + h + 14), "beta (deg) down, delta (cm) across", fill=(0, 0, 0), font=font
    )
    for frac, label in (
        (0.0, f"{np.degrees(betas[0]):.0f}"),
        (0.5, "0"),
        (1.0, f"{np.degrees(betas[-1]):.0f}"),
    ):
        y = top + frac * (h - 1)
        draw.line([(left - 4, y), (left - 1, y)], fill=(0, 0, 0))
        draw.text((2, y - 5), label, fill=(0, 0, 0), font=font)
    bar = (cmap(np.linspace(1, 0, h))[:, :3] * 255).astype(np.uint8)
    bar = np.repeat(bar[:, None], 8, 1)
    img.paste(Image.fromarray(bar), (left + w + 4, top))
    draw.text((left + w + 14, top - 2), f"{hi:.1f}", fill=(0, 0, 0), font=font)
    draw.text((left + w + 14, top + h - 10), f"{lo:.1f}", fill=(0, 0, 0), font=font)
    draw.text((left + w + 14, top + h // 2 - 5), "log10", fill=(0, 0, 0), font=font)
    return np.asarray(img)


class PlannerPanel:
    """Plans for the chosen target of ``cloud``'s scene and shows the result. State: ``target``
    (index), ``num_candidates``, ``delta_charge``, ``obstacles`` (added, by name: position),
    ``grasp`` and ``scene`` (the last plan's), ``replans``, ``last_plan_ms``,
    ``top_candidates`` ((alpha, beta, delta) of the best shown), ``hand_handles`` (the scene's
    10 hand points)."""

    def __init__(self, page: Page, cloud: CloudView):
        self.page, self.cloud = page, cloud
        self.target = 0
        self.num_candidates = 20_000
        self.delta_charge = 600.0
        self.obstacles: dict[str, np.ndarray] = {}
        self.grasp: Grasp | None = None
        self.scene: Scene | None = None
        self.replans = 0
        self.last_plan_ms = float("nan")
        self.top_candidates: list[tuple[float, float, float]] = []
        self.hand_handles: list = []
        self._compiled: set = set()  # (sweep size, continuous alphas) planned so far
        self.on_scene_change: list = []
        """Functions called when the target or the added obstacles change (the last execution
        was for another scene: the viewer clears it)."""
        self._build_gui()

    def _build_gui(self) -> None:
        gui = self.page.server.gui
        self.target_dd = gui.add_dropdown(
            "Target", (object_label(0),), initial_value=object_label(0)
        )
        self.candidates_sl = gui.add_slider(
            "Candidates", min=1_000, max=100_000, step=1_000, initial_value=self.num_candidates
        )
        self.charge_num = gui.add_number("Delta charge", initial_value=self.delta_charge, min=0.0)
        replan_btn = gui.add_button("Re-plan")
        obstacle_btn = gui.add_button("Add obstacle")
        clear_btn = gui.add_button("Clear obstacles")
        self.landscape = gui.add_image(
            np.full((270, 369, 3), 90, np.uint8),  # grey until the first plan
            label="cost over beta (down) x delta (across): side | top",
        )

        @self.target_dd.on_update
        def _(_event) -> None:
            if self.cloud.perception is None:
                return
            k = int(self.target_dd.value.split()[1]) - 1
            if k != self.target or self.grasp is None:
                self.set_target(k)

        replan_btn.on_click(lambda _event: self.press_replan())
        obstacle_btn.on_click(lambda _event: self.add_obstacle())
        clear_btn.on_click(lambda _event: self.clear_obstacles())

    def show_targets(self) -> None:
        """The target dropdown lists the perceived objects; the first is chosen."""
        n = self.cloud.perception.num_objects
        self.target_dd.options = tuple(object_label(k) for k in range(n))
        self.target_dd.value = object_label(0)

    def press_replan(self) -> Grasp | None:
        """The Re-plan button: take the panel's sweep size and delta charge, plan again."""
        self.num_candidates = int(self.candidates_sl.value)
        self.delta_charge = float(self.charge_num.value)
        return self.replan()

    def set_target(self, k: int) -> Grasp | None:
        """Plan for object ``k`` (0-based) as the target, the others its obstacles."""
        if self.cloud.perception is None or not 0 <= k < self.cloud.perception.num_objects:
            self.page.fail(f"no object {k + 1} to choose")
            return None
        if k != self.target:
            self._scene_changed()
        self.target = k
        label = object_label(k)
        if self.target_dd.value != label:
            self.target_dd.value = label  # its callback comes back here with the same k
        return self.replan()

    def add_obstacle(self, position=None) -> str | None:
        """A draggable obstacle Gaussian (isotropic, :data:`OBSTACLE_STD`), by default beside the
        target; dragging it re-plans. Returns its name (None without a scene)."""
        if self.cloud.perception is None:
            self.page.fail("no scene to add an obstacle to: nothing was perceived")
            return None
        server = self.page.server
        with self.page.lock:
            name = f"/obstacles/{len(self.obstacles)}"
            if position is None:
                m = self.cloud.means[self.target]
                position = (m[0] + 0.08, m[1] - 0.08, m[2])
            position = np.asarray(position, np.float64)
            self.obstacles[name] = position
            gizmo = server.scene.add_transform_controls(
                name, scale=0.12, position=tuple(position), disable_rotations=True
            )
            server.scene.add_icosphere(
                name + "/sphere", radius=2 * OBSTACLE_STD, color=(200, 60, 60), opacity=0.3
            )

            @gizmo.on_update
            def _(_event) -> None:
                self.obstacles[name] = np.asarray(gizmo.position, np.float64)
                self._scene_changed()
                self.replan()

        self._scene_changed()
        self.replan()
        return name

    def move_obstacle(self, name: str, position) -> None:
        """Move an added obstacle (what dragging its gizmo does) and re-plan."""
        with self.page.lock:
            if name not in self.obstacles:
                raise KeyError(f"no obstacle {name!r}")
            self.obstacles[name] = np.asarray(position, np.float64)
        self._scene_changed()
        self.replan()

    def clear_obstacles(self) -> None:
        """Remove every added obstacle and re-plan."""
        with self.page.lock:
            for name in self.obstacles:
                self.page.server.scene.remove_by_name(name)
            self.obstacles.clear()
        self._scene_changed()
        self.replan()

    def _scene_changed(self) -> None:
        for f in self.on_scene_change:
            f()

    def current_scene(self) -> Scene:
        """The perceived scene for the target, with the added obstacles (table frame)."""
        scene = self.cloud.perception.scene(self.target)
        for pos in self.obstacles.values():
            scene = scene.add_obstacle(pos, np.eye(3) * OBSTACLE_STD**2)
        return scene

    def replan(self) -> Grasp | None:
        """Plan for the current target, obstacles and options; update the hand, the candidates
        and the landscape. Returns the grasp (None after an error, which the page shows)."""
        if self.cloud.perception is None:
            return None
        with self.page.lock:
            # a sweep not planned before compiles (seconds): a new size, or the continuous alphas
            # of an inclined target (plan's alpha_mode 'auto'); say so in the page meanwhile
            notices = []
            try:
                scene = self.current_scene()
                program = (self.num_candidates, self._continuous(scene))
                if program not in self._compiled:
                    notices = self.page.loading(
                        "Planning", f"compiling the sweep of {self.num_candidates} candidates ..."
                    )
                t0 = time.perf_counter()
                grasp = plan(
                    scene, num_candidates=self.num_candidates, delta_charge=self.delta_charge
                )
                grasp.cost.block_until_ready()
                self.last_plan_ms = 1e3 * (time.perf_counter() - t0)
                betas, deltas, cost = cost_landscape(scene, delta_charge=self.delta_charge)
            except ValueError as e:
                self.page.fail(str(e))
                return None
            finally:
                for n in notices:
                    n.remove()
            self._compiled.add(program)
            self.page.error = None
            self.scene, self.grasp = scene, grasp
            self.replans += 1
            self._show_grasp(grasp)
            self._show_candidates(scene, betas, deltas, cost)
            # the cross marks the grasp on its map: only a side (0) or top (90 deg) grasp is on one
            a = float(grasp.alpha) / (math.pi / 2)
            best = None
            if min(abs(a), abs(a - 1.0)) < 1e-3:
                best = (
                    int(round(a)),
                    int(np.argmin(np.abs(betas - float(grasp.beta)))),
                    int(np.argmin(np.abs(deltas - float(grasp.delta)))),
                )
            self.landscape.image = landscape_image(cost, best, betas, deltas)
            self.page.status(self._summary(grasp))
            return grasp

    @staticmethod
    def _continuous(scene: Scene) -> bool:
        """The planner sweeps continuous alphas for this target (an inclined Gaussian)."""
        tilt = vertical_tilt(np.asarray(scene.target.cov, np.float64), np)
        return bool(tilt > math.radians(10.0))

    def _summary(self, grasp: Grasp) -> str:
        feas = "feasible" if bool(grasp.feasible) else "INFEASIBLE"
        return (
            f"{self.cloud.source}: {self.cloud.perception.num_objects} objects, target "
            f"{self.target + 1}, {len(self.obstacles)} added obstacles; grasp {feas}: "
            f"alpha {math.degrees(float(grasp.alpha)):.0f} deg, beta "
            f"{math.degrees(float(grasp.beta)):.0f} deg, delta "
            f"{100 * float(grasp.delta):.1f} cm, cost {float(grasp.cost):.3g} "
            f"({self.last_plan_ms:.0f} ms)"
        )

    def _show_grasp(self, grasp: Grasp) -> None:
        pts = np.asarray(grasp.finger_points, np.float64)
        sc = self.page.server.scene
        self.hand_handles = [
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
            wxyz=quat_from_matrix(np.asarray(grasp.rotation, np.float64)),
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
            wxyzs.append(quat_from_matrix(R))
            positions.append(target - deltas[d] * R[:, 2])
        if positions:
            self.page.server.scene.add_batched_axes(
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
