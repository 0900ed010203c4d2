"""The viewer's cloud component: load a cloud (or the simulated clutter), perceive it, and draw
the points by cluster, the table and each object's Gaussian as 1- and 2-sigma ellipsoids, in the
table frame (z up from the table, z = 0 on it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .page import Page

__all__ = [
    "CloudView",
    "simulated_clutter",
    "ellipsoid_pose",
    "quat_from_matrix",
    "object_label",
    "CLUSTER_COLOURS",
    "COLOUR_NAMES",
]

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
"""The clusters' colours, by label (cycled)."""
COLOUR_NAMES = ("blue", "orange", "green", "red", "purple", "brown", "pink", "olive", "cyan")
"""What :data:`CLUSTER_COLOURS` are called (the target list names each object by its colour)."""


def object_label(k: int) -> str:
    """The panel's name of object ``k`` (0-based): its number and its colour in the scene."""
    return f"object {k + 1} ({COLOUR_NAMES[k % len(COLOUR_NAMES)]})"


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
    return quat_from_matrix(vec), np.sqrt(np.maximum(val, 0.0))


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """``wxyz`` of a rotation matrix (MuJoCo's ``mju_mat2Quat``)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, np.float64).reshape(9))
    return q


class CloudView:
    """The perceived scene in the page. After :meth:`load`: ``perception``
    (:class:`gaussgrasp.Perception`), ``means``/``covs`` (the objects' Gaussians, table frame),
    ``source`` (what was loaded) and ``camera_input`` (the camera's position in the input
    frame)."""

    def __init__(self, page: Page):
        self.page = page
        self.perception = None
        self.means = np.zeros((0, 3))
        self.covs = np.zeros((0, 3, 3))
        self.source = ""
        self.camera_input = np.zeros(3)
        self.cloud_handle = None
        """The point cloud's scene node (``.visible`` shows or hides it)."""
        self.ellipsoid_handles: list = []
        """The objects' 1- and 2-sigma ellipsoids' scene nodes."""

    def add_toggles(self) -> None:
        """A "View" folder in the panel: show or hide the cloud and the ellipsoids."""
        gui = self.page.server.gui
        with gui.add_folder("View"):
            self.show_cloud_cb = gui.add_checkbox("Show the cloud", initial_value=True)
            self.show_ellipsoids_cb = gui.add_checkbox("Show the ellipsoids", initial_value=True)

        @self.show_cloud_cb.on_update
        def _(_event) -> None:
            if self.cloud_handle is not None:
                self.cloud_handle.visible = bool(self.show_cloud_cb.value)

        @self.show_ellipsoids_cb.on_update
        def _(_event) -> None:
            for h in self.ellipsoid_handles:
                h.visible = bool(self.show_ellipsoids_cb.value)

    def load(self, cloud, T_world_camera=None, seed: int = 0, name: str | None = None) -> bool:
        """Perceive ``cloud`` (a path, an array, or None for :func:`simulated_clutter`) and draw
        it; False after an error, which the page shows. ``name``: what the status line calls
        it."""
        from gaussgrasp.io import CloudError, load_cloud
        from gaussgrasp.perception import perceive

        try:
            if cloud is None:
                points, T = simulated_clutter(seed)
                self.source = "simulated SR4000 clutter"
            elif isinstance(cloud, (str, Path)):
                points, T = load_cloud(cloud), T_world_camera
                self.source = Path(cloud).name
            else:
                points, T = np.asarray(cloud, np.float32), T_world_camera
                self.source = "array"
            kwargs: dict[str, Any] = dict(min_points=30)
            if T is not None:
                kwargs["camera_to_world"] = T
                self.camera_input = np.asarray(T, np.float64)[:3, 3]
            perception = perceive(points, **kwargs)
            if perception.num_objects == 0:
                raise ValueError("perception found no objects on the table")
        except (CloudError, FileNotFoundError, ValueError, OSError) as e:
            what = name or (str(cloud) if isinstance(cloud, (str, Path)) else "the cloud")
            self.page.fail(
                f"cannot use {what if cloud is not None else 'the simulated scene'}: {e}"
            )
            return False
        self.source = name or self.source
        self.perception = perception
        self._draw(points, T)
        return True

    def _draw(self, points, T) -> None:
        per, scene = self.perception, self.page.server.scene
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
        self.cloud_handle = scene.add_point_cloud(
            "/cloud", pts.astype(np.float32), colours, point_size=0.003, point_shape="circle"
        )
        lo, hi = pts[lab == 0].min(0), pts[lab == 0].max(0)
        centre = (lo + hi) / 2
        scene.add_box(
            "/table",
            dimensions=(float(hi[0] - lo[0]), float(hi[1] - lo[1]), 0.004),
            position=(float(centre[0]), float(centre[1]), -0.002),
            color=(170, 140, 110),
            opacity=0.5,
        )
        cam = self.page.server.initial_camera
        cam.look_at = (float(centre[0]), float(centre[1]), 0.05)
        cam.position = (float(centre[0]) + 0.35, float(centre[1]) - 0.75, 0.6)
        cam.up = (0.0, 0.0, 1.0)
        g = per.objects_in_table_frame()
        self.means, self.covs = np.asarray(g.mean, np.float64), np.asarray(g.cov, np.float64)
        for k in range(per.num_objects):
            wxyz, std = ellipsoid_pose(self.covs[k])
            c = tuple(int(v) for v in CLUSTER_COLOURS[k % len(CLUSTER_COLOURS)])
            for n_sigma, opacity in ((1, 0.75), (2, 0.25)):
                handle = scene.add_icosphere(
                    f"/objects/{k}/sigma{n_sigma}",
                    radius=1.0,
                    scale=tuple(float(n_sigma * s) for s in std),
                    wxyz=wxyz,
                    position=tuple(self.means[k]),
                    color=c,
                    opacity=opacity,
                    subdivisions=3,
                )
                self.ellipsoid_handles.append(handle)
