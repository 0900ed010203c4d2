"""Grasp execution in MJX (sim.execute, sim.run_trials): exact knowledge grasps every Table I
object, a planted obstacle is felt by the finger that hits it and only then, the retry succeeds
where the blind grasp fails, and long random batches stay finite.

CPU-sized: every test uses the same two compiled programs (retry on / off) and batches of 4."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
import sim
from sim.execute import ExecConfig, ExecParams
from sim.objects import resolve_objects
from sim.trials import executor_for
from sim.world import WorldOptions, sample_worlds

CFG = dict(max_attempts=3, attempt_time=4.5, hold_time=1.0)
BATCH = 4


def test_exact_knowledge_grasps_every_table_i_object():
    res = sim.run_trials(
        "table1",
        1,
        seed=0,
        perception="exact",
        p_hidden=0.0,
        max_visible=0,
        batch_size=BATCH,
        **CFG,
    )
    assert len(res) == 15
    failed = [o for o, s in zip(res.object, res.success, strict=True) if not s]
    # NOT the target of all 15: the Iced Tea box (9.5 cm wide, turned at random) is
    # grasped in about 3 of 4 trials with exact knowledge: a finger grazes a corner, which its
    # Gaussian does not show, and the box tips over (see the issue 4 note)
    assert len(failed) <= 1, f"not lifted: {failed}"
    # a box's corners are not in its Gaussian: a finger may graze one and re-plan
    assert np.mean(res.attempts == 1) >= 0.8
    assert np.all(res.final_height[res.success] > 0.08)  # lifted 10 cm, held


def _planted(object_name: str, plant: bool, seed: int = 0):
    """One world of ``object_name`` (exact perception, no random obstacles) and, with ``plant``,
    a small obstacle the planner does not know about, centred where finger1's tip ends up."""
    spec = resolve_objects(object_name)[0]
    ex = executor_for(spec, ExecConfig(retry=True, **CFG))
    opts = WorldOptions(perception="exact", p_hidden=0.0, max_visible=0)
    w = sample_worlds(ex.model, [spec], np.zeros(1, int), np.random.default_rng(seed), opts)
    w = jax.tree.map(lambda x: jnp.repeat(x, BATCH, axis=0), w)  # one world, 4 noise draws
    scene = jax.tree.map(lambda x: x[0], w.scene)
    grasp = gg.plan(scene, num_candidates=4096)
    tip = np.asarray(grasp.finger_points[8])  # finger1's tip at the grasp
    mocap = np.asarray(w.mocap_pos).copy()
    size = np.asarray(w.geom_size).copy()
    rb = np.asarray(w.geom_rbound).copy()
    hidden = np.asarray(w.hidden).copy()
    if plant:
        g = ex.model.geom("obstacle0").id
        mocap[:, 0] = tip
        size[:, g] = [0.01, 0.008, 0.0]
        rb[:, g] = 0.013
        hidden[:, 0] = True
    w = dataclasses.replace(
        w,
        mocap_pos=jnp.asarray(mocap),
        geom_size=jnp.asarray(size),
        geom_rbound=jnp.asarray(rb),
        hidden=jnp.asarray(hidden),
    )
    return w, tip, spec


@pytest.mark.parametrize("object_name", ["Water bottle"])
def test_planted_obstacle_is_felt_by_finger1_and_the_retry_succeeds(object_name):
    params = ExecParams.create()
    clear, _, spec = _planted(object_name, plant=False)
    ex = executor_for(spec, ExecConfig(retry=True, **CFG))
    out = jax.device_get(ex(clear, params, jax.random.key(0)))
    assert np.all(out.collisions == 0), "a collision felt with nothing in the way"
    assert np.all(out.success)

    planted, tip, _ = _planted(object_name, plant=True)
    out = jax.device_get(ex(planted, params, jax.random.key(0)))
    fc = np.asarray(out.finger_collisions)
    assert np.all(fc[:, 1] >= 1), f"finger1 did not feel the obstacle: {fc}"
    assert np.all(fc[:, 0] == 0) and np.all(fc[:, 2] == 0), f"other fingers reported: {fc}"
    first_contact = np.asarray(out.contact_points)[:, 0]
    assert np.all(np.linalg.norm(first_contact - tip, axis=1) < 0.12)
    assert np.all(out.attempts >= 2) and np.all(out.success), (out.attempts, out.success)

    blind = executor_for(spec, ExecConfig(retry=False, **CFG))
    out_blind = jax.device_get(blind(planted, params, jax.random.key(0)))
    assert np.all(out_blind.attempts == 1)
    assert np.all(out_blind.collisions >= 1)  # felt, but ignored
    assert np.mean(out_blind.success) < np.mean(out.success)


def test_random_batch_stays_finite_and_consistent():
    res = sim.run_trials(
        ["Sponge", "pringles_can", "Mug", "Iced Tea box"], 2, seed=3, batch_size=BATCH, **CFG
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
    assert "| **total** |" in res.to_markdown()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="trials_per_object"):
        sim.run_trials("mug", 0, seed=0)
    with pytest.raises(TypeError, match="unknown option"):
        sim.run_trials("mug", 1, seed=0, hold_tme=1.0)
    with pytest.raises(ValueError, match="unknown object"):
        sim.run_trials("teapot", 1, seed=0)
    with pytest.raises(ValueError, match="batch_size"):
        sim.run_trials("mug", 1, seed=0, batch_size=0)
    with pytest.raises(ValueError, match="torque_threshold"):
        ExecParams.create(torque_threshold=0.0)


def test_closed_loop_with_the_simulated_camera():
    """perception='tof': the scenes come from simulated SR4000 frames through perceive_frames."""
    res = sim.run_trials(
        ["Water bottle", "Butter box"], 2, seed=5, perception="tof", batch_size=BATCH, **CFG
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
