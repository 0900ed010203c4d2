"""Sec. VII's other scenes (sim.tasks): the transport task's worlds and execution, checked
against MuJoCo C's contacts and the geometry of the way (clearing a cluttered table:
tests/test_sim_removal.py)."""

import dataclasses

import jax
import mujoco
import numpy as np
import pytest

import gaussgrasp as gg
import sim
from sim.config import executor_for
from sim.episode import EpisodeConfig, EpisodeParams, Phase, TransportParams
from sim.models import arm_hand_model
from sim.objects import resolve_objects
from sim.tasks import (
    DROP_POSITION,
    transport_config,
    transport_worlds,
)
from sim.world import (
    TABLE_Z,
    WorldOptions,
    apply_to_model,
    obstacle_geoms,
    park_obstacle,
    place_obstacle,
)


def test_object_hits_obstacles_only_in_the_transport_model():
    """MuJoCo C: an obstacle overlapping the object makes a contact with the transport model's
    solid capsule, none with the grasp model; obstacles never touch the table."""
    for hits in (False, True):
        m = arm_hand_model(object_hits_obstacles=hits)
        d = mujoco.MjData(m)
        q = m.jnt_qposadr[m.joint("object").id]
        d.qpos[q : q + 3] = [0.0, 0.0, TABLE_Z + 0.1]
        m.geom_size[m.geom("object_box").id] = [0.03, 0.03, 0.1]
        d.mocap_pos[0] = [0.05, 0.0, TABLE_Z + 0.1]  # 2 cm into the box
        m.geom_size[m.geom("obstacle0").id] = [0.03, 0.1, 0]
        if hits:
            s = m.geom("obstacle0_solid").id
            m.geom_size[s] = [0.03, 0.07, 0]
            m.geom_rbound[s] = 0.1
            m.geom_aabb[s] = [0, 0, 0, 0.03, 0.03, 0.1]
        mujoco.mj_forward(m, d)
        names = {
            frozenset((m.geom(int(c.geom1)).name, m.geom(int(c.geom2)).name))
            for c in d.contact[: d.ncon]
        }
        touching = any(
            "object_box" in n and any(x.startswith("obstacle0") for x in n) for n in names
        )
        assert touching == hits
        assert not any("table" in n and any(x.startswith("obstacle") for x in n) for n in names)


def test_transport_worlds_put_the_obstacles_on_the_way():
    specs = resolve_objects(["Soda can", "Milk carton", "Sponge"])
    m = arm_hand_model(object_hits_obstacles=True)
    opts = WorldOptions(perception="exact")
    w = transport_worlds(m, specs, np.arange(3).repeat(10), np.random.default_rng(0), opts)
    drop = np.asarray(DROP_POSITION[:2])
    counts = []
    for i in range(30):
        start = np.asarray(w.object_qpos[i, :2])
        way = drop - start
        mask = np.asarray(w.scene.obstacle_mask[i])
        counts.append(mask.sum())
        for c in np.asarray(w.scene.obstacles.mean[i])[mask]:
            u = np.dot(c[:2] - start, way) / np.dot(way, way)
            off = c[:2] - start
            side = abs(way[0] * off[1] - way[1] * off[0]) / np.linalg.norm(way)
            assert 0.35 - 1e-6 <= u <= 0.7 + 1e-6 and side <= 0.03 + 1e-6
        # the obstacles the planner is told are the ones the simulation holds
        on_table = np.asarray(w.mocap_pos[i])[:, 0] < 4.0
        np.testing.assert_allclose(
            np.sort(np.asarray(w.mocap_pos[i])[on_table, 0]),
            np.sort(np.asarray(w.scene.obstacles.mean[i])[mask, 0]),
            atol=1e-6,
        )
    assert set(counts) <= {0, 1, 2} and 2 in counts and np.mean(np.array(counts) > 0) >= 0.9
    with pytest.raises(ValueError, match="perception"):
        transport_worlds(m, specs, np.arange(3), np.random.default_rng(0), WorldOptions())


def test_transport_places_the_object_and_its_contacts_match_mujoco_c():
    """Two worlds: a free way (the Soda can is put down standing within the tolerance of the
    place: checked from its final pose) and one with a 20 cm obstacle halfway that the planner
    believes 6 cm tall (no higher carry, no carry repellers: the carried can runs into it). MJX's per-step
    obstacle contact flag agrees with MuJoCo C's contacts on the recorded states."""
    spec = resolve_objects(["Soda can"])
    cfg = EpisodeConfig(max_attempts=1, hold_time=0.5, transport_time=4.0, record=True)
    ex = executor_for(spec[0], cfg)
    rng = np.random.default_rng(3)
    opts = WorldOptions(perception="exact")
    w = transport_worlds(ex.model, spec, np.zeros(2, int), rng, opts, num_in_way=(1, 1))
    # world 0: no obstacle at all; world 1: a 20 cm tall one straight on the way, halfway
    mocap, size, rbound = np.array(w.mocap_pos), np.array(w.geom_size), np.array(w.geom_rbound)
    gid = obstacle_geoms(ex.model, 0)
    park_obstacle(mocap[0], size[0], rbound[0], gid, 0)
    start = np.asarray(w.object_qpos[1, :2])
    xy = start + 0.5 * (np.asarray(DROP_POSITION[:2]) - start)
    place_obstacle(mocap[1], size[1], rbound[1], gid, 0, xy, 0.03, 0.20)
    # the planner believes world 1's obstacle 6 cm tall (its transit's repellers keep the hand
    # off it: the way from the arm's home to the can passes the same spot) and carries at the
    # lift's height, without the carry's repellers: the carried can runs into the true 20 cm
    mask = np.zeros(np.shape(w.scene.obstacle_mask), bool)
    mask[1, 0] = True
    o_mean, o_cov = np.array(w.scene.obstacles.mean), np.array(w.scene.obstacles.cov)
    o_mean[1, 0] = [xy[0], xy[1], TABLE_Z + 0.03]
    o_cov[1, 0] = np.diag([0.03**2, 0.03**2, 0.01**2])
    believed = gg.Gaussian(jax.numpy.asarray(o_mean), jax.numpy.asarray(o_cov))
    scene = dataclasses.replace(w.scene, obstacle_mask=jax.numpy.asarray(mask), obstacles=believed)
    f32 = lambda a: jax.numpy.asarray(a, jax.numpy.float32)  # noqa: E731
    w = dataclasses.replace(
        w, mocap_pos=f32(mocap), geom_size=f32(size), geom_rbound=f32(rbound), scene=scene
    )
    params = EpisodeParams(transport=TransportParams(drop_position=DROP_POSITION, repel_gain=0.0))
    out = jax.device_get(ex(w, params, jax.random.key(0)))
    # world 0 must grasp and place; world 1 must reach its grasp and carry into the obstacle
    # (its lift is not asserted: once, in a full CI-like run with MuJoCo 4.1 on an AMD EPYC, its
    # can slipped while the same test alone lifted it, so it sits on a contact's knife edge)
    assert bool(out.success[0]) and bool(out.reached[1]) and int(out.attempts[1]) == 1
    q = np.asarray(out.object_qpos)
    # world 0: placed, by the definition (near, upright, down), recomputed from the final pose
    near = np.linalg.norm(q[0, :2] - np.asarray(DROP_POSITION[:2])) < 0.05
    upright = 1 - 2 * (q[0, 4] ** 2 + q[0, 5] ** 2) > np.cos(np.radians(20))
    standing = abs(q[0, 2] - (TABLE_Z + spec[0].height / 2)) < 0.01
    assert near and upright and standing and bool(out.placed[0])
    assert int(out.transport_contact_steps[0]) == 0
    assert int(out.transport_contact_steps[1]) > 0
    # MuJoCo C on the recorded states of world 1's carry and release
    touch = np.asarray(out.traces["obstacle_contact"][1])
    phase = np.asarray(out.traces["phase"][1])
    qpos = np.asarray(out.traces["qpos"][1])
    first = int(np.argmax(phase >= Phase.CARRY))
    assert touch.shape[0] == len(phase) - first
    # the steps shown after the attempts' end only repeat their last state, and are marked
    n_att = int(np.prod(ex.rig.slots()))
    for k in range(2):
        paused = np.flatnonzero(np.asarray(out.traces["paused"][k]))
        q_k = np.asarray(out.traces["qpos"][k])
        # what is left is every step the world ran (its own count)
        assert len(q_k) - paused.size == int(out.steps[k])
        if paused.size:  # one run up to the attempts' end, repeating the step before it
            assert np.array_equal(paused, np.arange(paused[0], n_att))
            assert np.array_equal(
                q_k[paused], np.broadcast_to(q_k[paused[0] - 1], q_k[paused].shape)
            )
            assert not np.array_equal(q_k[n_att], q_k[paused[0] - 1])  # the pinch moves on
    model = apply_to_model(ex.model, w, 1)
    d = mujoco.MjData(model)
    d.mocap_pos[:] = mocap[1]
    obstacle = {model.geom(f"obstacle{k}").id for k in range(3)}
    obstacle |= {model.geom(f"obstacle{k}_solid").id for k in range(3)}
    obj = model.body("object").id
    c_touch = []
    for s in range(0, len(touch), 4):
        d.qpos[:] = qpos[first + s]
        mujoco.mj_forward(model, d)
        hit = False
        for c in d.contact[: d.ncon]:
            g = (int(c.geom1), int(c.geom2))
            carried = [model.geom_contype[x] == 2 or model.geom_bodyid[x] == obj for x in g]
            if c.dist < 0 and (
                (g[0] in obstacle and carried[1]) or (g[1] in obstacle and carried[0])
            ):
                hit = True
        c_touch.append(hit)
    agree = np.mean(np.asarray(c_touch) == touch[::4])
    assert np.sum(c_touch) > 0 and agree > 0.95, (np.sum(c_touch), touch.sum(), agree)


def test_transport_task_options_are_checked():
    with pytest.raises(ValueError, match="task"):
        sim.TrialConfig(task="juggle")
    with pytest.raises(ValueError, match="transport_time"):
        sim.TrialConfig(task="transport")
    with pytest.raises(ValueError, match="drop_position"):
        TransportParams(drop_position=(0.0, float("nan"), 0.75))
    # the transport's config: 5 s of carrying to the task's place
    cfg = transport_config(rounds=2)
    assert cfg.task == "transport" and cfg.episode.transport_time == 5.0 and cfg.rounds == 2
    assert cfg.params.transport.drop_position == tuple(DROP_POSITION)
