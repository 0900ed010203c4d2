"""The transport (Sec. VII): the carry's way from the end of the hold, and its goal at each
step of the carry and release."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from .. import control
from .params import EpisodeParams
from .rig import Rig
from .state import CarryPlan, EpisodeState, Phase

__all__ = ["plan_carry", "carry_goal"]


def plan_carry(s: EpisodeState, p: EpisodeParams, rig: Rig) -> CarryPlan:
    """The transport's way from where the hand holds the object now: the believed object in the
    hand's frame, its repellers' precisions, and the palm's waypoints (up, over, down, back,
    out)."""
    sc = s.scene
    up = jnp.array([0.0, 0.0, 1.0])
    pos, _, _, _ = control.forward_kinematics(rig.kin, s.d.qpos[:7])
    R_g = s.R_grasp
    p_hand_obj = R_g.T @ (sc.target.mean - s.p_grasp)  # the believed object, hand frame
    prec_obj = jnp.linalg.inv(sc.obstacles.cov + sc.target.cov[None] + 1e-8 * jnp.eye(3))
    # the palm where the believed object is over the place, at the carrying height: the lift,
    # or higher so that the object's believed bottom passes 3 cm over the obstacles' 2-sigma tops
    obj_now = pos + R_g @ p_hand_obj
    sd_z = lambda c: jnp.sqrt(jnp.maximum(c[..., 2, 2], 0.0))  # noqa: E731
    tops = jnp.where(
        sc.obstacle_mask, sc.obstacles.mean[:, 2] + 2.0 * sd_z(sc.obstacles.cov), -jnp.inf
    )
    z_carry = jnp.maximum(obj_now[2], jnp.max(tops) + 2.0 * sd_z(sc.target.cov) + 0.03)
    drop = jnp.asarray(p.transport.drop_position)
    carry_goal = jnp.concatenate([drop[:2], z_carry[None]]) - R_g @ p_hand_obj
    # set down: the object a little below where it was grasped (it slips in the pinch)
    lowered = carry_goal - (z_carry - obj_now[2] + p.grip.lift_height + 0.01) * up
    back = lowered - p.approach.pre_distance * R_g[:, 2]  # out along the approach axis, then up
    return CarryPlan(
        p_hand_obj=p_hand_obj,
        prec_obj=prec_obj,
        carry_goal=carry_goal,
        lowered=lowered,
        back=back,
        withdraw=back + 0.05 * up,
        rise=jnp.concatenate([pos[:2], carry_goal[2:]]),  # the palm straight up first
        stuck=s.phase == Phase.STUCK,
    )


def carry_goal(s: EpisodeState, rig: Rig) -> tuple[Array, Array, Array, Array, Array]:
    """The carry's and release's goal at the stage's step ``s.t``: first straight up to the
    carrying height, then over to the place (the attractor and the repellers), then down; the
    hand opens once the palm is down (or the lowering time is up), then backs out and up.
    Returns ``(goal, phase, opening, risen, t_open)``."""
    t = s.t
    _, _, _, n_carry, n_rel = rig.lengths()
    n_open = max(1, int(0.2 * n_rel))
    n_out = max(1, int(0.3 * n_rel))
    n_lower = max(1, n_rel - n_open - n_out)  # at most; the hand opens once it is down
    c = s.plan
    lowered = c.lowered
    p_now, _, _, _ = control.forward_kinematics(rig.kin, s.d.qpos[:7])
    risen = s.risen | (p_now[2] > c.rise[2] - 0.02) | (t > 0.5 * n_carry)
    down = (t >= n_carry) & (jnp.sqrt(jnp.sum((p_now - lowered) ** 2)) < 0.015)
    t_open = s.t_open
    t_open = jnp.where((t_open > t) & (down | (t >= n_carry + n_lower)), t, t_open)
    opening = jnp.clip((t - t_open) / n_open, 0.0, 1.0)
    out = jnp.clip((t - t_open - n_open) / n_out, 0.0, 1.0)
    goal = jnp.where(
        t < n_carry,
        jnp.where(risen, c.carry_goal, c.rise),
        jnp.where(
            t < t_open + n_open,
            lowered,
            lowered
            + jnp.clip(2 * out, 0, 1) * (c.back - lowered)
            + jnp.clip(2 * out - 1, 0, 1) * (c.withdraw - c.back),
        ),
    )
    phase = jnp.where(c.stuck, Phase.STUCK, jnp.where(t < n_carry, Phase.CARRY, Phase.RELEASE))
    return goal, phase, opening, risen, t_open
