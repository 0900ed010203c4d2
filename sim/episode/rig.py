"""What the episode reads off the MuJoCo model once: the arm's kinematics, the planner's hand,
the sites, joints and geom sets, and the steps of each stage (:class:`Rig`)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

import gaussgrasp as gg
from gaussgrasp.plan import GridConfig, make_grid

from .. import control
from ..grippers import Gripper
from ..models import hand_model_from_sites
from .params import EpisodeConfig

__all__ = ["Rig"]


@dataclasses.dataclass(frozen=True, eq=False)
class Rig:
    """The model's constants for one episode program (host-side: numpy and Python numbers)."""

    config: EpisodeConfig
    gripper: Gripper
    """The gripper's record (``config.gripper_dims()``): its joints, fingers and sensing."""
    kin: control.ArmKinematics
    hand: gg.HandModel
    grid: GridConfig
    dt: float
    """Seconds: the model's time step."""
    site_ids: np.ndarray
    """The planner's hand points P0..P9 as sites (``sim.models.SITE_ORDER``)."""
    tip_site_ids: np.ndarray
    """``(finger,)`` the site of each finger's press (``Gripper.tip_sites``)."""
    jaw_site_ids: np.ndarray
    """``(2,)`` the parallel jaw's force sensor sites (empty for the pinch hand)."""
    jaw_weight: float
    """N: each jaw's weight, which its force sensor reads at rest (0 for the pinch hand)."""
    phalanx_radius: float
    """How far a fingertip's surface reaches past its site (``Gripper.tip_radius``)."""
    obj_qadr: int
    """The object's free joint in ``qpos``."""
    finger_qadr: np.ndarray
    obstacle_geom: np.ndarray
    """``(ngeom,)`` the obstacles' geoms: fixed obstacles' and free neighbours'."""
    neighbour_geom: np.ndarray
    """``(neighbour, ngeom)`` each free neighbour's geoms."""
    neighbour_qadr: tuple[int, ...]
    """Each free neighbour's free joint in ``qpos``."""
    target_geom: np.ndarray
    """``(ngeom,)`` the object's geoms."""
    carried_geom: np.ndarray
    """The hand's and the object's geoms (the transport's contacts)."""
    hand_geom: np.ndarray
    """The palm's and the phalanges' geoms."""
    finger_geom: np.ndarray
    """``(finger, ngeom)`` each finger's geoms (``Gripper.fingers``: thumb, finger1, finger2;
    or the two jaws)."""
    finger_or_palm: np.ndarray
    """``(2, ngeom)`` ``hand_geom`` split: the phalanges (whose joint torques the hand senses)
    and the rest, the palm (which no torque senses)."""
    q_starts: np.ndarray
    """``(2, 7)`` :func:`sim.control.start_configurations`."""
    q_home: np.ndarray
    pyramidal: bool
    """The model's friction cones are pyramidal (how :func:`normal_forces` reads them)."""

    @staticmethod
    def from_model(model: mujoco.MjModel, config: EpisodeConfig, q_home=None) -> Rig:
        kin = control.ArmKinematics.from_model(model)
        names = [model.geom(g).name for g in range(model.ngeom)]
        obj_body = int(model.body("object").id)
        contype = model.geom_contype
        nb_bodies = []
        while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"neighbour{len(nb_bodies)}") >= 0:
            nb_bodies.append(f"neighbour{len(nb_bodies)}")
        q_starts = control.start_configurations(kin)
        gripper = config.gripper_dims()
        missing = [
            j for j in gripper.joints if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) < 0
        ]
        if missing:
            raise ValueError(
                f"the model has no joints {missing} of the config's gripper {gripper.kind!r}: "
                "build it with arm_hand_model(hand=config.gripper_dims())"
            )
        hand = np.array([contype[g] == 2 for g in range(model.ngeom)])
        fingers = np.array([[n.startswith(f + "_") for n in names] for f in gripper.fingers])
        phalanx = fingers.any(axis=0)
        return Rig(
            config=config,
            gripper=gripper,
            kin=kin,
            hand=hand_model_from_sites(model, gripper),
            grid=make_grid(config.num_candidates, continuous=False),
            dt=float(model.opt.timestep),
            site_ids=np.array([model.site(n).id for n in gripper.site_order]),
            tip_site_ids=np.array([model.site(n).id for n in gripper.tip_sites]),
            jaw_site_ids=np.array([model.site(n).id for n in gripper.force_sites], dtype=int),
            jaw_weight=float(
                model.body_subtreemass[model.site(gripper.force_sites[0]).bodyid[0]]
                * -model.opt.gravity[2]
                if gripper.force_sites
                else 0.0
            ),
            phalanx_radius=float(gripper.tip_radius),
            obj_qadr=int(model.jnt_qposadr[model.joint("object").id]),
            finger_qadr=np.array([model.jnt_qposadr[model.joint(j).id] for j in gripper.joints]),
            obstacle_geom=np.array([n.startswith(("obstacle", "neighbour")) for n in names]),
            neighbour_geom=np.array(
                [[n.startswith(f"neighbour{k}_") for n in names] for k in range(len(nb_bodies))],
                dtype=bool,
            ).reshape(len(nb_bodies), model.ngeom),
            neighbour_qadr=tuple(int(model.jnt_qposadr[model.joint(b).id]) for b in nb_bodies),
            target_geom=model.geom_bodyid == obj_body,
            carried_geom=np.array(
                [contype[g] == 2 or model.geom_bodyid[g] == obj_body for g in range(model.ngeom)]
            ),
            hand_geom=hand,
            finger_geom=fingers,
            finger_or_palm=np.stack([hand & phalanx, hand & ~phalanx]),
            q_starts=q_starts,
            q_home=q_starts[0] if q_home is None else np.asarray(q_home, np.float32),
            pyramidal=model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL,
        )

    def slots(self) -> tuple[int, int]:
        """``(steps, slots)``: the attempts' time as ``slots`` scans of ``steps`` steps (the same
        for the blind grasp)."""
        cfg = self.config
        total = cfg.max_attempts * cfg.steps(cfg.attempt_time, self.dt)
        n = min(cfg.steps(cfg.replan_interval, self.dt), total)
        return n, -(-total // n)

    def lengths(self) -> tuple[int, int, int, int, int]:
        """Steps of the pinch, lift, hold, carry and release (the last two 0 without
        transport)."""
        cfg = self.config
        n = [cfg.steps(t, self.dt) for t in (cfg.close_time, cfg.lift_time, cfg.hold_time)]
        if cfg.transport_time > 0:
            n += [cfg.steps(cfg.transport_time, self.dt), cfg.steps(cfg.release_time, self.dt)]
        else:
            n += [0, 0]
        return tuple(n)

    @property
    def num_fingers(self) -> int:
        return len(self.gripper.fingers)

    @property
    def transport(self) -> bool:
        return self.config.transport_time > 0
