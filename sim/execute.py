"""Sec. VI grasp execution as one jitted program over a batch of worlds.

For one world (vmapped over the batch in :func:`execute`):

1. plan (``gaussgrasp.plan.plan_seeds`` on the world's estimated scene) and take the best
   candidate that damped least squares IK reaches (the reachability check);
2. move to the pre-grasp pose ``pre_distance`` behind the grasp along the approach axis, under the
   vector field (point attractor, table plane and obstacle spheres as repellers) and DLS IK, at
   240 Hz; then approach in a straight line at ``approach_speed`` (its goal waits for a palm
   held back, ``approach_lag``, and the servo targets stay within ``approach_windup`` of the
   joints: no push builds up against the target);
3. sense: the six finger joint torques, with noise, low-pass filtered; a finger whose filtered
   torque exceeds ``torque_threshold`` while the hand moves in reports a collision, unless its
   tip is where the target is believed to be (within ``target_margin`` of the target's 2-sigma
   footprint and below its top): touching the target on the way in is expected, not a collision
   (``ExecParams.expected_contacts``; off, every contact is one, as in the paper); nor is a
   fingertip at the believed table plane (``table_margin``). With ``blocked_time`` (off by
   default) a finger pressed while the palm is held back that long is not excused: the pinch
   begins there if the hand is round the target, else it is a collision;
4. on a collision (with retries on): back off ``retreat_distance``, add the finger tip's position
   as an obstacle Gaussian (Eq. 13, std ``contact_std``), re-plan at the next multiple of
   ``replan_interval`` after the back-off, and approach again, at most ``max_attempts`` times in
   all; a finger reports again only once its torque has fallen below the threshold. Without
   retries the approach goes on blind;
5. the 3-finger pinch (each finger joint closes with at most ``grip_torque``), lift by
   ``lift_height``, hold for ``hold_time``. The pinch starts at the first ``replan_interval``
   slot's end at which the attempts are over (the hand at the grasp pose, no grasp reachable,
   or no attempt left), at the latest when the attempts' time is up. Success: the object is
   still lifted at the end;
6. with ``ExecConfig.transport_time > 0``: carry the object to the predefined place
   ``ExecParams.drop_position`` under the vector field (the perceived obstacles repel the palm, the
   fingers and the carried object's believed centre, and the push slides around them), lower it,
   open the hand and withdraw (``release_time``). ``Outcome.placed``: the object stands at the
   place; ``Outcome.transport_contact_steps``: steps in which the hand or the object touched an
   obstacle on the way (the model must let them collide: ``executor_for`` builds it so).

Nothing returns to Python per step: the whole episode is one ``lax.while_loop`` over
``replan_interval`` slots whose body is a ``lax.scan`` of simulation steps and, at the slot's
end, the re-plan of the worlds whose back-off is done. Every stage (attempts, pinch, lift, hold,
carry, release) runs through the same step function, its stage in the loop's state, so the
program holds one copy of the physics step, which its compile time is mostly spent on (the
tests' config on a 2-core CPU: trace and compile 151 s with a copy per stage, 115 s with one,
measured one after the other). On a CPU the worlds run one after the other through one
program of one world, whatever the batch's size; on a GPU as one vmapped batch. ``retry`` is an
argument of the program: the closed loop and the blind grasp of one config share it. Each world
is done when its last stage is (on a CPU each on its own; a vmapped batch's loop runs until its
last world is done, the others keeping their state); with ``record`` the traces show a world
whose attempts ended early as paused until their time is up, then the pinch.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float
from mujoco import mjx

import gaussgrasp as gg
from gaussgrasp.gaussian import whitening
from gaussgrasp.plan import SearchParams, make_grid, plan_seeds
from gaussgrasp.types import check_non_negative, pytree_dataclass

from . import control
from .models import FINGER_JOINTS, FINGER_KP, SITE_ORDER, hand_model_from_sites
from .world import MODEL_FIELDS, Worlds

__all__ = ["ExecConfig", "ExecParams", "Outcome", "Executor", "PHASES", "normal_forces"]

PRE, APPROACH, RETREAT, READY, WAIT, STUCK, VIA, CARRY, RELEASE = range(9)
_ATTEMPTING, _HOLDING, _CARRYING, _DONE = range(4)
"""The episode's stages (one ``lax.while_loop`` of re-plan slots runs them all)."""
_CORRIDOR = 0.06
"""Metres: an obstacle's footprint this close to the transit's horizontal line is on its way
(:meth:`Executor._transit_floor`)."""
BETA_RANGE = (-1.2, 1.2)
"""The planner's beta range in the simulation, radians: the arm stands on the -y side, and IK
reaches side grasps that approach within about 70 degrees of +y (wider ones mostly not)."""
PHASES = (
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


@dataclasses.dataclass(frozen=True)
class ExecConfig:
    """What changes the program's shape (static: a new value recompiles), but for ``retry`` and
    ``hold_step_factor``, which are arguments of the one compiled program."""

    max_attempts: int = 3
    attempt_time: float = 4.5
    """Seconds of simulation per attempt (move to pre-grasp, approach, back off): the attempts
    take ``max_attempts * attempt_time`` in all (the blind grasp, ``retry=False``, as long), however
    they share it: a slow transit goes on, a quick back-off re-plans early."""
    replan_interval: float = 0.5
    """Seconds: a world whose back-off after a felt collision is done re-plans at the next
    multiple of this (the attempts' time is one ``lax.scan`` of this many seconds' steps each;
    ``attempt_time``: a re-plan only at the end of an attempt's time)."""
    close_time: float = 1.0
    lift_time: float = 1.5
    hold_time: float = 10.0
    num_candidates: int = 4096
    """Planner grid size per re-plan."""
    ik_iterations: int = 60
    record: bool = False
    """Keep per-step traces (raw and filtered finger torques, phase, object height, qpos)."""
    retry: bool = True
    transport_time: float = 0.0
    """Seconds to carry the held object to ``ExecParams.drop_position`` after the hold (then
    ``release_time`` to lower it, open the hand and withdraw). 0: no transport, the object stays
    held (Table I's grasp trials)."""
    release_time: float = 4.0
    """Seconds to lower the carried object (at most 50%: the hand opens once the palm is down),
    open the hand (20%) and back out and up (30%)."""
    object_hits_obstacles: bool = False
    """The target collides with the obstacles (as in the transport task, always on there; each
    obstacle's solid is a capsule inside its cylinder: MJX has no box-cylinder collision). Off
    (Table I's default so far): a target pushed by the hand passes through an obstacle behind it,
    which only the hand touches."""
    hold_step_factor: int = 1
    """The hold's physics steps (after the lift, until ``hold_time`` is over) are this many times
    the model's 1/240 s: 2 simulates the 10 s hold in 1200 steps of 1/120 s instead of 2400 (a
    vmapped batch's program is as long as its slowest world's steps). 1: every step 1/240 s.
    The hand holds still then (no sensing, no re-plan); the servo targets and the contacts are
    what a longer step could change. Not with ``record`` (its traces are one per 1/240 s).
    Measured (Table I, 15 x 8, 2-core CPU, compile included): seed 1, 2 lifted the same 118
    trials as 1, execution 270 s instead of 355; seed 2, 116 against 117 (one Salt shaker lost in
    the second round, which starts where the first round's hold left things), 197 s instead of
    276, and a finger pressing an obstacle through the hold pushed it up to a third less; 4 lost
    two 20 g Sponges on seed 1 (116/120). On an H100, Table I 15 x 100 seed 0 (pre-registered,
    2026-12-22): 1449 against 1447 of 1500 lifted, the second round 52.0 s against 62.7 s, so
    ``benchmarks/table1.py`` holds in 1/120 s steps by default; this default stays 1, which
    ``record`` needs. The factor is an argument of the compiled program, as ``retry`` is:
    executors that differ only in it share one compile."""

    def __post_init__(self):
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 1):
            raise ValueError(f"max_attempts must be an integer >= 1; got {self.max_attempts!r}")
        f = self.hold_step_factor
        if not (isinstance(f, int) and not isinstance(f, bool) and 1 <= f <= 4):
            raise ValueError(f"hold_step_factor must be an integer from 1 to 4; got {f!r}")
        if f > 1 and self.record:
            raise ValueError(
                "hold_step_factor > 1 cannot be recorded: the traces are one per model step"
            )
        for name in ("attempt_time", "replan_interval"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds; got {v!r}")

    def steps(self, seconds: float, dt: float) -> int:
        return max(1, int(round(seconds / dt)))


@pytree_dataclass
class ExecParams:
    """The numbers of execution (array leaves: changing them does not recompile)."""

    control: control.ControlParams
    search: SearchParams
    """The planner's (default: beta in :data:`BETA_RANGE`, the cost's approach from
    ``pre_distance``)."""
    pre_distance: Float[Array, ""]
    via_height: Float[Array, ""]
    """Metres: the hand first goes this far above the pre-grasp pose, then down to it."""
    transit_clearance: Float[Array, ""]
    """Metres: on the way to the pre-grasp pose, while the palm is more than ``transit_near``
    from it horizontally, the hand's lowest point keeps this far above the 2-sigma top of every
    perceived obstacle near the rest of the way (within its 2-sigma footprint plus 6 cm of the
    line from the palm, or from a finger site, to where it would be at the pre-grasp pose, the
    hand not turning): it first rises, the horizontal motion held, and comes down only past
    them: the arm starts low in front of the table and swung its fingers, which lead the palm,
    into the obstacles between (simulated, 2-core CPU: 5 of 60 first attempts felt such a
    collision, 3 of them then failed). Until 2026-12-17 the floor held for
    the transit's first 2 s only, and the hand then came down across the obstacles (6 of 10
    failed first attempts of diagnose.py seed 6). A floor the arm cannot reach stalls the
    transit (``stall_time``: joint mode). Negative: off (straight to the pre-grasp pose under
    the repellers)."""
    transit_near: Float[Array, ""]
    """Metres: horizontally this close to the pre-grasp pose the clearance no longer holds the hand
    up (it goes down to a low pre-grasp pose)."""
    approach_speed: Float[Array, ""]
    approach_lag: Float[Array, ""]
    """Metres: the straight approach's goal moves on only while the palm is this close to it (a
    hand held back does not leave its goal running ahead)."""
    approach_windup: Float[Array, ""]
    """Radians: on the approach the joints' servo targets stay this close to the joints (0.3
    elsewhere): a hand held back by the target (its contact is expected) builds up no push that
    surges into it when a finger slips past (measured: the 3.5 cm Nivea and the Milk carton
    knocked over 8-12 cm in 0.25 s)."""
    retreat_distance: Float[Array, ""]
    torque_threshold: Float[Array, ""]
    """N m, on the filtered torque of any joint of a finger."""
    filter_tau: Float[Array, ""]
    """Seconds, first-order low-pass time constant."""
    torque_noise: Float[Array, ""]
    """N m, one sigma, added to every raw torque sample."""
    contact_std: Float[Array, ""]
    """Metres: the constant std of a felt contact's obstacle Gaussian (Eq. 13)."""
    grip_torque: Float[Array, ""]
    """N m: each finger joint closes with at most this torque (the thumb's: times
    ``thumb_grip_ratio``). 0.5 (was 0.8): the 20 g Sponge squeezed at 0.8 rose and tilted
    within the pinch and fell in the lift (``diagnose.py --timeline`` Sponge seed 2 world 3).
    Table I, 2-core CPU, the same worlds: seed 1 15 x 8 118/120 (0.8: 116), seed 2 117/120
    (114), seeds 3 and 4 15 x 4 54/60 and 58/60 (the same); 1 trial dropped in the four, as
    with 0.8."""
    thumb_grip_ratio: Float[Array, ""]
    """The thumb's joints close with this multiple of ``grip_torque``: the thumb opposes the two
    fingers, so with 2 the pinch's forces on the object balance (same phalanges, same torques
    per finger). With 1 the two fingers push the object toward the thumb and bend it open: a
    light object rides the thumb out of the hand as it lifts (simulated Sponge, 20 g, 2-core
    CPU: the thumb pushed open in the failures, the object tipped ~40 degrees in the hand)."""
    latch_grip: Array
    """From the lift on, a finger joint pushed open past where the pinch left it closes with
    more than its grip torque (its servo target stays at that position plus torque over kp: a
    spring), one that closes further keeps its grip torque: an object that slides along the
    grasp axis pushes one side open against a growing force. False:
    the target keeps following the joint (a constant torque, the pinch's own rule, with no
    restoring force: a light object crept along the grasp axis during the hold and was thrown
    out, simulated Sponge, 2-core CPU)."""
    lift_height: Float[Array, ""]
    reach_tolerance: Float[Array, ""]
    """Metres: IK must come this close to a grasp pose for it to count as reachable."""
    stall_time: Float[Array, ""]
    """Seconds: a transit to the pre-grasp pose that has not come 5 mm closer in this long (the
    vector field held by a joint limit, e.g. the wrist's roll on the way to a top-down grasp, or
    by its repellers) goes on in joint space, straight to the IK solution of the pre-grasp pose
    (the repellers still act), unless it stalled at the pre-grasp pose (``stall_approach``).
    Large: never."""
    stall_approach: Float[Array, ""]
    """Metres: a stall within this distance (and 0.1 rad) of the pre-grasp pose goes on to the
    approach, as one held there 2.5 s does, not in joint space: the straight way to the IK
    solution can swing the hand round through the wrist's limit into an obstacle beside
    (diagnose.py Butter box seed 1, world 6: held 1.3 cm and 5 degrees off a top grasp by the
    flange's roll at its limit, turned to 43 degrees in joint space, felt the obstacle, and again
    after the re-plan; the time ran out). Such a hand ends a little off the planned grasp pose
    (the four stalled Butter box worlds of ``test_a_stalled_transit_goes_on_in_joint_space``: 1
    reached it within ``reach_tolerance`` against 3 in joint space; all four lifted it; Table I
    seeds 1, 2 and 4 on the 2-core CPU trial by trial the same). 0: joint space there too (before
    2026-12-18)."""
    approach_clearance: Float[Array, ""]
    """Mahalanobis distance: a candidate whose hand points, moved back along its approach axis
    to where the approach passes (3-12 cm), come this close to a perceived obstacle's Gaussian
    has its way in blocked; the best reachable candidate with a clear way is taken when there is
    one (the paper's cost looks at the grasp pose only: a side grasp's approach ran the palm into
    a short visible obstacle on its line, diagnose.py Nivea seed 1 --p-hidden 1, world 0).
    0 (the default): off. Not on by default: measured at 2.0 on the 2-core CPU, closed loop,
    Table I seed 1 15 x 8 trial by trial the same (118/120), seed 2 116/120 against 117 (a Salt
    shaker), seed 1 15 x 4 with a hidden obstacle in every world 54/60 against 53: no measurable
    gain."""
    stall_turn: Float[Array, ""]
    """Radians: a transit to the pre-grasp pose whose rotation error has grown this far above
    its smallest so far goes on in joint space too (as a stalled one, ``stall_time``): the
    flange's roll at its limit, the vector field moved the hand on across the table while it
    turned away from the grasp's rotation, and it arrived at a top grasp's pre-grasp pose 55-100
    degrees off, its open thumb in the obstacle beside (diagnose.py Sponge seed 2 --timeline,
    3 of 8 worlds). Large: never."""
    target_margin: Float[Array, ""]
    """Metres: with ``expected_contacts``, a felt contact this close to the believed target's
    2-sigma footprint (horizontal) and below its 2-sigma top plus this margin is the target.
    8 cm (was 6): a fingertip landing on a low box's top or beside a target perceived 2-3 cm off
    was taken for an obstacle and re-planned (simulated, 2-core CPU: Table I 15 x 8, seed 1,
    113 -> 115 of 120 lifted, first attempt 102 both; seed 2: 113 both, first attempt 97 -> 100;
    `benchmarks/diagnose.py` Nivea, Salt shaker, Butter box x 16, seed 2: 41 -> 40 lifted, first
    attempt 32 -> 37)."""
    blocked_time: Float[Array, ""]
    """Seconds: with ``expected_contacts`` and retries on, a finger whose torque is above the
    threshold while the approach's palm has not come 5 mm further for this long is not excused
    by ``target_margin``: what holds the hand back that long is not the object it is to close
    round (a finger pressed on an occluded obstacle right behind the target passed for touching
    the target, and the hand pushed it until the attempts' time was up: diagnose.py seed 3,
    9-13 s, on the Water bottle and the Nivea gel, which the push then knocked over). With the
    believed target's centre between the palm and the fingertips along the approach the pinch
    begins where the hand is (the fingers are round the target, on what stands behind it);
    otherwise it is a collision: back off and re-plan. Large (the default): never. Not on by
    default: measured on the 2-core CPU, Table I seed 1 15 x 8, closed loop, against the default's
    118/120 lifted (first attempt 113), 2272 N s pushed on the obstacles in all: 1 s 116/120
    (111), 1585 N s (less in 6 trials, more in 2); 2 s 116/120 (111), 1125 N s (less 5, more 2);
    1 s with ``blocked_margin`` 1.5 cm trial by trial the same as without. A Nivea gel and a
    Butter box (1 s) or a Salt shaker (2 s) lost. Seed 2, 2 s: 116/120 (111) against 117 (111),
    2091 against 3604 N s (less in 4, more in 0), a Butter box lost that touched no obstacle (the
    box itself held the hand). It pushes less and lifts a little less."""
    blocked_margin: Float[Array, ""]
    """Metres: with ``blocked_time``, a finger whose tip is within this of the believed target's
    2-sigma footprint (and below its top plus this) stays the target's however long the palm is
    held back; 0: only the footprint itself."""
    blocked_pinch: Array
    """With ``blocked_time``: a blocked hand round the believed target's centre begins the pinch
    where it is (True, the default), or (False) every blocked finger is a collision: back off
    and re-plan, the felt contact an obstacle (Eq. 13), as the paper treats a contact.
    Measured (2-core CPU, Table I 15 x 8, closed loop, ``blocked_time`` 1 s, False): seed 8
    113/120 lifted, first attempt 104, trial by trial the default's lifts (first 108), 2493
    against 2543 N s pushed; seed 1 114/120 (first 107) against the default's 118 (113), 552
    against 2272 N s (lost besides the default's two: two Nivea gels, a Salt shaker, a Butter
    box). With ``approach_clearance`` 2 as well (the re-planned way in kept clear of the
    perceived obstacles): seed 8 115/120 (first 106; both lost Nivea gels lifted: their re-plans had run
    into a seen obstacle), 991 N s; seed 1 115/120 (first 108), 431 N s, lost besides the
    default's two (diagnose.py --like-table1): a Nivea gel that never reached a grasp pose and
    then lay fallen, a Salt shaker knocked over, a Butter box perceived 3.9 cm off whose re-plan
    came too late. Net -1 of 240: not kept."""
    blocked_pinch_within: Float[Array, ""]
    """Metres: with ``blocked_time`` and ``blocked_pinch``, the blocked hand begins the pinch
    where it is only while its palm is this close to the grasp pose; farther off the blocked
    finger is a collision (back off, re-plan). Large (the default): no limit. (A pinch begun
    4-6 cm short of a side grasp's pose knocked the Nivea gel over: diagnose.py --like-table1
    seed 8 trial 3, seed 10 trials 3 and 5; a Butter box perceived 4 cm off held a top grasp's
    thumb 2 cm short of its pose, and its re-plan ran out of time: seed 1 trial 114.) Measured
    at 3 cm with ``blocked_time`` 1 s and ``approach_clearance`` 2 (2-core CPU, Table I 15 x 8,
    closed loop): seed 8 115/120, trial by trial and push for push as with ``blocked_pinch`` off
    (no blocked hand was that close); seed 1 115/120 (first attempt 109 against 108), the same
    three trials lost, 517 against 431 N s. No gain: not kept."""
    table_margin: Float[Array, ""]
    """Metres: a felt contact whose fingertip is this close above the believed table plane (past
    the phalanx's radius) is the table, not an obstacle: not a collision, the approach goes on
    (the table is known; the vector field's planar repeller lifts the hand). Negative: off, the
    paper's rule."""
    expected_contacts: Array
    """A finger that touches the believed target does not count as a collision: the approach goes
    on. False: every felt contact is an obstacle (the paper's rule)."""
    nearest_contact: Array
    """With ``expected_contacts``: a felt contact within ``target_margin`` of the believed target
    is the target only if its fingertip is no nearer a believed obstacle (a perceived one, or an
    earlier felt contact): the distance to each one's 2-sigma footprint, horizontally, below its
    top plus 2 cm. Off (the default): the margin alone decides, and a finger pressing on a seen
    obstacle that stands within 8 cm of a small target passes for touching the target (a Salt
    shaker in diagnose.py seed 1: 11 s against a perceived obstacle, grasp pose not reached, no
    collision felt). Not on: measured on the 2-core CPU, Table I seed 1 15 x 8, closed loop
    113/120 lifted, first attempt 104, against 118 and 113 off (the target's own contacts near an
    obstacle re-plan too); the hand touched an obstacle in 24 trials against 22."""
    contact_oracle: Array
    """An experiment, not a sensor: a felt contact is a collision exactly when the finger touches
    an obstacle in the simulation (its geoms' contacts), whatever the believed target and table
    say: the upper bound of what any rule that tells the target's contacts from an obstacle's
    (``expected_contacts``, ``target_margin``) can give the re-plan. Default off. Measured on the
    2-core CPU, Table I seed 1 15 x 4 with a hidden obstacle in every world: 54/60 lifted (first
    attempt 46) against the default rule's 53 (51) and the blind grasp's 53; trial by trial
    against the blind grasp only the oracle 2, only blind 1: even a perfect rule buys the re-plan
    about one trial in 60 here."""
    drop_position: Float[Array, "3"]
    """Metres, world: where a transported object is put down (x, y of its centre; z is ignored,
    the object is lowered by ``lift_height`` from where it is carried)."""
    carry_speed: Float[Array, ""]
    """m/s: the attractor's speed limit while carrying (slower than in transit: the repellers must
    be able to hold the carried object off an obstacle)."""
    carry_repel_gain: Float[Array, ""]
    carry_margin: Float[Array, ""]
    """Metres: the repellers' margin while carrying (the perceived obstacles are some 3 cm off)."""
    drop_tolerance: Float[Array, ""]
    """Metres: a put-down object counts as placed when its centre is this close to the place
    (horizontally), it stands upright (within 20 degrees) on the table and the hand let it go."""

    @staticmethod
    def create(
        pre_distance: float = 0.13,
        via_height: float = 0.0,
        transit_clearance: float = 0.03,
        transit_near: float = 0.08,
        approach_speed: float = 0.08,
        approach_lag: float = 0.015,
        approach_windup: float = 0.06,
        retreat_distance: float = 0.06,
        torque_threshold: float = 0.02,
        filter_tau: float = 0.02,
        torque_noise: float = 0.003,
        contact_std: float = 0.015,
        grip_torque: float = 0.5,
        thumb_grip_ratio: float = 2.0,
        lift_height: float = 0.10,
        reach_tolerance: float = 0.01,
        stall_time: float = 0.75,
        stall_approach: float = 0.03,
        stall_turn: float = 0.26,
        approach_clearance: float = 0.0,
        target_margin: float = 0.08,
        blocked_time: float = 1e9,
        blocked_margin: float = 0.0,
        blocked_pinch: bool = True,
        blocked_pinch_within: float = 1e9,
        table_margin: float = 0.008,
        expected_contacts: bool = True,
        nearest_contact: bool = False,
        contact_oracle: bool = False,
        latch_grip: bool = True,
        drop_position=(-0.25, -0.05, 0.75),
        drop_tolerance: float = 0.05,
        carry_speed: float = 0.12,
        carry_repel_gain: float = 10.0,
        carry_margin: float = 0.05,
        control_params: control.ControlParams | None = None,
        search: SearchParams | None = None,
    ) -> ExecParams:
        vals = dict(
            pre_distance=pre_distance,
            via_height=via_height,
            transit_near=transit_near,
            approach_speed=approach_speed,
            approach_lag=approach_lag,
            approach_windup=approach_windup,
            retreat_distance=retreat_distance,
            torque_threshold=torque_threshold,
            filter_tau=filter_tau,
            torque_noise=torque_noise,
            contact_std=contact_std,
            grip_torque=grip_torque,
            thumb_grip_ratio=thumb_grip_ratio,
            lift_height=lift_height,
            reach_tolerance=reach_tolerance,
            stall_time=stall_time,
            stall_approach=stall_approach,
            stall_turn=stall_turn,
            approach_clearance=approach_clearance,
            target_margin=target_margin,
            blocked_time=blocked_time,
            blocked_margin=blocked_margin,
            blocked_pinch_within=blocked_pinch_within,
            drop_tolerance=drop_tolerance,
            carry_speed=carry_speed,
            carry_repel_gain=carry_repel_gain,
            carry_margin=carry_margin,
        )
        check_non_negative(**vals)
        if not math.isfinite(table_margin):
            raise ValueError(f"table_margin must be finite; got {table_margin!r}")
        vals["table_margin"] = table_margin
        if not math.isfinite(transit_clearance):
            raise ValueError(f"transit_clearance must be finite; got {transit_clearance!r}")
        vals["transit_clearance"] = transit_clearance
        drop = np.asarray(drop_position, np.float64)
        if drop.shape != (3,) or not np.all(np.isfinite(drop)):
            raise ValueError(f"drop_position must be 3 finite numbers; got {drop_position!r}")
        for k in (
            "approach_speed",
            "approach_lag",
            "approach_windup",
            "filter_tau",
            "torque_threshold",
        ):
            if vals[k] <= 0:
                raise ValueError(f"{k} must be positive; got {vals[k]}")
        return ExecParams(
            control=control_params or control.ControlParams.create(),
            search=search
            or SearchParams.create(beta_range=BETA_RANGE, approach_distance=pre_distance),
            expected_contacts=jnp.asarray(bool(expected_contacts)),
            nearest_contact=jnp.asarray(bool(nearest_contact)),
            contact_oracle=jnp.asarray(bool(contact_oracle)),
            latch_grip=jnp.asarray(bool(latch_grip)),
            blocked_pinch=jnp.asarray(bool(blocked_pinch)),
            drop_position=jnp.asarray(drop, jnp.float32),
            **{k: jnp.asarray(v, jnp.float32) for k, v in vals.items()},
        )


@pytree_dataclass
class Outcome:
    """What happened in each world (leading axis: world)."""

    success: Array
    attempts: Array
    """Approaches started (1 + re-plans)."""
    first_attempt_success: Array
    collisions: Array
    """Collision events detected (at most one per attempt)."""
    finger_collisions: Array
    """``(world, 3)``: events per finger (thumb, finger1, finger2)."""
    reached: Array
    """The hand reached a grasp pose before closing."""
    unreachable: Array
    """No planned candidate was reachable at some attempt."""
    object_height: Array
    """Final height of the object's centre above its start, metres."""
    object_qpos: Array
    """``(world, 7)``: the object's free joint at the end (centre, quaternion w x y z)."""
    lifted: Array
    held_up: Array
    """The object was above half the lift height at some step of the pinch, lift and hold
    (``held_up & ~lifted``: it was dropped)."""
    finite: Array
    """No NaN or inf in the state at the end of any re-plan slot and at the end."""
    grasp_position: Array
    """``(world, attempt, 3)``: the palm position of each attempt's grasp, metres, world."""
    grasp_rotation: Array
    """``(world, attempt, 3, 3)``: ``R_world_hand`` of each attempt's grasp."""
    contact_points: Array
    """``(world, attempt, 3)``: where each attempt's collision was felt (NaN: none)."""
    placed: Array
    """With transport: the object was lifted, carried and now stands at ``drop_position``
    (False without transport)."""
    transport_contact_steps: Array
    """With transport: 240 Hz steps in which the hand or the object touched an obstacle while
    carrying, lowering and withdrawing (0 without transport)."""
    obstacle_contact_steps: Array
    """240 Hz steps of the attempts, pinch, lift and hold in which the hand (palm or a phalanx)
    touched an obstacle, seen or not (penetration depth below zero): a blind grasp that presses
    on against an unseen obstacle counts its steps here (the obstacles are static bodies in the
    simulation, so a push that would knock a real one over costs the lift nothing)."""
    obstacle_peak_force: Array
    """Newtons: the largest normal force of one hand-obstacle contact in those steps (what the
    constraint solver applied: how hard the hand pressed, :func:`normal_forces`); 0 if none."""
    obstacle_impulse: Array
    """Newton-seconds: the hand-obstacle contacts' normal forces summed over those steps times
    the time step (a brush of 0.1 N for 1 s: 0.1; a finger pressing 10 N through the hold: 100)."""
    steps: Array
    """Physics steps the world ran until it was done (a vmapped batch runs as many as its
    slowest world: the largest of these)."""
    sim_time: Array
    """Seconds of simulated time at the end (``mjx.Data.time``): ``steps`` / 240 unless
    ``ExecConfig.hold_step_factor`` made the hold's steps longer."""
    traces: dict | None


@pytree_dataclass
class _State:
    d: mjx.Data
    q_des: Array
    q_goal: Array
    q_pre: Array
    """The IK solution of the pre-grasp pose (the joint-space transit's goal after a stall)."""
    phase: Array
    t_phase: Array
    s: Array
    p_grasp: Array
    R_grasp: Array
    p_hold: Array
    filt: Array
    grasps_p: Array
    """``(max_attempts, 3)``: each attempt's grasp position (zeros: not started)."""
    grasps_R: Array
    contacts: Array
    """``(max_attempts, 3)``: where each attempt's collision was felt (NaN: none)."""
    collided: Array
    armed: Array
    """``(3,)``: the finger may report a collision: its filtered torque has been below the
    threshold since the last re-plan (a finger still pressed against what it felt reports no
    second collision the moment the new approach starts)."""
    collisions: Array
    finger_collisions: Array
    attempts: Array
    unreachable: Array
    scene: gg.Scene
    repellers: tuple[Array, Array]
    """``_repellers(scene)``: recomputed only when the scene changes (at a re-plan)."""
    best_err: Array
    """The smallest distance to the goal in this phase so far, metres."""
    best_rot: Array
    """Radians: the smallest rotation error to the goal in this phase (``stall_turn``)."""
    t_stall: Array
    """Steps since the distance last fell 5 mm below ``best_err``."""
    t_held: Array
    """Steps since the approach's palm last came 5 mm further along the approach axis
    (:attr:`ExecParams.blocked_time`)."""
    best_progress: Array
    """Metres: the palm's furthest point along the approach axis from the pre-grasp pose in
    this phase."""
    joint_mode: Array
    """This phase's transit has stalled and goes on in joint space (:attr:`ExecParams.stall_time`)."""
    retry: Array
    """``ExecConfig.retry``, traced: the closed loop and the blind grasp are one program."""
    key: Array


def _penetrating(d, a, b) -> Array:
    """``(..., contact)``: ``d``'s contacts that penetrate (distance below zero) between a geom
    of the boolean mask ``a`` (``(..., ngeom)``: one row per set) and one of ``b`` (``(ngeom,)``),
    either way round."""
    cs = d._impl.contact if hasattr(d, "_impl") else d.contact
    g1, g2 = cs.geom[:, 0], cs.geom[:, 1]
    return ((a[..., g1] & b[g2]) | (a[..., g2] & b[g1])) & (cs.dist < 0.0)


def normal_forces(d, pyramidal: bool) -> Array:
    """``(contact,)``: the normal force (N) of each of the MJX data ``d``'s contacts, as MuJoCo's
    ``mj_contactForce`` gives it (the constraint solver's force of the contact's first row for
    elliptic cones, the sum of its pyramid's edges for pyramidal ones); 0 for a slot without
    constraint rows (``efc_address < 0``; a slot MJX keeps for a pair past its margin has rows,
    whose force is 0). Also reads MuJoCo C's ``MjData`` (its ``contact`` and ``efc_force``).
    ``pyramidal``: the model's
    ``opt.cone`` is ``mjCONE_PYRAMIDAL``."""
    impl = d._impl if hasattr(d, "_impl") else d
    cs, efc = impl.contact, impl.efc_force
    addr = cs.efc_address
    at = jnp.clip(addr, 0, efc.shape[-1] - 1)
    if pyramidal:  # condim 1: one row; condim n > 1: 2 (n - 1) edges, whose sum is the normal
        k = jnp.arange(10)
        rows = jnp.where(cs.dim == 1, 1, 2 * (cs.dim - 1))
        edge = efc[jnp.clip(at[:, None] + k[None], 0, efc.shape[-1] - 1)]
        f = jnp.sum(jnp.where(k[None] < rows[:, None], edge, 0.0), axis=1)
    else:
        f = efc[at]
    return jnp.where(addr >= 0, f, 0.0)


def _finger_torque(filt: Array) -> Array:
    """``(..., 3)``: each finger's larger |filtered torque| of its two joints (``filt``:
    ``(..., 6)``, the finger joints in ``FINGER_JOINTS``' order)."""
    return jnp.max(jnp.abs(filt.reshape(filt.shape[:-1] + (3, 2))), axis=-1)


def _footprint(g: gg.Gaussian) -> tuple[Array, Array]:
    """``(radius, top)`` of Gaussians (any leading axes): the radius of the 2-sigma footprint (a
    circle of the horizontal standard deviations' mean) and the height of the 2-sigma top."""
    c = g.cov
    r = 2.0 * jnp.sqrt(jnp.maximum(0.5 * (c[..., 0, 0] + c[..., 1, 1]), 0.0))
    return r, g.mean[..., 2] + 2.0 * jnp.sqrt(jnp.maximum(c[..., 2, 2], 0.0))


def _repellers(sc: gg.Scene) -> tuple[Array, Array]:
    """Centres and precisions of the repellers: the obstacles and, in transit, the target."""
    centres = jnp.concatenate([sc.obstacles.mean, sc.target.mean[None]])
    prec = jnp.linalg.inv(
        jnp.concatenate([sc.obstacles.cov, sc.target.cov[None]]) + 1e-8 * jnp.eye(3)
    )
    return centres, prec


class Executor:
    """The compiled execution program for one MuJoCo model (built once, reused for every batch of
    the same shape)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        config: ExecConfig = ExecConfig(),
        q_home=None,
        vectorize: str = "auto",
    ):
        """``vectorize``: 'vmap' runs the worlds as one batch (the GPU's way), 'map' one after the
        other through a one-world program (on a CPU, XLA runs MJX's vmapped solver some 60x
        slower per world than a loop of unbatched steps; one program serves every batch size),
        'auto' picks by the default backend."""
        if vectorize == "auto":
            vectorize = "map" if jax.default_backend() == "cpu" else "vmap"
        if vectorize not in ("vmap", "map"):
            raise ValueError(f"vectorize must be 'auto', 'vmap' or 'map'; got {vectorize!r}")
        self.vectorize = vectorize
        self.model = model
        self.config = config
        self.mx = mjx.put_model(model)
        self.kin = control.ArmKinematics.from_model(model)
        self.hand = hand_model_from_sites(model)
        self.dt = float(model.opt.timestep)
        self.grid = make_grid(config.num_candidates, continuous=False)
        self.site_ids = np.array([model.site(n).id for n in SITE_ORDER])
        self.phalanx_radius = float(model.geom_size[model.geom("thumb_distal").id, 0])
        self.obj_qadr = int(model.jnt_qposadr[model.joint("object").id])
        self.obj_body = int(model.body("object").id)
        self.finger_qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in FINGER_JOINTS])
        # the geoms whose contacts the transport counts: an obstacle against the hand or object
        names = [model.geom(g).name for g in range(model.ngeom)]
        self.obstacle_geom = np.array([n.startswith("obstacle") for n in names])
        self.carried_geom = np.array(
            [
                model.geom_contype[g] == 2 or model.geom_bodyid[g] == self.obj_body
                for g in range(model.ngeom)
            ]
        )
        # ... and Outcome.obstacle_contact_steps: an obstacle against the hand (palm, phalanges)
        self.hand_geom = np.array([model.geom_contype[g] == 2 for g in range(model.ngeom)])
        # ... and ExecParams.contact_oracle: each finger's (thumb, finger1, finger2) phalanges
        self.finger_geom = np.array(
            [
                [names[g].startswith(f + "_") for g in range(model.ngeom)]
                for f in ("thumb", "finger1", "finger2")
            ]
        )
        self.q_starts = start_configurations(self.kin)
        self.q_home = self.q_starts[0] if q_home is None else np.asarray(q_home, np.float32)
        # ExecConfig.retry and hold_step_factor are arguments, not constants: a closed-loop and a
        # blind executor of the same config, and its holds in longer steps, compile to the same
        # program (JAX's persistent cache shares it)
        self._jit = jax.jit(self._run)
        self._jit_one = jax.jit(self._run_one)

    def _slots(self) -> tuple[int, int]:
        """``(steps, slots)``: the attempts' time as ``slots`` scans of ``steps`` steps."""
        cfg = self.config
        # without retries too: the blind grasp gets the same time as the closed loop
        total = cfg.max_attempts * cfg.steps(cfg.attempt_time, self.dt)
        n = min(cfg.steps(cfg.replan_interval, self.dt), total)
        return n, -(-total // n)

    def attempt_steps(self) -> int:
        """Simulation steps of the attempts (before the pinch, lift and hold)."""
        n, slots = self._slots()
        return n * slots

    # ---------------------------------------------------------------- one world
    def _world_model(self, w: Worlds):
        return self.mx.tree_replace({name: getattr(w, name) for name in MODEL_FIELDS})

    def reach_seeds(self, p: ExecParams, scene: gg.Scene, q):
        """The planner's candidates for one scene (``plan_seeds``, best first) and how well IK
        reaches each from the joints ``q`` and from the start configurations. Returns ``(seeds,
        info)``; ``info``'s arrays have a leading seed axis: ``ok`` (grasp and pre-grasp poses
        both within ``reach_tolerance`` and 0.05 rad from one start), ``ok_here`` (from ``q``),
        ``q_goal`` / ``q_pre`` (the IK solutions from the first such start), and the best errors
        over the starts: ``grasp_err`` / ``pre_err`` (metres), ``grasp_rot_err`` /
        ``pre_rot_err`` (radians), ``clear`` (the way in keeps clear of the perceived
        obstacles, :attr:`ExecParams.approach_clearance`). ``benchmarks/diagnose.py`` prints
        them for a failed re-plan."""
        seeds = plan_seeds(scene, self.hand, p.search, self.grid)
        starts = jnp.concatenate([q[None], jnp.asarray(self.q_starts)])

        def solve(pos, R):
            return jax.vmap(
                lambda q0: control.solve_ik(
                    self.kin, q0, pos, R, p.control, self.config.ik_iterations
                )
            )(starts)

        def reach(pos, R):
            qs, ep, er = solve(pos, R)
            ok1 = (ep < p.reach_tolerance) & (er < 0.05)
            qs2, ep2, er2 = solve(pos - p.pre_distance * R[:, 2], R)
            ok2 = (ep2 < p.reach_tolerance) & (er2 < 0.05)
            both = ok1 & ok2
            j = jnp.argmax(both)
            return dict(
                ok=jnp.any(both),
                ok_here=both[0],
                q_goal=qs[j],
                q_pre=qs2[j],
                grasp_err=jnp.min(ep),
                grasp_rot_err=jnp.min(er),
                pre_err=jnp.min(ep2),
                pre_rot_err=jnp.min(er2),
            )

        info = jax.vmap(reach)(seeds.position, seeds.rotation)
        info["ok"] = info["ok"] & jnp.isfinite(seeds.cost)
        info["clear"] = self._way_in_clear(seeds, scene, p.approach_clearance)
        return seeds, info

    def _choose(self, p: ExecParams, scene: gg.Scene, q):
        """Plan, then the best candidate whose grasp and pre-grasp poses IK reaches (from the
        current joints and from the start configurations; :meth:`reach_seeds`). Returns (grasp,
        reachable, q_goal, q_pre): q_goal is the IK solution of the grasp, which the controller's
        null space heads for; q_pre the pre-grasp pose's (from the same start), the goal of a
        stalled transit."""
        seeds, info = self.reach_seeds(p, scene, q)
        ok, ok_here, q_goal, q_pre = info["ok"], info["ok_here"], info["q_goal"], info["q_pre"]
        # the first reachable (seeds are sorted by cost), or one as good (within 2% of its cost)
        # that IK reaches from the current joints: the controller starts from there (from
        # another start configuration it can stall at a joint limit on the way, e.g. the wrist's
        # roll for a top-down grasp). The seeds are other ways to grasp (plan_seeds), so a worse
        # one is not taken only for being reachable from here. A clear way in first
        # (ExecParams.approach_clearance), when one is reachable
        ok = jnp.where(jnp.any(ok & info["clear"]), ok & info["clear"], ok)
        best = seeds.cost[jnp.argmax(ok)]
        as_good = ok & (seeds.cost <= best + 0.02 * jnp.abs(best))
        k = jnp.argmax(ok.astype(jnp.int32) * (1 + (ok_here & as_good)))
        grasp = jax.tree.map(lambda x: x[k], seeds)
        return grasp, ok[k], q_goal[k], q_pre[k]

    @staticmethod
    def _way_in_clear(seeds: gg.Grasp, scene: gg.Scene, clearance) -> jax.Array:
        """``(seed,)``: the approach to each candidate keeps its hand points at least
        ``clearance`` (Mahalanobis) from every perceived obstacle (:attr:`ExecParams.
        approach_clearance`; 0: all clear)."""
        ob = scene.obstacles
        mask = scene.obstacle_mask
        cov = jnp.where(mask[:, None, None], ob.cov, jnp.eye(3, dtype=ob.cov.dtype))
        W = whitening(gg.Gaussian(ob.mean, cov))  # (K, 3, 3)
        back = jnp.array([0.03, 0.06, 0.09, 0.12], jnp.float32)
        z = seeds.rotation[:, :, 2]  # (S, 3)
        pts = seeds.finger_points[:, None] - back[None, :, None, None] * z[:, None, None]
        d = pts[:, :, :, None, :] - ob.mean[None, None, None]  # (S, B, P, K, 3)
        u = jnp.einsum("kij,sbpkj->sbpki", W, d)
        dist = jnp.sqrt(jnp.sum(u * u, -1))
        near = jnp.any((dist < clearance) & mask[None, None, None], axis=(1, 2, 3))
        return ~near

    def _control(
        self,
        st: _State,
        p: ExecParams,
        m,
        sensing,
        closing,
        close_cmd,
        carrying,
        carry,
        grip,
    ):
        """One 240 Hz control step and one physics step. ``sensing``: the finger torques report
        collisions (the attempts); ``closing``: the goal is ``st.p_hold`` and the fingers close
        to ``close_cmd`` (0 open, 1 closed: the pinch, lift, hold, carry and release); with
        ``carrying`` (and ``carry``: ``(p_hand_object, centres, precisions)``) the perceived
        obstacles repel the palm, the fingers and the carried object's believed centre
        (``p_hand_object``, hand frame; its repellers are the obstacles grown by the object:
        precisions of the summed covariances); ``grip``: ``(q_grip, latched)``: where
        ``latched`` (and ``ExecParams.latch_grip``), the fingers' servo targets are set from
        ``q_grip`` (the joints at the pinch's end) instead of the joints now. The flags may be
        traced: the episode's one scan of steps runs every stage through this one function (one
        copy of the physics step in the program, which is what its compile time is mostly spent
        on)."""
        cp = p.control
        d = st.d
        q = d.qpos[:7]
        pos, R, anchors, axes = control.forward_kinematics(self.kin, q)
        z = st.R_grasp[:, 2]
        pre = st.p_grasp - p.pre_distance * z
        ph = st.phase
        via = pre + jnp.array([0.0, 0.0, 1.0]) * p.via_height
        goal = jnp.where(
            ph == VIA,
            via,
            jnp.where(
                ph == PRE,
                pre,
                jnp.where(ph == APPROACH, pre + st.s * z, st.p_hold),
            ),
        )
        goal = jnp.where(closing, st.p_hold, goal)  # pinch, lift, hold: the hold point
        R_goal = jnp.where(ph == STUCK, R, st.R_grasp)
        sites = d.site_xpos[self.site_ids]
        lowest = jnp.min(sites[:, 2]) - self.phalanx_radius
        transit = ((ph == VIA) | (ph == PRE) | (ph == RETREAT)) & ~closing
        sc = st.scene
        centres, prec = st.repellers
        near_goal = jnp.clip(jnp.sqrt(jnp.sum((pos - goal) ** 2)) / 0.1, 0.0, 1.0)
        on = (jnp.concatenate([sc.obstacle_mask, jnp.ones(1, bool)]) & transit).astype(
            jnp.float32
        ) * near_goal
        # spherical repellers act on the palm and on the six finger sites (their pushes add up
        # on the palm: the hand is moved as a whole)
        if carry is not None:
            p_hand_obj, c_obj, prec_obj = carry
            sel = lambda a, b: jnp.where(carrying, a, b)  # noqa: E731
            cp = dataclasses.replace(
                cp,
                max_speed=sel(p.carry_speed, cp.max_speed),
                repel_gain=sel(p.carry_repel_gain, cp.repel_gain),
                repel_margin=sel(p.carry_margin, cp.repel_margin),
            )
            on_obs = sc.obstacle_mask.astype(jnp.float32) * near_goal
            on = sel(jnp.concatenate([on_obs, jnp.zeros(1)]), on)
        v = control.vector_field(pos, goal, lowest, sc.table_z, centres, prec, on, cp)
        for j in range(4, 10):
            v = v + control.repulsion(sites[j], centres, prec, on, cp)
        # the transit's clearance: first up over the obstacles near the way, then across
        floor = self._hand_floor(pos, sites[4:10], goal, sc, p.transit_clearance)
        hold = (ph == VIA) & ~closing & (p.transit_clearance >= 0)
        far = jnp.clip((jnp.sqrt(jnp.sum((goal - pos)[:2] ** 2)) - p.transit_near) / 0.05, 0, 1)
        deficit = floor - lowest
        lim = jnp.where(hold, far * jnp.clip(deficit / 0.03, 0.0, 1.0), 0.0)
        rise = jnp.minimum(cp.pos_gain * jnp.maximum(deficit, 0.0), cp.max_speed)
        v = jnp.concatenate(
            [v[:2] * (1.0 - lim), jnp.where(lim > 0, jnp.maximum(v[2], far * rise), v[2])[None]]
        )
        if carry is not None:
            v_obj = control.repulsion(pos + R @ p_hand_obj, c_obj, prec_obj, on_obs, cp)
            push = v_obj + control.repulsion(pos, centres, prec, on, cp)
            v = jnp.where(carrying, v + v_obj + control.detour(push, goal - pos), v)
        w = control._clip_norm(cp.rot_gain * control.orientation_error(R_goal, R), cp.max_turn)
        J = control.jacobian(pos, anchors, axes)
        J_pinv = control.damped_pinv(J, cp.damping)
        twist = jnp.concatenate([v, w])
        dq = control.dls_from_jacobian(self.kin, q, J, twist, cp, st.q_goal, J_pinv)
        # a stalled transit: straight to the pre-grasp's IK solution in joint space, the
        # repellers (the vector field less its attractor) still pushing
        v_att = control._clip_norm(cp.pos_gain * (goal - pos), cp.max_speed)
        push = control.dls_from_jacobian(
            self.kin, q, J, jnp.concatenate([v - v_att, jnp.zeros(3)]), cp, J_pinv=J_pinv
        )
        dq_joint = control._clip_norm(cp.pos_gain * (st.q_pre - q), cp.max_turn) + push
        joint = st.joint_mode & ((ph == VIA) | (ph == PRE)) & ~closing
        dq = jnp.where(joint, dq_joint, dq)
        lo, hi = self.kin.limits[:, 0], self.kin.limits[:, 1]
        q_des = jnp.clip(st.q_des + dq * self.dt, lo, hi)
        # anti-windup: the servo target stays near the joints (closer on the approach: a hand
        # held back by the target must not wind up and then surge into it)
        band = jnp.where(ph == APPROACH, p.approach_windup, 0.3)
        q_des = jnp.clip(q_des, q - band, q + band)
        qf = d.qpos[self.finger_qadr]
        # close each joint with at most its grip torque (servo target within torque/kp); the
        # thumb (FINGER_JOINTS' first two) against the two fingers with thumb_grip_ratio times it
        closed = jnp.array([1.6, 1.0, 1.6, 1.0, 1.6, 1.0]) * close_cmd
        ratio = jnp.concatenate([jnp.full(2, p.thumb_grip_ratio), jnp.ones(4)])
        torque = p.grip_torque * ratio
        # latched: a joint pushed open past where the pinch left it closes with more torque (a
        # spring), one that closes further keeps its grip torque
        q_grip, latched = grip
        base = jnp.where(latched & p.latch_grip, jnp.maximum(q_grip, qf), qf)
        fingers = jnp.where(closing, jnp.minimum(closed, base + torque / FINGER_KP), 0.0)
        d = mjx.step(m, d.replace(ctrl=jnp.concatenate([q_des, fingers])))
        # sensing
        key, sub = jax.random.split(st.key)
        raw = d.sensordata[:6] + p.torque_noise * jax.random.normal(sub, (6,))
        a = self.dt / (p.filter_tau + self.dt)
        filt = st.filt + a * (raw - st.filt)
        per_finger = _finger_torque(filt)
        hit = (
            (per_finger > p.torque_threshold)
            & sensing
            & ((ph == VIA) | (ph == PRE) | (ph == APPROACH))
        )
        tips = d.site_xpos[self.site_ids[7:]]
        on_target = self._on_target(tips, sc.target, p.target_margin)
        on_target = on_target & ~(p.nearest_contact & self._nearer_an_obstacle(tips, sc))
        excused = p.expected_contacts & on_target
        table = self._on_table(tips, sc.table_z, self.phalanx_radius + p.table_margin)
        # ... unless the palm has been held back on the approach for blocked_time: what holds
        # the hand that long is not the target it is to close around. With the target's
        # believed centre between the palm and the fingertips (along the approach) the pinch
        # begins where the hand is (the fingers are round the target, pressed on what stands
        # behind it); otherwise it is a collision (back off, re-plan)
        blocked = (ph == APPROACH) & (st.t_held * self.dt > p.blocked_time) & ~p.contact_oracle
        # (a fingertip within blocked_margin of the target's footprint is on the target)
        doubt = (
            hit & st.armed & excused & ~table & ~self._on_target(tips, sc.target, p.blocked_margin)
        )
        depth = jnp.dot(sc.target.mean - pos, z)
        encloses = (depth > 0.0) & (depth < jnp.max((tips - pos[None]) @ z))
        near_pose = jnp.sqrt(jnp.sum((pos - st.p_grasp) ** 2)) < p.blocked_pinch_within
        # else the blocked finger is a collision
        pinch_here = encloses & p.blocked_pinch & near_pose
        pinch_now = blocked & pinch_here & jnp.any(doubt) & st.retry
        excused = excused & ~(blocked & ~pinch_here & st.retry & doubt)
        hit = hit & jnp.where(p.contact_oracle, self._touching_obstacle(d), ~excused & ~table)
        hit = hit & st.armed
        event = jnp.any(hit) & ~st.collided
        finger = jnp.argmax(jnp.where(hit, per_finger, -1.0))
        # transitions
        err = jnp.sqrt(jnp.sum((pos - goal) ** 2))
        rot_err = jnp.sqrt(jnp.sum(control.orientation_error(R_goal, R) ** 2))
        # the approach's goal moves on only while the palm keeps up with it
        keep_up = err < p.approach_lag
        s = jnp.where(
            ph == APPROACH,
            jnp.minimum(st.s + keep_up * p.approach_speed * self.dt, p.pre_distance),
            0.0,
        )
        new_phase = ph
        arrived = (err < 0.01) & (rot_err < 0.05)
        # the table repeller or a joint limit can hold the hand a little off the pre-grasp pose
        late = (st.t_phase * self.dt > 2.5) & (err < 0.03) & (rot_err < 0.1)
        # ... and so does a stall there (ExecParams.stall_approach), not in joint space
        held = (st.t_stall * self.dt > p.stall_time) & (err < p.stall_approach) & (rot_err < 0.1)
        new_phase = jnp.where((ph == PRE) & (arrived | late | held), APPROACH, new_phase)
        near = (err < 0.02) & (rot_err < 0.1)
        new_phase = jnp.where((ph == VIA) & (near | late), PRE, new_phase)
        new_phase = jnp.where(
            (ph == APPROACH) & (((st.s >= p.pre_distance) & (err < 0.01)) | pinch_now),
            READY,
            new_phase,
        )
        new_phase = jnp.where(
            (ph == RETREAT) & ((err < 0.01) | (st.t_phase * self.dt > 1.0)), WAIT, new_phase
        )
        retreat = event & st.retry
        new_phase = jnp.where(retreat, RETREAT, new_phase)
        p_hold = jnp.where(retreat, pos - p.retreat_distance * z, st.p_hold)
        p_hold = jnp.where(
            (new_phase == READY) & (ph != READY), jnp.where(pinch_now, pos, st.p_grasp), p_hold
        )
        t_phase = jnp.where(new_phase == ph, st.t_phase + 1, 0)
        changed = new_phase != ph
        improved = err < st.best_err - 0.005
        best_err = jnp.where(changed, jnp.inf, jnp.where(improved, err, st.best_err))
        best_rot = jnp.where(changed, jnp.inf, jnp.minimum(rot_err, st.best_rot))
        # rising over the obstacles need not bring the hand closer: not a stall while it rises
        # (a floor the arm cannot reach stalls it: joint mode)
        rising = (lim > 0) & ((J[:3] @ d.qvel[:7])[2] > 0.01)
        t_stall = jnp.where(changed | improved | rising, 0, st.t_stall + 1)
        # held back: the palm has not come 5 mm further along the approach axis
        progress = jnp.dot(pos - pre, z)
        advanced = progress > st.best_progress + 0.005
        best_progress = jnp.where(
            changed, -jnp.inf, jnp.where(advanced, progress, st.best_progress)
        )
        t_held = jnp.where((ph == APPROACH) & ~changed & ~advanced, st.t_held + 1, 0)
        # a transit that turns away from the grasp's rotation (a wrist joint at its limit while
        # the arm moves on) is stalled too
        turned = (ph == VIA) & (rot_err > st.best_rot + p.stall_turn)
        stalled = ((ph == VIA) | (ph == PRE)) & ((t_stall * self.dt > p.stall_time) | turned)
        joint_mode = ~changed & (st.joint_mode | stalled)
        st = dataclasses.replace(
            st,
            d=d,
            q_des=q_des,
            phase=new_phase,
            t_phase=t_phase,
            best_err=best_err,
            best_rot=best_rot,
            t_stall=t_stall,
            t_held=t_held,
            best_progress=best_progress,
            joint_mode=joint_mode,
            s=jnp.where(new_phase == APPROACH, s, 0.0),
            p_hold=p_hold,
            filt=filt,
            contacts=jnp.where(
                event, st.contacts.at[st.attempts - 1].set(tips[finger]), st.contacts
            ),
            collided=st.collided | event,
            armed=st.armed | (per_finger < p.torque_threshold),
            collisions=st.collisions + event,
            finger_collisions=st.finger_collisions + (event & (jnp.arange(3) == finger)),
            key=key,
        )
        obj_z = d.qpos[self.obj_qadr + 2]
        return st, (raw, filt, new_phase, obj_z, d.qpos)

    @staticmethod
    def _attempts_over(st: _State, max_attempts):
        """The world's attempts can change nothing more: the hand is at the grasp pose
        (READY), no grasp is reachable (STUCK), or it backed off from a felt collision with no
        attempt left (READY and STUCK have no way out; a felt collision needs VIA, PRE or
        APPROACH)."""
        ph = st.phase
        spent = (ph == WAIT) & st.collided & (st.attempts >= max_attempts)
        return (ph == READY) | (ph == STUCK) | spent

    @staticmethod
    def _transit_floor(pos, goal, scene: gg.Scene, clearance):
        """The height the hand's lowest point keeps in transit (:attr:`ExecParams.
        transit_clearance`): ``clearance`` above the 2-sigma top of the highest perceived
        obstacle whose 2-sigma footprint (a circle of the horizontal standard deviations' mean)
        comes within ``_CORRIDOR`` of the horizontal line from ``pos`` to ``goal``; -inf if
        none does."""
        ob = scene.obstacles
        r, top = _footprint(ob)
        a, b = pos[:2], goal[:2]
        ab = b - a
        t = jnp.clip((ob.mean[:, :2] - a[None]) @ ab / jnp.maximum(ab @ ab, 1e-9), 0.0, 1.0)
        off = ob.mean[:, :2] - (a[None] + t[:, None] * ab[None])
        near = scene.obstacle_mask & (jnp.sqrt(jnp.sum(off**2, axis=-1)) < r + _CORRIDOR)
        return jnp.max(jnp.where(near, top + clearance, -jnp.inf))

    @staticmethod
    def _hand_floor(pos, points, goal, scene: gg.Scene, clearance):
        """:meth:`_transit_floor` of the palm's way (``pos`` to ``goal``) and of each of
        ``points`` (the finger sites: they lead the palm by up to 12 cm, off its line) to where
        it would be with the palm at the goal, the hand not turning; the highest."""
        way = jnp.concatenate([pos[None], points])
        floors = jax.vmap(lambda a: Executor._transit_floor(a, a + goal - pos, scene, clearance))
        return jnp.max(floors(way))

    @staticmethod
    def _on_table(points, table_z, margin):
        """``(n,)``: finger sites less than ``margin`` above the table plane (a contact there is
        the table's)."""
        return points[:, 2] - table_z < margin

    @staticmethod
    def _nearer_an_obstacle(points, sc: gg.Scene) -> Array:
        """``(n,)``: points nearer a believed obstacle's 2-sigma footprint than the target's
        (horizontal distances to the footprints' circles), below that obstacle's 2-sigma top plus
        2 cm (ExecParams.nearest_contact)."""
        r_t, _ = _footprint(sc.target)
        d_t = jnp.sqrt(jnp.sum((points[:, :2] - sc.target.mean[None, :2]) ** 2, axis=-1)) - r_t
        r_o, top_o = _footprint(sc.obstacles)
        diff = points[:, None, :2] - sc.obstacles.mean[None, :, :2]
        d_o = jnp.sqrt(jnp.sum(diff**2, axis=-1)) - r_o[None, :]
        below = points[:, None, 2] < top_o[None, :] + 0.02
        return jnp.any(sc.obstacle_mask[None, :] & below & (d_o < d_t[:, None]), axis=1)

    def _touching_obstacle(self, d) -> Array:
        """``(3,)``: each finger (thumb, finger1, finger2) touches an obstacle in ``d``'s
        contacts (ExecParams.contact_oracle)."""
        fg, obs = jnp.asarray(self.finger_geom), jnp.asarray(self.obstacle_geom)
        return jnp.any(_penetrating(d, fg, obs), axis=-1)

    @staticmethod
    def _on_target(points, target: gg.Gaussian, margin):
        """``(n,)``: points where a finger touching the believed target may be: within
        ``margin`` of its 2-sigma footprint (a circle of the horizontal standard deviations'
        mean) and below its 2-sigma top plus ``margin``."""
        r, top = _footprint(target)
        d = jnp.sqrt(jnp.sum((points[:, :2] - target.mean[None, :2]) ** 2, axis=-1))
        return (d < r + margin) & (points[:, 2] < top + margin)

    def initial_data(self, m, w: Worlds) -> mjx.Data:
        """One world's start: the arm at home holding it, the fingers open, the object and the
        obstacles placed (``m``: that world's model, :meth:`_world_model`). Only its kinematics
        are computed (the sites the first control step reads): the first physics step computes
        the rest from the joints, and ``mjx.forward`` here would be a second copy of the
        collision and constraint pipeline in the program."""
        d = mjx.make_data(self.mx)
        qpos = d.qpos.at[:7].set(jnp.asarray(self.q_home))
        qpos = qpos.at[self.obj_qadr : self.obj_qadr + 7].set(w.object_qpos)
        d = d.replace(
            qpos=qpos, mocap_pos=w.mocap_pos, ctrl=jnp.concatenate([qpos[:7], jnp.zeros(6)])
        )
        return mjx.kinematics(m, d)

    def _lengths(self) -> tuple[int, int, int, int, int]:
        """Steps of the pinch, lift, hold, carry and release (the last two 0 without
        transport)."""
        cfg = self.config
        n = [cfg.steps(t, self.dt) for t in (cfg.close_time, cfg.lift_time, cfg.hold_time)]
        if cfg.transport_time > 0:
            n += [cfg.steps(cfg.transport_time, self.dt), cfg.steps(cfg.release_time, self.dt)]
        else:
            n += [0, 0]
        return tuple(n)

    def _paused_traces(self, st: _State) -> tuple:
        """A paused world's per-step trace values (raw and filtered torque, phase, object
        height, joints): its state, repeated."""
        return (st.filt, st.filt, st.phase, st.d.qpos[self.obj_qadr + 2], st.d.qpos)

    def _begin_hold(self, st: _State, sx: dict, go, step):
        """The worlds with ``go`` end their attempts and begin the pinch at ``step``: the hold
        point is where the hand is now."""
        pos, _, _, _ = control.forward_kinematics(self.kin, st.d.qpos[:7])
        sel = lambda a, b: jnp.where(go, a, b)  # noqa: E731
        sx = dict(
            sx,
            stage=sel(_HOLDING, sx["stage"]).astype(jnp.int32),
            t=sel(0.0, sx["t"]),
            start=sel(pos, sx["start"]),
            # READY: at the grasp pose (not a pinch begun short of it, ExecParams.blocked_time)
            reached=sel(
                (st.phase == READY) & (jnp.sqrt(jnp.sum((pos - st.p_grasp) ** 2)) < 0.02),
                sx["reached"],
            ),
            final_start=sel(step, sx["final_start"]).astype(jnp.int32),
        )
        if "pause" in sx:  # what the traces show of the attempts' time after their end
            sx["pause"] = jax.tree.map(sel, self._paused_traces(st), sx["pause"])
        phase = jnp.where(st.phase == STUCK, STUCK, READY)
        st = dataclasses.replace(
            st, p_hold=sel(pos, st.p_hold), phase=sel(phase, st.phase).astype(jnp.int32)
        )
        return st, sx

    def _carry_plan(self, st: _State, p: ExecParams) -> dict:
        """The transport's way from the end of the hold: the believed object in the hand's frame,
        its repellers' precisions, and the palm's waypoints (up, over, down, back, out)."""
        sc = st.scene
        up = jnp.array([0.0, 0.0, 1.0])
        pos, _, _, _ = control.forward_kinematics(self.kin, st.d.qpos[:7])
        R_g = st.R_grasp
        p_hand_obj = R_g.T @ (sc.target.mean - st.p_grasp)  # the believed object, hand frame
        prec_obj = jnp.linalg.inv(sc.obstacles.cov + sc.target.cov[None] + 1e-8 * jnp.eye(3))
        # the palm where the believed object is over the place, at the carrying height: the
        # lift, or higher so that the object's believed bottom passes 3 cm over the obstacles'
        # 2-sigma tops
        obj_now = pos + R_g @ p_hand_obj
        sd_z = lambda c: jnp.sqrt(jnp.maximum(c[..., 2, 2], 0.0))  # noqa: E731
        tops = jnp.where(
            sc.obstacle_mask, sc.obstacles.mean[:, 2] + 2.0 * sd_z(sc.obstacles.cov), -jnp.inf
        )
        z_carry = jnp.maximum(obj_now[2], jnp.max(tops) + 2.0 * sd_z(sc.target.cov) + 0.03)
        carry_goal = jnp.concatenate([p.drop_position[:2], z_carry[None]]) - R_g @ p_hand_obj
        # set down: the object a little below where it was grasped (it slips in the pinch)
        lowered = carry_goal - (z_carry - obj_now[2] + p.lift_height + 0.01) * up
        back = lowered - p.pre_distance * R_g[:, 2]  # out along the approach axis, then up
        return dict(
            p_hand_obj=p_hand_obj,
            prec_obj=prec_obj,
            carry_goal=carry_goal,
            lowered=lowered,
            back=back,
            withdraw=back + 0.05 * up,
            rise=jnp.concatenate([pos[:2], carry_goal[2:]]),  # the palm straight up first
            stuck=st.phase == STUCK,
        )

    def _carry_goal(self, st: _State, sx: dict, t):
        """The carry's and release's goal at step ``t``: first straight up to the carrying
        height, then over to the place (the attractor and the repellers), then down; the hand
        opens once the palm is down (or the lowering time is up), then backs out and up.
        Returns ``(goal, phase, opening, risen, t_open)``."""
        _, _, _, n_carry, n_rel = self._lengths()
        n_open = max(1, int(0.2 * n_rel))
        n_out = max(1, int(0.3 * n_rel))
        n_lower = max(1, n_rel - n_open - n_out)  # at most; the hand opens once it is down
        c = sx["plan"]
        lowered = c["lowered"]
        p_now, _, _, _ = control.forward_kinematics(self.kin, st.d.qpos[:7])
        risen = sx["risen"] | (p_now[2] > c["rise"][2] - 0.02) | (t > 0.5 * n_carry)
        down = (t >= n_carry) & (jnp.sqrt(jnp.sum((p_now - lowered) ** 2)) < 0.015)
        t_open = sx["t_open"]
        t_open = jnp.where((t_open > t) & (down | (t >= n_carry + n_lower)), t, t_open)
        opening = jnp.clip((t - t_open) / n_open, 0.0, 1.0)
        out = jnp.clip((t - t_open - n_open) / n_out, 0.0, 1.0)
        goal = jnp.where(
            t < n_carry,
            jnp.where(risen, c["carry_goal"], c["rise"]),
            jnp.where(
                t < t_open + n_open,
                lowered,
                lowered
                + jnp.clip(2 * out, 0, 1) * (c["back"] - lowered)
                + jnp.clip(2 * out - 1, 0, 1) * (c["withdraw"] - c["back"]),
            ),
        )
        phase = jnp.where(c["stuck"], STUCK, jnp.where(t < n_carry, CARRY, RELEASE))
        return goal, phase, opening, risen, t_open

    def _episode(self, w: Worlds, p: ExecParams, key, retry, hold_factor):
        cfg = self.config
        m = self._world_model(w)
        d = self.initial_data(m, w)
        q0 = jnp.asarray(self.q_home)
        # the arrays hold max_attempts; without retries one attempt is all (the same program)
        attempts = jnp.where(retry, cfg.max_attempts, 1)
        pos0, R0, _, _ = control.forward_kinematics(self.kin, q0)
        # the first plan is made at the first slot's start, by the re-plans' code (one copy of
        # the planner and the reachability IK in the program: their compile is a good part of
        # its compile); until then no grasp and no attempt
        st = _State(
            d=d,
            q_des=q0,
            q_goal=q0,
            q_pre=q0,
            phase=jnp.int32(VIA),
            t_phase=jnp.int32(0),
            s=jnp.float32(0.0),
            p_grasp=jnp.zeros(3),
            R_grasp=jnp.eye(3),
            p_hold=pos0,
            filt=jnp.zeros(6),
            grasps_p=jnp.zeros((cfg.max_attempts, 3)),
            grasps_R=jnp.zeros((cfg.max_attempts, 3, 3)),
            contacts=jnp.full((cfg.max_attempts, 3), jnp.nan),
            collided=jnp.bool_(False),
            armed=jnp.ones(3, bool),
            collisions=jnp.int32(0),
            finger_collisions=jnp.zeros(3, jnp.int32),
            attempts=jnp.int32(0),
            unreachable=jnp.bool_(False),
            scene=w.scene,
            repellers=_repellers(w.scene),
            best_err=jnp.float32(jnp.inf),
            best_rot=jnp.float32(jnp.inf),
            t_stall=jnp.int32(0),
            t_held=jnp.int32(0),
            best_progress=jnp.float32(-jnp.inf),
            joint_mode=jnp.bool_(False),
            retry=jnp.asarray(retry, bool),
            key=key,
        )
        n_slot, slots = self._slots()
        n_close, n_lift, n_hold, n_carry, n_rel = self._lengths()
        n_final = n_close + n_lift + n_hold
        transport = cfg.transport_time > 0
        n_after = n_final + n_carry + n_rel  # steps from the pinch on
        total_slots = slots + -(-n_after // n_slot)
        up = jnp.array([0.0, 0.0, 1.0])
        z0 = w.object_qpos[2]
        obj_z = lambda s: s.d.qpos[self.obj_qadr + 2]  # noqa: E731
        obs = jnp.asarray(self.obstacle_geom)
        held = jnp.asarray(self.carried_geom)
        hand = jnp.asarray(self.hand_geom)
        pyramidal = self.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL

        sx = dict(
            stage=jnp.int32(_ATTEMPTING),
            t=jnp.float32(0.0),
            start=pos0,
            reached=jnp.bool_(False),
            final_start=jnp.int32(0),
            z_end=z0,
            z_peak=z0,
            grip=st.d.qpos[self.finger_qadr],
            obstacle_steps=jnp.int32(0),
            obstacle_peak=jnp.float32(0.0),
            obstacle_impulse=jnp.float32(0.0),
            steps=jnp.int32(0),
        )
        if cfg.record:
            sx["pause"] = self._paused_traces(st)
        if transport:
            sx.update(
                plan=self._carry_plan(st, p),
                risen=jnp.bool_(False),
                t_open=jnp.float32(n_carry + n_rel + 1),
                touch_steps=jnp.int32(0),
            )

        def step(c, _):
            """One step of whatever stage the world is in (attempts, hold, carry): every stage
            goes through the same physics step."""
            st, sx = c
            stage, t = sx["stage"], sx["t"]
            # the pinch, lift and hold: the goal rises from where the hand was
            close = jnp.clip(t / (0.5 * n_close), 0.0, 1.0)
            lift = jnp.clip((t - n_close) / n_lift, 0.0, 1.0)
            p_hold = jnp.where(
                stage == _HOLDING, sx["start"] + p.lift_height * lift * up, st.p_hold
            )
            phase, carrying, carry = st.phase, False, None
            if transport:
                goal, phase_c, opening, risen, t_open = self._carry_goal(st, sx, t)
                carrying = stage == _CARRYING
                p_hold = jnp.where(carrying, goal, p_hold)
                phase = jnp.where(carrying, phase_c, phase)
                close = jnp.where(carrying, 1.0 - opening, close)
                carry = (sx["plan"]["p_hand_obj"], st.scene.obstacles.mean, sx["plan"]["prec_obj"])
            st_in = dataclasses.replace(st, p_hold=p_hold, phase=phase.astype(jnp.int32))
            sensing = stage == _ATTEMPTING
            # from the lift on (and while carrying) the fingers hold the pinch's posture
            latched = ((stage == _HOLDING) & (t >= n_close)) | (stage == _CARRYING)
            # the hold after the lift in steps of hold_factor (ExecConfig.hold_step_factor, an
            # argument: 1 multiplies the time step by exactly 1, the 240 Hz hold)
            coarse = (stage == _HOLDING) & (t >= n_close + n_lift)
            advance = jnp.where(coarse, hold_factor, jnp.float32(1.0))
            dt_step = self.dt * advance
            m_step = m.tree_replace({"opt.timestep": m.opt.timestep * advance})
            new, tr = self._control(
                st_in, p, m_step, sensing, ~sensing, close, carrying, carry, (sx["grip"], latched)
            )
            t1 = t + advance
            end_hold = (stage == _HOLDING) & (t1 >= n_final)
            nsx = dict(
                sx,
                z_end=jnp.where(end_hold, obj_z(new), sx["z_end"]),
                grip=jnp.where(
                    (stage == _HOLDING) & (t1 == n_close),
                    new.d.qpos[self.finger_qadr],
                    sx["grip"],
                ),
                z_peak=jnp.where(
                    stage == _HOLDING, jnp.maximum(sx["z_peak"], obj_z(new)), sx["z_peak"]
                ),
            )
            # the hand against an obstacle before the carry (the attempts, pinch, lift, hold)
            between = _penetrating(new.d, hand, obs)
            before_carry = (stage == _ATTEMPTING) | (stage == _HOLDING)
            touching = jnp.any(between) & before_carry  # counted in 1/240 s steps
            nsx["obstacle_steps"] = sx["obstacle_steps"] + jnp.where(touching, advance, 0).astype(
                jnp.int32
            )
            push = jnp.where(between & before_carry, normal_forces(new.d, pyramidal), 0.0)
            nsx["obstacle_peak"] = jnp.maximum(sx["obstacle_peak"], jnp.max(push))
            nsx["obstacle_impulse"] = sx["obstacle_impulse"] + jnp.sum(push) * dt_step
            nsx["steps"] = sx["steps"] + 1
            if transport:
                touch = jnp.any(_penetrating(new.d, held, obs))
                plan_now = self._carry_plan(new, p)
                nsx.update(
                    plan=jax.tree.map(lambda a, b: jnp.where(end_hold, a, b), plan_now, sx["plan"]),
                    risen=jnp.where(carrying, risen, sx["risen"]),
                    t_open=jnp.where(carrying, t_open, sx["t_open"]),
                    touch_steps=sx["touch_steps"] + (carrying & touch),
                )
                end_carry = carrying & (t1 >= n_carry + n_rel)
                nstage = jnp.where(end_hold, _CARRYING, jnp.where(end_carry, _DONE, stage))
                tr = tr + (touch,)
            else:
                nstage = jnp.where(end_hold, _DONE, stage)
            nsx["stage"] = nstage.astype(jnp.int32)
            nsx["t"] = jnp.where(nstage != stage, 0.0, t1)
            # a world that is done keeps its state for the rest of the slot
            done = stage == _DONE
            keep = lambda a, b: jnp.where(done, a, b)  # noqa: E731
            return (jax.tree.map(keep, st, new), jax.tree.map(keep, sx, nsx)), (
                tr if cfg.record else None
            )

        def slot_start(st: _State, sx: dict, k):
            # the first slot plans on the perceived scene; later ones (Eq. 13): the felt contact
            # of the last slot becomes an obstacle and the worlds whose back-off is done re-plan
            # (the others go on where they are)
            attempting = sx["stage"] == _ATTEMPTING
            first = k == 0
            felt = st.collided & (st.phase == WAIT) & (st.attempts < attempts)
            replan = attempting & (first | felt)
            sc = st.scene
            slot_k = jnp.argmin(sc.obstacle_mask)  # first free slot
            cov = p.contact_std**2 * jnp.eye(3)
            added = gg.Scene(
                target=sc.target,
                obstacles=gg.Gaussian(
                    sc.obstacles.mean.at[slot_k].set(st.contacts[st.attempts - 1]),
                    sc.obstacles.cov.at[slot_k].set(cov),
                ),
                obstacle_mask=sc.obstacle_mask.at[slot_k].set(True),
                table_z=sc.table_z,
            )
            added = jax.tree.map(lambda a, b: jnp.where(first, a, b), sc, added)
            q = st.d.qpos[:7]  # the first slot: the home joints

            def choose():
                g, ok, q_goal, q_pre = self._choose(p, added, q)
                return g.position, g.rotation, ok, q_goal, q_pre

            if self.vectorize == "map":  # one world: plan only when it re-plans
                keep = lambda: (st.p_grasp, st.R_grasp, jnp.bool_(True), st.q_goal, st.q_pre)  # noqa: E731
                g_pos, g_rot, ok, q_goal, q_pre = jax.lax.cond(replan, choose, keep)
            else:  # a batch: a cond would run both branches anyway
                g_pos, g_rot, ok, q_goal, q_pre = choose()
            scene = jax.tree.map(lambda a, b: jnp.where(replan, a, b), added, sc)
            pick = lambda a, b: jnp.where(replan, a, b)  # noqa: E731
            n = st.attempts  # the new attempt's index
            st = dataclasses.replace(
                st,
                scene=scene,
                repellers=jax.tree.map(
                    lambda a, b: jnp.where(replan, a, b), _repellers(added), st.repellers
                ),
                p_grasp=pick(g_pos, st.p_grasp),
                R_grasp=pick(g_rot, st.R_grasp),
                grasps_p=pick(st.grasps_p.at[n].set(g_pos), st.grasps_p),
                grasps_R=pick(st.grasps_R.at[n].set(g_rot), st.grasps_R),
                q_goal=pick(q_goal, st.q_goal),
                q_pre=pick(q_pre, st.q_pre),
                best_err=jnp.where(replan, jnp.inf, st.best_err),
                best_rot=jnp.where(replan, jnp.inf, st.best_rot),
                t_stall=jnp.where(replan, 0, st.t_stall),
                t_held=jnp.where(replan, 0, st.t_held),
                best_progress=jnp.where(replan, -jnp.inf, st.best_progress),
                joint_mode=st.joint_mode & ~replan,
                phase=jnp.where(replan, jnp.where(ok, VIA, STUCK), st.phase).astype(jnp.int32),
                t_phase=jnp.where(replan, 0, st.t_phase),
                collided=jnp.where(replan, False, st.collided),
                armed=jnp.where(replan, _finger_torque(st.filt) < p.torque_threshold, st.armed),
                attempts=st.attempts + replan,
                unreachable=st.unreachable | (replan & ~ok),
            )
            # the attempts end when they can change nothing more (e.g. no grasp reachable at
            # the first plan), at the latest when their time is up; the pinch begins at this
            # slot's start
            over = attempting & (self._attempts_over(st, attempts) | (k >= slots))
            return self._begin_hold(st, sx, over, k * n_slot)

        # the slots run until the world is done (on a CPU each world stops on its
        # own; a vmapped batch runs until its last world is done, the others keeping their state)
        def more(c):
            k, _, sx, _, _ = c
            return (k < total_slots) & (sx["stage"] != _DONE)

        def body(c):
            k, st, sx, fin, buf = c
            st, sx = slot_start(st, sx, k)
            (st, sx), tr = jax.lax.scan(step, (st, sx), None, length=n_slot)
            fin = fin & jnp.all(jnp.isfinite(st.d.qpos))
            if cfg.record:
                buf = jax.tree.map(lambda b, x: b.at[k].set(x), buf, tr)
            return k + 1, st, sx, fin, buf

        buf = None
        if cfg.record:
            vals = self._paused_traces(st) + ((jnp.bool_(False),) if transport else ())
            buf = tuple(jnp.broadcast_to(v, (total_slots, n_slot) + jnp.shape(v)) for v in vals)
        _, st, sx, finite, buf = jax.lax.while_loop(more, body, (0, st, sx, jnp.bool_(True), buf))
        height = sx["z_end"] - z0
        finite = finite & jnp.all(jnp.isfinite(st.d.qpos))
        lifted = height > 0.5 * p.lift_height
        success = lifted & finite
        held_up = (sx["z_peak"] - z0 > 0.5 * p.lift_height) & finite
        placed, contact_steps = jnp.bool_(False), jnp.int32(0)
        if transport:
            q = st.d.qpos[self.obj_qadr : self.obj_qadr + 7]
            near = jnp.sqrt(jnp.sum((q[:2] - p.drop_position[:2]) ** 2)) < p.drop_tolerance
            upright = 1.0 - 2.0 * (q[4] ** 2 + q[5] ** 2) > math.cos(math.radians(20.0))
            down = q[2] < sx["z_end"] - 0.5 * p.lift_height  # put down, not still held up
            placed = near & upright & down & success & finite
            contact_steps = sx["touch_steps"].astype(jnp.int32)
        traces = None
        if cfg.record:
            # the traces as if the attempts took all their time (paused after their end), then
            # the pinch, lift, hold and carry: the buffer's steps from where the pinch began
            n_att = n_slot * slots
            fs = sx["final_start"]
            i = jnp.arange(n_att)
            idx = jnp.concatenate([jnp.clip(jnp.minimum(i, fs - 1), 0), fs + jnp.arange(n_after)])
            paused = jnp.concatenate([i >= fs, jnp.zeros(n_after, bool)])
            flat = [b.reshape((-1,) + b.shape[2:])[idx] for b in buf]

            def shown(a, pz):
                return jnp.where(paused.reshape((-1,) + (1,) * (a.ndim - 1)), pz, a)

            names = ("raw_torque", "filtered_torque", "phase", "object_z", "qpos")
            traces = {n: shown(a, pz) for n, a, pz in zip(names, flat, sx["pause"], strict=False)}
            if transport:  # per step of the carry and release
                traces["obstacle_contact"] = flat[5][n_att + n_final :]
        return Outcome(
            success=success,
            attempts=st.attempts,
            first_attempt_success=success & (st.attempts == 1),
            collisions=st.collisions,
            finger_collisions=st.finger_collisions,
            reached=sx["reached"],
            unreachable=st.unreachable,
            object_height=height,
            object_qpos=st.d.qpos[self.obj_qadr : self.obj_qadr + 7],
            lifted=lifted,
            held_up=held_up,
            finite=finite,
            grasp_position=st.grasps_p,
            grasp_rotation=st.grasps_R,
            contact_points=st.contacts,
            placed=placed,
            transport_contact_steps=contact_steps,
            obstacle_contact_steps=sx["obstacle_steps"].astype(jnp.int32),
            obstacle_peak_force=sx["obstacle_peak"],
            obstacle_impulse=sx["obstacle_impulse"],
            steps=sx["steps"],
            sim_time=st.d.time,
            traces=traces,
        )

    def _run(self, worlds: Worlds, p: ExecParams, key, retry, hold_factor):
        """The vmapped batch: one program for the batch's size."""
        keys = jax.random.split(key, worlds.object_qpos.shape[0])
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            return jax.vmap(self._episode, in_axes=(0, None, 0, None, None))(
                worlds, p, keys, retry, hold_factor
            )

    def _run_one(self, w: Worlds, p: ExecParams, key, retry, hold_factor):
        """One world: one program for any batch (the CPU's way)."""
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            return self._episode(w, p, key, retry, hold_factor)

    def __call__(self, worlds: Worlds, params: ExecParams, key, only=None) -> Outcome:
        """Run every world's episode; returns their outcomes (leading axis: world).

        ``only``: indices of the worlds whose outcomes are wanted (in that order; the outcome
        has ``len(only)`` worlds), each run exactly as in the whole batch (its own key of the
        batch's). One world after the other (``vectorize='map'``) runs only those, e.g. the
        failed trials of a round again; a vmapped batch runs them all (its program has the
        batch's size) and takes those."""
        retry = jnp.bool_(self.config.retry)
        hold_factor = jnp.float32(self.config.hold_step_factor)
        n = worlds.object_qpos.shape[0]
        index = np.arange(n) if only is None else np.asarray(only, dtype=int).reshape(-1)
        if only is not None and not index.size:
            raise ValueError("only: no world to run")
        if index.size and (index.min() < 0 or index.max() >= n):
            raise IndexError(f"only: world indices must lie in [0, {n}); got {index.tolist()}")
        with (
            jax.numpy_dtype_promotion("standard"),
            jax.numpy_rank_promotion("allow"),
            jax.default_matmul_precision("highest"),
        ):
            if self.vectorize == "vmap":
                out = self._jit(worlds, params, key, retry, hold_factor)
                return out if only is None else jax.tree.map(lambda x: x[index], out)
            # one world after the other through the one-world program: the batch's size does
            # not recompile (the demo's single worlds and the tests' batches of 4 share it)
            keys = jax.random.split(key, n)
            outs = [
                self._jit_one(
                    jax.tree.map(lambda x, i=i: x[i], worlds), params, keys[i], retry, hold_factor
                )
                for i in index
            ]
            return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)


_STARTS: dict[bytes, np.ndarray] = {}


def start_configurations(kin: control.ArmKinematics) -> np.ndarray:
    """``(2, 7)``: the arm's home and a second seed for the reachability IK, both found by IK
    once per arm geometry in a process (2-4 s on the 2-core CPU; every executor and
    ``sim.world.home_qpos`` ask for them). The home holds the palm 22 cm left of the table's
    centre, 20 cm in front (y = -0.2 m), 10 cm above the table, approaching +y (the LWR-4's elbow
    cannot fold enough to hold it higher or closer to its base): from there the vector field
    reaches every pre-grasp that IK reaches (from a pose above the table, pointing down, it
    stalled at the elbow's limit for about 1 in 5). The second seed points down 45 cm above the
    table."""
    key = b"".join(np.asarray(a).tobytes() for a in jax.tree.leaves(kin))
    if key not in _STARTS:
        _STARTS[key] = _solve_start_configurations(kin)
    return _STARTS[key].copy()


def _solve_start_configurations(kin: control.ArmKinematics) -> np.ndarray:
    from gaussgrasp.hand import hand_rotation

    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        base = np.asarray(kin.p_parent_body[0]) - np.array([0.0, 0.0, 0.1])
        cp = control.ControlParams.create()
        q0 = jnp.asarray([math.pi / 2, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0], jnp.float32)
        out = []
        goals = [
            (base + np.array([0.0, 0.4, 0.45]), math.pi / 2),
            (np.array([0.0, -0.14, base[2] + 0.10]), 0.0),
            (np.array([-0.22, -0.2, base[2] + 0.10]), 0.0),
        ]
        for pos, alpha in goals:
            R = hand_rotation(jnp.float32(alpha), jnp.float32(0.0))
            q, ep, er = control.solve_ik(kin, q0, jnp.asarray(pos, jnp.float32), R, cp, 100)
            if float(ep) > 1e-3 or float(er) > 1e-2:
                raise RuntimeError(
                    f"start pose not reachable (error {float(ep):.3g} m, {float(er):.3g} rad)"
                )
            out.append(np.asarray(q))
            q0 = q
    return np.stack([out[2], out[0]]).astype(np.float32)
