"""Where one world's episode starts: its MJX data and its :class:`EpisodeState`."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from mujoco import mjx

from .. import control
from ..world import Worlds
from .carry import plan_carry
from .params import EpisodeParams
from .replan import paused_traces
from .rig import Rig
from .state import Command, EpisodeState, Felt, Phase, Stage
from .transit import repellers

__all__ = ["initial_data", "initial_state"]


def initial_data(mx, m, w: Worlds, rig: Rig, d0: mjx.Data | None = None) -> mjx.Data:
    """One world's start (``mx``: the shared MJX model, ``m``: the world's): the arm at home,
    the fingers open, the object and the obstacles placed. Only its kinematics are computed
    (the first physics step computes the rest). ``d0``: the data to start from (MuJoCo Warp's,
    made for the whole batch); default ``mjx.make_data(mx)``."""
    d = mjx.make_data(mx) if d0 is None else d0
    qpos = d.qpos.at[:7].set(jnp.asarray(rig.q_home))
    qpos = qpos.at[rig.obj_qadr : rig.obj_qadr + 7].set(w.object_qpos)
    for k, a in enumerate(rig.neighbour_qadr):
        qpos = qpos.at[a : a + 7].set(w.neighbour_qpos[k])
    d = d.replace(
        qpos=qpos,
        mocap_pos=w.mocap_pos,
        ctrl=jnp.concatenate([qpos[:7], jnp.zeros(len(rig.finger_qadr))]),
    )
    return mjx.kinematics(m, d)


def initial_state(
    mx, m, w: Worlds, p: EpisodeParams, rig: Rig, key, world=0, d0: mjx.Data | None = None
) -> EpisodeState:
    """The state before the first slot: no grasp and no attempt yet (the first plan is made
    at the first slot's start, by the re-plans' code: one copy of the planner in the
    program). ``world``, ``d0``: :attr:`EpisodeState.world` and :func:`initial_data`'s."""
    cfg = rig.config
    d = initial_data(mx, m, w, rig, d0)
    q0 = jnp.asarray(rig.q_home)
    pos0, _, _, _ = control.forward_kinematics(rig.kin, q0)
    z0 = w.object_qpos[2]
    f0, i0, no = jnp.float32(0.0), jnp.int32(0), jnp.bool_(False)
    s = EpisodeState(
        d=d,
        stage=jnp.int32(Stage.ATTEMPTING),
        phase=jnp.int32(Phase.VIA),
        t=f0,
        t_phase=i0,
        key=key,
        world=jnp.asarray(world, jnp.int32),
        scene=w.scene,
        repellers=repellers(w.scene),
        p_grasp=jnp.zeros(3),
        R_grasp=jnp.eye(3),
        q_goal=q0,
        q_pre=q0,
        attempts=i0,
        grasps_p=jnp.zeros((cfg.max_attempts, 3)),
        grasps_R=jnp.zeros((cfg.max_attempts, 3, 3)),
        contacts=jnp.full((cfg.max_attempts, 3), jnp.nan),
        unreachable=no,
        q_des=q0,
        s=f0,
        p_hold=pos0,
        best_err=jnp.float32(jnp.inf),
        best_rot=jnp.float32(jnp.inf),
        t_stall=i0,
        t_held=i0,
        best_progress=jnp.float32(-jnp.inf),
        joint_mode=no,
        filt=jnp.zeros(6),
        collided=no,
        armed=jnp.ones(rig.num_fingers, bool),
        collisions=i0,
        finger_collisions=jnp.zeros(rig.num_fingers, jnp.int32),
        start=pos0,
        reached=no,
        final_start=i0,
        grip=d.qpos[rig.finger_qadr],
        z_end=z0,
        z_peak=z0,
        steps=i0,
        obstacle_steps=i0,
        obstacle_steps_by=jnp.zeros(3, jnp.int32),
        obstacle_peak=f0,
        obstacle_impulse=f0,
        neighbour_peak=jnp.zeros(len(rig.neighbour_qadr)),
        target_peak=f0,
        plan=None,
        risen=None,
        t_open=None,
        touch_steps=None,
        touch=None,
        cmd=Command.zeros(),
        felt=Felt.zeros(rig.num_fingers),
        pause=None,
        given=w.given_grasp,
    )
    if cfg.record:
        s = dataclasses.replace(s, pause=paused_traces(s, rig))
    if rig.transport:
        _, _, _, n_carry, n_rel = rig.lengths()
        s = dataclasses.replace(
            s,
            plan=plan_carry(s, p, rig),
            risen=no,
            t_open=jnp.float32(n_carry + n_rel + 1),
            touch_steps=i0,
            touch=no,
        )
    return s
