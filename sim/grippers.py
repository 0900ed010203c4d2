"""The two grippers the simulation builds, each as one frozen record of its dimensions that also
says how the episode drives and senses it: the paper's 3-finger pinch hand (:class:`HandDims`)
and a parallel-jaw gripper of a Franka Hand's size (:class:`ParallelJawDims`).

Both share the hand frame of ``sim.models``: origin at the palm centre (site ``P0``), +z the
approach (out of the flange), +x the closing axis; open, the sites ``P0``...``P9`` sit at the
planner's :class:`gaussgrasp.HandModel` points for that gripper. What differs, and what the
episode reads off the record (``sim.episode.Rig``):

* ``joints``: the finger joints, in the order of their actuators after the arm's;
  ``closed``: their fully closed positions; ``efforts``: the most each closes with.
* ``fingers``: the geom name prefix of each finger (the fingers whose sensing reports a press);
  ``tip_sites``: where each finger's press is taken to be.
* ``per_finger``: the six sensor channels (the hand: its six joint torques; the jaws: each
  jaw's 3-axis force) as one number per finger in N m, the unit of
  ``SensingParams.torque_threshold``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

import gaussgrasp as gg

__all__ = [
    "HandDims",
    "ParallelJawDims",
    "Gripper",
    "FINGER_KP",
    "FINGER_KV",
    "FINGER_JOINTS",
    "SITE_ORDER",
]

FINGER_KP, FINGER_KV = 2.0, 0.05
"""The pinch hand's finger servos: stiffness (N m/rad) and damping (N m s/rad). The closing
torque is limited by the controller (it keeps the target within torque / kp of the joint), not by
an actuator force range: MuJoCo C and MJX treat a clamped servo's implicit damping differently."""
FINGER_JOINTS = (
    "thumb_base",
    "thumb_distal",
    "finger1_base",
    "finger1_distal",
    "finger2_base",
    "finger2_distal",
)
"""The pinch hand's six finger joints, in the order of the actuators and torque sensors after the
arm's."""
SITE_ORDER = (  # the planner's hand points P0..P9, by site name
    "P0",
    "thumb_base_site",
    "finger1_base_site",
    "finger2_base_site",
    "thumb_mid_site",
    "finger1_mid_site",
    "finger2_mid_site",
    "thumb_tip_site",
    "finger1_tip_site",
    "finger2_tip_site",
)
"""The pinch hand's sites of the planner's points P0..P9."""


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


def _finger(name: str, base, mid, tip, axis: str, radius: float, tip_condim: int = 3) -> str:
    base, mid, tip = (np.asarray(v, float) for v in (base, mid, tip))
    return f"""
      <body name="{name}_proximal" pos="{_f(base)}" gravcomp="1">
        <joint name="{name}_base" type="hinge" axis="{axis}" range="-0.3 1.6" damping="0.05" armature="0.001"/>
        <geom name="{name}_proximal" type="capsule" fromto="0 0 0 {_f(mid - base)}" size="{radius}" class="robot"/>
        <site name="{name}_base_site" pos="0 0 0" size="0.004"/>
        <body name="{name}_distal" pos="{_f(mid - base)}" gravcomp="1">
          <joint name="{name}_distal" type="hinge" axis="{axis}" range="-0.3 1.6" damping="0.05" armature="0.001"/>
          <geom name="{name}_distal" type="capsule" fromto="0 0 0 {_f(tip - mid)}" size="{radius}" class="robot"
                condim="{tip_condim}"/>
          <site name="{name}_mid_site" pos="0 0 0" size="0.004"/>
          <site name="{name}_tip_site" pos="{_f(tip - mid)}" size="0.004"/>
        </body>
      </body>"""


@dataclasses.dataclass(frozen=True)
class HandDims:
    """The paper's 3-finger pinch hand (Fig. 7), metres (the same numbers as
    ``HandModel.create``): a palm capsule, a thumb opposing two fingers, each finger two
    capsule phalanges on hinge joints whose torques are sensed."""

    palm_width: float = 0.08
    finger_length: float = 0.10
    finger_spread: float = 0.04
    tip_opening: float = 0.13
    phalanx_radius: float = 0.009
    tip_condim: int = 3
    """The distal phalanges' contact dimensionality (MuJoCo's ``condim``): 3, sliding friction
    only (a point contact, about whose normal the object turns freely); 4 adds torsional
    friction (the geoms' ``friction[1]``, 0.01 m: a soft fingertip's contact patch resisting
    that turn); 6 also rolling friction. Only the distal phalanges: what a pinch holds with."""

    kind: ClassVar[str] = "pinch3"
    joints: ClassVar[tuple[str, ...]] = FINGER_JOINTS
    fingers: ClassVar[tuple[str, ...]] = ("thumb", "finger1", "finger2")
    site_order: ClassVar[tuple[str, ...]] = SITE_ORDER
    tip_sites: ClassVar[tuple[str, ...]] = (
        "thumb_tip_site",
        "finger1_tip_site",
        "finger2_tip_site",
    )
    closed: ClassVar[tuple[float, ...]] = (1.6, 1.0, 1.6, 1.0, 1.6, 1.0)
    """The finger joints' fully closed positions, radians."""
    kp: ClassVar[float] = FINGER_KP
    force_sites: ClassVar[tuple[str, ...]] = ()
    """Sites of 3-axis force sensors whose readings are corrected for weight (none: the hand
    senses joint torques)."""
    noise_scale: ClassVar[float] = 1.0
    """``SensingParams.torque_noise`` (N m) times this is each channel's noise (N m)."""

    def __post_init__(self):
        c = self.tip_condim
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c not in (3, 4, 6):
            raise ValueError(
                f"HandDims.tip_condim must be 3, 4 or 6 (the model's elliptic friction cones "
                f"take no condim 1); got {c!r}"
            )

    def hand_model(self) -> gg.HandModel:
        return gg.HandModel.create(
            palm_width=self.palm_width,
            finger_length=self.finger_length,
            finger_spread=self.finger_spread,
            tip_opening=self.tip_opening,
        )

    @property
    def tip_radius(self) -> float:
        """How far a fingertip's surface reaches past its site (the phalanx's radius)."""
        return self.phalanx_radius

    def body_xml(self, z: float) -> str:
        """The hand's body ``z`` above link 7's frame: the palm capsule, its site P0 and the
        three two-phalanx fingers."""
        pts = np.asarray(self.hand_model().points, np.float64)
        r, c = self.phalanx_radius, self.tip_condim
        thumb = _finger("thumb", pts[1], pts[4], pts[7], "0 1 0", r, c)
        f1 = _finger("finger1", pts[2], pts[5], pts[8], "0 -1 0", r, c)
        f2 = _finger("finger2", pts[3], pts[6], pts[9], "0 -1 0", r, c)
        palm_half = self.palm_width / 2
        return f"""
<body name="hand" pos="0 0 {z:g}" gravcomp="1">
  <geom name="palm" type="capsule" fromto="{-palm_half:g} 0 -0.022 {palm_half:g} 0 -0.022" size="0.022"
        class="robot"/>
  <site name="P0" pos="{_f(pts[0])}" size="0.003" rgba="1 0 0 0.5"/>
  {thumb}{f1}{f2}
</body>"""

    def actuators_xml(self) -> tuple[str, str]:
        """``(actuators, sensors)``: the finger joints' position servos and torque sensors."""
        act = "\n".join(
            f'<position name="{j}" joint="{j}" kp="{self.kp:g}" kv="{FINGER_KV:g}" ctrlrange="-0.3 1.6"/>'
            for j in self.joints
        )
        sensors = "\n".join(
            f'<jointactuatorfrc name="{j}_torque" joint="{j}"/>' for j in self.joints
        )
        return act, sensors

    def efforts(self, torque, thumb_ratio):
        """``(6,)`` each joint's most closing torque, N m: ``torque``, the thumb's times
        ``thumb_ratio`` (``GripParams``)."""
        return torque * jnp.concatenate([jnp.full(2, thumb_ratio), jnp.ones(4)])

    def open_targets(self, half_width, margin, max_angle):
        """``(6,)`` the finger servos' targets that open the hand for a target ``half_width``
        (metres) across its opening (its x axis, where the thumb opposes the fingers): the base
        joints turned outward (negative, at most ``max_angle`` radians) just enough that the
        fingertips, ``finger_length`` out, clear it by ``margin`` each side; 0 where a straight
        hand's tips already do."""
        inner = self.tip_opening / 2 - self.phalanx_radius  # a straight fingertip's clearance
        gap = jnp.maximum(half_width + margin - inner, 0.0)
        angle = jnp.minimum(jnp.arcsin(jnp.minimum(gap / self.finger_length, 1.0)), max_angle)
        base = jnp.array([j.endswith("_base") for j in self.joints], jnp.float32)
        return -angle * base

    def per_finger(self, channels):
        """``(..., 3)``: each finger's larger |torque| of its two joints (``channels``:
        ``(..., 6)``, the joints in ``FINGER_JOINTS``' order)."""
        return jnp.max(jnp.abs(channels.reshape(channels.shape[:-1] + (3, 2))), axis=-1)


@dataclasses.dataclass(frozen=True)
class ParallelJawDims:
    """A parallel-jaw gripper, metres (defaults: a Franka Hand's size): two flat jaws on slide
    joints closing along the hand's x axis, a housing behind them, and a 3-axis force sensor at
    each jaw's root (finger force sensing: a contact from any side is felt, also a tip landing
    on top of something, which the jaws' slide joints alone would not feel).

    Open, the jaws' inner faces stand ``opening`` apart from base to tip and the sites P0..P9
    sit at ``gaussgrasp.HandModel.parallel_jaw(opening, finger_depth, pad_width)``'s points on
    those faces (P1/P4/P7 along the left jaw's centre line on -x, P2/P3, P5/P6, P8/P9 along the
    right pad's edges on +x). MJX's JAX backend collides no box with a cylinder, so each jaw is
    two capsules side by side (together ``pad_width`` wide and ``jaw_thickness`` thick) and the
    housing is one capsule across the closing axis. Each jaw closes with at most
    ``GripParams.torque / finger_depth`` newtons (the force whose moment about the jaw's root
    is the pinch hand's joint torque: 10 N with the defaults); the sensed number per jaw is its
    force's magnitude times ``finger_depth`` (N m, the same moment), so one torque threshold
    serves both grippers."""

    opening: float = 0.08
    """The jaws' inner faces apart when open (a Franka Hand: 8 cm)."""
    finger_depth: float = 0.05
    """How far the jaws reach past the palm along the approach (a Franka Hand's: about 5 cm)."""
    pad_width: float = 0.02
    """The jaws' width across the closing axis."""
    jaw_thickness: float = 0.012
    """Each jaw's thickness along the closing axis."""
    housing_length: float = 0.20
    """The housing's extent along the closing axis (a Franka Hand's body: about 20 cm)."""
    housing_radius: float = 0.03
    """The housing capsule's radius (a Franka Hand's body is about 6 cm thick)."""
    jaw_mass: float = 0.03
    """kg, each jaw."""
    charge_scale: float | None = 8.0
    """The planner's delta charge times this (``HandModel.charge_scale``) in the closed loop;
    None: ``HandModel.parallel_jaw``'s, ``(0.10 / finger_depth)^2`` (4 with 5 cm jaws). 8 by
    simulation: Table I's 15 objects x 2 dense worlds (seed 3, the camera loop) lifted 9/30
    with 4, 14/30 with 8, 13/30 with 12; with 4 the palm stops so far out that a side grasp's
    jaws close in front of the object."""

    kind: ClassVar[str] = "parallel"
    joints: ClassVar[tuple[str, ...]] = ("jaw_left", "jaw_right")
    fingers: ClassVar[tuple[str, ...]] = ("jaw_left", "jaw_right")
    site_order: ClassVar[tuple[str, ...]] = (
        "P0",
        "jaw_left_base_site",
        "jaw_right_base_site_a",
        "jaw_right_base_site_b",
        "jaw_left_mid_site",
        "jaw_right_mid_site_a",
        "jaw_right_mid_site_b",
        "jaw_left_tip_site",
        "jaw_right_tip_site_a",
        "jaw_right_tip_site_b",
    )
    tip_sites: ClassVar[tuple[str, ...]] = ("jaw_left_tip_site", "jaw_right_tip_site")
    force_sites: ClassVar[tuple[str, ...]] = ("jaw_left_ft", "jaw_right_ft")
    """Each jaw's force sensor site, at its root (``sensor_channels`` takes off its weight)."""
    kp: ClassVar[float] = 300.0
    """N/m: the jaws' position servos (kv 8 N s/m)."""

    def __post_init__(self):
        for key in (
            "opening",
            "finger_depth",
            "pad_width",
            "jaw_thickness",
            "housing_length",
            "housing_radius",
            "jaw_mass",
        ):
            v = getattr(self, key)
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            if not (ok and np.isfinite(v) and 0 < v <= gg.types.MAX_HAND_SIZE):
                raise ValueError(
                    f"ParallelJawDims.{key} must be a positive number at most "
                    f"{gg.types.MAX_HAND_SIZE:g}; got {v!r}"
                )
        c = self.charge_scale
        if c is not None and not (
            isinstance(c, (int, float, np.integer, np.floating)) and np.isfinite(c) and c > 0
        ):
            raise ValueError(f"ParallelJawDims.charge_scale must be positive or None; got {c!r}")
        if self.pad_width < self.jaw_thickness:
            raise ValueError(
                f"ParallelJawDims.pad_width ({self.pad_width:g}) must be at least its "
                f"jaw_thickness ({self.jaw_thickness:g}): each jaw is two capsules of that "
                "thickness side by side"
            )

    def hand_model(self) -> gg.HandModel:
        hand = gg.HandModel.parallel_jaw(
            opening=self.opening, finger_depth=self.finger_depth, pad_width=self.pad_width
        )
        if self.charge_scale is None:
            return hand
        return dataclasses.replace(hand, charge_scale=jnp.asarray(self.charge_scale, jnp.float32))

    @property
    def tip_radius(self) -> float:
        """How far a jaw's surface reaches past its tip site (its capsules' radius)."""
        return self.jaw_thickness / 2

    @property
    def closed(self) -> tuple[float, float]:
        """Each slide joint's travel to the middle, metres."""
        return (self.opening / 2, self.opening / 2)

    def body_xml(self, z: float) -> str:
        """The gripper's body ``z`` above link 7's frame: the housing, P0, the two jaws."""
        o, L, r = self.opening / 2, self.finger_depth, self.jaw_thickness / 2
        s = self.pad_width / 2  # the pad's edges (the planner's P2/P3 ... P8/P9)
        c = s - r  # the two capsules' axes across the pad
        h = self.housing_radius
        hx = self.housing_length / 2 - h

        def jaw(name: str, side: int) -> str:
            axis = "1 0 0" if side < 0 else "-1 0 0"
            inner = -side * r  # the inner face, in the jaw body (its axis plane at x = 0)
            sites = (
                [(f"{name}_base_site", 0.0, 0.0), (f"{name}_mid_site", 0.0, L / 2)]
                + [(f"{name}_tip_site", 0.0, L)]
                if side < 0
                else [
                    (f"{name}_{w}_site_{ab}", y, z_)
                    for w, z_ in (("base", 0.0), ("mid", L / 2), ("tip", L))
                    for ab, y in (("a", s), ("b", -s))
                ]
                + [(f"{name}_tip_site", 0.0, L)]
            )
            site_xml = "".join(
                f'\n          <site name="{n}" pos="{inner:g} {y:g} {zz:g}" size="0.004"/>'
                for n, y, zz in sites
            )
            return f"""
      <body name="{name}" pos="{side * (o + r):g} 0 0" gravcomp="1">
        <joint name="{name}" type="slide" axis="{axis}" range="0 {o - 0.001:g}" damping="1" armature="0.02"/>
        <inertial pos="0 0 {L / 2:g}" mass="{self.jaw_mass:g}" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="{name}_pad0" type="capsule" fromto="0 {c:g} 0 0 {c:g} {L:g}" size="{r:g}" class="robot"/>
        <geom name="{name}_pad1" type="capsule" fromto="0 {-c:g} 0 0 {-c:g} {L:g}" size="{r:g}" class="robot"/>
        <site name="{name}_ft" pos="0 0 0" size="0.003"/>{site_xml}
      </body>"""

        return f"""
<body name="hand" pos="0 0 {z:g}" gravcomp="1">
  <geom name="palm" type="capsule" fromto="{-hx:g} 0 {-h:g} {hx:g} 0 {-h:g}" size="{h:g}" class="robot"/>
  <site name="P0" pos="0 0 0" size="0.003" rgba="1 0 0 0.5"/>
  {jaw("jaw_left", -1)}{jaw("jaw_right", 1)}
</body>"""

    def actuators_xml(self) -> tuple[str, str]:
        """``(actuators, sensors)``: the jaws' position servos and each jaw's 3-axis force sensor
        at its root (six channels: left x y z, right x y z, in each jaw's frame)."""
        top = self.opening / 2
        act = "\n".join(
            f'<position name="{j}" joint="{j}" kp="{self.kp:g}" kv="8" ctrlrange="0 {top:g}"/>'
            for j in self.joints
        )
        sensors = "\n".join(
            f'<force name="{j}_force" site="{s}"/>'
            for j, s in zip(self.joints, self.force_sites, strict=True)
        )
        return act, sensors

    @property
    def noise_scale(self) -> float:
        """``SensingParams.torque_noise`` (N m) times this is each force channel's noise (N):
        the force whose moment about the jaw's root is that torque."""
        return 1.0 / self.finger_depth

    def efforts(self, torque, thumb_ratio):
        """``(2,)`` each jaw's most closing force, N: ``torque / finger_depth`` (the jaws are
        symmetric: ``thumb_ratio`` is the pinch hand's)."""
        del thumb_ratio
        return jnp.full(2, torque / self.finger_depth)

    def open_targets(self, half_width, margin, max_angle):
        """``(2,)`` the jaws' servo targets before the grasp: 0, fully open (the arguments are
        the pinch hand's :meth:`HandDims.open_targets`')."""
        del half_width, margin, max_angle
        return jnp.zeros(len(self.joints))

    def per_finger(self, channels):
        """``(..., 2)``: each jaw's force magnitude (``channels`` ``(..., 6)``: each jaw's force
        less its own weight, N) times ``finger_depth``: N m."""
        f = channels.reshape(channels.shape[:-1] + (2, 3))
        return jnp.sqrt(jnp.sum(f**2, axis=-1)) * self.finger_depth


Gripper = HandDims | ParallelJawDims
"""Either gripper's record."""
