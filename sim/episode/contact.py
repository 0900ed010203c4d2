"""The contact rules: small pure functions of where the fingertips are and what the planner
believes, composed by :func:`classify` into which fingers felt a collision; and the readings of
the contacts (:func:`penetrating`, :func:`normal_forces`) that score what the hand did, the same
for MJX's JAX and Warp backends and MuJoCo C (:func:`contacts_of`)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

import gaussgrasp as gg

from ..grippers import Gripper
from ..models import PINCH_HAND
from .params import ContactRules
from .transit import footprint

__all__ = [
    "contacts_of",
    "penetrating",
    "normal_forces",
    "sensor_channels",
    "finger_torque",
    "on_target",
    "on_table",
    "nearer_an_obstacle",
    "classify",
]


def contacts_of(d, world=0) -> tuple[Array, Array, Array, Array, Array, Array]:
    """One world's contacts as ``(geom (c, 2), dist (c,), efc_address (c,), dim (c,), mine,
    efc_force)``, whichever holds them: MJX data of the JAX backend (every candidate pair has a
    slot; ``mine`` is True), of MJX's ``impl='warp'`` (MuJoCo Warp: one pool of
    ``naconmax`` slots for the whole vmapped batch, each naming its world; ``mine``: the slots in
    use that are ``world``'s, the state's :attr:`EpisodeState.world`), or MuJoCo C's
    ``MjData``. ``efc_address`` is each contact's first constraint row in this world's
    ``efc_force`` (MuJoCo Warp writes a contact's rows as one block, as C and MJX-JAX do)."""
    impl = getattr(d, "_impl", d)
    if hasattr(impl, "contact__geom"):  # MJX-Warp
        slots = impl.contact__geom.shape[0]
        mine = (jnp.arange(slots) < impl.nacon[0]) & (impl.contact__worldid == world)
        return (
            impl.contact__geom,
            impl.contact__dist,
            impl.contact__efc_address[:, 0],
            impl.contact__dim,
            mine,
            impl.efc__force,
        )
    cs = impl.contact
    return cs.geom, cs.dist, cs.efc_address, cs.dim, jnp.bool_(True), impl.efc_force


def penetrating(d, a, b, world=0) -> Array:
    """``(..., contact)``: ``d``'s contacts (:func:`contacts_of` of ``world``) that penetrate
    (distance below zero) between a geom of the boolean mask ``a`` (``(..., ngeom)``: one row per
    set) and one of ``b`` (``(ngeom,)``), either way round."""
    geom, dist, _, _, mine, _ = contacts_of(d, world)
    g1, g2 = geom[:, 0], geom[:, 1]
    return ((a[..., g1] & b[g2]) | (a[..., g2] & b[g1])) & (dist < 0.0) & mine


def normal_forces(d, pyramidal: bool, world=0) -> Array:
    """``(contact,)``: the normal force (N) of each of ``d``'s contacts (:func:`contacts_of` of
    ``world``), as MuJoCo's ``mj_contactForce`` gives it (the constraint solver's force of the
    contact's first row for elliptic cones, the sum of its pyramid's edges for pyramidal ones);
    0 for a slot without constraint rows (``efc_address < 0``) or another world's. Also reads
    MuJoCo C's ``MjData``. ``pyramidal``: the model's ``opt.cone`` is ``mjCONE_PYRAMIDAL``."""
    _, _, addr, dim, mine, efc = contacts_of(d, world)
    at = jnp.clip(addr, 0, efc.shape[-1] - 1)
    if pyramidal:  # condim 1: one row; condim n > 1: 2 (n - 1) edges, whose sum is the normal
        k = jnp.arange(10)
        rows = jnp.where(dim == 1, 1, 2 * (dim - 1))
        edge = efc[jnp.clip(at[:, None] + k[None], 0, efc.shape[-1] - 1)]
        f = jnp.sum(jnp.where(k[None] < rows[:, None], edge, 0.0), axis=1)
    else:
        f = efc[at]
    return jnp.where((addr >= 0) & mine, f, 0.0)


def sensor_channels(d, rig) -> Array:
    """``(6,)``: what the gripper's sensors read now. The pinch hand: its six finger joint
    torques (N m, ``sim.grippers.FINGER_JOINTS``' order). The parallel jaw: each jaw's force
    (N, world frame: left x y z, right x y z) less the jaw's own weight, which its sensor reads
    at rest (what is left is what touches the jaw, and the jaw's small inertial forces)."""
    if not len(rig.jaw_site_ids):
        return d.sensordata[:6]
    R = d.site_xmat[rig.jaw_site_ids].reshape(2, 3, 3)
    f = jnp.einsum("kij,kj->ki", R, d.sensordata[:6].reshape(2, 3))
    return (f - jnp.array([[0.0, 0.0, rig.jaw_weight]])).reshape(6)


def finger_torque(filt: Array, gripper: Gripper = PINCH_HAND) -> Array:
    """``(..., finger)``: each finger's sensed number, N m, of the filtered channels ``filt``
    (``(..., 6)``, :func:`sensor_channels`): the pinch hand's larger |torque| of a finger's two
    joints, a jaw's force magnitude times its depth (``Gripper.per_finger``)."""
    return gripper.per_finger(filt)


def on_target(points, target: gg.Gaussian, margin) -> Array:
    """``(n,)``: points where a finger touching the believed target may be: within ``margin`` of
    its 2-sigma footprint (a circle of the horizontal standard deviations' mean) and below its
    2-sigma top plus ``margin``."""
    r, top = footprint(target)
    d = jnp.sqrt(jnp.sum((points[:, :2] - target.mean[None, :2]) ** 2, axis=-1))
    return (d < r + margin) & (points[:, 2] < top + margin)


def on_table(points, table_z, margin) -> Array:
    """``(n,)``: points less than ``margin`` above the table plane (a contact there is the
    table's)."""
    return points[:, 2] - table_z < margin


def nearer_an_obstacle(points, sc: gg.Scene) -> Array:
    """``(n,)``: points nearer a believed obstacle's 2-sigma footprint than the target's
    (horizontal distances to the footprints' circles), below that obstacle's 2-sigma top plus
    2 cm (:attr:`ContactRules.nearest_contact`)."""
    r_t, _ = footprint(sc.target)
    d_t = jnp.sqrt(jnp.sum((points[:, :2] - sc.target.mean[None, :2]) ** 2, axis=-1)) - r_t
    r_o, top_o = footprint(sc.obstacles)
    diff = points[:, None, :2] - sc.obstacles.mean[None, :, :2]
    d_o = jnp.sqrt(jnp.sum(diff**2, axis=-1)) - r_o[None, :]
    below = points[:, None, 2] < top_o[None, :] + 0.02
    return jnp.any(sc.obstacle_mask[None, :] & below & (d_o < d_t[:, None]), axis=1)


def classify(
    pressed: Array,
    armed: Array,
    tips: Array,
    palm: Array,
    approach_axis: Array,
    p_grasp: Array,
    scene: gg.Scene,
    blocked: Array,
    retry: Array,
    rules: ContactRules,
    tip_radius: float,
    touching: Array,
) -> tuple[Array, Array]:
    """Which fingers felt a collision, and whether a blocked hand begins the pinch where it is.

    ``pressed``: ``(finger,)`` fingers whose filtered torque is above the threshold while the
    hand moves in; ``armed``: those that may report; ``tips``: ``(finger, 3)`` fingertips,
    world;
    ``palm``, ``approach_axis``, ``p_grasp``: the palm now, the grasp's approach axis and its
    palm position; ``blocked``: the palm has been held back on the approach for
    ``rules.blocked_time``; ``touching``: ``(finger,)`` each finger touches an obstacle in the
    simulation (used only by ``rules.oracle``). A press is excused where it is the believed
    target's (:func:`on_target`, unless :func:`nearer_an_obstacle`) or the table's
    (:func:`on_table`); a blocked hand round the target's centre pinches, one that is not
    counts its press as a collision. Returns ``(hit (finger,), pinch_now)``."""
    c = rules
    on_t = on_target(tips, scene.target, c.target_margin)
    on_t = on_t & ~(c.nearest_contact & nearer_an_obstacle(tips, scene))
    excused = c.expected_contacts & on_t
    table = on_table(tips, scene.table_z, tip_radius + c.table_margin)
    # a fingertip within blocked_margin of the target's footprint is on the target
    doubt = pressed & armed & excused & ~table & ~on_target(tips, scene.target, c.blocked_margin)
    depth = jnp.dot(scene.target.mean - palm, approach_axis)
    encloses = (depth > 0.0) & (depth < jnp.max((tips - palm[None]) @ approach_axis))
    near_pose = jnp.sqrt(jnp.sum((palm - p_grasp) ** 2)) < c.blocked_pinch_within
    # round the target's believed centre the pinch begins; else the blocked finger collides
    pinch_here = encloses & c.blocked_pinch & near_pose
    pinch_now = blocked & pinch_here & jnp.any(doubt) & retry
    excused = excused & ~(blocked & ~pinch_here & retry & doubt)
    hit = pressed & jnp.where(c.oracle, touching, ~excused & ~table)
    return hit & armed, pinch_now
