"""One world's episode as one pytree: :class:`EpisodeState`, its phases and stages, and the
per-step quantities that one stage hands the next (:class:`Command`, :class:`Felt`), as MJX's
``Data`` holds what ``fwd_position`` computed for ``fwd_velocity``."""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp
from jax import Array
from mujoco import mjx

import gaussgrasp as gg
from gaussgrasp.types import pytree_dataclass

__all__ = [
    "Phase",
    "Stage",
    "Command",
    "Felt",
    "CarryPlan",
    "EpisodeState",
    "PHASE_NAMES",
    "keep",
]


class Phase(enum.IntEnum):
    """Where the hand is in an attempt (and, after the attempts, in the transport)."""

    PRE = 0
    """Transit to the pre-grasp pose under the vector field."""
    APPROACH = 1
    """The straight approach from the pre-grasp pose to the grasp pose."""
    RETREAT = 2
    """Backing off after a felt collision."""
    READY = 3
    """At the grasp pose (or blocked round the target): the pinch comes next."""
    WAIT = 4
    """Backed off; waiting for the next re-plan slot."""
    STUCK = 5
    """No planned candidate is reachable."""
    VIA = 6
    """Transit's first leg, to ``via_height`` above the pre-grasp pose."""
    CARRY = 7
    """Carrying the held object to the place."""
    RELEASE = 8
    """Lowering it, opening the hand and withdrawing."""


PHASE_NAMES = (
    "pre-grasp",
    "approach",
    "retreat",
    "ready",
    "wait",
    "unreachable",
    "via",
    "carry",
    "release",
)
"""What each :class:`Phase` is called in traces and the viewer, by its value."""


class Stage(enum.IntEnum):
    """The episode's stages; one ``lax.while_loop`` of re-plan slots runs them all."""

    ATTEMPTING = 0
    """Plan, transit, approach, sense, back off, re-plan."""
    HOLDING = 1
    """The pinch, the lift and the hold."""
    CARRYING = 2
    """Carry, lower, release and withdraw (transport only)."""
    DONE = 3


@pytree_dataclass
class Command:
    """This step's reference, from the command stage: where the hand is and is told to go."""

    pos: Array
    """``(3,)`` the palm before the physics step, metres, world."""
    R: Array
    """``(3, 3)`` ``R_world_hand`` before the physics step."""
    goal: Array
    """``(3,)`` the attractor's goal, metres, world."""
    R_goal: Array
    """``(3, 3)`` the goal rotation."""
    J: Array
    """``(6, 7)`` the palm's Jacobian."""
    lift: Array
    """How much the transit's clearance holds the horizontal motion back (0 free, 1 held)."""
    close: Array
    """The fingers' closing command: 0 open, 1 closed."""

    @staticmethod
    def zeros() -> Command:
        z = jnp.float32(0.0)
        return Command(jnp.zeros(3), jnp.eye(3), jnp.zeros(3), jnp.eye(3), jnp.zeros((6, 7)), z, z)


@pytree_dataclass
class Felt:
    """This step's sensing, from the sense stage."""

    raw: Array
    """``(6,)`` the sensor channels with noise (:func:`sim.episode.contact.sensor_channels`)."""
    per_finger: Array
    """``(finger,)`` each finger's sensed number, N m (``Gripper.per_finger`` of the filtered
    channels: the pinch hand's larger |torque| of a finger's two joints)."""
    event: Array
    """A new collision was felt this step."""
    pinch_now: Array
    """A blocked hand round the target begins the pinch where it is."""

    @staticmethod
    def zeros(fingers: int = 3) -> Felt:
        return Felt(jnp.zeros(6), jnp.zeros(fingers), jnp.bool_(False), jnp.bool_(False))


@pytree_dataclass
class CarryPlan:
    """The transport's way from the end of the hold (:func:`sim.episode.carry.plan_carry`)."""

    p_hand_obj: Array
    """``(3,)`` the believed object's centre, hand frame."""
    prec_obj: Array
    """``(obstacle, 3, 3)`` the obstacles' repellers grown by the object (summed covariances)."""
    carry_goal: Array
    """``(3,)`` the palm with the object over the place at the carrying height."""
    lowered: Array
    """``(3,)`` the palm with the object set down."""
    back: Array
    """``(3,)`` backed out along the approach axis."""
    withdraw: Array
    """``(3,)`` and up."""
    rise: Array
    """``(3,)`` straight up first, to the carrying height."""
    stuck: Array
    """The attempts ended with no reachable grasp."""


@pytree_dataclass
class EpisodeState:
    """Everything one world's episode carries from step to step."""

    d: mjx.Data
    stage: Array
    """:class:`Stage`."""
    phase: Array
    """:class:`Phase`."""
    t: Array
    """Steps (of 1/240 s) in this stage."""
    t_phase: Array
    """Steps in this phase."""
    key: Array
    world: Array
    """The world's place in its vmapped batch: MJX-Warp keeps one contact pool for the whole
    batch, whose slots name their world (:func:`sim.episode.contact.contacts_of`); 0 with MJX's
    JAX backend."""
    # the plan and the attempts
    scene: gg.Scene
    """The planner's scene: the perceived one plus the felt contacts (Eq. 13)."""
    repellers: tuple[Array, Array]
    """:func:`sim.episode.transit.repellers` of ``scene`` (recomputed at a re-plan)."""
    p_grasp: Array
    R_grasp: Array
    q_goal: Array
    """The IK solution of the grasp, which the controller's null space heads for."""
    q_pre: Array
    """The IK solution of the pre-grasp pose (the joint-space transit's goal after a stall)."""
    attempts: Array
    """Approaches started (1 + re-plans)."""
    grasps_p: Array
    """``(max_attempts, 3)`` each attempt's grasp position (zeros: not started)."""
    grasps_R: Array
    contacts: Array
    """``(max_attempts, 3)`` where each attempt's collision was felt (NaN: none)."""
    unreachable: Array
    """No planned candidate was reachable at some attempt."""
    # the motion
    q_des: Array
    """The arm's servo targets."""
    s: Array
    """Metres the approach's goal has moved from the pre-grasp pose."""
    p_hold: Array
    """The goal of the retreat, the pinch, lift and hold (and, carrying, the carry's)."""
    best_err: Array
    """The smallest distance to the goal in this phase so far, metres."""
    best_rot: Array
    """The smallest rotation error to the goal in this phase so far, radians."""
    t_stall: Array
    """Steps since the distance last fell 5 mm below ``best_err``."""
    t_held: Array
    """Steps since the approach's palm last came 5 mm further along the approach axis."""
    best_progress: Array
    """The palm's furthest point along the approach axis from the pre-grasp pose, metres."""
    joint_mode: Array
    """This phase's transit has stalled and goes on in joint space."""
    # sensing
    filt: Array
    """``(6,)`` the low-pass filtered sensor channels."""
    collided: Array
    """A collision was felt in this attempt."""
    armed: Array
    """``(3,)`` the finger may report a collision (its torque has been below the threshold
    since the last re-plan)."""
    collisions: Array
    finger_collisions: Array
    """``(finger,)`` collision events per finger (thumb, finger1, finger2; or the two jaws)."""
    # the pinch, lift and hold
    start: Array
    """``(3,)`` where the palm was when the pinch began."""
    reached: Array
    """The hand was at the grasp pose when the pinch began."""
    final_start: Array
    """The step at which the pinch began."""
    grip: Array
    """``(finger joint,)`` the finger joints at the pinch's end (the latched grip's
    reference)."""
    z_end: Array
    """The object's height at the end of the hold, metres."""
    z_peak: Array
    """Its highest during the pinch, lift and hold."""
    steps: Array
    """Physics steps so far."""
    # what the hand did to the obstacles
    obstacle_steps: Array
    obstacle_steps_by: Array
    """``(3,)`` the steps of ``obstacle_steps`` by where the touch was
    (:data:`sim.episode.outcome.TOUCHED_BY`)."""
    obstacle_peak: Array
    obstacle_impulse: Array
    neighbour_peak: Array
    """``(neighbour,)`` Newtons: the hardest hand contact with each free neighbour so far."""
    target_peak: Array
    """Newtons: the hardest hand contact with the target so far."""
    # the transport (None without it)
    plan: CarryPlan | None
    risen: Array | None
    t_open: Array | None
    touch_steps: Array | None
    touch: Array | None
    """The hand or the carried object touches an obstacle in this step."""
    # per step
    cmd: Command
    felt: Felt
    pause: tuple | None
    """With ``record``: what the traces show of the attempts' time after their end."""
    given: tuple | None = None
    """``(position (3,), rotation (3, 3))``: a grasp chosen outside (another planner's, e.g.
    VGN's: ``Worlds.given_grasp``) that the first attempt executes instead of planning; None:
    the planner plans."""


def keep(done: Array, old, new):
    """``old`` where ``done``, else ``new``, leaf by leaf, for a state or any pytree holding one
    (``done`` a scalar, or one per world of a batch). MJX data go through ``Data.where``: under
    ``impl='warp'`` the contact pool is one for all worlds and stays ``new``'s."""

    def pick(a, b):
        if isinstance(a, mjx.Data):
            return b.where(done, a)
        return jnp.where(done, a, b)

    return jax.tree.map(pick, old, new, is_leaf=lambda x: isinstance(x, mjx.Data))
