"""MuJoCo / MJX side of gaussgrasp: the simulated time-of-flight camera (``sim.tof``), the arm,
hand and object models (``sim.models``, ``sim.objects``; the paper's 15 objects in
``sim.paper_objects``), the Sec. VI grasp execution with torque
sensing and re-planning (``sim.control``, ``sim.episode``), randomized trials
(:func:`run_trials` with a :class:`TrialConfig`; ``sim.tasks.transport_config()`` carries the
object to a place past obstacles), the
closed loop's camera (``sim.camera``), clearing a cluttered table (``sim.tasks.clear_tables``),
clutter removal on VGN's and GIGA's protocol (:func:`sim.removal.clutter_removal`; VGN itself
beside it, ``sim.peers``),
one execution kept for playback (``sim.playback``, what ``gaussgrasp viz`` shows) and the demo
(``sim.demo``). ``sim`` imports
``gaussgrasp``; ``gaussgrasp`` imports ``sim`` only inside the viewer's and demo's functions.

    import sim
    results = sim.run_trials(["Nivea Shower gel", "Tape roll"], trials_per_object=10, seed=0)
    print(results.to_markdown())
"""

import os as _os
import sys as _sys

# MuJoCo's offscreen renderer (sim.clips) without a display: EGL, chosen when MuJoCo is imported
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from . import collide as _collide  # noqa: E402, F401  (MJX collides cylinders with boxes)
from . import newton as _newton  # noqa: E402, F401  (MJX's elliptic Newton step, per contact block)
from ._mjx import mjx as _mjx  # noqa: E402, F401  (first: MJX without its Warp notice, sim._mjx)
from .config import TrialConfig as TrialConfig
from .episode import EpisodeConfig as EpisodeConfig
from .episode import EpisodeParams as EpisodeParams
from .objects import ObjectSpec as ObjectSpec
from .objects import object_names as object_names
from .objects import stand_in_objects as stand_in_objects
from .objects import table_i_objects as table_i_objects
from .parts import Part as Part
from .removal import RemovalOptions as RemovalOptions
from .removal import clutter_removal as clutter_removal
from .results import RoundView as RoundView
from .results import TrialResults as TrialResults
from .trials import run_trials as run_trials
