"""MJCF models written by this project: a 7-DoF arm with the KUKA LWR-4's link lengths and a
gripper whose sites are the planner's hand points (one source of truth): the paper's 3-finger
pinch hand or a parallel jaw (:mod:`sim.grippers`), a table, the target object, fixed
obstacles and free neighbours.

Frames. The arm's base stands at ``base_pos`` (world, z up; the robot faces +y, matching the
planner's default beta range). The hand body's frame is the planner's hand frame: origin at the
palm centre (site ``P0``), +z the approach (out of the flange), +x the closing axis (the hand's
thumb on -x, its two fingers on +x at y = +-spread/2; the jaws on -x and +x). With the finger
joints at 0 the gripper is open and the sites ``P0``...``P9`` sit exactly at its
``HandModel``'s points. Finger joints close for positive values.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np

import gaussgrasp as gg

from .grippers import (
    FINGER_JOINTS,
    FINGER_KP,
    FINGER_KV,
    SITE_ORDER,
    Gripper,
    HandDims,
    ParallelJawDims,
)

__all__ = [
    "ObjectSlots",
    "PRIMITIVE_SLOTS",
    "COMPOUND_SLOTS",
    "NEIGHBOUR_PARK",
    "FINGER_JOINTS",
    "SITE_ORDER",
    "HandDims",
    "ParallelJawDims",
    "Gripper",
    "FINGER_KP",
    "FINGER_KV",
    "LWR4",
    "arm_hand_xml",
    "arm_hand_model",
    "hand_model_from_sites",
]


@dataclasses.dataclass(frozen=True)
class LWR4:
    """KUKA LWR-4 link lengths (metres) and joint limits (degrees)."""

    shoulder: float = 0.31  # base to joint 2
    upper_arm: float = 0.40  # joint 2 to joint 4
    forearm: float = 0.39  # joint 4 to joint 6
    flange: float = 0.078  # joint 6 to the flange
    palm_offset: float = 0.06  # flange to the palm centre
    limits_deg: tuple[float, ...] = (170, 120, 170, 120, 170, 120, 170)
    link_radius: float = 0.06


ARM_KP, ARM_KV = 300.0, 30.0
"""Arm joint impedance: stiffness (N m/rad) and damping (N m s/rad) of the position servos; the
links are gravity compensated, as the LWR-4 is in its joint impedance mode."""


PINCH_HAND = HandDims()
"""The paper's hand with its default dimensions (every model's gripper unless told)."""


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


# per joint: axis, capsule length (to the next joint) from the link lengths, radius factor,
# damping (N m s/rad), armature (kg m^2); joints alternate about z and y like the LWR-4's
_JOINTS = (
    ("0 0 1", lambda a: a.shoulder - 0.1, 1.0, 2.0, 0.05),
    ("0 1 0", lambda a: a.upper_arm / 2, 1.0, 2.0, 0.05),
    ("0 0 1", lambda a: a.upper_arm / 2, 1.0, 1.0, 0.03),
    ("0 -1 0", lambda a: a.forearm / 2, 0.9, 1.0, 0.03),
    ("0 0 1", lambda a: a.forearm / 2, 0.9, 0.5, 0.02),
    ("0 1 0", lambda a: a.flange / 2, 0.8, 0.5, 0.02),
    ("0 0 1", lambda a: a.flange / 2, 0.7, 0.3, 0.01),
)


def _arm_chain(arm: LWR4, tip: str) -> str:
    """Links 1-7 nested body in body (link 1 starts 0.1 m above the base), ``tip`` inside link 7."""
    xml = tip
    for i in reversed(range(7)):
        axis, length, radius, damping, armature = _JOINTS[i]
        pos = 0.1 if i == 0 else _JOINTS[i - 1][1](arm)
        lim = np.radians(arm.limits_deg[i])
        xml = f"""
<body name="link{i + 1}" pos="0 0 {pos:g}" gravcomp="1">
  <joint name="j{i + 1}" axis="{axis}" range="{-lim:.4f} {lim:.4f}" damping="{damping:g}" armature="{armature:g}"/>
  <geom type="capsule" fromto="0 0 0 0 0 {length(arm):g}" size="{arm.link_radius * radius:g}" class="link"/>
  {xml}
</body>"""
    return xml


@dataclasses.dataclass(frozen=True)
class ObjectSlots:
    """How many geoms of each part kind the object body has (``sim.parts.PART_KINDS``). A world
    sizes and places them for its object's parts (``sim.world``); a slot its object does not use
    is shrunk to 1 mm inside the object's first part. Objects whose parts fit one layout share
    one compiled model."""

    box: int = 1
    cylinder: int = 1
    capsule: int = 0
    sphere: int = 0

    def __post_init__(self):
        for kind in ("box", "cylinder", "capsule", "sphere"):
            n = getattr(self, kind)
            if not isinstance(n, (int, np.integer)) or n < 0:
                raise ValueError(f"ObjectSlots.{kind} must be a non-negative integer; got {n!r}")

    def names(self, body: str = "object") -> list[tuple[str, str]]:
        """``(kind, geom name)`` of every slot of ``body`` (the target 'object' or a neighbour
        'neighbour{k}'), in the model's geom order."""
        return [
            (kind, slot_name(kind, i, body))
            for kind in ("box", "cylinder", "capsule", "sphere")
            for i in range(getattr(self, kind))
        ]

    def fits(self, counts: dict[str, int]) -> bool:
        return all(
            counts.get(k, 0) <= getattr(self, k) for k in ("box", "cylinder", "capsule", "sphere")
        )

    def union(self, counts: dict[str, int]) -> ObjectSlots:
        return ObjectSlots(
            **{
                k: max(getattr(self, k), counts.get(k, 0))
                for k in ("box", "cylinder", "capsule", "sphere")
            }
        )


PRIMITIVE_SLOTS = ObjectSlots()
"""One box and one cylinder: every box or cylinder object (the stand-ins)."""
COMPOUND_SLOTS = ObjectSlots(box=6, cylinder=3, capsule=4, sphere=1)
"""Every object of the paper's Table I (``sim.paper_objects``) fits it."""

_SLOT_PREFIX = dict(box="box", cylinder="cyl", capsule="cap", sphere="sph")
_SLOT_TYPE = dict(box="box", cylinder="cylinder", capsule="capsule", sphere="sphere")
_SLOT_SIZE = dict(
    box="0.001 0.001 0.001", cylinder="0.001 0.001", capsule="0.001 0.001", sphere="0.001"
)


def slot_name(kind: str, i: int, body: str = "object") -> str:
    """The geom name of ``body``'s ``i``-th ``kind`` slot: 'object_box', 'object_box1', ...,
    'neighbour0_cyl', ..."""
    return f"{body}_{_SLOT_PREFIX[kind]}" + ("" if i == 0 else str(i))


def _slot_geoms(slots: ObjectSlots, body: str, bits: str, rgba: str) -> str:
    """The part slot geoms of ``body`` (placed per world: off the body's frame as compiled, so
    that MuJoCo C reads their poses; it skips the pose of a geom compiled in its body's frame)."""
    placed = (
        ""
        if slots == PRIMITIVE_SLOTS and body == "object"
        else ' pos="0.0001 0 0" quat="1 0 0.0001 0"'
    )
    return "".join(
        f"""
      <geom name="{name}" type="{_SLOT_TYPE[kind]}" size="{"0.03 0.03 0.1" if name == "object_box" else _SLOT_SIZE[kind]}"{placed} class="env"{bits} rgba="{rgba}"/>"""
        for kind, name in slots.names(body)
    )


def _object_xml(object_mesh, obj_bits: str, slots: ObjectSlots) -> tuple[str, str]:
    """``(asset, geoms)`` of the free object: its part slots, or one mesh geom."""
    if object_mesh is None:
        return "", _slot_geoms(slots, "object", obj_bits, "0.2 0.5 0.8 1")
    verts, faces = (np.asarray(a) for a in object_mesh)
    asset = (
        f'<mesh name="object_mesh" vertex="{_f(verts.reshape(-1))}" '
        f'face="{" ".join(str(int(i)) for i in faces.reshape(-1))}"/>'
    )
    return (
        asset,
        f"""
      <geom name="object_mesh" type="mesh" mesh="object_mesh" class="env"{obj_bits} rgba="0.2 0.5 0.8 1"/>""",
    )


def _obstacles_xml(num_obstacles: int, table_height: float, solid: bool) -> str:
    """The mocap obstacle bodies, parked off the table (with ``solid``, each also a capsule that
    the object collides with)."""

    def capsule(k: int) -> str:
        if not solid:
            return ""
        return f"""
      <geom name="obstacle{k}_solid" type="capsule" size="0.03 0.07" contype="0" conaffinity="8"
            group="3" rgba="0.8 0.4 0.2 0"/>"""

    return "\n".join(
        f"""    <body name="obstacle{k}" mocap="true" pos="{5 + k:g} 0 {table_height + 0.1:g}">
      <geom name="obstacle{k}" type="cylinder" size="0.03 0.1" class="obstacle" rgba="0.8 0.4 0.2 1"/>{capsule(k)}
    </body>"""
        for k in range(num_obstacles)
    )


NEIGHBOUR_PARK = (5.0, 5.0, 1.0)
"""Where neighbour ``k`` waits unused: ``(x + k, y, z)`` metres, far off the table, weightless
(``body_gravcomp`` 1 in its world), touching nothing."""


def _neighbours_xml(num: int, slots: ObjectSlots) -> str:
    """The free neighbour bodies ``neighbour{k}``: each with part slots like the target's
    (``sim.world`` sizes and places them as other objects of the set, or parks them)."""
    x, y, z = NEIGHBOUR_PARK
    return "\n".join(
        f"""    <body name="neighbour{k}" pos="{x + k:g} {y:g} {z:g}">
      <freejoint name="neighbour{k}"/>
      <inertial pos="0 0 0" quat="1 0.0001 0 0" mass="0.3" diaginertia="0.001 0.001 0.0005"/>{_slot_geoms(slots, f"neighbour{k}", "", "0.55 0.6 0.3 1")}
    </body>"""
        for k in range(num)
    )


def _actuators_xml(arm: LWR4, hand: Gripper) -> tuple[str, str, str]:
    """The arm's position servos, the gripper's servos and its sensors."""
    lim = [np.radians(v) for v in arm.limits_deg]
    arm_act = "\n".join(
        f'<position name="a{i + 1}" joint="j{i + 1}" kp="{ARM_KP:g}" kv="{ARM_KV:g}" ctrlrange="{-lim[i]:.4f} {lim[i]:.4f}"/>'
        for i in range(7)
    )
    hand_act, sensors = hand.actuators_xml()
    return arm_act, hand_act, sensors


def arm_hand_xml(
    hand: Gripper = PINCH_HAND,
    arm: LWR4 = LWR4(),
    base_pos=(0.0, -0.65, 0.75),
    table_height: float = 0.75,
    num_obstacles: int = 3,
    object_mesh: tuple[np.ndarray, np.ndarray] | None = None,
    solver_iterations: int = 8,
    max_geom_pairs: int = 10,
    max_contact_points: int | None = None,
    cone: str = "elliptic",
    extra_worldbody: str = "",
    object_hits_obstacles: bool = False,
    object_slots: ObjectSlots = PRIMITIVE_SLOTS,
    num_neighbours: int = 0,
) -> str:
    """The MJCF text of the grasping world: a table, the arm, the hand, one free object and
    ``num_obstacles`` static obstacles.

    * The table top is a plane at ``table_height`` (every contact with it is a cheap plane test).
    * The arm's links do not collide (only the hand can touch the world: palm and six phalanges).
    * The target object is the free body ``object`` with the part slots of ``object_slots``
      (default: a box ``object_box`` and a cylinder ``object_cyl``). A world sizes and places
      the slots for its object's parts and shrinks the rest to 1 mm inside the first part
      (``sim.world`` sets the sizes, poses, mass and friction per world), so every object whose
      parts fit the slots shares one compiled model. With ``object_mesh=(vertices, faces)`` (a
      convex hull, centred) the body has one mesh geom.
    * Obstacles are mocap bodies ``obstacle{k}`` with one cylinder each (positions and sizes per
      world; an unused one is parked away from the table). They touch only the hand.

    Collision bits (contype/conaffinity): hand 2/1, table and object 1/3, obstacles 4/2: the
    obstacles touch the hand only. ``object_hits_obstacles`` (the transport task: the carried
    object must not pass through them): each obstacle body gets a second geom
    ``obstacle{k}_solid``, a vertical capsule inside its cylinder's height (bits 0/8; MJX has no
    box-cylinder collision), and the object's geoms 9/3, so object and obstacles collide. MJX
    tests only the ``max_geom_pairs`` geom pairs whose bounding spheres are closest and keeps the
    ``max_contact_points`` deepest contacts (MuJoCo C ignores both and tests every pair;
    default: 16, and 24 for more part slots than the primitive pair, whose parts each rest on
    the table with several contacts).
    ``cone``: friction cone, 'elliptic' (default) or 'pyramidal'.
    """
    obj_bits = ' contype="9"' if object_hits_obstacles else ""
    if num_neighbours and object_mesh is not None:
        raise ValueError(
            "free neighbours need a target of parts (MJX collides no mesh with a cylinder): "
            "a mesh object runs among fixed obstacles (WorldOptions(clutter='fixed'))"
        )
    if max_contact_points is None:
        max_contact_points = 16 if len(object_slots.names()) <= 2 else 24
        max_contact_points += 12 * num_neighbours  # each resting neighbour, and what it touches
    if cone not in ("elliptic", "pyramidal"):
        raise ValueError(f"cone must be 'elliptic' or 'pyramidal'; got {cone!r}")
    arm_chain = _arm_chain(arm, hand.body_xml(arm.flange / 2 + arm.palm_offset))
    asset, object_geoms = _object_xml(object_mesh, obj_bits, object_slots)
    # a compound's principal axes are turned per world: not compiled as its body's frame (nor
    # as its geoms' frames, above)
    compound = object_mesh is None and object_slots != PRIMITIVE_SLOTS
    inertia_quat = ' quat="1 0.0001 0 0"' if compound else ""
    obstacles = _obstacles_xml(num_obstacles, table_height, object_hits_obstacles)
    arm_act, hand_act, sensors = _actuators_xml(arm, hand)
    return f"""
<mujoco model="lwr4_pinch_hand">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="{1 / 240:.8f}" integrator="implicitfast" iterations="{solver_iterations}"
          ls_iterations="{solver_iterations}" impratio="5" cone="{cone}"/>
  <default>
    <default class="robot"><geom contype="2" conaffinity="1" rgba="0.7 0.7 0.75 1" density="800"
      friction="0.5 0.01 0.001"/></default>
    <default class="link"><geom contype="0" conaffinity="0" rgba="0.9 0.55 0.1 1" density="800"/></default>
    <default class="env"><geom contype="1" conaffinity="3" friction="0.8 0.01 0.001"/></default>
    <default class="obstacle"><geom contype="4" conaffinity="2" friction="0.8 0.01 0.001"/></default>
  </default>
  <custom>
    <numeric name="max_geom_pairs" data="{max_geom_pairs}"/>
    <numeric name="max_contact_points" data="{max_contact_points}"/>
  </custom>
  <asset><material name="unused" rgba="1 1 1 1"/>{asset}</asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="table" type="plane" pos="0 0 {table_height:g}" size="0.6 0.45 0.01" class="env"
          rgba="0.6 0.45 0.3 1"/>
    <body name="base" pos="{_f(base_pos)}">
      <geom name="base" type="cylinder" size="0.08 0.05" pos="0 0 0.05" class="link"/>
      {arm_chain}
    </body>
    <body name="object" pos="0 0 {table_height + 0.1:g}">
      <freejoint name="object"/>
      <inertial pos="0 0 0"{inertia_quat} mass="0.3" diaginertia="0.001 0.001 0.0005"/>{object_geoms}
    </body>
{obstacles}
{_neighbours_xml(num_neighbours, object_slots)}
    {extra_worldbody}
  </worldbody>
  <actuator>
{arm_act}
{hand_act}
  </actuator>
  <sensor>
{sensors}
  </sensor>
</mujoco>"""


def arm_hand_model(**kwargs) -> mujoco.MjModel:
    """:func:`arm_hand_xml` compiled by MuJoCo."""
    return mujoco.MjModel.from_xml_string(arm_hand_xml(**kwargs))


def hand_model_from_sites(model: mujoco.MjModel, hand: Gripper = PINCH_HAND) -> gg.HandModel:
    """The planner's HandModel read off the gripper's sites in the open pose (finger joints at
    0), in the hand body's frame: the points the planner scores are the ones the simulation
    moves. ``hand``: the gripper the model was built with (its sites, lengths and charge)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hid = model.body("hand").id
    R, p = data.xmat[hid].reshape(3, 3), data.xpos[hid]
    pts = np.stack([R.T @ (data.site(name).xpos - p) for name in hand.site_order])
    ref = hand.hand_model()
    return gg.HandModel(
        points=jnp.asarray(pts, jnp.float32),
        finger_length=ref.finger_length,
        palm_width=ref.palm_width,
        charge_scale=ref.charge_scale,
    )
