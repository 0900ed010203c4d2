"""The episode's settings: :class:`EpisodeConfig` (static: what changes the program's shape) and
:class:`EpisodeParams` (the numbers, grouped by stage: every one is an argument of the compiled
program, so changing it never recompiles; ``retry`` and the hold's step factor included).

The groups are frozen dataclasses of plain numbers with defaults, registered as pytrees: a user
writes ``EpisodeParams(contact=ContactRules(target_margin=0.1))`` or
``params.replace(**{"contact.target_margin": 0.1})``, tyro parses them as nested options, and the
executor turns every number into a device array at its call (:func:`as_arrays`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Annotated, Any, Literal

import jax
import jax.numpy as jnp
import tyro

from gaussgrasp.plan import SearchParams

from .. import control
from ..grippers import Gripper, HandDims, ParallelJawDims
from ..models import PINCH_HAND

__all__ = [
    "BETA_RANGE",
    "EpisodeConfig",
    "EpisodeParams",
    "ApproachParams",
    "TransitParams",
    "SensingParams",
    "ContactRules",
    "GripParams",
    "TransportParams",
    "as_arrays",
]

BETA_RANGE = (-1.2, 1.2)
"""The planner's beta range in the simulation, radians: the arm stands on the -y side, and IK
reaches side grasps that approach within about 70 degrees of +y (wider ones mostly not)."""


def _params(cls):
    """A frozen dataclass registered as a pytree of its fields, checked where they are numbers
    (under ``jit`` the same class holds tracers, which are not checked)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


def _known(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _check(obj, *, positive=(), finite=(), flags=()) -> None:
    """Every number field of ``obj`` is finite and >= 0, but those in ``finite`` (any sign) and
    ``positive`` (> 0); those in ``flags`` are True or False."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        where = f"{type(obj).__name__}.{f.name}"
        if f.name in flags:
            if not isinstance(v, (bool, jax.Array)) and _known(v):
                raise ValueError(f"{where} must be True or False; got {v!r}")
            continue
        if not _known(v):
            continue
        if not math.isfinite(v):
            raise ValueError(f"{where} must be a finite number; got {v!r}")
        if f.name in positive and v <= 0:
            raise ValueError(f"{where} must be positive; got {v!r}")
        if f.name not in finite and f.name not in positive and v < 0:
            raise ValueError(f"{where} must be a finite number >= 0; got {v!r}")


@_params
class ApproachParams:
    """The straight approach from the pre-grasp pose and its back-off."""

    pre_distance: float = 0.13
    """Metres: the pre-grasp pose stands this far behind the grasp along the approach axis (the
    planner's ``approach_distance`` is set to the same in :class:`EpisodeParams`' default)."""
    speed: float = 0.08
    """m/s: the approach's goal moves along the approach axis this fast."""
    lag: float = 0.015
    """Metres: the goal moves on only while the palm is this close to it (a hand held back does
    not leave its goal running ahead)."""
    windup: float = 0.06
    """Radians: on the approach the joints' servo targets stay this close to the joints (0.3
    elsewhere): a hand held back builds up no push that surges when a finger slips past."""
    retreat_distance: float = 0.06
    """Metres: after a felt collision the hand backs off this far along the approach axis."""
    reach_tolerance: float = 0.01
    """Metres: IK must come this close to a grasp pose (and to its pre-grasp pose) for it to count
    as reachable."""
    clearance: float = 0.0
    """Mahalanobis distance: a candidate whose hand points, moved back 3-12 cm along its approach,
    come this close to a perceived obstacle has its way in blocked; the best reachable candidate
    with a clear way is taken when there is one (:func:`gaussgrasp.plan.way_in_clear`). 0: off."""
    from_here: bool = False
    """True: a grasp counts as reachable only if IK reaches it and its pre-grasp pose from the
    arm's current joints; False: from them or from the arm's other start configuration (the
    choice then prefers, within 2% of the best cost, a grasp reached from here). The controller
    moves locally from the current joints, and it stalls short of many poses that IK reaches
    only from the other start ('grasp pose not reached'). Given grasps (another planner's) are
    held to the same rule."""

    def __post_init__(self):
        _check(self, positive=("speed", "lag", "windup"), flags=("from_here",))


@_params
class TransitParams:
    """The vector field's way from where the hand is to the pre-grasp pose."""

    via_height: float = 0.0
    """Metres: the hand first goes this far above the pre-grasp pose, then down to it."""
    clearance: float = 0.03
    """Metres: while the palm is more than ``near`` from the pre-grasp pose horizontally, the
    hand's lowest point keeps this far above the 2-sigma top of every perceived obstacle near the
    rest of its way (:func:`sim.episode.transit.hand_floor`): it rises first, then crosses.
    Negative: off."""
    near: float = 0.08
    """Metres: horizontally this close to the pre-grasp pose the clearance no longer holds the
    hand up."""
    stall_time: float = 0.75
    """Seconds: a transit that has not come 5 mm closer in this long goes on in joint space,
    straight to the IK solution of the pre-grasp pose (the repellers still act), unless it
    stalled within ``stall_approach`` of the pre-grasp pose (then the approach begins)."""
    stall_approach: float = 0.03
    """Metres: a stall this close (and within 0.1 rad) to the pre-grasp pose begins the approach
    instead of the joint-space transit. 0: joint space there too."""
    stall_turn: float = 0.26
    """Radians: a transit whose rotation error has grown this far above its smallest so far is
    stalled too (a wrist joint at its limit while the arm moves on). Large: never."""

    def __post_init__(self):
        _check(self, finite=("clearance",))


@_params
class SensingParams:
    """The finger joint torques and what a felt contact becomes (Eq. 13)."""

    torque_threshold: float = 0.02
    """N m, on the filtered torque of any joint of a finger: above it the finger feels a
    contact."""
    filter_tau: float = 0.02
    """Seconds: the first-order low-pass filter's time constant."""
    torque_noise: float = 0.003
    """N m, one sigma, added to every raw torque sample."""
    contact_std: float = 0.015
    """Metres: the std of a felt contact's obstacle Gaussian (Eq. 13)."""
    contact_column: bool = False
    """A felt contact's obstacle reaches down to the table: what a finger hits on a tabletop
    stands on the table, so its Gaussian spans the column from the table to the contact (mean
    half way, vertical std that column's height over sqrt(12), as a box's; never below
    ``contact_std``), horizontally ``contact_std``. False: the paper's Gaussian at the finger's
    position (Eq. 13), which a re-plan's grasp pose, lower than where the finger was stopped on
    its way in, may not reach: the hand comes down the same way again."""

    def __post_init__(self):
        _check(self, positive=("torque_threshold", "filter_tau"), flags=("contact_column",))


@_params
class ContactRules:
    """Which felt contacts are collisions (:func:`sim.episode.contact.classify`)."""

    expected_contacts: bool = True
    """A finger that touches the believed target is not a collision: the approach goes on.
    False: every felt contact is an obstacle (the paper's rule)."""
    target_margin: float = 0.08
    """Metres: a contact this close to the believed target's 2-sigma footprint (horizontally)
    and below its 2-sigma top plus this is the target's."""
    table_margin: float = 0.008
    """Metres: a contact whose fingertip is this close above the believed table plane (past the
    phalanx's radius) is the table's. Negative: off, the paper's rule."""
    nearest_contact: bool = False
    """A contact within ``target_margin`` is the target's only if its fingertip is no nearer a
    believed obstacle's footprint."""
    oracle: bool = False
    """An experiment, not a sensor: a felt contact is a collision exactly when the finger touches
    an obstacle in the simulation (the bound of what any rule can give the re-plan)."""
    blocked_time: float = 1e9
    """Seconds: a finger pressed while the approach's palm has not come 5 mm further for this
    long is not excused by ``target_margin``: the pinch begins there if the hand is round the
    target (``blocked_pinch``), else it is a collision. Large: never."""
    blocked_margin: float = 0.0
    """Metres: with ``blocked_time``, a fingertip this close to the target's 2-sigma footprint
    stays the target's however long the palm is held back."""
    blocked_pinch: bool = True
    """With ``blocked_time``: a blocked hand round the believed target's centre begins the pinch
    where it is (True) or backs off and re-plans (False)."""
    blocked_pinch_within: float = 1e9
    """Metres: the blocked hand begins the pinch only while its palm is this close to the grasp
    pose. Large: no limit."""

    def __post_init__(self):
        flags = ("expected_contacts", "nearest_contact", "oracle", "blocked_pinch")
        _check(self, finite=("table_margin",), flags=flags)


@_params
class GripParams:
    """The 3-finger pinch, the lift and the hold."""

    torque: float = 0.5
    """N m: each finger joint closes with at most this torque (the thumb's: times
    ``thumb_ratio``)."""
    thumb_ratio: float = 2.0
    """The thumb opposes the two fingers: with 2 the pinch's forces on the object balance."""
    latch: bool = True
    """From the lift on, a finger joint pushed open past where the pinch left it closes with more
    than its grip torque (a spring); False: a constant torque."""
    torque_per_litre: float = 0.0
    """N m per litre of the perceived target (its Gaussian's box, ``sqrt(12)^3 sqrt(det cov)``):
    with it, each joint closes with ``min(torque, max(min_torque, torque_per_litre x
    volume))``, a light hand for a small object (a 10 g paper cup is thrown out of a pinch
    strong enough for a 700 g teapot); 0: ``torque`` for every object."""
    min_torque: float = 0.1
    """N m: the least closing torque with ``torque_per_litre``."""
    preshape: bool = False
    """Before the pinch, open the 3-finger hand's base joints outward as far as the believed
    target's width across the hand needs (:func:`sim.episode.step.preshape`): a straight hand's
    fingertips clear 11.2 cm, less than the Green Teapot's 12 cm body. False: straight."""
    preshape_margin: float = 0.01
    """Metres: with ``preshape``, each fingertip's clearance past the target's 2-sigma width."""
    max_preshape: float = 0.3
    """Radians: with ``preshape``, the most a base joint opens (the joints' range ends at -0.3)."""
    preshape_rate: float = 0.2
    """rad/s: with ``preshape``, the fingers' servo targets move toward the opened hand at most
    this fast, so that the hand's own opening is not felt as a collision: a finger servo moving
    at rate r loads its joint with about its damping times r (0.05 N m s/rad x 0.2 rad/s =
    0.01 N m, half of ``SensingParams.torque_threshold``); a step to 0.3 rad reads 0.25 N m."""
    lift_height: float = 0.10
    """Metres: the lift; success is the object's centre above half of it at the end."""
    hold_step_factor: int = 1
    """The hold's physics steps (after the lift) are this many times the model's 1/240 s (1 to
    4; the hand holds still then). 1: every step 1/240 s, which ``record`` needs."""

    def __post_init__(self):
        _check(self, positive=("preshape_rate",), flags=("latch", "preshape"))
        f = self.hold_step_factor
        if isinstance(f, bool) or (_known(f) and not (isinstance(f, int) and 1 <= f <= 4)):
            raise ValueError(
                f"GripParams.hold_step_factor must be an integer from 1 to 4; got {f!r}"
            )


@_params
class TransportParams:
    """Carrying the held object to a place past obstacles (``EpisodeConfig.transport_time``)."""

    drop_position: tuple[float, float, float] = (-0.25, -0.05, 0.75)
    """Metres, world: where the object is put down (x, y of its centre; z is not used)."""
    drop_tolerance: float = 0.05
    """Metres: a put-down object counts as placed this close to the place (horizontally),
    upright within 20 degrees, on the table and let go."""
    speed: float = 0.12
    """m/s: the attractor's speed limit while carrying."""
    repel_gain: float = 10.0
    """1/s: the repellers' gain while carrying."""
    margin: float = 0.05
    """Metres: the repellers' margin while carrying (the perceived obstacles are some 3 cm off)."""

    def __post_init__(self):
        _check(self)
        d = self.drop_position
        if isinstance(d, tuple) and all(_known(v) for v in d):
            if len(d) != 3 or not all(math.isfinite(v) for v in d):
                raise ValueError(f"drop_position must be 3 finite numbers; got {d!r}")


def _default_search() -> SearchParams:
    return SearchParams.create(beta_range=BETA_RANGE, approach_distance=0.13)


@_params
class EpisodeParams:
    """Every number of one episode, by stage."""

    approach: ApproachParams = ApproachParams()
    transit: TransitParams = TransitParams()
    sensing: SensingParams = SensingParams()
    contact: ContactRules = ContactRules()
    grip: GripParams = GripParams()
    transport: TransportParams = TransportParams()
    retry: bool = True
    """A felt collision backs off and re-plans (the closed loop); False: the blind grasp, which
    goes on and gets the same time. One compiled program serves both."""
    control: Annotated[control.ControlParams, tyro.conf.Suppress] = dataclasses.field(
        default_factory=control.ControlParams.create
    )
    """The vector field's and the IK's gains."""
    search: Annotated[SearchParams, tyro.conf.Suppress] = dataclasses.field(
        default_factory=_default_search
    )
    """The planner's (beta in :data:`BETA_RANGE`, the cost's approach from the default
    ``pre_distance``; set its ``approach_distance`` too when changing that)."""

    def replace(self, **changes: Any) -> EpisodeParams:
        """A copy with fields changed by their dotted paths: ``replace(**{"contact.target_margin":
        0.1, "retry": False})``. An unknown path is a ``TypeError`` that names it."""
        out = self
        for path, value in changes.items():
            out = _replace_path(out, path.split("."), value, path)
        return out


def _replace_path(obj, parts: list[str], value, path: str):
    names = {f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else set()
    if parts[0] not in names:
        raise TypeError(f"unknown parameter {path!r}; {type(obj).__name__} has {sorted(names)}")
    if len(parts) > 1:
        value = _replace_path(getattr(obj, parts[0]), parts[1:], value, path)
    return dataclasses.replace(obj, **{parts[0]: value})


def as_arrays(tree):
    """``tree`` with its Python numbers as device arrays (bools as bool, other numbers as
    float32), the form the compiled program takes: the same program for any values."""

    def leaf(x):
        if isinstance(x, bool):
            return jnp.asarray(x)
        if isinstance(x, numbers.Real):
            return jnp.asarray(x, jnp.float32)
        return x

    return jax.tree.map(leaf, tree)


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """What changes the program's shape (static: a new value compiles a new program)."""

    max_attempts: int = 3
    """Approaches at most (1 + re-plans); the blind grasp has one, in the same time."""
    attempt_time: float = 4.5
    """Seconds of simulation per attempt: the attempts take ``max_attempts * attempt_time`` in
    all, however they share it."""
    replan_interval: float = 0.5
    """Seconds: a world whose back-off is done re-plans at the next multiple of this."""
    close_time: float = 1.0
    """Seconds of the pinch."""
    lift_time: float = 1.5
    """Seconds of the lift."""
    hold_time: float = 10.0
    """Seconds of the hold."""
    num_candidates: int = 4096
    """The planner's grid size per re-plan."""
    ik_iterations: int = 60
    """Damped least squares iterations of the reachability check."""
    record: bool = False
    """Keep per-step traces (raw and filtered finger torques, phase, object height, qpos)."""
    transport_time: float = 0.0
    """Seconds to carry the held object to ``TransportParams.drop_position`` after the hold (then
    ``release_time``). 0: no transport (Table I's grasp trials)."""
    release_time: float = 4.0
    """Seconds to lower the carried object (at most 50%), open the hand (20%) and withdraw
    (30%)."""
    object_hits_obstacles: bool = False
    """The target collides with the obstacles (always with transport). Off: a target pushed by
    the hand passes through an obstacle behind it, which only the hand touches."""
    gripper: Literal["pinch3", "parallel"] = "pinch3"
    """The simulated gripper on the arm: 'pinch3' (the paper's 3-finger hand,
    :class:`sim.grippers.HandDims`) or 'parallel' (a parallel jaw of ``jaw``'s dimensions)."""
    jaw: ParallelJawDims = ParallelJawDims()
    """The parallel jaw's dimensions (with ``gripper='parallel'``; default a Franka Hand's)."""
    hand: HandDims = PINCH_HAND
    """The 3-finger hand's record (with ``gripper='pinch3'``): its fingertips' ``tip_condim``
    (its sizes are the planner's ``HandModel``'s)."""

    def __post_init__(self):
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 1):
            raise ValueError(f"max_attempts must be an integer >= 1; got {self.max_attempts!r}")
        if self.gripper not in ("pinch3", "parallel"):
            raise ValueError(f"gripper must be 'pinch3' or 'parallel'; got {self.gripper!r}")
        if not isinstance(self.jaw, ParallelJawDims):
            raise TypeError(f"jaw must be a sim.grippers.ParallelJawDims; got {self.jaw!r}")
        if not isinstance(self.hand, HandDims):
            raise TypeError(f"hand must be a sim.grippers.HandDims; got {self.hand!r}")
        for name in ("attempt_time", "replan_interval", "close_time", "lift_time", "hold_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds; got {v!r}")

    def gripper_dims(self) -> Gripper:
        """The gripper's record (``gripper``: ``hand`` for 'pinch3', ``jaw`` for 'parallel')."""
        return self.jaw if self.gripper == "parallel" else self.hand

    def steps(self, seconds: float, dt: float) -> int:
        """Physics steps of ``seconds`` (at least one)."""
        return max(1, int(round(seconds / dt)))
