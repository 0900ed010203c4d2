"""One 240 Hz step of one world, whatever its stage: a chain of stage functions over the one
:class:`EpisodeState`, as MJX's ``forward`` chains its stages:

    schedule -> command -> physics -> sense -> transition -> account

Every stage (attempts, pinch, lift, hold, carry, release) runs through this one step, so the
compiled program holds one copy of the physics step, which its compile time is mostly spent on.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array
from mujoco import mjx

from .. import control
from .carry import carry_goal, plan_carry
from .contact import classify, finger_torque, normal_forces, penetrating, sensor_channels
from .params import EpisodeParams
from .rig import Rig
from .state import EpisodeState, Phase, Stage, keep
from .transit import hand_floor

__all__ = ["step", "schedule", "command", "physics", "sense", "transition", "account"]

_UP = (0.0, 0.0, 1.0)


def _in_transit(ph) -> Array:
    return (ph == Phase.VIA) | (ph == Phase.PRE)


def step_factor(s: EpisodeState, p: EpisodeParams, rig: Rig) -> Array:
    """How many 1/240 s this step lasts: the hold after the lift takes
    ``GripParams.hold_step_factor`` (1 multiplies the time step by exactly 1)."""
    n_close, n_lift, _, _, _ = rig.lengths()
    coarse = (s.stage == Stage.HOLDING) & (s.t >= n_close + n_lift)
    return jnp.where(coarse, p.grip.hold_step_factor, jnp.float32(1.0))


def schedule(s: EpisodeState, p: EpisodeParams, rig: Rig) -> EpisodeState:
    """The stage's goal for this step: the pinch, lift and hold raise the hold point from where
    the hand was; the carry follows :func:`carry_goal`. Sets ``p_hold``, the phase while
    carrying and the fingers' closing command ``cmd.close``."""
    n_close, n_lift, _, _, _ = rig.lengths()
    stage, t = s.stage, s.t
    close = jnp.clip(t / (0.5 * n_close), 0.0, 1.0)
    lift = jnp.clip((t - n_close) / n_lift, 0.0, 1.0)
    up = jnp.array(_UP)
    p_hold = jnp.where(stage == Stage.HOLDING, s.start + p.grip.lift_height * lift * up, s.p_hold)
    phase = s.phase
    if rig.transport:
        goal, phase_c, opening, risen, t_open = carry_goal(s, rig)
        carrying = stage == Stage.CARRYING
        p_hold = jnp.where(carrying, goal, p_hold)
        phase = jnp.where(carrying, phase_c, phase)
        close = jnp.where(carrying, 1.0 - opening, close)
        s = dataclasses.replace(
            s,
            risen=jnp.where(carrying, risen, s.risen),
            t_open=jnp.where(carrying, t_open, s.t_open),
        )
    cmd = dataclasses.replace(s.cmd, close=close)
    return dataclasses.replace(s, p_hold=p_hold, phase=phase.astype(jnp.int32), cmd=cmd)


def _goal(s: EpisodeState, p: EpisodeParams, closing) -> Array:
    z = s.R_grasp[:, 2]
    pre = s.p_grasp - p.approach.pre_distance * z
    ph = s.phase
    via = pre + jnp.array(_UP) * p.transit.via_height
    goal = jnp.where(
        ph == Phase.VIA,
        via,
        jnp.where(ph == Phase.PRE, pre, jnp.where(ph == Phase.APPROACH, pre + s.s * z, s.p_hold)),
    )
    return jnp.where(closing, s.p_hold, goal)  # pinch, lift, hold: the hold point


def command(s: EpisodeState, p: EpisodeParams, rig: Rig) -> EpisodeState:
    """The arm's and fingers' servo targets: the vector field (attractor, table plane, obstacle
    spheres; while carrying the obstacles also repel the believed object), the transit's
    clearance (first up over the obstacles near the way, then across), damped least squares IK
    (or, for a stalled transit, straight to the pre-grasp's IK solution in joint space), and
    the grip servo. Sets ``d.ctrl``, ``q_des`` and ``cmd``."""
    cp = p.control
    d = s.d
    stage = s.stage
    closing = stage != Stage.ATTEMPTING
    carrying = stage == Stage.CARRYING
    q = d.qpos[:7]
    pos, R, anchors, axes = control.forward_kinematics(rig.kin, q)
    ph = s.phase
    goal = _goal(s, p, closing)
    R_goal = jnp.where(ph == Phase.STUCK, R, s.R_grasp)
    sites = d.site_xpos[rig.site_ids]
    lowest = jnp.min(sites[:, 2]) - rig.phalanx_radius
    transit = (_in_transit(ph) | (ph == Phase.RETREAT)) & ~closing
    sc = s.scene
    centres, prec = s.repellers
    near_goal = jnp.clip(jnp.sqrt(jnp.sum((pos - goal) ** 2)) / 0.1, 0.0, 1.0)
    on = (jnp.concatenate([sc.obstacle_mask, jnp.ones(1, bool)]) & transit).astype(
        jnp.float32
    ) * near_goal
    if rig.transport:
        tp = p.transport
        sel = lambda a, b: jnp.where(carrying, a, b)  # noqa: E731
        cp = dataclasses.replace(
            cp,
            max_speed=sel(tp.speed, cp.max_speed),
            repel_gain=sel(tp.repel_gain, cp.repel_gain),
            repel_margin=sel(tp.margin, cp.repel_margin),
        )
        on_obs = sc.obstacle_mask.astype(jnp.float32) * near_goal
        on = sel(jnp.concatenate([on_obs, jnp.zeros(1)]), on)
    # spherical repellers act on the palm and on the six finger sites (their pushes add up on
    # the palm: the hand is moved as a whole)
    v = control.vector_field(pos, goal, lowest, sc.table_z, centres, prec, on, cp)
    for j in range(4, 10):
        v = v + control.repulsion(sites[j], centres, prec, on, cp)
    # the transit's clearance: first up over the obstacles near the way, then across
    tr = p.transit
    floor = hand_floor(pos, sites[4:10], goal, sc, tr.clearance)
    hold = (ph == Phase.VIA) & ~closing & (tr.clearance >= 0)
    far = jnp.clip((jnp.sqrt(jnp.sum((goal - pos)[:2] ** 2)) - tr.near) / 0.05, 0, 1)
    deficit = floor - lowest
    lim = jnp.where(hold, far * jnp.clip(deficit / 0.03, 0.0, 1.0), 0.0)
    rise = jnp.minimum(cp.pos_gain * jnp.maximum(deficit, 0.0), cp.max_speed)
    v = jnp.concatenate(
        [v[:2] * (1.0 - lim), jnp.where(lim > 0, jnp.maximum(v[2], far * rise), v[2])[None]]
    )
    if rig.transport:
        plan = s.plan
        v_obj = control.repulsion(
            pos + R @ plan.p_hand_obj, sc.obstacles.mean, plan.prec_obj, on_obs, cp
        )
        push = v_obj + control.repulsion(pos, centres, prec, on, cp)
        v = jnp.where(carrying, v + v_obj + control.detour(push, goal - pos), v)
    w = control.clip_norm(cp.rot_gain * control.orientation_error(R_goal, R), cp.max_turn)
    J = control.jacobian(pos, anchors, axes)
    J_pinv = control.damped_pinv(J, cp.damping)
    twist = jnp.concatenate([v, w])
    dq = control.dls_from_jacobian(rig.kin, q, J, twist, cp, s.q_goal, J_pinv)
    # a stalled transit: straight to the pre-grasp's IK solution in joint space, the repellers
    # (the vector field less its attractor) still pushing
    v_att = control.clip_norm(cp.pos_gain * (goal - pos), cp.max_speed)
    push = control.dls_from_jacobian(
        rig.kin, q, J, jnp.concatenate([v - v_att, jnp.zeros(3)]), cp, J_pinv=J_pinv
    )
    dq_joint = control.clip_norm(cp.pos_gain * (s.q_pre - q), cp.max_turn) + push
    joint = s.joint_mode & _in_transit(ph) & ~closing
    dq = jnp.where(joint, dq_joint, dq)
    lo, hi = rig.kin.limits[:, 0], rig.kin.limits[:, 1]
    q_des = jnp.clip(s.q_des + dq * rig.dt, lo, hi)
    # anti-windup: the servo target stays near the joints (closer on the approach: a hand held
    # back by the target must not wind up and then surge into it)
    band = jnp.where(ph == Phase.APPROACH, p.approach.windup, 0.3)
    q_des = jnp.clip(q_des, q - band, q + band)
    fingers = _grip_targets(s, p, rig, closing)
    cmd = dataclasses.replace(s.cmd, pos=pos, R=R, goal=goal, R_goal=R_goal, J=J, lift=lim)
    d = d.replace(ctrl=jnp.concatenate([q_des, fingers]))
    return dataclasses.replace(s, d=d, q_des=q_des, cmd=cmd)


def grip_torque(cov, g) -> Array:
    """N m: the pinch's closing torque for a target of covariance ``cov`` (``GripParams``'
    ``torque``, scaled by the target's size with ``torque_per_litre``)."""
    litres = 1e3 * 12.0**1.5 * jnp.sqrt(jnp.maximum(jnp.linalg.det(cov), 0.0))
    sized = jnp.clip(g.torque_per_litre * litres, g.min_torque, g.torque)
    return jnp.where(g.torque_per_litre > 0, sized, g.torque)


def _grip_targets(s: EpisodeState, p: EpisodeParams, rig: Rig, closing) -> Array:
    """The finger servos' targets: each joint closes with at most its grip effort (its target
    within effort/kp of it; ``Gripper.efforts``: the pinch hand's thumb with ``thumb_ratio``
    times the torque); latched (from the lift on), a joint pushed open past where the pinch
    left it closes with more (a spring)."""
    n_close = rig.lengths()[0]
    g, gr = p.grip, rig.gripper
    qf = s.d.qpos[rig.finger_qadr]
    closed = jnp.asarray(gr.closed, jnp.float32) * s.cmd.close
    effort = gr.efforts(grip_torque(s.scene.target.cov, g), g.thumb_ratio)
    latched = ((s.stage == Stage.HOLDING) & (s.t >= n_close)) | (s.stage == Stage.CARRYING)
    base = jnp.where(latched & g.latch, jnp.maximum(s.grip, qf), qf)
    return jnp.where(closing, jnp.minimum(closed, base + effort / gr.kp), opening(s, p, rig))


def opening(s: EpisodeState, p: EpisodeParams, rig: Rig) -> Array:
    """The finger servos' targets while the hand moves in: :func:`preshape`'s, reached from
    the last step's targets at most ``GripParams.preshape_rate`` per second with the pre-shape
    (the hand's own opening stays below the torque threshold); straight at once without."""
    target = preshape(s, p, rig)
    last = s.d.ctrl[-len(rig.finger_qadr) :]
    most = p.grip.preshape_rate * rig.dt
    ramped = last + jnp.clip(target - last, -most, most)
    return jnp.where(p.grip.preshape, ramped, target)


def preshape(s: EpisodeState, p: EpisodeParams, rig: Rig) -> Array:
    """The finger servos' targets before the pinch: straight (0), or with
    ``GripParams.preshape`` the gripper opened for the believed target's 2-sigma half-width
    across the hand's opening (along the grasp's x axis, where the thumb opposes the fingers)
    plus ``preshape_margin`` (``Gripper.open_targets``: the pinch hand's base joints turned
    outward, at most ``max_preshape``; a parallel jaw fully open as always)."""
    g = p.grip
    x = s.R_grasp[:, 0]
    half_width = 2.0 * jnp.sqrt(jnp.maximum(x @ s.scene.target.cov @ x, 0.0))
    opened = rig.gripper.open_targets(half_width, g.preshape_margin, g.max_preshape)
    return jnp.where(g.preshape, opened, 0.0)


def physics(s: EpisodeState, p: EpisodeParams, rig: Rig, m) -> EpisodeState:
    """One MJX step of the world's model ``m``, as long as :func:`step_factor` says."""
    advance = step_factor(s, p, rig)
    m_step = m.tree_replace({"opt.timestep": m.opt.timestep * advance})
    return dataclasses.replace(s, d=mjx.step(m_step, s.d))


def sense(s: EpisodeState, p: EpisodeParams, rig: Rig) -> EpisodeState:
    """The gripper's six sensor channels (:func:`sim.episode.contact.sensor_channels`: the
    pinch hand's joint torques, the jaws' forces), with noise, low-pass filtered; each
    finger's number (:func:`finger_torque`); which fingers felt a collision
    (:func:`sim.episode.contact.classify`) while the hand moves in; the felt contact's place in
    ``contacts``. A finger reports again only once its torque has fallen below the
    threshold. Sets ``filt``, ``felt`` and the collision counts."""
    sn, d, ph = p.sensing, s.d, s.phase
    key, sub = jax.random.split(s.key)
    raw = sensor_channels(d, rig) + sn.torque_noise * rig.gripper.noise_scale * jax.random.normal(
        sub, (6,)
    )
    a = rig.dt / (sn.filter_tau + rig.dt)
    filt = s.filt + a * (raw - s.filt)
    per_finger = finger_torque(filt, rig.gripper)
    sensing = s.stage == Stage.ATTEMPTING
    pressed = (
        (per_finger > sn.torque_threshold) & sensing & (_in_transit(ph) | (ph == Phase.APPROACH))
    )
    tips = d.site_xpos[rig.tip_site_ids]
    c = p.contact
    blocked = (ph == Phase.APPROACH) & (s.t_held * rig.dt > c.blocked_time) & ~c.oracle
    touching = jnp.any(
        penetrating(d, jnp.asarray(rig.finger_geom), jnp.asarray(rig.obstacle_geom), s.world),
        axis=-1,
    )
    hit, pinch_now = classify(
        pressed,
        s.armed,
        tips,
        s.cmd.pos,
        s.R_grasp[:, 2],
        s.p_grasp,
        s.scene,
        blocked,
        p.retry,
        c,
        rig.phalanx_radius,
        touching,
    )
    event = jnp.any(hit) & ~s.collided
    finger = jnp.argmax(jnp.where(hit, per_finger, -1.0))
    felt = dataclasses.replace(
        s.felt, raw=raw, per_finger=per_finger, event=event, pinch_now=pinch_now
    )
    return dataclasses.replace(
        s,
        key=key,
        filt=filt,
        felt=felt,
        contacts=jnp.where(event, s.contacts.at[s.attempts - 1].set(tips[finger]), s.contacts),
        collided=s.collided | event,
        armed=s.armed | (per_finger < sn.torque_threshold),
        collisions=s.collisions + event,
        finger_collisions=s.finger_collisions + (event & (jnp.arange(rig.num_fingers) == finger)),
    )


def transition(s: EpisodeState, p: EpisodeParams, rig: Rig) -> EpisodeState:
    """The phase changes: via -> pre-grasp -> approach -> ready (at the grasp pose, or a blocked
    hand that pinches), a felt collision -> retreat (with retries) -> wait; the approach's goal
    moving on while the palm keeps up; and the stall and held-back bookkeeping
    (:class:`TransitParams`, :attr:`ContactRules.blocked_time`)."""
    a, tr = p.approach, p.transit
    c, ph, dt = s.cmd, s.phase, rig.dt
    z = s.R_grasp[:, 2]
    pre = s.p_grasp - a.pre_distance * z
    err = jnp.sqrt(jnp.sum((c.pos - c.goal) ** 2))
    rot_err = jnp.sqrt(jnp.sum(control.orientation_error(c.R_goal, c.R) ** 2))
    keep_up = err < a.lag
    s_new = jnp.where(
        ph == Phase.APPROACH, jnp.minimum(s.s + keep_up * a.speed * dt, a.pre_distance), 0.0
    )
    new_phase = ph
    arrived = (err < 0.01) & (rot_err < 0.05)
    # the table repeller or a joint limit can hold the hand a little off the pre-grasp pose
    late = (s.t_phase * dt > 2.5) & (err < 0.03) & (rot_err < 0.1)
    # ... and so does a stall there (TransitParams.stall_approach), not in joint space
    held = (s.t_stall * dt > tr.stall_time) & (err < tr.stall_approach) & (rot_err < 0.1)
    new_phase = jnp.where((ph == Phase.PRE) & (arrived | late | held), Phase.APPROACH, new_phase)
    near = (err < 0.02) & (rot_err < 0.1)
    new_phase = jnp.where((ph == Phase.VIA) & (near | late), Phase.PRE, new_phase)
    pinch_now = s.felt.pinch_now
    at_grasp = (s.s >= a.pre_distance) & (err < 0.01)
    new_phase = jnp.where((ph == Phase.APPROACH) & (at_grasp | pinch_now), Phase.READY, new_phase)
    new_phase = jnp.where(
        (ph == Phase.RETREAT) & ((err < 0.01) | (s.t_phase * dt > 1.0)), Phase.WAIT, new_phase
    )
    retreat = s.felt.event & p.retry
    new_phase = jnp.where(retreat, Phase.RETREAT, new_phase)
    p_hold = jnp.where(retreat, c.pos - a.retreat_distance * z, s.p_hold)
    p_hold = jnp.where(
        (new_phase == Phase.READY) & (ph != Phase.READY),
        jnp.where(pinch_now, c.pos, s.p_grasp),
        p_hold,
    )
    t_phase = jnp.where(new_phase == ph, s.t_phase + 1, 0)
    changed = new_phase != ph
    improved = err < s.best_err - 0.005
    best_err = jnp.where(changed, jnp.inf, jnp.where(improved, err, s.best_err))
    best_rot = jnp.where(changed, jnp.inf, jnp.minimum(rot_err, s.best_rot))
    # rising over the obstacles need not bring the hand closer: not a stall while it rises (a
    # floor the arm cannot reach stalls it: joint mode)
    rising = (c.lift > 0) & ((c.J[:3] @ s.d.qvel[:7])[2] > 0.01)
    t_stall = jnp.where(changed | improved | rising, 0, s.t_stall + 1)
    # held back: the palm has not come 5 mm further along the approach axis
    progress = jnp.dot(c.pos - pre, z)
    advanced = progress > s.best_progress + 0.005
    best_progress = jnp.where(changed, -jnp.inf, jnp.where(advanced, progress, s.best_progress))
    t_held = jnp.where((ph == Phase.APPROACH) & ~changed & ~advanced, s.t_held + 1, 0)
    # a transit that turns away from the grasp's rotation (a wrist joint at its limit while the
    # arm moves on) is stalled too
    turned = (ph == Phase.VIA) & (rot_err > s.best_rot + tr.stall_turn)
    stalled = _in_transit(ph) & ((t_stall * dt > tr.stall_time) | turned)
    return dataclasses.replace(
        s,
        phase=new_phase,
        t_phase=t_phase,
        best_err=best_err,
        best_rot=best_rot,
        t_stall=t_stall,
        t_held=t_held,
        best_progress=best_progress,
        joint_mode=~changed & (s.joint_mode | stalled),
        s=jnp.where(new_phase == Phase.APPROACH, s_new, 0.0),
        p_hold=p_hold,
    )


def account(s: EpisodeState, before: EpisodeState, p: EpisodeParams, rig: Rig) -> EpisodeState:
    """What the step did, scored, and the stage's clock: the object's height (its peak, at the
    hold's end), the fingers' posture at the pinch's end (the latched grip's reference), the
    hand's contacts with the obstacles before the carry (steps, hardest force, impulse), the
    transport's contacts and carry plan, and the stage ending. ``before``: the state at the
    step's start (its stage and clock)."""
    n_close, n_lift, n_hold, n_carry, n_rel = rig.lengths()
    n_final = n_close + n_lift + n_hold
    stage, t = before.stage, before.t
    advance = step_factor(before, p, rig)
    obj_z = s.d.qpos[rig.obj_qadr + 2]
    t1 = t + advance
    holding = stage == Stage.HOLDING
    end_hold = holding & (t1 >= n_final)
    # the hand against an obstacle before the carry (the attempts, pinch, lift, hold)
    hand = jnp.asarray(rig.hand_geom)
    # (phalanges, palm) x contact; the two rows make up the hand
    parts = penetrating(
        s.d, jnp.asarray(rig.finger_or_palm), jnp.asarray(rig.obstacle_geom), s.world
    )
    between = jnp.any(parts, axis=0)
    attempting = stage == Stage.ATTEMPTING
    before_carry = attempting | holding
    touching = jnp.any(between) & before_carry  # counted in 1/240 s steps
    # where: a phalanx or the palm during the attempts, the hand during the pinch, lift and hold
    by = jnp.concatenate([jnp.any(parts, axis=-1) & attempting, touching[None] & holding])
    force = jnp.where(before_carry, normal_forces(s.d, rig.pyramidal, s.world), 0.0)
    push = jnp.where(between, force, 0.0)
    # the hardest hand contact with each free neighbour and with the target
    on_nb = penetrating(s.d, jnp.asarray(rig.neighbour_geom), hand, s.world)
    nb_push = jnp.max(jnp.where(on_nb, force, 0.0), axis=-1, initial=0.0)
    on_t = penetrating(s.d, jnp.asarray(rig.target_geom), hand, s.world)
    t_push = jnp.max(jnp.where(on_t, force, 0.0), initial=0.0)
    s = dataclasses.replace(
        s,
        z_end=jnp.where(end_hold, obj_z, s.z_end),
        grip=jnp.where(holding & (t1 == n_close), s.d.qpos[rig.finger_qadr], s.grip),
        z_peak=jnp.where(holding, jnp.maximum(s.z_peak, obj_z), s.z_peak),
        obstacle_steps=s.obstacle_steps + jnp.where(touching, advance, 0).astype(jnp.int32),
        obstacle_steps_by=s.obstacle_steps_by + jnp.where(by, advance, 0).astype(jnp.int32),
        obstacle_peak=jnp.maximum(s.obstacle_peak, jnp.max(push)),
        obstacle_impulse=s.obstacle_impulse + jnp.sum(push) * (rig.dt * advance),
        neighbour_peak=jnp.maximum(s.neighbour_peak, nb_push),
        target_peak=jnp.maximum(s.target_peak, t_push),
        steps=s.steps + 1,
    )
    if rig.transport:
        carrying = stage == Stage.CARRYING
        touch = jnp.any(
            penetrating(s.d, jnp.asarray(rig.carried_geom), jnp.asarray(rig.obstacle_geom), s.world)
        )
        plan_now = plan_carry(s, p, rig)
        s = dataclasses.replace(
            s,
            plan=jax.tree.map(lambda a, b: jnp.where(end_hold, a, b), plan_now, s.plan),
            touch_steps=s.touch_steps + (carrying & touch),
            touch=touch,
        )
        end_carry = carrying & (t1 >= n_carry + n_rel)
        nstage = jnp.where(end_hold, Stage.CARRYING, jnp.where(end_carry, Stage.DONE, stage))
    else:
        nstage = jnp.where(end_hold, Stage.DONE, stage)
    return dataclasses.replace(
        s, stage=nstage.astype(jnp.int32), t=jnp.where(nstage != stage, 0.0, t1)
    )


def step(s: EpisodeState, p: EpisodeParams, rig: Rig, m) -> EpisodeState:
    """One step of whatever stage the world is in; a world that is done keeps its state."""
    new = schedule(s, p, rig)
    new = command(new, p, rig)
    new = physics(new, p, rig, m)
    new = sense(new, p, rig)
    new = transition(new, p, rig)
    new = account(new, s, p, rig)
    return keep(s.stage == Stage.DONE, s, new)
