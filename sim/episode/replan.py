"""Planning inside the episode: the planner's candidates and the arm's reach of them
(:func:`reach_seeds`, :func:`choose`), the felt contact as an obstacle (Eq. 13), and the
re-plan at a slot's start (:func:`replan`), which also ends the attempts (:func:`begin_hold`)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

import gaussgrasp as gg
from gaussgrasp.plan import plan_seeds, way_in_clear

from .. import control
from .contact import finger_torque
from .params import EpisodeParams
from .rig import Rig
from .state import EpisodeState, Phase, Stage
from .transit import repellers

__all__ = [
    "reach_seeds",
    "reach_pose",
    "choose",
    "felt_obstacle",
    "with_felt_contact",
    "replan",
    "attempts_over",
    "begin_hold",
]


def reach_seeds(p: EpisodeParams, rig: Rig, scene: gg.Scene, q) -> tuple[gg.Grasp, dict]:
    """The planner's candidates for one scene (``plan_seeds``, best first) and how well IK
    reaches each from the joints ``q`` and from the start configurations. Returns ``(seeds,
    info)``; ``info``'s arrays have a leading seed axis: ``ok`` (grasp and pre-grasp poses both
    within ``reach_tolerance`` and 0.05 rad from one start), ``ok_here`` (from ``q``),
    ``q_goal`` / ``q_pre`` (the IK solutions from the first such start), and the best errors
    over the starts: ``grasp_err`` / ``pre_err`` (metres), ``grasp_rot_err`` /
    ``pre_rot_err`` (radians), ``clear`` (:func:`gaussgrasp.plan.way_in_clear`).
    ``benchmarks/diagnose.py`` prints them for a failed re-plan."""
    a = p.approach
    seeds = plan_seeds(scene, rig.hand, p.search, rig.grid)
    info = jax.vmap(lambda pos, R: reach_pose(p, rig, pos, R, q))(seeds.position, seeds.rotation)
    info["ok"] = info["ok"] & jnp.isfinite(seeds.cost)
    info["clear"] = way_in_clear(seeds, scene, a.clearance)
    return seeds, info


def reach_pose(p: EpisodeParams, rig: Rig, pos, R, q) -> dict:
    """How well IK reaches the grasp pose ``(pos, R)`` and its pre-grasp pose from the joints
    ``q`` and from the start configurations (:func:`reach_seeds`' ``info`` for one pose)."""
    a = p.approach
    starts = jnp.concatenate([q[None], jnp.asarray(rig.q_starts)])

    def solve(pos, R):
        return jax.vmap(
            lambda q0: control.solve_ik(rig.kin, q0, pos, R, p.control, rig.config.ik_iterations)
        )(starts)

    def reach(pos, R):
        qs, ep, er = solve(pos, R)
        ok1 = (ep < a.reach_tolerance) & (er < 0.05)
        qs2, ep2, er2 = solve(pos - a.pre_distance * R[:, 2], R)
        ok2 = (ep2 < a.reach_tolerance) & (er2 < 0.05)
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

    return reach(pos, R)


def choose(p: EpisodeParams, rig: Rig, scene: gg.Scene, q):
    """Plan, then the best candidate whose grasp and pre-grasp poses IK reaches
    (:func:`reach_seeds`). Returns ``(grasp, reachable, q_goal, q_pre)``."""
    seeds, info = reach_seeds(p, rig, scene, q)
    ok, ok_here, q_goal, q_pre = info["ok"], info["ok_here"], info["q_goal"], info["q_pre"]
    ok = jnp.where(p.approach.from_here, ok & ok_here, ok)  # ApproachParams.from_here
    # the first reachable (seeds are sorted by cost), or one as good (within 2% of its cost)
    # that IK reaches from the current joints: the controller starts from there (from another
    # start configuration it can stall at a joint limit on the way). A clear way in first
    # (ApproachParams.clearance), when one is reachable
    ok = jnp.where(jnp.any(ok & info["clear"]), ok & info["clear"], ok)
    best = seeds.cost[jnp.argmax(ok)]
    as_good = ok & (seeds.cost <= best + 0.02 * jnp.abs(best))
    k = jnp.argmax(ok.astype(jnp.int32) * (1 + (ok_here & as_good)))
    grasp = jax.tree.map(lambda x: x[k], seeds)
    return grasp, ok[k], q_goal[k], q_pre[k]


def felt_obstacle(point, table_z, std, column=False) -> tuple[Array, Array]:
    """The obstacle Gaussian ``(mean, cov)`` of a felt contact at ``point`` (Eq. 13): standard
    deviation ``std`` round it; with ``column``, the column from the table (``table_z``) up to
    it, its mean half way and its vertical std the column's height over sqrt(12), never below
    ``std`` (``SensingParams.contact_column``). Broadcasts over leading axes of ``point`` and
    ``table_z``."""
    point = jnp.asarray(point)
    height = jnp.maximum(point[..., 2] - table_z, 0.0)
    std_z = jnp.where(column, jnp.maximum(std, height / jnp.sqrt(12.0)), std)
    z = jnp.where(column, table_z + 0.5 * height, point[..., 2])
    mean = jnp.concatenate([point[..., :2], z[..., None]], axis=-1)
    var = jnp.stack([jnp.full_like(std_z, std**2), jnp.full_like(std_z, std**2), std_z**2], -1)
    i = jnp.arange(3)
    return mean, jnp.zeros(var.shape + (3,), var.dtype).at[..., i, i].set(var)


def with_felt_contact(sc: gg.Scene, point: Array, std, column=False) -> gg.Scene:
    """``sc`` with a felt contact at ``point`` as an obstacle Gaussian (:func:`felt_obstacle`)
    in its first free obstacle slot (Eq. 13)."""
    slot_k = jnp.argmin(sc.obstacle_mask)  # first free slot
    point, cov = felt_obstacle(point, sc.table_z, std, column)
    return gg.Scene(
        target=sc.target,
        obstacles=gg.Gaussian(
            sc.obstacles.mean.at[slot_k].set(point), sc.obstacles.cov.at[slot_k].set(cov)
        ),
        obstacle_mask=sc.obstacle_mask.at[slot_k].set(True),
        table_z=sc.table_z,
    )


def attempts_over(s: EpisodeState, max_attempts) -> Array:
    """The world's attempts can change nothing more: the hand is at the grasp pose (READY), no
    grasp is reachable (STUCK), or it backed off from a felt collision with no attempt left."""
    ph = s.phase
    spent = (ph == Phase.WAIT) & s.collided & (s.attempts >= max_attempts)
    return (ph == Phase.READY) | (ph == Phase.STUCK) | spent


def begin_hold(s: EpisodeState, rig: Rig, go: Array, step) -> EpisodeState:
    """The worlds with ``go`` end their attempts and begin the pinch at ``step``: the hold point
    is where the hand is now."""
    pos, _, _, _ = control.forward_kinematics(rig.kin, s.d.qpos[:7])
    sel = lambda a, b: jnp.where(go, a, b)  # noqa: E731
    # READY: at the grasp pose (not a pinch begun short of it, ContactRules.blocked_time)
    at_pose = (s.phase == Phase.READY) & (jnp.sqrt(jnp.sum((pos - s.p_grasp) ** 2)) < 0.02)
    pause = s.pause
    if pause is not None:  # what the traces show of the attempts' time after their end
        pause = jax.tree.map(sel, paused_traces(s, rig), pause)
    phase = jnp.where(s.phase == Phase.STUCK, Phase.STUCK, Phase.READY)
    return dataclasses.replace(
        s,
        stage=sel(Stage.HOLDING, s.stage).astype(jnp.int32),
        t=sel(0.0, s.t),
        start=sel(pos, s.start),
        reached=sel(at_pose, s.reached),
        final_start=sel(step, s.final_start).astype(jnp.int32),
        pause=pause,
        p_hold=sel(pos, s.p_hold),
        phase=sel(phase, s.phase).astype(jnp.int32),
    )


def paused_traces(s: EpisodeState, rig: Rig) -> tuple:
    """A paused world's per-step trace values (raw and filtered torque, phase, object height,
    joints): its state, repeated."""
    return (s.filt, s.filt, s.phase, s.d.qpos[rig.obj_qadr + 2], s.d.qpos)


def replan(s: EpisodeState, p: EpisodeParams, rig: Rig, k, vectorized: bool) -> EpisodeState:
    """A re-plan slot's start. The first slot plans on the perceived scene; later ones (Eq. 13):
    the last attempt's felt contact becomes an obstacle and the worlds whose back-off is done
    re-plan (the others go on where they are). Then the attempts end where they can change
    nothing more, at the latest when their time is up: the pinch begins
    (:func:`begin_hold`). ``vectorized``: a vmapped batch, where a ``cond`` would run both
    branches anyway (one world plans only when it re-plans)."""
    n_slot, slots = rig.slots()
    allowed = jnp.where(p.retry, rig.config.max_attempts, 1)  # the blind grasp: one attempt
    attempting = s.stage == Stage.ATTEMPTING
    first = k == 0
    felt = s.collided & (s.phase == Phase.WAIT) & (s.attempts < allowed)
    again = attempting & (first | felt)
    sc = s.scene
    added = with_felt_contact(
        sc, s.contacts[s.attempts - 1], p.sensing.contact_std, p.sensing.contact_column
    )
    added = jax.tree.map(lambda a, b: jnp.where(first, a, b), sc, added)
    q = s.d.qpos[:7]  # the first slot: the home joints

    def chosen():
        g, ok, q_goal, q_pre = choose(p, rig, added, q)
        if s.given is None:
            return g.position, g.rotation, ok, q_goal, q_pre
        # another planner's grasp for the first attempt; a felt contact's re-plan is ours
        g_pos, g_rot = s.given
        r = reach_pose(p, rig, g_pos, g_rot, q)
        reached = jnp.where(p.approach.from_here, r["ok_here"], r["ok"])
        ok_g = reached & jnp.all(jnp.isfinite(g_pos)) & jnp.all(jnp.isfinite(g_rot))
        pick_g = lambda a, b: jnp.where(first, a, b)  # noqa: E731
        return (
            pick_g(g_pos, g.position),
            pick_g(g_rot, g.rotation),
            pick_g(ok_g, ok),
            pick_g(r["q_goal"], q_goal),
            pick_g(r["q_pre"], q_pre),
        )

    if vectorized:
        g_pos, g_rot, ok, q_goal, q_pre = chosen()
    else:
        kept = lambda: (s.p_grasp, s.R_grasp, jnp.bool_(True), s.q_goal, s.q_pre)  # noqa: E731
        g_pos, g_rot, ok, q_goal, q_pre = jax.lax.cond(again, chosen, kept)
    pick = lambda a, b: jnp.where(again, a, b)  # noqa: E731
    n = s.attempts  # the new attempt's index
    s = dataclasses.replace(
        s,
        scene=jax.tree.map(pick, added, sc),
        repellers=jax.tree.map(pick, repellers(added), s.repellers),
        p_grasp=pick(g_pos, s.p_grasp),
        R_grasp=pick(g_rot, s.R_grasp),
        grasps_p=pick(s.grasps_p.at[n].set(g_pos), s.grasps_p),
        grasps_R=pick(s.grasps_R.at[n].set(g_rot), s.grasps_R),
        q_goal=pick(q_goal, s.q_goal),
        q_pre=pick(q_pre, s.q_pre),
        best_err=jnp.where(again, jnp.inf, s.best_err),
        best_rot=jnp.where(again, jnp.inf, s.best_rot),
        t_stall=jnp.where(again, 0, s.t_stall),
        t_held=jnp.where(again, 0, s.t_held),
        best_progress=jnp.where(again, -jnp.inf, s.best_progress),
        joint_mode=s.joint_mode & ~again,
        phase=jnp.where(again, jnp.where(ok, Phase.VIA, Phase.STUCK), s.phase).astype(jnp.int32),
        t_phase=jnp.where(again, 0, s.t_phase),
        collided=jnp.where(again, False, s.collided),
        armed=jnp.where(
            again, finger_torque(s.filt, rig.gripper) < p.sensing.torque_threshold, s.armed
        ),
        attempts=s.attempts + again,
        unreachable=s.unreachable | (again & ~ok),
    )
    over = attempting & (attempts_over(s, allowed) | (k >= slots))
    return begin_hold(s, rig, over, k * n_slot)
