"""Free clutter (issue 36): MJX's mended pair collisions against MuJoCo C (sim.collide), the dense
worlds' neighbours as sampled and at rest in MuJoCo C, and the disturbance measures against
MuJoCo C's own body poses."""

import copy
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import sim  # noqa: F401  (registers sim.collide)
from sim._mjx import mjx
from sim.clutter import disturbance
from sim.config import object_slots
from sim.models import arm_hand_model
from sim.objects import resolve_objects
from sim.world import WorldOptions, apply_to_model, sample_worlds, set_world_qpos

_PAIR = """<mujoco><option gravity="0 0 0"/><worldbody>
<geom name="floor" type="plane" size="1 1 0.01"/>
<body name="a"><freejoint/><geom type="cylinder" size="0.035 0.055"/></body>
<body name="b" pos="1 0 0"><freejoint/><geom type="box" size="0.05 0.035 0.085"/></body>
</worldbody></mujoco>"""


def _quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


@pytest.fixture(scope="module")
def pair():
    m = mujoco.MjModel.from_xml_string(_PAIR)
    mx = mjx.put_model(m)

    @jax.jit
    def contacts(qpos):
        # MJX's code needs both (as sim.episode's program)
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            d = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos))
            c = mjx.collision(mx, d)._impl.contact
        return c.dist, c.geom

    return m, contacts


def _c_min_dist(m, d, g1, g2):
    """MuJoCo C's deepest contact between geoms g1 and g2 (1.0: none)."""
    mujoco.mj_forward(m, d)
    ds = [d.contact[i].dist for i in range(d.ncon) if {*d.contact[i].geom} == {g1, g2}]  # noqa: C416
    return min(ds, default=1.0)


def test_a_cylinder_meets_a_box_as_in_mujoco_c(pair):
    """At contact depths 0-5 mm (found by bisection along a random direction in MuJoCo C), MJX's
    cylinder-box contact (sim.collide.cylinder_box) is found in at least three of four poses,
    its depth within 8 mm of MuJoCo C's general convex collider's (median within 1.5 mm; MJX's
    own cylinder-cylinder is as close: median 0.4 mm, 95% within 3.3 mm); 2 mm apart, no
    contact."""
    m, contacts = pair
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    errs, found, apart_clear = [], 0, 0
    for _ in range(40):
        qa, qb = _quat(rng), _quat(rng)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        target = rng.uniform(-0.005, 0.0)

        def qpos(r, qa=qa, qb=qb, u=u):
            return np.r_[0, 0, 0.5, qa, np.r_[0, 0, 0.5] + r * u, qb]

        lo, hi = 0.0, 0.3
        for _ in range(40):
            mid = (lo + hi) / 2
            d.qpos[:] = qpos(mid)
            lo, hi = (mid, hi) if _c_min_dist(m, d, 1, 2) < target else (lo, mid)
        d.qpos[:] = qpos(hi)
        c = _c_min_dist(m, d, 1, 2)
        dist, geom = contacts(jnp.asarray(qpos(hi), jnp.float32))
        mine = np.asarray(dist)[np.all(np.sort(np.asarray(geom), 1) == [1, 2], axis=1)]
        if c < 0:
            found += bool(mine.min() < 0)
            errs.append(abs(float(mine.min()) - c))
        # 2 mm further apart than touching: neither reports a contact
        d.qpos[:] = qpos(hi + 0.002 - min(c, 0.0))
        far = np.asarray(contacts(jnp.asarray(d.qpos, jnp.float32))[0])
        apart_clear += bool(_c_min_dist(m, d, 1, 2) > 0 and far.min() > 0)
    print(
        f"found {found}/{len(errs)}, depth error median {np.median(errs):.2e} max {max(errs):.2e}"
    )
    # measured: found 31 of 40 (MJX's clearance search from its four starts misses some
    # shallow contacts; they are found once deeper), median error 0.8 mm
    assert found >= 0.75 * len(errs) and len(errs) >= 30
    assert np.median(errs) < 0.0015 and max(errs) < 0.008
    assert apart_clear >= 38


def test_an_upright_turned_cylinder_rests_on_the_plane_as_in_mujoco_c(pair):
    """MJX's own plane-cylinder test put a standing cylinder turned about the vertical up to
    half its radius deep in float32 (sim.collide.plane_cylinder mends it): every turn now
    reads MuJoCo C's depth within 0.1 mm."""
    m, contacts = pair
    d = mujoco.MjData(m)
    for yaw in np.linspace(-math.pi, math.pi, 37):
        q = np.r_[0, 0, 0.055 - 0.0004, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2), 1, 0, 0.5]
        d.qpos[:] = np.r_[q, 1, 0, 0, 0]
        c = _c_min_dist(m, d, 0, 1)
        dist, geom = contacts(jnp.asarray(d.qpos, jnp.float32))
        mine = np.asarray(dist)[np.all(np.sort(np.asarray(geom), 1) == [0, 1], axis=1)]
        assert abs(float(mine.min()) - c) < 1e-4, yaw


@pytest.fixture(scope="module")
def dense():
    specs = resolve_objects("table1")
    opts = WorldOptions(clutter="dense", perception="exact", p_hidden=1.0)
    model = arm_hand_model(object_slots=object_slots(specs), num_obstacles=0, num_neighbours=4)
    worlds = sample_worlds(model, specs, np.arange(15), np.random.default_rng(2), opts)
    return model, specs, worlds, opts


def test_dense_neighbours_are_other_objects_standing_clear_of_the_target(dense):
    """Every world of the paper's set has a hidden neighbour (p_hidden 1) and 2-3 visible ones,
    other objects of the set, their footprints apart from the target's and from one another,
    the hidden one behind the target as the camera sees it."""
    model, specs, worlds, opts = dense
    index = np.asarray(worlds.neighbour_index)
    q = np.asarray(worlds.neighbour_qpos)
    for w in range(15):
        used = np.flatnonzero(index[w] >= 0)
        assert 3 <= len(used) <= 4 and index[w, 0] >= 0 and bool(worlds.hidden[w, 0])
        assert all(index[w, k] != w for k in used)
        centre = np.asarray(worlds.object_qpos[w, :3])
        circles = [(centre, specs[w].footprint_radius)] + [
            (q[w, k, :3], specs[index[w, k]].footprint_radius) for k in used
        ]
        for i in range(len(circles)):
            for j in range(i + 1, len(circles)):
                (a, ra), (b, rb) = circles[i], circles[j]
                assert np.linalg.norm(a[:2] - b[:2]) > ra + rb
        # behind: farther from the camera than the target, within 0.9 rad of the view ray
        view = centre[:2] - sim.world.CAMERA_POS[:2]
        off = q[w, 0, :2] - centre[:2]
        assert off @ view / (np.linalg.norm(off) * np.linalg.norm(view)) > math.cos(0.9)
    # the exact scene holds the target and every neighbour, the hidden one included
    assert np.all(np.asarray(worlds.scene.obstacle_mask).sum(1) == (index >= 0).sum(1))


def test_dense_clutter_rests_still_in_mujoco_c(dense):
    """One second of MuJoCo C physics (arm out of the way): the target and every neighbour
    stay within 2 mm and 2 degrees of where they were sampled; the parked ones do not move."""
    model, specs, worlds, opts = dense
    for w in (0, 4, 9, 11):
        m = apply_to_model(copy.deepcopy(model), worlds, w)
        d = mujoco.MjData(m)
        d.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
        d.ctrl[:7] = d.qpos[:7]
        set_world_qpos(m, d, worlds, w)
        start = np.asarray(worlds.neighbour_qpos[w], float)
        o0 = d.qpos[13:20].copy()
        for _ in range(240):
            mujoco.mj_step(m, d)
        end = np.stack([d.qpos[a : a + 7] for a in range(20, 20 + 7 * 4, 7)])
        dist = disturbance(start[None], end[None], np.ones((1, 4), bool))
        assert np.all(dist["displacement"] < 0.002) and np.all(dist["tilt_deg"] < 2.0), w
        assert np.linalg.norm(d.qpos[13:16] - o0[:3]) < 0.002


def test_disturbance_reads_mujoco_cs_own_body_poses(dense):
    """A neighbour pushed over in MuJoCo C (a hard shove of its top, then 2 s of physics):
    ``sim.clutter.disturbance`` from its free joint at the start and end gives the displacement
    of MuJoCo C's body position ``xpos`` and the tilt of its body frame ``xmat`` (the angle
    between the up direction it had and the one it has), and calls it toppled and moved; its
    untouched neighbours are neither."""
    model, specs, worlds, opts = dense
    w = 4  # the paper towel roll: tall, easy to shove over
    m = apply_to_model(copy.deepcopy(model), worlds, w)
    d = mujoco.MjData(m)
    d.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
    d.ctrl[:7] = d.qpos[:7]
    set_world_qpos(m, d, worlds, w)
    mujoco.mj_forward(m, d)
    used = np.flatnonzero(np.asarray(worlds.neighbour_index[w]) >= 0)
    # its tallest neighbour: easy to shove over
    k = int(max(used, key=lambda j: specs[int(worlds.neighbour_index[w][j])].height))
    b = m.body(f"neighbour{k}").id
    x0, R0 = d.xpos[b].copy(), d.xmat[b].reshape(3, 3).copy()
    start = np.stack([d.qpos[a : a + 7].copy() for a in range(20, 48, 7)])
    away = d.xpos[b] - d.qpos[13:16]
    away[2] = 0.0
    away /= np.linalg.norm(away)
    for i in range(480):
        if i < 24:  # 0.1 s shove (20 m/s^2 of its mass), away from the target: it falls over
            d.xfrc_applied[b, :3] = 20.0 * m.body_mass[b] * away
        else:
            d.xfrc_applied[b, :3] = 0.0
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)  # xpos and xmat of the final qpos
    end = np.stack([d.qpos[a : a + 7].copy() for a in range(20, 48, 7)])
    mask = np.zeros((1, 4), bool)
    mask[0, used] = True
    dist = disturbance(start[None], end[None], mask)
    R1 = d.xmat[b].reshape(3, 3)
    tilt_c = math.degrees(math.acos(np.clip((R0.T @ [0, 0, 1]) @ (R1.T @ [0, 0, 1]), -1, 1)))
    np.testing.assert_allclose(
        dist["displacement"][0, k], np.linalg.norm(d.xpos[b] - x0), atol=1e-9
    )
    np.testing.assert_allclose(dist["tilt_deg"][0, k], tilt_c, atol=1e-6)
    assert dist["toppled"][0, k] and dist["moved"][0, k]
    still = [j for j in used if j != k]
    assert not np.any(dist["toppled"][0, still] & (dist["displacement"][0, still] < 1e-3))


def test_the_disturbing_trials_are_counted_by_where_the_hand_touched():
    """``totals()``: of the trials that disturbed a neighbour, those the hand touched an obstacle
    in by a phalanx, the palm or in the grip (``obstacle_contact_steps_by``), and those it never
    touched; hand-made outcomes of five trials, counted here by hand."""
    n = 5
    # trial: 0 phalanx, 1 palm and grip, 2 untouched, 3 phalanx but undisturbed, 4 untouched and
    # undisturbed; trials 0-2 moved their neighbour
    by = np.array([[12, 0, 0], [0, 3, 7], [0, 0, 0], [4, 0, 0], [0, 0, 0]])
    total = np.array([12, 9, 0, 4, 0])
    moved = np.array([[True], [True], [True], [False], [False]])
    res = sim.TrialResults(
        object=["Can of Peas"] * n,
        size_m=[(0.07, 0.07, 0.11)] * n,
        success=np.array([True, True, False, True, True]),
        attempts=np.ones(n, int),
        first_attempt_success=np.array([True, True, False, True, True]),
        collisions=np.zeros(n, int),
        finger_collisions=np.zeros((n, 3), int),
        final_height=np.zeros(n),
        reached=np.ones(n, bool),
        unreachable=np.zeros(n, bool),
        finite=np.ones(n, bool),
        contact_points=np.full((n, 3, 3), np.nan),
        retry=True,
        seed=0,
        wall_time_s=0.0,
        device="cpu",
        held_up=np.ones(n, bool),
        obstacle_contact_steps=total,
        obstacle_contact_steps_by=by,
        neighbour_objects=[["Peppermint Tea box"]] * n,
        neighbour_used=np.ones((n, 1), bool),
        neighbour_displacement=np.where(moved, 0.05, 0.0),
        neighbour_tilt_deg=np.zeros((n, 1)),
        neighbour_toppled=np.zeros((n, 1), bool),
        neighbour_moved=moved,
        neighbour_fell_off=np.zeros((n, 1), bool),
        neighbour_peak_force=np.zeros((n, 1)),
        target_peak_force=np.zeros(n),
    )
    t = res.totals()
    assert t["trials_disturbing"] == 3
    assert (
        t["obstacle_touched_phalanx"],
        t["obstacle_touched_palm"],
        t["obstacle_touched_grip"],
    ) == (2, 1, 1)
    assert (t["disturbing_touched_phalanx"], t["disturbing_touched_palm"]) == (1, 1)
    assert (t["disturbing_touched_grip"], t["disturbing_untouched"]) == (1, 1)
    assert res.to_dict()["trials"][1]["obstacle_contact_steps_by"] == dict(
        phalanx=0, palm=3, grip=7
    )
