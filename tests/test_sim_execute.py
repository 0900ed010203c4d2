"""Grasp execution in MJX (sim.episode, sim.run_trials): a planted obstacle is felt by the finger
that hits it and only then and the retry succeeds, a stalled transit (or one that turns away from
the grasp) goes on in joint space (one stalled at the pre-grasp pose goes on to the approach),
batches pair trial by trial whatever their rounds, and long random batches stay finite (exact
knowledge grasping every Table I object: tests/test_demo.py, on the demo's program).

CPU-sized: every test uses the same compiled program (retry and every number are its
arguments) and batches of 4."""

import dataclasses
import json
import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
import sim
from gaussgrasp.plan import way_in_clear
from sim.config import executor_for
from sim.episode import (
    ContactRules,
    EpisodeConfig,
    EpisodeParams,
    GripParams,
    SensingParams,
    TransitParams,
)
from sim.episode.contact import nearer_an_obstacle, on_table, on_target
from sim.episode.params import as_arrays
from sim.episode.replan import reach_seeds
from sim.episode.transit import hand_floor, transit_floor
from sim.objects import resolve_objects
from sim.rounds import run_pending
from sim.world import WorldOptions, sample_worlds

CFG = EpisodeConfig(max_attempts=3, attempt_time=4.5, hold_time=1.0)
P = EpisodeParams()
BATCH = 4


def _config(world: WorldOptions | None = None, **changes) -> sim.TrialConfig:
    """The tests' run: ``CFG``'s episode, the closed loop unless ``world`` says otherwise."""
    return sim.TrialConfig(world=world or WorldOptions(perception="tof"), episode=CFG, **changes)


@pytest.mark.parametrize("cone", ["elliptic", "pyramidal"])
def test_normal_forces_hold_up_resting_bodies_as_mujoco_decodes_them(cone):
    """``sim.episode.normal_forces`` (how hard the hand presses an obstacle): a 0.7 kg box and a
    0.2 kg sphere come to rest on a plane under MJX, and each body's contacts' normal forces add
    up to its weight, m g (Newton). On MuJoCo C's data of the same state (``mj_forward``: C's
    own solver) the same function reads what ``mj_contactForce`` decodes, contact by contact (the
    pyramid's edges for pyramidal cones), and C's forces hold each body up as MJX's do."""
    import mujoco
    from mujoco import mjx

    from sim.episode import normal_forces

    xml = f"""<mujoco><option timestep="0.004" cone="{cone}"/><worldbody>
      <geom name="floor" type="plane" size="1 1 .1"/>
      <body pos="0 0 0.05"><freejoint/><geom name="box" type="box" size=".05 .04 .03" mass="0.7"/></body>
      <body pos="0.3 0 0.1"><freejoint/><geom name="ball" type="sphere" size=".04" mass="0.2"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    mx = mjx.put_model(m)
    settle = jax.jit(lambda d: jax.lax.fori_loop(0, 300, lambda i, d: mjx.step(mx, d), d))
    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):  # MJX's
        d = settle(mjx.make_data(mx))
    pyramidal = cone == "pyramidal"
    f = np.asarray(normal_forces(d, pyramidal))
    geom = np.asarray(d._impl.contact.geom)
    weight = {m.geom("box").id: 0.7 * 9.81, m.geom("ball").id: 0.2 * 9.81}
    for g, w in weight.items():
        np.testing.assert_allclose(f[np.any(geom == g, axis=1)].sum(), w, rtol=1e-3)

    dc = mujoco.MjData(m)
    dc.qpos[:], dc.qvel[:] = np.asarray(d.qpos), np.asarray(d.qvel)
    mujoco.mj_forward(m, dc)
    assert dc.ncon == 5  # the box's four corners and the ball
    fc = np.asarray(normal_forces(dc, pyramidal))
    want = np.zeros(dc.ncon)
    out = np.zeros(6)
    for i in range(dc.ncon):
        mujoco.mj_contactForce(m, dc, i, out)
        want[i] = out[0]
    np.testing.assert_allclose(fc, want, rtol=1e-5, atol=1e-7)
    geom_c = np.stack([dc.contact.geom1, dc.contact.geom2], axis=1)
    for g, w in weight.items():
        np.testing.assert_allclose(fc[np.any(geom_c == g, axis=1)].sum(), w, rtol=1e-2)
    # MJX keeps a slot for every geom pair it tests (here the ball and the box, 30 cm apart):
    # C has only those within the margin (0); the far slot pushes nothing
    far = np.asarray(d._impl.contact.dist) > 0.0
    assert np.sum(far) == 1 and np.all(f[far] == 0.0)


def _planted(object_name: str, seed: int = 0):
    """One world of ``object_name`` (exact perception, no random obstacles), 4 noise draws: its
    outcome as it is, and the world with a small obstacle the planner does not know about,
    centred where finger1's tip ends up. Returns ``(clear_outcome, planted, tip, spec)``."""
    spec = resolve_objects(object_name)[0]
    ex = executor_for(spec, CFG)
    opts = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    w = sample_worlds(ex.model, [spec], np.zeros(1, int), np.random.default_rng(seed), opts)
    w = jax.tree.map(lambda x: jnp.repeat(x, BATCH, axis=0), w)  # one world, 4 noise draws
    # finger1's tip at the grasp the executor chooses (its beta range and reach check) in the
    # clear world
    out = jax.device_get(
        ex(w, P.replace(**{"contact.expected_contacts": False}), jax.random.key(0))
    )
    pos, R = np.asarray(out.grasp_position)[0, 0], np.asarray(out.grasp_rotation)[0, 0]
    tip = pos + R @ np.asarray(ex.rig.hand.points[8])
    mocap = np.asarray(w.mocap_pos).copy()
    size = np.asarray(w.geom_size).copy()
    rb = np.asarray(w.geom_rbound).copy()
    hidden = np.asarray(w.hidden).copy()
    g = ex.model.geom("obstacle0").id
    mocap[:, 0] = tip
    size[:, g] = [0.01, 0.008, 0.0]
    rb[:, g] = 0.013
    hidden[:, 0] = True
    planted = dataclasses.replace(
        w,
        mocap_pos=jnp.asarray(mocap),
        geom_size=jnp.asarray(size),
        geom_rbound=jnp.asarray(rb),
        hidden=jnp.asarray(hidden),
    )
    return out, planted, tip, spec


def test_only_the_chosen_worlds_run_each_as_in_the_whole_batch():
    """``Executor(..., only=...)`` (a later round's failed trials): the chosen worlds' outcomes,
    in the order asked, equal the whole batch's for them (each world keeps its own key of the
    batch's); a bad choice is refused."""
    spec = resolve_objects("Soda can")[0]
    ex = executor_for(spec, CFG)
    opts = WorldOptions(perception="exact")
    w = sample_worlds(ex.model, [spec], np.zeros(2, int), np.random.default_rng(7), opts)
    p, key = P, jax.random.key(3)
    whole = jax.device_get(ex(w, p, key))
    part = jax.device_get(ex(w, p, key, only=[1, 0]))
    for name in ("success", "attempts", "collisions", "object_qpos", "grasp_position"):
        np.testing.assert_array_equal(
            np.asarray(getattr(part, name)), np.asarray(getattr(whole, name))[[1, 0]], name
        )
    # a later round (run_pending): the pending worlds take the new run, the others keep the last
    last = jax.tree.map(np.zeros_like, whole)
    merged = run_pending(ex, w, p, key, last, np.array([False, True]))
    for name in ("success", "object_qpos", "grasp_position"):
        got, want = np.asarray(getattr(merged, name)), np.asarray(getattr(whole, name))
        np.testing.assert_array_equal(got[1], want[1], name)
        np.testing.assert_array_equal(got[0], np.zeros_like(want[0]), name)
    with pytest.raises(IndexError, match="only: world indices must lie in"):
        ex(w, p, key, only=[2])
    with pytest.raises(ValueError, match="only: no world to run"):
        ex(w, p, key, only=[])


@pytest.mark.parametrize("object_name", ["Water bottle"])
def test_planted_obstacle_is_felt_by_finger1_and_the_retry_succeeds(object_name):
    # the paper's rule (every felt contact is an obstacle): the planted obstacle stands where
    # finger1's tip ends, close enough to the target to pass for it under expected_contacts
    params = P.replace(**{"contact.expected_contacts": False})
    out, planted, tip, spec = _planted(object_name)
    ex = executor_for(spec, CFG)
    assert np.all(out.collisions == 0), "a collision felt with nothing in the way"
    assert np.all(out.success)
    # nothing to touch but the target and the table (parked obstacles, far off, do not count)
    assert np.all(out.obstacle_contact_steps == 0), out.obstacle_contact_steps
    assert np.all(out.obstacle_impulse == 0) and np.all(out.obstacle_peak_force == 0)

    out = jax.device_get(ex(planted, params, jax.random.key(0)))
    fc = np.asarray(out.finger_collisions)
    assert np.all(fc[:, 1] >= 1), f"finger1 did not feel the obstacle: {fc}"
    assert np.all(fc[:, 2] == 0), f"finger2 reported: {fc}"
    contacts = np.asarray(out.contact_points)
    assert np.all(np.linalg.norm(contacts[:, 0] - tip, axis=1) < 0.03)  # felt there first
    # a later report is not the planted obstacle again (the re-plan keeps clear of it): under
    # the paper's rule a finger touching the target is one too (since the transit's clearance
    # holds the hand over the felt contact, the thumb brushes the bottle's top on the way down)
    later = contacts[:, 1:][np.all(np.isfinite(contacts[:, 1:]), axis=-1)]
    assert np.all(np.linalg.norm(later - tip, axis=-1) > 0.05), later
    assert np.all(out.attempts >= 2) and np.all(out.success), (out.attempts, out.success)
    # the felt collision was a touch of the obstacle in the physics too (the contacts' geoms)
    steps = np.asarray(out.obstacle_contact_steps)
    assert np.all(steps > 0), steps

    # the blind grasp: the same config less the retries (the same compiled program: retry is an
    # argument of it; the blind world goes on to the pinch when it reaches the grasp pose)
    out_blind = jax.device_get(ex(planted, params.replace(retry=False), jax.random.key(0)))
    assert np.all(out_blind.attempts == 1)
    assert np.all(out_blind.collisions >= 1)  # felt, but ignored
    # ... and pressed on: the blind hand touches the obstacle for longer than the one that backs
    # off at the felt collision
    steps_blind = np.asarray(out_blind.obstacle_contact_steps)
    assert np.all(steps_blind > steps), (steps_blind, steps)
    # ... and pushed harder and longer (the contacts' normal forces: the retry's brush against
    # the blind finger pressed on): a positive push where there was a touch, none in the clear
    push, push_blind = np.asarray(out.obstacle_impulse), np.asarray(out_blind.obstacle_impulse)
    assert np.all(push > 0) and np.all(np.asarray(out.obstacle_peak_force) > 0), push
    assert np.all(push_blind > push), (push_blind, push)
    # ContactRules.oracle (the simulation's contacts tell the obstacle): under the default
    # rule the planted obstacle, this close to the bottle, passes for the target; the oracle
    # feels it with finger1 all the same, and never the target with the others
    oracle = jax.device_get(ex(planted, P.replace(**{"contact.oracle": True}), jax.random.key(0)))
    fo = np.asarray(oracle.finger_collisions)
    assert np.all(fo[:, 1] >= 1) and np.all(fo[:, [0, 2]] == 0), fo
    # NOT asserted any more: that the blind grasp fails here. Since the delta charge scales with
    # the target's density (CostParams.charge_density) the bottle is grasped deeper and the blind
    # grasp lifts it past the blocked finger (also with a 6 cm tall obstacle): 4/4, like the retry


def _blocked(seconds: float, **rules) -> EpisodeParams:
    return P.replace(contact=ContactRules(blocked_time=seconds, **rules))


def test_a_hand_held_back_by_what_passes_for_the_target_pinches_where_it_is():
    """``ContactRules.blocked_time``: the planted obstacle at finger1's tip passes for the target
    (default contact rule), so the finger presses on it and holds the palm back short of the
    grasp pose until the attempts' time is up, and the late pinch drops the bottle. With
    ``blocked_time`` 1 s the closed loop pinches where the hand is held (the bottle's believed
    centre lies between the palm and the fingertips): lifted, and the hand touches the obstacle
    for fewer steps (the simulation's contacts). The blind grasp ignores it. With
    ``blocked_pinch`` off it is a collision instead: felt at the obstacle, re-planned; so it is
    with ``blocked_pinch_within`` 0, and with 20 cm the pinch where the hand is."""
    out, planted, tip, spec = _planted("Water bottle")
    key = jax.random.key(0)
    ex = executor_for(spec, CFG)
    off = jax.device_get(ex(planted, _blocked(1e9), key))
    assert np.all(off.collisions == 0)  # excused: no collision, the approach pressed on
    assert not np.any(off.success) and not np.any(off.reached), (off.success, off.reached)
    on = jax.device_get(ex(planted, _blocked(1.0), key))
    assert np.all(on.success) and np.all(on.collisions == 0), (on.success, on.collisions)
    assert not np.any(on.reached)  # pinched short of the grasp pose
    steps_off, steps_on = (
        np.asarray(off.obstacle_contact_steps),
        np.asarray(on.obstacle_contact_steps),
    )
    assert np.all(steps_on < steps_off), (steps_on, steps_off)
    assert np.all(np.asarray(on.obstacle_impulse) < np.asarray(off.obstacle_impulse))
    b = jax.device_get(ex(planted, _blocked(1.0).replace(retry=False), key))
    np.testing.assert_array_equal(np.asarray(b.obstacle_contact_steps), steps_off)
    assert not np.any(b.success)
    # blocked_pinch off: the held-back finger is a collision, felt where the obstacle stands
    # (finger1's tip), and the hand backs off and re-plans
    back = jax.device_get(ex(planted, _blocked(1.0, blocked_pinch=False), key))
    assert np.all(back.collisions >= 1) and np.all(back.attempts >= 2), back.attempts
    felt = np.asarray(back.contact_points)[:, 0]
    assert np.all(np.linalg.norm(felt - tip, axis=1) < 0.04), felt - tip
    # blocked_pinch_within: held back farther than this from the grasp pose, it is a collision
    # as with blocked_pinch off (0: always); 20 cm takes in where the hand was held (pinched)
    for within, like in ((0.0, back), (0.2, on)):
        w = jax.device_get(ex(planted, _blocked(1.0, blocked_pinch_within=within), key))
        for f in ("success", "collisions", "attempts", "contact_points"):
            np.testing.assert_array_equal(np.asarray(getattr(w, f)), np.asarray(getattr(like, f)))


def test_later_rounds_remember_the_felt_contacts_in_free_slots():
    """``sim.rounds.remember_felt_contacts`` on two hand-made worlds of 4 slots: world 0 has one
    perceived obstacle and felt two contacts (one NaN row between them), world 1 is not pending;
    world 0's contacts fill slots 1 and 2 in order with std 1.5 cm, the rest stays as it was.
    A world whose slots are full keeps what fits."""
    from sim.rounds import remember_felt_contacts

    obs = np.zeros((2, 4, 3))
    obs[0, 0] = [0.1, 0.0, 0.8]
    obs[1, :2] = [[0.0, 0.1, 0.8], [0.2, 0.1, 0.8]]
    scene = gg.Scene(
        target=gg.Gaussian(jnp.zeros((2, 3)), jnp.broadcast_to(1e-4 * jnp.eye(3), (2, 3, 3))),
        obstacles=gg.Gaussian(
            jnp.asarray(obs, jnp.float32), jnp.broadcast_to(4e-4 * jnp.eye(3), (2, 4, 3, 3))
        ),
        obstacle_mask=jnp.asarray([[True, False, False, False], [True, True, False, False]]),
        table_z=jnp.full((2,), 0.75),
    )
    nan = [np.nan] * 3
    felt = np.array([[[0.0, 0.05, 0.8], nan, [0.03, 0.06, 0.82]], [[1.0, 1.0, 1.0], nan, nan]])
    out = remember_felt_contacts(scene, felt, 0.015, pending=np.array([True, False]))
    mask = np.asarray(out.obstacle_mask)
    np.testing.assert_array_equal(mask, [[True, True, True, False], [True, True, False, False]])
    means, covs = np.asarray(out.obstacles.mean), np.asarray(out.obstacles.cov)
    np.testing.assert_allclose(means[0, 1:3], [[0.0, 0.05, 0.8], [0.03, 0.06, 0.82]], atol=1e-7)
    np.testing.assert_allclose(covs[0, 1], 0.015**2 * np.eye(3), rtol=1e-6)
    np.testing.assert_allclose(means[0, 0], obs[0, 0], atol=1e-7)  # the perceived one stays
    np.testing.assert_allclose(means[1], obs[1], atol=1e-7)  # not pending: as it was
    np.testing.assert_allclose(covs[1], 4e-4 * np.broadcast_to(np.eye(3), (4, 3, 3)), rtol=1e-6)
    # full slots: world 1 (2 free) takes the first two of three contacts
    three = np.array([[[0.0, 0.0, 0.9]] * 3, [[0.1, 0.0, 0.9], [0.2, 0.0, 0.9], [0.3, 0.0, 0.9]]])
    full = remember_felt_contacts(out, three, 0.015)
    np.testing.assert_array_equal(np.asarray(full.obstacle_mask), np.ones((2, 4), bool))
    np.testing.assert_allclose(
        np.asarray(full.obstacles.mean)[1, 2:], [[0.1, 0.0, 0.9], [0.2, 0.0, 0.9]], atol=1e-7
    )
    with pytest.raises(ValueError, match=r"contacts must have shape \(2, k, 3\)"):
        remember_felt_contacts(scene, np.zeros((3, 1, 3)), 0.015)
    with pytest.raises(ValueError, match="std must be a positive number"):
        remember_felt_contacts(scene, felt, float("nan"))


def test_a_felt_contact_as_a_column_down_to_the_table():
    """``SensingParams.contact_column``: the felt contact's obstacle (``felt_obstacle``) has the
    mean and covariance of the column below the contact (sampled here: uniform from the table
    up to the contact, ``contact_std`` round it horizontally); without it, the paper's Gaussian
    at the contact. The episode's slot (``with_felt_contact``) and a later round's memory
    (``remember_felt_contacts``) put the same Gaussian in the scene."""
    from sim.episode.replan import felt_obstacle, with_felt_contact
    from sim.rounds import remember_felt_contacts

    rng = np.random.default_rng(0)
    table_z, std, point = 0.75, 0.015, np.array([0.1, -0.05, 0.87])
    n = 400_000
    samples = np.column_stack(
        [
            point[0] + std * rng.standard_normal(n),
            point[1] + std * rng.standard_normal(n),
            rng.uniform(table_z, point[2], n),
        ]
    )
    mean, cov = (np.asarray(a) for a in felt_obstacle(point, table_z, std, True))
    np.testing.assert_allclose(mean, samples.mean(0), atol=2e-4)
    np.testing.assert_allclose(cov, np.cov(samples.T), atol=3e-6)
    assert np.sqrt(cov[2, 2]) == pytest.approx(0.12 / np.sqrt(12), rel=1e-5)
    mean, cov = (np.asarray(a) for a in felt_obstacle(point, table_z, std, False))
    np.testing.assert_allclose(mean, point, atol=1e-7)
    np.testing.assert_allclose(cov, std**2 * np.eye(3), rtol=1e-6)
    # at the table: the column is no taller than std, so the std stays
    low = np.array([0.0, 0.0, 0.755])
    _, cov = felt_obstacle(low, table_z, std, True)
    assert np.sqrt(float(cov[2, 2])) == pytest.approx(std, rel=1e-6)
    scene = gg.Scene(
        target=gg.Gaussian(jnp.zeros((1, 3)), jnp.broadcast_to(1e-4 * jnp.eye(3), (1, 3, 3))),
        obstacles=gg.Gaussian(jnp.zeros((1, 2, 3)), jnp.broadcast_to(1e-4 * jnp.eye(3), (1, 2, 3, 3))),
        obstacle_mask=jnp.asarray([[False, False]]),
        table_z=jnp.full((1,), table_z),
    )  # fmt: skip
    later = remember_felt_contacts(scene, point[None, None], std, column=True)
    one = jax.tree.map(lambda a: a[0], scene)
    now = with_felt_contact(one, jnp.asarray(point, jnp.float32), std, True)
    want_mean, want_cov = felt_obstacle(point, table_z, std, True)
    for sc in (jax.tree.map(lambda a: a[0], later), now):
        np.testing.assert_allclose(np.asarray(sc.obstacles.mean)[0], want_mean, atol=1e-6)
        np.testing.assert_allclose(np.asarray(sc.obstacles.cov)[0], want_cov, atol=1e-8)
        assert np.asarray(sc.obstacle_mask).tolist() == [True, False]


def test_a_stalled_transit_goes_on_in_joint_space():
    """Top-down grasps of the flat Butter box: on the way from the side-approach home the vector
    field can turn the wrist's roll into its limit and hold the hand 1-2 cm off the pre-grasp
    pose for good (IK, free of the path, reaches it). With ``stall_time`` the transit goes on in
    joint space to the pre-grasp's IK solution (``stall_approach=0``: also when held near the
    pre-grasp pose); without it (never) those worlds never close. The batch: four worlds (of
    seeds 0, 0, 1, 2) whose transit stalled without it."""
    spec = resolve_objects("Butter box")[0]
    ex = executor_for(spec, CFG)
    opts = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    pool = {
        seed: sample_worlds(
            ex.model, [spec], np.zeros(BATCH, int), np.random.default_rng(seed), opts
        )
        for seed in (0, 1, 2)
    }
    picks = [(0, 0), (0, 2), (1, 1), (2, 3)]
    w = jax.tree.map(
        lambda *xs: jnp.stack(xs), *[jax.tree.map(lambda x, i=i: x[i], pool[s]) for s, i in picks]
    )
    reached = {}
    for stall in (1000.0, 0.75):
        p = P.replace(
            transit=TransitParams(stall_time=stall, stall_approach=0.0)
        )  # joint space, also near
        out = jax.device_get(ex(w, p, jax.random.key(0)))
        assert np.all(out.finite)
        reached[stall] = int(np.sum(out.reached))
    assert reached[1000.0] <= 1 and reached[0.75] >= 3, reached
    # the default (stall_approach 3 cm): those held 1-2 cm off go on to the approach from there
    # instead; they end a little off the planned grasp pose (1 of 4 reached it, measured) but
    # every world lifts the box
    out = jax.device_get(ex(w, P, jax.random.key(0)))
    assert np.all(out.success), out.object_height


def _diagnose_worlds(name: str, seed: int, trials: int, picks: list[int]):
    """``benchmarks/diagnose.py --objects NAME --seed SEED --trials TRIALS``'s worlds (its
    stream), the planner told the true scene, those of ``picks`` in that order; with the
    retrying executor of the tests' config."""
    spec = resolve_objects(name)[0]
    ex = executor_for(spec, CFG)
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    rng.integers(2**31)  # diagnose.py's key
    opts = WorldOptions(perception="tof")
    w = sample_worlds(ex.model, [spec], np.zeros(trials, int), rng, opts)
    w = dataclasses.replace(w, scene=w.true_scene)
    return ex, jax.tree.map(lambda x: x[np.asarray(picks)], w)


def test_a_transit_that_turns_away_from_the_grasp_goes_on_in_joint_space():
    """Top-down grasps of the flat Sponge beside a tall obstacle (worlds 3 and 7 of
    ``benchmarks/diagnose.py --objects Sponge --seed 2``, known exactly here): on the way across
    the table the flange's roll sits at its limit and the hand turns away from the grasp's
    rotation while the vector field moves it on; it arrived above the Sponge 55-100 degrees off,
    its open thumb in the obstacle, and every re-plan did the same. With ``stall_turn`` the
    transit goes on in joint space once the error has grown 15 degrees: both worlds reach the
    grasp without a felt contact and lift the Sponge; without it (never) neither reaches it."""
    ex, w = _diagnose_worlds("Sponge", seed=2, trials=8, picks=[3, 7, 3, 7])
    out = {
        turn: jax.device_get(ex(w, P.replace(**{"transit.stall_turn": turn}), jax.random.key(0)))
        for turn in (100.0, 0.26)
    }
    never, turned = out[100.0], out[0.26]
    assert np.all(never.finite) and np.all(turned.finite)
    assert not np.any(never.reached), never.reached
    assert np.all(never.finger_collisions[:, 0] >= 1)  # the thumb felt the obstacle
    assert np.all(turned.reached) and np.all(turned.success), turned.object_height
    assert np.all(turned.collisions == 0), turned.finger_collisions


def test_a_stall_at_the_pre_grasp_pose_goes_on_to_the_approach():
    """A top-down grasp of the Butter box beside a visible obstacle (world 6 of
    ``benchmarks/diagnose.py --objects 'Butter box' --seed 1 --trials 16``, known exactly here;
    world 1 of it beside, which needs no help): the flange's roll at its limit holds the hand
    1.3 cm and 5 degrees off the pre-grasp pose. In joint space (``stall_approach=0``, the rule
    before 2026-12-18) the straight way to the IK solution swung the hand round into the
    obstacle, the re-plan did the same and the time ran out; going on to the approach from
    there (the default) lifts it without a felt contact."""
    ex, w = _diagnose_worlds("Butter box", seed=1, trials=16, picks=[6, 1, 6, 1])
    out = {
        sa: jax.device_get(ex(w, P.replace(**{"transit.stall_approach": sa}), jax.random.key(0)))
        for sa in (0.0, 0.03)
    }
    joint, approach = out[0.0], out[0.03]
    assert np.all(joint.finite) and np.all(approach.finite)
    assert not np.any(joint.success[[0, 2]]), joint.object_height
    assert np.all(joint.collisions[[0, 2]] >= 1), joint.collisions
    assert np.all(approach.success), approach.object_height
    assert np.all(approach.collisions == 0), approach.finger_collisions


def test_the_balanced_pinch_keeps_a_light_object_where_it_was():
    """The 20 g Sponge, exact knowledge, 4 worlds: with the thumb closing at twice the fingers'
    torque (it opposes two of them) every world lifts it and it stays where it stood (the hand
    centres on it). With the thumb at the fingers' torque (the old pinch) the two fingers push it
    toward the thumb: in these worlds up to 5 cm off, one not lifted (measured on the 2-core CPU:
    0.5-1.8 cm vs 0.4-5.2 cm). The latched grip (``latch_grip``) acts in longer holds than the
    tests' 1 s (the 10 s hold: 13/24 Sponges lifted with the thumb's ratio alone, 23/24 with the
    latch too, see GripParams)."""
    spec = resolve_objects("Sponge")[0]
    ex = executor_for(spec, CFG)
    opts = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    w = sample_worlds(ex.model, [spec], np.zeros(BATCH, int), np.random.default_rng(0), opts)
    shift = {}
    for label, kw in (("balanced", {}), ("old", dict(thumb_ratio=1.0, latch=False))):
        out = jax.device_get(ex(w, P.replace(grip=GripParams(**kw)), jax.random.key(0)))
        assert np.all(out.finite)
        moved = np.asarray(out.object_qpos)[:, :2] - np.asarray(w.object_qpos)[:, :2]
        shift[label] = np.linalg.norm(moved, axis=1)
        if label == "balanced":
            assert np.all(out.success), out.object_height
    assert np.all(shift["balanced"] < 0.025), shift
    assert np.mean(shift["old"]) > np.mean(shift["balanced"]) + 0.01, shift


def test_a_hold_in_longer_steps_ends_as_the_240_hz_hold():
    """GripParams.hold_step_factor=2 (the hold after the lift in 1/120 s steps) against the
    default program (every step 1/240 s) on the same worlds: the same worlds lifted, the object
    where the 240 Hz hold leaves it (the 0.55 kg Coffee can, which slides down in the hand).
    The factor is an argument of the program: both run the one compiled program."""
    spec = resolve_objects("Coffee can")[0]
    opts = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    out, traced = {}, {}
    ex = executor_for(spec, CFG)
    w = sample_worlds(ex.model, [spec], np.zeros(BATCH, int), np.random.default_rng(3), opts)
    for factor in (1, 2):
        params = P.replace(**{"grip.hold_step_factor": factor})
        out[factor] = jax.device_get(ex(w, params, jax.random.key(0)))
        traced[factor] = ex._jit_one._cache_size()
    assert traced[2] == traced[1], traced  # factor 2 ran the program that factor 1 compiled
    fine, coarse = out[1], out[2]
    assert np.all(fine.success) and np.all(coarse.success), (fine.success, coarse.success)
    assert np.all(coarse.finite)
    np.testing.assert_allclose(coarse.object_height, fine.object_height, atol=3e-3)
    np.testing.assert_allclose(coarse.object_qpos[:, :3], fine.object_qpos[:, :3], atol=3e-3)
    # the same attempts; the 1 s hold in 120 steps instead of 240, the same simulated time
    np.testing.assert_array_equal(coarse.attempts, fine.attempts)
    np.testing.assert_array_equal(fine.steps - coarse.steps, 120)
    np.testing.assert_allclose(fine.sim_time, fine.steps / 240.0, atol=1e-3)
    np.testing.assert_allclose(coarse.sim_time, fine.sim_time, atol=1e-3)


def test_random_batch_stays_finite_and_consistent():
    res = sim.run_trials(
        ["Sponge", "pringles_can", "Mug", "Iced Tea box"],
        2,
        seed=3,
        batch_size=BATCH,
        config=_config(),
    )
    assert np.all(res.finite)
    assert np.all(np.abs(res.final_height) < 0.5)
    assert np.all((res.attempts >= 1) & (res.attempts <= 3))
    assert np.all(res.collisions >= res.attempts - 1)  # every re-plan followed a felt collision
    assert np.all(res.success[res.first_attempt_success])
    rows = {r["name"]: r for r in res.per_object()}
    assert rows["Mug"]["trials"] == 2
    assert sum(r["successes"] for r in rows.values()) == int(res.success.sum())
    d = json.loads(res.to_json())
    assert d["total"]["trials"] == 8 and len(d["trials"]) == 8
    reasons = res.failure_reasons()
    assert [r == "" for r in reasons] == list(res.success)
    assert set(reasons) - {""} <= set(sim.results.FAILURE_REASONS)
    assert sum(d["total"]["failures"].values()) == 8 - d["total"]["successes"]
    assert "| **total** |" in res.to_markdown()


def test_failure_reasons_follow_the_outcome():
    """Hand-made outcomes of seven trials, one per reason but the simulation's NaN, plus a success."""
    n = 7
    half = np.sqrt(0.5)
    qpos = np.tile([0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0], (n, 1))
    qpos[3, 3:] = [half, half, 0.0, 0.0]  # lying on its side: 90 degrees about x
    qpos[4, 3:] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]  # turned about z only: still upright
    res = sim.TrialResults(
        object=["Mug"] * n,
        size_m=[(0.08, 0.08, 0.095)] * n,
        success=np.array([True, False, False, False, False, False, False]),
        attempts=np.ones(n, int),
        first_attempt_success=np.array([True, False, False, False, False, False, False]),
        collisions=np.zeros(n, int),
        finger_collisions=np.zeros((n, 3), int),
        final_height=np.zeros(n),
        reached=np.array([True, False, False, True, True, True, True]),
        unreachable=np.array([False, True, False, False, False, False, False]),
        finite=np.ones(n, bool),
        contact_points=np.full((n, 3, 3), np.nan),
        retry=True,
        seed=0,
        wall_time_s=0.0,
        device="cpu",
        perceived=np.array([True, True, True, True, True, False, True]),
        object_qpos=qpos,
        held_up=np.array([True, False, False, False, False, False, True]),
    )
    assert res.failure_reasons() == [
        "",
        "no reachable grasp",
        "grasp pose not reached",
        "knocked over",
        "not lifted",
        "not perceived",
        "dropped",
    ]
    assert res.totals()["failures"] == {
        "not perceived": 1,
        "no reachable grasp": 1,
        "grasp pose not reached": 1,
        "knocked over": 1,
        "dropped": 1,
        "not lifted": 1,
    }


def test_reach_report_agrees_with_the_arms_kinematics():
    """``sim.episode.replan.reach_seeds`` (what ``choose`` picks from; diagnose.py prints it): a candidate counts as
    reachable exactly when IK's best errors to its grasp and pre-grasp poses are within the
    tolerances, and the joints it returns put the hand there (MuJoCo C's forward kinematics)."""
    import mujoco

    spec = resolve_objects("Soda can")[0]
    ex = executor_for(spec, CFG)
    w = sample_worlds(ex.model, [spec], np.zeros(1, int), np.random.default_rng(3), WorldOptions())
    scene = jax.tree.map(lambda x: x[0], w.scene)
    reach = jax.jit(lambda p, sc, q: reach_seeds(p, ex.rig, sc, q))
    seeds, info = jax.device_get(reach(as_arrays(P), scene, jnp.asarray(ex.rig.q_home)))
    tol = P.approach.reach_tolerance
    within = (info["grasp_err"] < tol) & (info["grasp_rot_err"] < 0.05)
    within &= (info["pre_err"] < tol) & (info["pre_rot_err"] < 0.05)
    # "ok" needs both poses from one start; the best errors may come from different starts
    assert np.all(~info["ok"] | within) and info["ok"].any()
    finite = np.isfinite(seeds.cost)  # an infeasible candidate (cost inf) is never taken
    assert not np.any(info["ok"] & ~finite)
    assert np.all(np.diff(seeds.cost[finite]) >= 0) and np.all(np.diff(finite.astype(int)) <= 0)
    m = ex.model
    d = mujoco.MjData(m)
    palm = m.site("P0").id  # the palm centre, in the hand frame
    for i in np.flatnonzero(info["ok"]):
        for q, target in (
            (info["q_goal"][i], seeds.position[i]),
            (
                info["q_pre"][i],
                seeds.position[i] - P.approach.pre_distance * seeds.rotation[i][:, 2],
            ),
        ):
            d.qpos[:7] = q
            mujoco.mj_kinematics(m, d)
            assert np.linalg.norm(d.site_xpos[palm] - target) < tol + 1e-4
            np.testing.assert_allclose(
                d.site_xmat[palm].reshape(3, 3), seeds.rotation[i], atol=0.06
            )


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="trials_per_object"):
        sim.run_trials("mug", 0, seed=0)
    with pytest.raises(TypeError, match="unknown parameter 'contact.target_margn'"):
        P.replace(**{"contact.target_margn": 0.1})
    with pytest.raises(TypeError, match="config must be a sim.TrialConfig"):
        sim.run_trials("mug", 1, seed=0, config=CFG)
    with pytest.raises(TypeError, match="remember_contacts must be True or False"):
        sim.TrialConfig(remember_contacts="yes")
    with pytest.raises(ValueError, match="unknown object"):
        sim.run_trials("teapot", 1, seed=0)
    with pytest.raises(ValueError, match="batch_size"):
        sim.run_trials("mug", 1, seed=0, batch_size=0)
    for seed in (float("nan"), -1, 1.5, True):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            sim.run_trials("mug", 1, seed=seed)
    with pytest.raises(ValueError, match="torque_threshold must be positive"):
        SensingParams(torque_threshold=0.0)
    for factor in (0, 5, 1.5, True):
        with pytest.raises(ValueError, match="hold_step_factor must be an integer from 1 to 4"):
            GripParams(hold_step_factor=factor)
    recording = executor_for(resolve_objects("mug")[0], dataclasses.replace(CFG, record=True))
    with pytest.raises(ValueError, match="cannot be recorded"):  # before anything runs
        recording(None, P.replace(**{"grip.hold_step_factor": 2}), jax.random.key(0))
    with pytest.raises(TypeError, match="params must be a sim.episode.EpisodeParams"):
        recording(None, CFG, jax.random.key(0))


def test_closed_loop_with_the_simulated_camera():
    """perception='tof': the scenes come from simulated SR4000 frames through perceive_frames."""
    res = sim.run_trials(
        ["Water bottle", "Butter box"], 2, seed=5, batch_size=BATCH, config=_config()
    )
    assert res.perception == "tof" and res.perceived is not None
    # the target is found in nearly every frame (about 1 world in 120 loses it: it merges with
    # an obstacle standing close behind it into one cluster centred too far away)
    assert res.perceived.sum() >= 3
    assert np.all(res.finite) and np.all((res.attempts >= 1) & (res.attempts <= 3))
    assert np.all(res.success <= res.perceived)
    d = json.loads(res.to_json())
    assert d["perception"] == "tof"
    assert d["total"]["not_perceived"] == sum(not t["perceived"] for t in d["trials"])


class _SecondBatchSeen(Exception):
    pass


def test_a_later_batch_is_the_same_trials_whatever_the_rounds_before_it():
    """``run_trials`` in batches (``sim.trials.batch_streams``): a run of two rounds, whose
    first batch goes a second round (no grip torque: nothing is lifted), and a run of one round
    give the second batch the same worlds, the same camera noise (the planner's scene) and the
    same first-round outcome: the blind grasp and the closed loop pair trial by trial. (When
    the batches shared one stream, the second round's draws moved every later batch's.)"""
    weak = P.replace(**{"grip.torque": 0.0})
    seen = {}

    def second_batch(label):
        def f(view):
            if view.trial[0] >= BATCH:  # the second batch's first round: enough
                seen[label] = view
                raise _SecondBatchSeen
            if label == "two rounds" and view.round == 1:
                seen["first batch, second round"] = True

        return f

    for label, rounds in (("one round", 1), ("two rounds", 2)):
        with pytest.raises(_SecondBatchSeen):
            sim.run_trials(
                "Water bottle",
                2 * BATCH,
                seed=2,
                batch_size=BATCH,
                config=_config(params=weak, rounds=rounds),
                on_round=second_batch(label),
            )
    assert seen.get("first batch, second round"), "the first batch did not go a second round"
    a, b = seen["one round"], seen["two rounds"]
    np.testing.assert_array_equal(a.trial, b.trial)
    for name in ("object_qpos", "mocap_pos", "hidden"):
        np.testing.assert_array_equal(getattr(a.worlds, name), getattr(b.worlds, name), name)
    for part in ("target", "obstacles"):
        np.testing.assert_array_equal(
            getattr(a.worlds.scene, part).mean, getattr(b.worlds.scene, part).mean, part
        )
    np.testing.assert_array_equal(a.perceived, b.perceived)
    for name in ("attempts", "collisions", "object_qpos", "grasp_position"):
        np.testing.assert_array_equal(getattr(a.outcome, name), getattr(b.outcome, name), name)


def test_expected_contacts_are_the_targets_footprint():
    """A contact counts as the target's exactly inside its 2-sigma footprint + margin (a circle
    of the horizontal stds' mean) and below its 2-sigma top + margin; hand-computed points."""
    target = gg.Gaussian(
        jnp.array([0.1, 0.2, 0.85]), jnp.diag(jnp.array([0.02**2, 0.01**2, 0.05**2]))
    )
    r = 2 * np.sqrt(0.5 * (0.02**2 + 0.01**2))  # 3.16 cm
    m = 0.04
    pts = jnp.array(
        [
            [0.1, 0.2, 0.85],  # the centre
            [0.1 + r + m - 0.002, 0.2, 0.80],  # just inside the footprint's margin
            [0.1 + r + m + 0.002, 0.2, 0.80],  # just outside
            [0.1, 0.2 - (r + m - 0.002), 0.85 + 0.10 + m - 0.002],  # inside, just under the top
            [0.1, 0.2, 0.85 + 0.10 + m + 0.002],  # above the top + margin
        ]
    )
    got = np.asarray(on_target(pts, target, jnp.float32(m)))
    np.testing.assert_array_equal(got, [True, True, False, True, False])


def test_a_contact_nearer_a_believed_obstacle_is_the_obstacles():
    """ContactRules.nearest_contact: hand-computed footprints (2-sigma circles of the horizontal
    stds' mean) of a target at the origin and an obstacle 10 cm along x; a point counts for the
    obstacle when nearer its circle than the target's and below its top + 2 cm; a masked-out
    obstacle never does."""
    target = gg.Gaussian(jnp.array([0.0, 0.0, 0.85]), jnp.diag(jnp.array([1e-4, 1e-4, 0.0025])))
    # the target's footprint radius 2 cm; the obstacle's 4 cm, its 2-sigma top 0.85 + 0.06
    obs = gg.Gaussian(
        jnp.array([[0.10, 0.0, 0.85], [0.0, 0.0, 0.85]]),
        jnp.array([np.diag([4e-4, 4e-4, 9e-4]), np.diag([4e-4, 4e-4, 9e-4])]),
    )
    sc = gg.Scene(
        target=target, obstacles=obs, obstacle_mask=jnp.array([True, False]), table_z=0.75
    )
    pts = jnp.array(
        [
            [0.035, 0.0, 0.85],  # 1.5 cm from the target's circle, 2.5 from the obstacle's
            [0.045, 0.0, 0.85],  # 2.5 and 1.5: the obstacle's
            [0.045, 0.0, 0.85 + 0.06 + 0.02 + 0.005],  # the same, above its top + 2 cm
            [0.0, 0.05, 0.85],  # 3 cm from the target's circle, 7.2 from the obstacle's
        ]
    )
    got = np.asarray(nearer_an_obstacle(pts, sc))
    np.testing.assert_array_equal(got, [False, True, False, False])


def test_a_fingertip_at_the_table_is_not_a_collision():
    """A contact counts as the table's when the tip's site is less than the phalanx radius plus
    ``table_margin`` above the believed table plane; ``ContactRules`` checks the margin."""
    radius, margin, table_z = 0.009, 0.008, 0.75
    z = table_z + radius + margin + np.array([-0.012, -0.001, 0.001, 0.05])
    pts = jnp.asarray(np.stack([np.zeros(4), np.zeros(4), z], axis=1), jnp.float32)
    got = np.asarray(on_table(pts, jnp.float32(table_z), jnp.float32(radius + margin)))
    np.testing.assert_array_equal(got, [True, True, False, False])
    with pytest.raises(ValueError, match="table_margin"):
        ContactRules(table_margin=float("nan"))


def test_the_transit_floor_counts_only_the_obstacles_near_the_way():
    """``sim.episode.transit.transit_floor``: the clearance above the 2-sigma top of the highest perceived
    obstacle whose 2-sigma footprint comes within 6 cm of the horizontal line from the palm to
    the goal; off the line, masked out or none: -inf. Reference: the numbers by hand."""
    pos, goal = jnp.array([0.0, -0.3, 0.9]), jnp.array([0.0, 0.0, 1.0])  # along +y at x = 0
    # std 2 cm horizontally (footprint radius 4 cm), 5 cm vertically (2-sigma top: +10 cm)
    cov = np.diag([0.02**2, 0.02**2, 0.05**2])
    mean = np.array(
        [
            [0.09, -0.15, 0.80],  # 9 cm beside the line: footprint 4 + 6 cm reaches it
            [0.11, -0.15, 0.90],  # 11 cm beside: not on the way, although higher
            [0.00, -0.10, 0.95],  # on the line but masked out (no obstacle)
            [0.00, 0.05, 0.99],  # beyond the goal, 5 cm: the segment ends there, 5 < 10
        ]
    )
    mask = np.array([True, True, False, False])

    def floor(mask, clearance=0.03):
        sc = gg.Scene(
            target=gg.Gaussian(jnp.zeros(3), jnp.eye(3) * 1e-4),
            obstacles=gg.Gaussian(jnp.asarray(mean), jnp.asarray(np.stack([cov] * 4))),
            obstacle_mask=jnp.asarray(mask),
            table_z=jnp.float32(0.75),
        )
        return float(transit_floor(pos, goal, sc, jnp.float32(clearance)))

    assert floor(mask) == pytest.approx(0.80 + 0.10 + 0.03, abs=1e-6)
    assert floor(np.array([False, True, False, True])) == pytest.approx(0.99 + 0.13, abs=1e-6)
    assert floor(np.array([False, True, False, False])) == -np.inf
    # the hand's floor: a finger site 12 cm beside the palm (+x) has the obstacle 11 cm beside the
    # palm's line 1 cm from its own; one 12 cm to the other side adds nothing
    sc = gg.Scene(
        target=gg.Gaussian(jnp.zeros(3), jnp.eye(3) * 1e-4),
        obstacles=gg.Gaussian(jnp.asarray(mean), jnp.asarray(np.stack([cov] * 4))),
        obstacle_mask=jnp.asarray(np.array([False, True, False, False])),
        table_z=jnp.float32(0.75),
    )
    side = jnp.array([[0.12, 0.0, 0.0]])
    c = jnp.float32(0.03)
    assert float(hand_floor(pos, pos[None] + side, goal, sc, c)) == pytest.approx(1.03, abs=1e-6)
    assert float(hand_floor(pos, pos[None] - side, goal, sc, c)) == -np.inf
    with pytest.raises(ValueError, match="TransitParams.clearance must be a finite number"):
        TransitParams(clearance=float("nan"))


def test_the_first_round_keeps_its_own_failure_reason():
    """``TrialResults.first_round_failure``: what went wrong in each trial's first round (the
    final ``failure_reasons`` are the last round's). Reasons against hand-made outcomes, then a
    2-round run whose fingers close with no torque (no trial can succeed): every first
    round says why it failed, each trial took both rounds, and the JSON and totals carry it;
    ``on_round`` is shown each round (``sim.RoundView``)."""
    from sim.results import FAILURE_REASONS, failure_reasons_of

    up = [1.0, 0.0, 0.0, 0.0]
    tipped = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # 90 degrees about x
    q = np.array([[0, 0, 0, *up], [0, 0, 0, *up], [0, 0, 0, *tipped], [0, 0, 0, *up]])
    got = failure_reasons_of(
        success=[True, False, False, False],
        finite=[True, True, True, True],
        reached=[True, False, True, True],
        unreachable=[False, True, False, False],
        perceived=[True, True, True, True],
        held_up=[False, False, False, True],
        object_qpos=q,
    )
    assert got == ["", "no reachable grasp", "knocked over", "dropped"]
    views = []
    res = sim.run_trials(
        "Soda can",
        2,
        seed=0,
        batch_size=BATCH,
        config=_config(
            WorldOptions(perception="exact"), rounds=2, params=P.replace(**{"grip.torque": 0.0})
        ),
        on_round=views.append,
    )
    # on_round saw each round of the batch: the worlds, which ran, their outcome
    assert [v.round for v in views] == [0, 1]
    for v in views:
        np.testing.assert_array_equal(v.trial, [0, 1, -1, -1])  # two trials, two padding
        assert [s.name for s in v.specs] == ["Soda can"] * BATCH and v.ran.all()
        assert v.perceived is None and v.camera is None  # exact perception: no camera
    # the second round starts where the first left the object, and the attempts add up
    np.testing.assert_allclose(
        np.asarray(views[1].worlds.object_qpos), np.asarray(views[0].outcome.object_qpos), atol=1e-6
    )
    np.testing.assert_array_equal(
        res.attempts, (np.asarray(views[0].outcome.attempts) + views[1].outcome.attempts)[:2]
    )
    with pytest.raises(TypeError, match="on_round"):
        sim.run_trials("Soda can", 1, seed=0, on_round="print")
    assert res.first_round_failure is not None and len(res.first_round_failure) == 2
    assert all(r in FAILURE_REASONS for r in res.first_round_failure), res.first_round_failure
    assert not np.any(res.success) and np.all(res.rounds == 2)
    tot = res.totals()
    assert sum(tot["first_round_failures"].values()) == 2
    assert [t["first_round_failure"] for t in res.to_dict()["trials"]] == res.first_round_failure
    # each round's execution time on its own, adding up to the whole
    t = res.timings
    assert t["execution_round_1"] > 0 and t["execution_round_2"] > 0
    assert t["execution_round_1"] + t["execution_round_2"] == pytest.approx(t["execution"])


_NO_GRIP_TWO_ROUNDS = _config(rounds=2, params=P.replace(**{"grip.torque": 0.0}))


def test_the_last_round_tells_whether_its_target_was_perceived(monkeypatch):
    """``TrialResults.failure_reasons`` are the last round's, so 'not perceived' is whether the
    last round's frame showed the target (``last_perceived``), not the first's
    (``perceived``, which ``totals()['not_perceived']`` counts). The camera is a stand-in that
    finds trial 0's target only in round 1 and trial 1's only in round 2; the fingers close with
    no torque, so both fail both rounds."""
    import sim.rounds as rounds

    rounds_found = iter([[True, False, True, True], [False, True, True, True]])

    def camera(model, worlds, key, rng, opts, devices=None):
        return worlds.scene, jnp.asarray(next(rounds_found)), None

    monkeypatch.setattr(rounds, "perceive_worlds", camera)
    res = sim.run_trials("Soda can", 2, seed=0, batch_size=BATCH, config=_NO_GRIP_TWO_ROUNDS)
    np.testing.assert_array_equal(res.perceived, [True, False])
    np.testing.assert_array_equal(res.last_perceived, [False, True])
    reasons = res.failure_reasons()
    assert reasons[0] == "not perceived" and reasons[1] not in ("", "not perceived"), reasons
    assert res.first_round_failure[1] == "not perceived"  # the first round's own
    assert res.first_round_failure[0] != "not perceived", res.first_round_failure
    assert res.totals()["not_perceived"] == 1


def test_a_target_taken_from_another_objects_cluster_fails_as_the_wrong_object(monkeypatch):
    """A camera stand-in that finds both trials' targets, but trial 0's chosen cluster holds none
    of the target's pixels (``extra['wrong_object']``) in both rounds: trial 0 fails as
    'wrong object' (its first round too), trial 1 (the fingers close with no torque) as
    something else; ``TrialResults.wrong_object`` says which."""
    import sim.rounds as rounds

    def camera(model, worlds, key, rng, opts, devices=None):
        found = jnp.ones(BATCH, bool)
        return worlds.scene, found, dict(wrong_object=jnp.asarray([True, False, False, False]))

    monkeypatch.setattr(rounds, "perceive_worlds", camera)
    res = sim.run_trials("Soda can", 2, seed=0, batch_size=BATCH, config=_NO_GRIP_TWO_ROUNDS)
    np.testing.assert_array_equal(res.wrong_object, [True, False])
    reasons = res.failure_reasons()
    assert reasons[0] == "wrong object" and reasons[1] not in ("", "wrong object"), reasons
    assert res.first_round_failure[0] == "wrong object", res.first_round_failure
    assert res.totals()["failures"].get("wrong object") == 1


def test_a_new_round_starts_where_the_object_ended():
    """rounds > 1: the next round's world holds the object at the last round's final pose, and
    exact perception is told the Gaussian of the object at that pose (sample_worlds' own
    covariance for a yaw-only pose is the reference)."""
    from sim.rounds import next_round_worlds

    specs = resolve_objects(["Iced Tea box", "Mug"])
    ex = executor_for(specs[0], CFG)
    opts = WorldOptions(perception="exact")
    w = sample_worlds(ex.model, specs, np.array([0, 1]), np.random.default_rng(1), opts)
    q = np.asarray(w.object_qpos).copy()
    q[0, :2] += [0.03, -0.02]  # moved and turned about the vertical by 0.4 rad
    yaw0 = 2 * np.arctan2(q[0, 6], q[0, 3])
    q[0, 3:] = [np.cos((yaw0 + 0.4) / 2), 0, 0, np.sin((yaw0 + 0.4) / 2)]
    nxt = next_round_worlds(w, q, specs, opts)
    np.testing.assert_allclose(np.asarray(nxt.object_qpos), q, atol=1e-6)
    np.testing.assert_allclose(np.asarray(nxt.scene.target.mean[0]), q[0, :3], atol=1e-6)
    ref = specs[0].covariance(yaw0 + 0.4)
    np.testing.assert_allclose(np.asarray(nxt.scene.target.cov[0]), ref, atol=1e-7)
    # the mug did not move: its Gaussian is the first round's
    np.testing.assert_allclose(
        np.asarray(nxt.scene.target.cov[1]), np.asarray(w.scene.target.cov[1]), atol=1e-7
    )
    np.testing.assert_array_equal(np.asarray(nxt.mocap_pos), np.asarray(w.mocap_pos))
    with pytest.raises(ValueError, match="rounds"):
        sim.TrialConfig(world=WorldOptions(perception="front_view"), rounds=2)
    with pytest.raises(ValueError, match="rounds"):
        sim.TrialConfig(rounds=0)


def test_a_candidate_whose_way_in_passes_an_obstacle_is_blocked():
    """``gaussgrasp.plan.way_in_clear`` against a numpy reference: each candidate's hand points moved
    back 3-12 cm along its approach axis, their Mahalanobis distances to the real obstacles. A
    top-down candidate whose way in passes through an obstacle above it is blocked, a side one
    beside it is clear, a padded slot (even a degenerate one) blocks nothing, and 0 is off."""
    import types

    rng = np.random.default_rng(0)
    pts = rng.normal(0.0, 0.02, (10, 3))
    down = np.diag([1.0, -1.0, -1.0])  # approach axis -z: the way in comes from above
    side = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # z = (1, 0, 0)
    seeds = types.SimpleNamespace(
        rotation=jnp.asarray(np.stack([down, side]), jnp.float32),
        finger_points=jnp.asarray(np.stack([pts, pts]), jnp.float32),
    )
    means = np.array([[0.0, 0.0, 0.10], [-0.08, 0.0, 0.0], [0.0, 0.0, 0.0]])
    covs = np.stack([np.diag([0.02**2] * 3)] * 2 + [np.zeros((3, 3))])
    mask = np.array([True, False, False])  # the second would block the side one
    scene = gg.Scene(
        target=gg.Gaussian(jnp.zeros(3), jnp.eye(3) * 1e-3),
        obstacles=gg.Gaussian(jnp.asarray(means, jnp.float32), jnp.asarray(covs, jnp.float32)),
        obstacle_mask=jnp.asarray(mask),
        table_z=jnp.float32(-0.1),
    )

    def reference(clearance):
        out = []
        for R, P in zip((down, side), (pts, pts), strict=True):
            d = [
                np.sqrt((q - means[k]) @ np.linalg.solve(covs[k], q - means[k]))
                for s in (0.03, 0.06, 0.09, 0.12)
                for q in P - s * R[:, 2]
                for k in np.flatnonzero(mask)
            ]
            out.append(min(d) >= clearance)
        return out

    for c in (2.0, 0.5, 0.0):
        got = np.asarray(way_in_clear(seeds, scene, jnp.float32(c)))
        assert got.tolist() == reference(c), (c, got)
    assert np.asarray(way_in_clear(seeds, scene, jnp.float32(2.0))).tolist() == [
        False,
        True,
    ]
    mask[1] = True  # now the obstacle beside blocks the side candidate's way in too
    scene = dataclasses.replace(scene, obstacle_mask=jnp.asarray(mask))
    assert not np.any(np.asarray(way_in_clear(seeds, scene, jnp.float32(2.0))))
