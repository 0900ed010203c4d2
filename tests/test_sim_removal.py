"""Clutter removal on VGN's and GIGA's protocol (``sim.removal``, issue 38): the scaled solids
against the scaling laws, the packed layouts against MuJoCo C's physics, and a small run's
bookkeeping. CPU-sized: the episode program is test_sim_neighbours.py's (the same config and
one neighbour slot), loaded from the persistent cache where that file compiled it."""

import copy
import math

import mujoco
import numpy as np
import pytest

import sim  # noqa: F401
from sim.clutter import disturbance
from sim.config import TrialConfig, object_slots
from sim.episode import EpisodeConfig
from sim.models import arm_hand_model
from sim.objects import ObjectSpec, resolve_objects
from sim.removal import (
    RemovalOptions,
    _Dropper,
    _Placer,
    clutter_removal,
    layout_worlds,
    packed_layout,
    pile_layout,
    scaled,
)
from sim.tasks import clear_tables
from sim.world import apply_to_model, set_world_qpos

CFG = EpisodeConfig(max_attempts=3, attempt_time=4.5, hold_time=1.0)


def test_a_scaled_solid_follows_the_scaling_laws():
    """Lengths times s: the covariance times s^2, the mass times s^3 (the same density), the
    moments of inertia times s^5, the resting height times s; the compound's parts resampled
    (sim.parts.mass_properties on its 2 mm grid), so within the grid's 3%."""
    s = 0.8
    for spec in resolve_objects(["Tape roll", "Green Teapot"]) + [
        ObjectSpec.box(0.1, 0.06, 0.2, 0.3)
    ]:
        small = scaled(spec, s)
        assert small.name == spec.name and small.mass == pytest.approx(spec.mass * s**3)
        np.testing.assert_allclose(small.size_m, np.multiply(spec.size_m, s))
        for got, want in (
            (small.covariance(0.3), s**2 * spec.covariance(0.3)),
            (small.inertia(), s**5 * spec.inertia()),
        ):
            np.testing.assert_allclose(got, want, atol=0.03 * np.abs(want).max())
        assert small.rest_height == pytest.approx(s * spec.rest_height, rel=0.02)
    assert scaled(spec, 1.0) is spec


@pytest.fixture(scope="module")
def packed():
    """Four packed rounds of the paper's objects (5 drawn each) in a model of five bodies."""
    specs = resolve_objects("table1")
    model = arm_hand_model(object_slots=object_slots(specs), num_obstacles=0, num_neighbours=4)
    opts = RemovalOptions()
    placer = _Placer(model, opts.home_clearance)
    rng = np.random.default_rng(3)
    layouts = [packed_layout(rng, specs, opts, placer) for _ in range(4)]
    return model, opts, layouts


def test_packed_objects_stand_apart_and_rest_still_in_mujoco_c(packed):
    """Each round's objects stand upright in the workspace's inner square, scaled 0.7-0.9; in
    MuJoCo C no two of them touch and the arm at home touches none (no contact at the start);
    one second of physics (the arm up out of the way) moves none over 2 mm or 2 degrees, so
    each stands on the table by itself with its own mass and shape."""
    model, opts, layouts = packed
    assert sum(len(lay) for lay in layouts) >= 14  # most of the 20 drawn find a place
    originals = {s.name: s for s in resolve_objects("table1")}
    for lay in layouts:
        for p in lay:
            ratio = np.divide(p.spec.size_m, originals[p.spec.name].size_m)
            assert np.allclose(ratio, ratio[0]) and 0.7 <= ratio[0] <= 0.9
            assert np.all(
                np.abs(p.qpos[:2] - opts.centre) <= opts.workspace / 2 - opts.place_margin
            )
            assert abs(1 - 2 * (p.qpos[4] ** 2 + p.qpos[5] ** 2) - 1) < 1e-9  # upright
    worlds = layout_worlds(model, layouts, [0] * len(layouts))
    first_object = model.body("object").id
    for w, lay in enumerate(layouts):
        m = apply_to_model(copy.deepcopy(model), worlds, w)
        d = mujoco.MjData(m)
        d.qpos[:7] = sim.world.home_qpos(model)
        set_world_qpos(m, d, worlds, w)
        mujoco.mj_forward(m, d)
        bodies = {m.geom_bodyid[g] for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
        pairs = [(m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]) for c in d.contact[: d.ncon]]
        assert not [p for p in pairs if min(p) > 0], (w, pairs)  # only the table (world body)
        assert all(b == 0 or b >= first_object for b in bodies)
        d.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
        d.ctrl[:7] = d.qpos[:7]
        n_nb = len(lay) - 1
        start = np.asarray(worlds.neighbour_qpos[w], float)[None, :n_nb]
        o0 = d.qpos[13:20].copy()
        for _ in range(240):
            mujoco.mj_step(m, d)
        end = np.stack([d.qpos[a : a + 7] for a in range(20, 20 + 7 * 4, 7)])[None, :n_nb]
        moved = disturbance(start, end, np.ones((1, n_nb), bool))
        assert np.all(moved["displacement"] < 0.002) and np.all(moved["tilt_deg"] < 2.0), w
        assert np.linalg.norm(d.qpos[13:16] - o0[:3]) < 0.002


def _rest(model, layout, seconds=1.0):
    """The layout's objects' free joints at the start and after ``seconds`` of MuJoCo C physics
    in the episode's model (no box), the arm up out of the way: ``(start, end)``, object first."""
    worlds = layout_worlds(model, [layout], [0])
    m = apply_to_model(copy.deepcopy(model), worlds, 0)
    d = mujoco.MjData(m)
    d.qpos[:7] = [math.pi / 2, 0, 0, 0, 0, 0, 0]
    d.ctrl[:7] = d.qpos[:7]
    set_world_qpos(m, d, worlds, 0)
    adr = [13 + 7 * k for k in range(len(layout))]
    start = np.stack([d.qpos[a : a + 7].copy() for a in adr])
    for _ in range(round(seconds * 240)):
        mujoco.mj_step(m, d)
    return start, np.stack([d.qpos[a : a + 7].copy() for a in adr])


def test_a_pile_forms_in_the_box_and_rests_without_it(packed):
    """Objects dropped into the box come to rest in the workspace, some of them tilted or lying
    on others (a pile, not a packed table); in the episode's model, without the box, another
    second of MuJoCo C physics moves none over 1 cm (they rest where the protocol says)."""
    model, _, _ = packed
    opts = RemovalOptions(scene="pile")
    dropper = _Dropper(model, opts)
    rng = np.random.default_rng(0)
    layouts = [pile_layout(rng, resolve_objects("table1"), opts, dropper) for _ in range(3)]
    assert sum(len(lay) for lay in layouts) >= 10
    tilts = []
    for lay in layouts:
        for p in lay:
            assert opts.contains(p.qpos[:2]) and p.qpos[2] > sim.world.TABLE_Z
        start, end = _rest(model, lay)
        moved = disturbance(start[None], end[None], np.ones((1, len(lay)), bool))
        assert np.all(moved["displacement"] < 0.01), moved["displacement"]
        tilts += list(sim.clutter.tilt_deg(np.tile([1.0, 0, 0, 0], (len(lay), 1)), start[:, 3:]))
    assert max(tilts) > 45.0  # some lie on their side or lean


def test_removal_options_and_inputs_are_checked():
    with pytest.raises(ValueError, match="scene"):
        RemovalOptions(scene="heap")
    with pytest.raises(ValueError, match="objects_per_round"):
        RemovalOptions(objects_per_round=0)
    with pytest.raises(ValueError, match="place_margin"):
        RemovalOptions(workspace=0.1, place_margin=0.08)
    with pytest.raises(ValueError, match="view must be 'head' or 'side'"):
        RemovalOptions(view="top")
    with pytest.raises(ValueError, match="rounds"):
        clutter_removal(0, seed=0)
    with pytest.raises(ValueError, match="seed"):
        clutter_removal(1, seed=-1)
    with pytest.raises(TypeError, match="RemovalOptions"):
        clutter_removal(1, seed=0, options={"scene": "packed"})
    with pytest.raises(ValueError, match=r"devices=9: this process has 1 device"):
        clutter_removal(1, seed=0, devices=9)
    with pytest.raises(TypeError, match="devices must be None"):
        clutter_removal(1, seed=0, devices="gpu")
    with pytest.raises(ValueError, match="meshes"):
        mesh = ObjectSpec(
            "rock", "mesh", (0.05, 0.05, 0.05), 0.1, mesh=(np.eye(3), np.zeros((1, 3), int))
        )
        clutter_removal(1, seed=0, objects=[mesh])


def test_gigas_side_view_looks_at_the_workspace_from_60_cm_at_60_degrees():
    """``sim.camera.side_view``: GIGA's camera (r = 2 x 30 cm, theta = pi / 3) on the robot's
    side; the camera pose built from it points its optical axis (+z) at the workspace's centre
    and sees the whole 30 cm workspace within the SR4000's field of view."""
    from sim import tof
    from sim.camera import camera_poses, side_view
    from sim.world import TABLE_Z

    v = side_view((0.0, 0.07))
    pos, aim = np.array(v["position"]), np.array(v["aim"])
    np.testing.assert_allclose(aim, [0.0, 0.07, TABLE_Z])
    assert np.linalg.norm(pos - aim) == pytest.approx(0.6)
    assert math.degrees(math.acos((pos - aim)[2] / 0.6)) == pytest.approx(60.0)
    assert pos[1] < aim[1]  # the robot's side
    _, T = camera_poses(1, np.random.default_rng(0), (0.0, 0.0), pos, aim)
    np.testing.assert_allclose(T[:3, 3], pos)
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, 1], (aim - pos) / 0.6, atol=1e-9)
    # the workspace's corners, in the camera frame, inside the SR4000's field of view
    half = RemovalOptions().workspace / 2
    for dx in (-half, half):
        for dy in (-half, half):
            p = T[:3, :3].T @ (aim + [dx, dy, 0.0] - pos)
            assert abs(math.degrees(math.atan2(p[0], p[2]))) < tof.SR4000.hfov_deg / 2
            assert abs(math.degrees(math.atan2(p[1], p[2]))) < tof.SR4000.vfov_deg / 2


def test_a_small_removal_run_keeps_its_books():
    """Two rounds of two upright objects at their own size (Table I lifts each 98-99%): the
    grasps are counted as the objects' ends say (a success is a cleared object, GSR and DR from
    the counts), each round ends for one of the protocol's reasons, and the loop does clear
    objects."""
    res = clutter_removal(
        2,
        seed=1,
        objects=["Can of Peas", "Soup Box (Heisse Tasse)", "Peppermint Tea box"],
        options=RemovalOptions(objects_per_round=2, scale=(1.0, 1.0)),
        config=TrialConfig(episode=CFG),
        devices=1,  # one device, as the default on this machine: the choice reaches the episodes
    )
    t = res.totals()
    cleared = sum(s.count("cleared") for s in res.status)
    assert t["successes"] == cleared >= 1
    assert t["objects"] == sum(len(o) for o in res.objects) >= 3
    assert t["gsr"] == pytest.approx(cleared / len(res.grasps))
    assert t["dr"] == pytest.approx(cleared / t["objects"])
    for r, (objs, status, end) in enumerate(zip(res.objects, res.status, res.end, strict=True)):
        mine = [g for g in res.grasps if g["round"] == r]
        assert all(g["name"] == objs[g["object"]] for g in mine)
        # an object is cleared by exactly one successful grasp of it
        for i, st in enumerate(status):
            wins = [g for g in mine if g["object"] == i and g["success"]]
            assert len(wins) == (st == "cleared")
        assert end in ("cleared", "no grasp", "failures")
        if end == "cleared":
            assert "on" not in status
        if end == "failures":
            assert [g["success"] for g in mine[-2:]] == [False, False]


def test_clearing_a_small_table_keeps_its_books():
    """``sim.tasks.clear_tables`` (Sec. VII-B on the removal loop), one table of two objects,
    one failure allowed: the picks per object are those of the recorded order, a cleared
    object was picked and is not also lost, and the counts add up."""
    res = clear_tables(1, 2, seed=2, passes=1, config=TrialConfig(episode=CFG))
    assert res.cleared.shape == (1, 2) and not np.any(res.cleared & res.lost)
    order = res.pick_order[0]
    picked = order[order >= 0]
    assert np.all(np.bincount(picked, minlength=2) == res.picks[0])
    assert np.all(res.picks[0][res.cleared[0]] >= 1)  # a cleared object was picked
    t = res.totals()
    assert t["cleared"] == int(res.cleared.sum()) and t["objects"] == len(res.objects[0])
    assert sum(t["cleared_histogram"]) == 1
    assert "cleared" in res.to_markdown()
    with pytest.raises(ValueError, match="objects_per_scene"):
        clear_tables(1, 1, seed=0)
    with pytest.raises(TypeError, match="config must be a sim.TrialConfig"):
        clear_tables(1, 2, seed=0, config=CFG)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        clear_tables(1, 2, seed=-3)


def test_a_lying_object_is_knocked_over_only_if_its_tilt_from_its_start_changes():
    """``failure_reasons_of(start_qpos=...)``: an object lying on its side (90 degrees about x)
    that only turned about the vertical (180 degrees) was not knocked over; one stood up from
    lying (back to upright) was; without ``start_qpos`` both count from upright."""
    from sim.results import failure_reasons_of

    s2 = math.sqrt(0.5)
    lying = [0.0, 0.0, 0.8, s2, s2, 0.0, 0.0]
    turned = [0.0, 0.0, 0.8, 0.0, 0.0, s2, s2]  # lying, then 180 degrees about world z
    upright = [0.0, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0]
    args = (np.zeros(2, bool), np.ones(2, bool), np.ones(2, bool), np.zeros(2, bool), None, None)
    got = failure_reasons_of(*args, np.array([turned, upright]), start_qpos=np.array([lying] * 2))
    assert got[0] != "knocked over" and got[1] == "knocked over"
    assert failure_reasons_of(*args, np.array([turned, upright])) == ["knocked over", "not lifted"]


def test_a_peers_grasp_that_ik_reaches_only_from_another_start_is_refused():
    """A peer's grasp (VGN's) is executed from the home joints, where the controller moves
    locally: ``_reacher`` takes a pose whose grasp and pre-grasp IK reaches from home and
    refuses one that IK reaches only from the arm's other start configuration (the controller
    stalled short of such poses: 'grasp pose not reached'). Both poses are the palm's pose at
    a joint configuration, so an IK solution exists for each."""
    import jax
    import jax.numpy as jnp

    from sim import control
    from sim.config import executor_for
    from sim.episode.params import as_arrays
    from sim.episode.replan import reach_pose
    from sim.removal import _reacher

    ex = executor_for(resolve_objects("Soda can"), EpisodeConfig(gripper="parallel"), "map", 0, 1)
    rig, p = ex.rig, as_arrays(TrialConfig().params)
    # joint configurations near the second start's (pointing down, 45 cm above the table)
    q_elsewhere = [1.3673565, -0.00302785, 0.679338, -1.7500106, -0.3446994, 1.4727272, -0.7657784]
    q_home_side = [1.505142, -0.3160621, 0.21731624, -1.3425654, 0.8727609, 0.50033075, -0.6398242]
    poses = [control.forward_kinematics(rig.kin, jnp.asarray(q, jnp.float32))[:2]
             for q in (q_elsewhere, q_home_side)]  # fmt: skip
    pos = jnp.stack([a for a, _ in poses])
    R = jnp.stack([b for _, b in poses])
    home = jnp.asarray(rig.q_home, jnp.float32)
    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        info = [reach_pose(p, rig, pos[i], R[i], home) for i in range(2)]
    assert [bool(r["ok"]) for r in info] == [True, True]  # some start reaches each
    assert [bool(r["ok_here"]) for r in info] == [False, True]
    assert np.asarray(_reacher(ex)(p, pos, R)).tolist() == [False, True]


@pytest.mark.parametrize(
    "ok, here, cost, default, from_here",
    [
        # the first reachable (the cheapest), unless one within 2% of it is reached from here
        ([0, 1, 1, 1], [0, 0, 0, 1], [1.0, 2.0, 2.01, 2.1], 1, 3),
        ([0, 1, 1, 1], [0, 0, 0, 1], [1.0, 2.0, 2.01, 2.03], 3, 3),
        ([0, 1, 1, 1], [0, 0, 1, 1], [1.0, 2.0, 2.01, 2.03], 2, 2),
        # from_here: nothing reached from here, nothing reachable
        ([1, 1, 0, 0], [0, 0, 0, 0], [1.0, 2.0, 3.0, 4.0], 0, None),
    ],
)
def test_from_here_counts_only_the_grasps_ik_reaches_from_the_current_joints(
    monkeypatch, ok, here, cost, default, from_here
):
    """``choose``'s rule over the planner's seeds (best first), with reach information given:
    by default the first reachable seed, or one as good (within 2% of its cost) reached from
    the current joints; with ``ApproachParams.from_here`` the first reached from the current
    joints, or none."""
    import jax
    import jax.numpy as jnp

    import gaussgrasp as gg
    from sim.episode import EpisodeParams
    from sim.episode import replan as rp
    from sim.episode.params import as_arrays

    n = len(ok)
    seeds = gg.Grasp(
        alpha=jnp.zeros(n),
        beta=jnp.arange(n, dtype=jnp.float32),
        delta=jnp.zeros(n),
        position=jnp.zeros((n, 3)),
        rotation=jnp.tile(jnp.eye(3), (n, 1, 1)),
        cost=jnp.asarray(cost, jnp.float32),
        collision_cost=jnp.zeros(n),
        finger_points=jnp.zeros((n, 10, 3)),
        feasible=jnp.ones(n, bool),
    )
    info = dict(
        ok=jnp.asarray(ok, bool),
        ok_here=jnp.asarray(here, bool),
        clear=jnp.ones(n, bool),
        q_goal=jnp.zeros((n, 7)),
        q_pre=jnp.zeros((n, 7)),
    )
    monkeypatch.setattr(rp, "reach_seeds", lambda p, rig, scene, q: (seeds, info))
    for flag, want in ((False, default), (True, from_here)):
        p = as_arrays(EpisodeParams().replace(**{"approach.from_here": flag}))
        with jax.numpy_dtype_promotion("standard"):  # as the episode's program runs it
            g, reachable, _, _ = rp.choose(p, None, None, None)
        assert bool(reachable) == (want is not None), flag
        if want is not None:
            assert int(g.beta) == want, flag
