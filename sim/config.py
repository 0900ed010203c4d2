"""One config tree for a run of trials: :class:`TrialConfig` (the worlds, the camera, the
episode's shape and numbers, the rounds and the task), and the cache of compiled episode
programs (:func:`executor_for`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from .camera import CameraOptions
from .episode import EpisodeConfig, EpisodeParams, Executor
from .episode.executor import IMPLS
from .meshes import TEMPLATE_MESH
from .models import COMPOUND_SLOTS, PRIMITIVE_SLOTS, ObjectSlots, arm_hand_model
from .objects import ObjectSpec
from .world import WorldOptions

__all__ = [
    "TrialConfig",
    "executor_for",
    "check_seed",
    "checked_config",
    "model_key",
    "object_slots",
]


@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """Everything a run of trials is told, as one nested dataclass (tyro parses it as nested
    options, ``--world.p-hidden 1``, ``--params.contact.target-margin 0.1``)."""

    world: WorldOptions = WorldOptions(perception="tof")
    """How the worlds are randomized and what the planner is given (default: the closed loop,
    the simulated SR4000 and ``perceive_frames``)."""
    camera: CameraOptions = CameraOptions()
    """The simulated capture and the perception (its calibration error is ``world``'s)."""
    episode: EpisodeConfig = EpisodeConfig()
    """The episode's shape: attempts, times, planner grid, recording, transport."""
    params: EpisodeParams = dataclasses.field(default_factory=EpisodeParams)
    """The episode's numbers, ``retry`` among them (arguments of the compiled program)."""
    rounds: int = 1
    """A failed trial repeats the whole action, the capture and perception included, from where
    the object ended up, up to this many times in all (perception 'tof' or 'exact')."""
    remember_contacts: bool = False
    """With 'tof': a later round's scene also holds the earlier rounds' felt contacts as
    obstacles (:func:`sim.rounds.remember_felt_contacts`)."""
    task: Literal["grasp", "transport"] = "grasp"
    """'grasp' (Table I) or 'transport' (Sec. VII: carry the object past obstacles to
    ``TransportParams.drop_position``; needs ``episode.transport_time > 0``:
    :func:`sim.tasks.transport_config`)."""
    vectorize: Literal["auto", "vmap", "map"] = "auto"
    """How the worlds run (:class:`sim.episode.Executor`)."""
    impl: Literal["jax", "warp"] = "jax"
    """MJX's backend: 'jax', or 'warp' (MuJoCo Warp, ``pip install gaussgrasp[warp]``; the
    worlds run as one vmapped batch; :class:`sim.episode.Executor`)."""

    def __post_init__(self):
        if not isinstance(self.rounds, (int, np.integer)) or self.rounds < 1:
            raise ValueError(f"rounds must be a positive integer; got {self.rounds!r}")
        if not isinstance(self.remember_contacts, (bool, np.bool_)):
            raise TypeError(
                f"remember_contacts must be True or False; got {self.remember_contacts!r}"
            )
        if self.task not in ("grasp", "transport"):
            raise ValueError(f"task must be 'grasp' or 'transport'; got {self.task!r}")
        if self.task == "transport" and self.episode.transport_time <= 0:
            raise ValueError("the transport task needs episode.transport_time > 0")
        if self.rounds > 1 and self.world.perception == "front_view":
            raise ValueError(
                "rounds > 1 needs perception 'tof' or 'exact' (a new view of the object)"
            )
        if self.vectorize not in ("auto", "vmap", "map"):
            raise ValueError(f"vectorize must be 'auto', 'vmap' or 'map'; got {self.vectorize!r}")
        if self.impl not in IMPLS:
            raise ValueError(f"impl must be 'jax' or 'warp'; got {self.impl!r}")
        if self.impl == "warp" and self.vectorize == "map":
            raise ValueError(
                "impl='warp' runs the worlds as one vmapped batch, not vectorize='map'"
            )

    def camera_options(self, world: WorldOptions | None = None) -> CameraOptions:
        """``camera`` with the calibration error of ``world`` (default: this config's; one
        source of it)."""
        world = self.world if world is None else world
        return dataclasses.replace(self.camera, calibration_deg=world.calibration_deg)


_EXECUTORS: dict[Any, Executor] = {}


def model_key(spec: ObjectSpec):
    """Objects with one key share a MuJoCo model: every object of parts (boxes, cylinders,
    compounds) is sized and placed per world, every mesh object's hull is per-world data of
    the mesh model (``sim.meshes``)."""
    return ("mesh",) if spec.shape == "mesh" else ("parts",)


def object_slots(specs: Sequence[ObjectSpec]) -> ObjectSlots:
    """The part slots a model needs for ``specs``: the primitive pair where every object is a
    box or a cylinder (not a compound, even of one part), else :data:`sim.models.COMPOUND_SLOTS` (grown where a custom compound
    has more parts of a kind), so that the paper's objects all share one compiled program."""
    counts = [s.slot_counts() for s in specs]
    # a compound's principal axes turn per world: its model's inertial frame is compiled off
    # the body's (sim.models.arm_hand_xml), which the primitive layout's is not
    if all(s.shape != "compound" for s in specs):
        return PRIMITIVE_SLOTS
    slots = COMPOUND_SLOTS
    for c in counts:
        slots = slots.union(c)
    return slots


def executor_for(
    specs: ObjectSpec | Sequence[ObjectSpec],
    config: EpisodeConfig,
    vectorize: str = "auto",
    num_obstacles: int = 3,
    num_neighbours: int = 0,
    impl: str = "jax",
) -> Executor:
    """The compiled program for a model that holds each of ``specs`` (one object or several of
    one :func:`model_key`), ``num_obstacles`` fixed obstacles and ``num_neighbours`` free
    neighbours (``WorldOptions.model_counts()``) and an episode config (cached: built once a
    process). The params (``retry``, the hold's step factor, every number) are its arguments:
    the closed loop and the blind grasp share it. ``impl``: MJX's backend ('jax' or 'warp')."""
    specs = [specs] if isinstance(specs, ObjectSpec) else list(specs)
    if not specs or len({model_key(s) for s in specs}) > 1:
        raise ValueError("executor_for needs objects that share one model (sim.model_key)")
    mesh = TEMPLATE_MESH if specs[0].shape == "mesh" else None
    slots = object_slots(specs) if mesh is None else None
    key = (model_key(specs[0]), slots, config, vectorize, num_obstacles, num_neighbours, impl)
    if key not in _EXECUTORS:
        model = arm_hand_model(
            hand=config.gripper_dims(),
            object_mesh=mesh,
            object_slots=PRIMITIVE_SLOTS if slots is None else slots,
            num_obstacles=num_obstacles,
            num_neighbours=num_neighbours,
            # the carried object must not pass through an obstacle
            object_hits_obstacles=config.transport_time > 0 or config.object_hits_obstacles,
        )
        _EXECUTORS[key] = Executor(model, config, vectorize=vectorize, impl=impl)
    return _EXECUTORS[key]


def check_seed(seed) -> None:
    """A ``ValueError`` naming the seed unless it is a non-negative integer (NumPy's and JAX's
    generators both take it)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")


def checked_config(config) -> TrialConfig:
    """``config``, or the default :class:`TrialConfig` for None; a ``TypeError`` naming what it
    is otherwise."""
    cfg = TrialConfig() if config is None else config
    if not isinstance(cfg, TrialConfig):
        raise TypeError(f"config must be a sim.TrialConfig; got {type(cfg).__name__}")
    return cfg
