"""``GraspViewer``: the viser session, composed of its components (as viser composes
``ViserUrdf``): the page (status and errors), the cloud, the planner panel and the playback."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..types import Grasp
from .cloud import CloudView
from .page import Page
from .planner import PlannerPanel
from .player import PlaybackPanel

__all__ = ["GraspViewer"]


class GraspViewer:
    """The viser session. ``cloud``: a file path, an (H, W, 3) / (N, 3) array, or None for
    :func:`gaussgrasp.viz.simulated_clutter`; ``T_world_camera`` for an array given in its
    camera frame; ``name``: what the status line calls the cloud (default: the file's name).
    Its parts: ``page`` (:class:`Page`: the server, the status line and errors),
    ``cloud`` (:class:`CloudView`), ``planner`` (:class:`PlannerPanel`) and ``player``
    (:class:`PlaybackPanel`)."""

    def __init__(
        self,
        cloud: str | Path | np.ndarray | None = None,
        *,
        port: int = 8080,
        host: str = "127.0.0.1",
        T_world_camera: np.ndarray | None = None,
        seed: int = 0,
        verbose: bool = False,
        name: str | None = None,
    ):
        import viser

        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.page = Page(self.server)
        self.cloud = CloudView(self.page)
        self.planner = PlannerPanel(self.page, self.cloud)
        self.player = PlaybackPanel(self.page, self.cloud, self.planner)
        self.planner.on_scene_change.append(self.player.clear)
        self.cloud.add_toggles()
        if self.cloud.load(cloud, T_world_camera, seed, name):
            self.planner.show_targets()
            self.page.status(f"{self.cloud.source}: {self.cloud.perception.num_objects} objects")
            self.planner.replan()

    @property
    def error(self) -> str | None:
        """The page's last error (None: the last action succeeded)."""
        return self.page.error

    @property
    def perception(self):
        """The perceived scene (:class:`gaussgrasp.Perception`; None after a loading error)."""
        return self.cloud.perception

    @property
    def grasp(self) -> Grasp | None:
        """The grasp shown (``gaussgrasp.plan``'s for the current target and obstacles)."""
        return self.planner.grasp

    def replan(self) -> Grasp | None:
        """Plan again (see :meth:`PlannerPanel.replan`)."""
        return self.planner.replan()

    def execute(self, wait: bool = True):
        """Execute the shown grasp in MJX (see :meth:`PlaybackPanel.execute`)."""
        return self.player.execute(wait)
