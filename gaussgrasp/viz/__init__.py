"""``gaussgrasp viz``: an interactive viser session of what the planner saw and chose.

The browser shows, in the table frame (z up from the table, z = 0 on it): the point cloud
coloured by cluster, the table plane, each object's Gaussian as 1-sigma and 2-sigma ellipsoids
(:mod:`.cloud`), the hand at the chosen grasp (its 10 points P0..P9 and the fingers' skeleton),
the best candidates of the sweep as small frames, and in the panel the cost landscape over beta x
delta for alpha = 0 (side) and alpha = pi/2 (top) (:mod:`.planner`). The panel chooses the
target, the sweep's size and the delta charge, re-plans, and adds obstacles as draggable gizmos
(each a Gaussian of ``OBSTACLE_STD``; dragging re-plans). "Execute in MJX" runs the grasp's
execution and plays it back on a timeline (:mod:`.player`).

    viewer = GraspViewer(cloud="scene.pcd", port=8080)   # or cloud=None: a simulated clutter
    viewer.grasp                                         # the grasp shown (gaussgrasp.plan's)
    viewer.server.sleep_forever()

Errors (an unreadable file, a cloud without a table, no objects) do not stop the server: they
are shown in the page (a notification to every client and the status text).
"""

from .cloud import CloudView as CloudView
from .cloud import ellipsoid_pose as ellipsoid_pose
from .cloud import simulated_clutter as simulated_clutter
from .page import Page as Page
from .planner import OBSTACLE_STD as OBSTACLE_STD
from .planner import PlannerPanel as PlannerPanel
from .planner import cost_landscape as cost_landscape
from .player import SIM_TARGET_XY as SIM_TARGET_XY
from .player import PlaybackPanel as PlaybackPanel
from .viewer import GraspViewer as GraspViewer
