"""What happened in each world: :class:`Outcome`, one schema that every report reads. Each field
declares how a later round of the whole action combines with the rounds before
(:func:`combine_rounds`)."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
from jax import Array

from gaussgrasp.types import pytree_dataclass

from .params import EpisodeParams
from .rig import Rig
from .state import EpisodeState

__all__ = [
    "Outcome",
    "outcome_of",
    "combine_rounds",
    "ROUND_RULES",
    "TOUCHED_BY",
    "traced",
    "shown_traces",
]

TOUCHED_BY = ("phalanx", "palm", "grip")
"""Where the hand touched an obstacle (``Outcome.obstacle_contact_steps_by``' columns): a
phalanx during the attempts, the palm during the attempts, the hand during the pinch, lift and
hold."""


def _field(rounds: str):
    return dataclasses.field(metadata={"rounds": rounds})


@pytree_dataclass
class Outcome:
    """What happened in each world (leading axis: world). Per field, how rounds combine
    (``metadata['rounds']``, :data:`ROUND_RULES`)."""

    success: Array = _field("last")
    """Lifted, and the simulation stayed finite."""
    attempts: Array = _field("sum")
    """Approaches started (1 + re-plans)."""
    first_attempt_success: Array = _field("first")
    collisions: Array = _field("sum")
    """Collision events felt (at most one per attempt)."""
    finger_collisions: Array = _field("sum")
    """``(world, 3)``: events per finger (thumb, finger1, finger2)."""
    reached: Array = _field("last")
    """The hand reached a grasp pose before closing."""
    unreachable: Array = _field("any")
    """No planned candidate was reachable at some attempt."""
    object_height: Array = _field("last")
    """Final height of the object's centre above its start, metres."""
    object_qpos: Array = _field("last")
    """``(world, 7)``: the object's free joint at the end (centre, quaternion w x y z)."""
    lifted: Array = _field("last")
    """The object's centre ends above half the lift height."""
    held_up: Array = _field("last")
    """The object was above half the lift height at some step of the pinch, lift and hold
    (``held_up & ~lifted``: it was dropped)."""
    finite: Array = _field("all")
    """No NaN or inf in the state at the end of any re-plan slot and at the end."""
    grasp_position: Array = _field("first")
    """``(world, attempt, 3)``: the palm position of each attempt's grasp, metres, world."""
    grasp_rotation: Array = _field("first")
    """``(world, attempt, 3, 3)``: ``R_world_hand`` of each attempt's grasp."""
    contact_points: Array = _field("first")
    """``(world, attempt, 3)``: where each attempt's collision was felt (NaN: none)."""
    placed: Array = _field("last")
    """With transport: the object was lifted, carried and now stands at the place."""
    transport_contact_steps: Array = _field("sum")
    """With transport: 240 Hz steps in which the hand or the object touched an obstacle while
    carrying, lowering and withdrawing (0 without transport)."""
    obstacle_contact_steps: Array = _field("sum")
    """240 Hz steps of the attempts, pinch, lift and hold in which the hand (palm or a phalanx)
    touched an obstacle, seen or not (penetration depth below zero)."""
    obstacle_contact_steps_by: Array = _field("sum")
    """``(world, 3)``: those steps by where the hand touched (:data:`TOUCHED_BY`): a phalanx
    during the attempts (transit, approach, back-off: what the finger torques may feel), the palm
    during the attempts (no torque feels it), the hand during the pinch, lift and hold (the
    torques are not read for collisions then). A step may count in the first two both."""
    obstacle_peak_force: Array = _field("max")
    """Newtons: the largest normal force of one hand-obstacle contact in those steps; 0 if
    none."""
    obstacle_impulse: Array = _field("sum")
    """Newton-seconds: the hand-obstacle contacts' normal forces summed over those steps times
    the time step."""
    neighbour_qpos: Array = _field("last")
    """``(world, neighbour, 7)``: each free neighbour's free joint at the end."""
    neighbour_peak_force: Array = _field("max")
    """``(world, neighbour)`` Newtons: the largest normal force of one hand contact with each
    free neighbour during the attempts, pinch, lift and hold; 0 if none."""
    target_peak_force: Array = _field("max")
    """Newtons: the same for the hand and the target."""
    steps: Array = _field("sum")
    """Physics steps the world ran until it was done."""
    sim_time: Array = _field("sum")
    """Seconds of simulated time at the end (``mjx.Data.time``)."""
    traces: dict | None = _field("first")
    """With ``record``: per-step ``raw_torque``, ``filtered_torque``, ``phase``, ``object_z``,
    ``qpos`` (and, with transport, ``obstacle_contact``), laid out as if the attempts took all
    their time: ``paused`` marks the steps that only repeat the attempts' last state
    (:func:`shown_traces`)."""


ROUND_RULES = {
    "last": lambda old, new, pending: np.where(_col(pending, new), new, old),
    "first": lambda old, new, pending: old,
    "sum": lambda old, new, pending: old + _col(pending, new) * new,
    "max": lambda old, new, pending: np.maximum(old, _col(pending, new) * new),
    "any": lambda old, new, pending: old | (_col(pending, new) & new),
    "all": lambda old, new, pending: old & (~_col(pending, new) | new),
}
"""How a field of the rounds so far (``old``) and of a later round (``new``) combine, where
``pending`` marks the worlds that ran that round: 'last' the new round's result, 'first' the
first round's, 'sum' / 'max' / 'any' / 'all' over the rounds that ran."""


def _col(pending: np.ndarray, like) -> np.ndarray:
    return pending.reshape((-1,) + (1,) * (np.ndim(like) - 1))


def combine_rounds(out: Outcome, new: Outcome, pending: np.ndarray) -> Outcome:
    """The outcome after another round (on the host): each field by its rule (the pending worlds
    are the ones that ran it)."""
    pending = np.asarray(pending, bool)
    merged = {}
    for f in dataclasses.fields(Outcome):
        a, b = getattr(out, f.name), getattr(new, f.name)
        if a is None or f.metadata["rounds"] == "first":
            merged[f.name] = a
        else:
            merged[f.name] = ROUND_RULES[f.metadata["rounds"]](
                np.asarray(a), np.asarray(b), pending
            )
    return Outcome(**merged)


def outcome_of(s: EpisodeState, p: EpisodeParams, rig: Rig, z0, finite, traces) -> Outcome:
    """One world's outcome from its final state (``z0``: the object's height at the start)."""
    lift = p.grip.lift_height
    height = s.z_end - z0
    finite = finite & jnp.all(jnp.isfinite(s.d.qpos))
    lifted = height > 0.5 * lift
    success = lifted & finite
    held_up = (s.z_peak - z0 > 0.5 * lift) & finite
    q = s.d.qpos[rig.obj_qadr : rig.obj_qadr + 7]
    placed, contact_steps = jnp.bool_(False), jnp.int32(0)
    if rig.transport:
        drop = jnp.asarray(p.transport.drop_position)
        near = jnp.sqrt(jnp.sum((q[:2] - drop[:2]) ** 2)) < p.transport.drop_tolerance
        upright = 1.0 - 2.0 * (q[4] ** 2 + q[5] ** 2) > math.cos(math.radians(20.0))
        down = q[2] < s.z_end - 0.5 * lift  # put down, not still held up
        placed = near & upright & down & success & finite
        contact_steps = s.touch_steps.astype(jnp.int32)
    return Outcome(
        success=success,
        attempts=s.attempts,
        first_attempt_success=success & (s.attempts == 1),
        collisions=s.collisions,
        finger_collisions=s.finger_collisions,
        reached=s.reached,
        unreachable=s.unreachable,
        object_height=height,
        object_qpos=q,
        lifted=lifted,
        held_up=held_up,
        finite=finite,
        grasp_position=s.grasps_p,
        grasp_rotation=s.grasps_R,
        contact_points=s.contacts,
        placed=placed,
        transport_contact_steps=contact_steps,
        obstacle_contact_steps=s.obstacle_steps.astype(jnp.int32),
        obstacle_contact_steps_by=s.obstacle_steps_by,
        obstacle_peak_force=s.obstacle_peak,
        obstacle_impulse=s.obstacle_impulse,
        neighbour_qpos=s.d.qpos[
            np.asarray(rig.neighbour_qadr, int).reshape(-1, 1) + np.arange(7)[None]
        ],
        neighbour_peak_force=s.neighbour_peak,
        target_peak_force=s.target_peak,
        steps=s.steps,
        sim_time=s.d.time,
        traces=traces,
    )


TRACE_NAMES = ("raw_torque", "filtered_torque", "phase", "object_z", "qpos")
"""The per-step traces of ``record``, in the order :func:`traced` gives them."""


def traced(s: EpisodeState, rig: Rig) -> tuple:
    """One step's trace values (raw and filtered torque, phase, object height, joints; the
    transport's obstacle contact)."""
    vals = (s.felt.raw, s.filt, s.phase, s.d.qpos[rig.obj_qadr + 2], s.d.qpos)
    return vals + ((s.touch,) if rig.transport else ())


def shown_traces(s: EpisodeState, rig: Rig, buf) -> dict:
    """The traces as if the attempts took all their time (paused after their end), then the
    pinch, lift, hold and carry: the buffer's steps from where the pinch began. ``paused``:
    ``(step,)`` the steps that repeat the attempts' last state (the world was already
    pinching then: nothing waited in the simulation)."""
    n_slot, slots = rig.slots()
    n_final = sum(rig.lengths()[:3])
    n_after = sum(rig.lengths())
    n_att = n_slot * slots
    fs = s.final_start
    i = jnp.arange(n_att)
    idx = jnp.concatenate([jnp.clip(jnp.minimum(i, fs - 1), 0), fs + jnp.arange(n_after)])
    paused = jnp.concatenate([i >= fs, jnp.zeros(n_after, bool)])
    flat = [b.reshape((-1,) + b.shape[2:])[idx] for b in buf]

    def shown(a, pz):
        return jnp.where(paused.reshape((-1,) + (1,) * (a.ndim - 1)), pz, a)

    traces = {n: shown(a, pz) for n, a, pz in zip(TRACE_NAMES, flat, s.pause, strict=False)}
    traces["paused"] = paused
    if rig.transport:  # per step of the carry and release
        traces["obstacle_contact"] = flat[5][n_att + n_final :]
    return traces
