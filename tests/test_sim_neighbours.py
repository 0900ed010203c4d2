"""A free neighbour in an MJX episode (issue 36): planted in finger1's way where the planner
does not expect it, it is pushed over by the blind grasp and left standing in place by the
torque-sensed retry, which backs off when finger1 feels it.

CPU-sized: one compiled program (the target and one neighbour slot), two noise draws."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim  # noqa: F401  (registers sim.collide and sim.newton)
from sim.clutter import MOVED_M, disturbance
from sim.config import executor_for
from sim.episode import EpisodeConfig, EpisodeParams
from sim.objects import resolve_objects
from sim.world import WorldOptions, sample_worlds

CFG = EpisodeConfig(max_attempts=3, attempt_time=4.5, hold_time=1.0)
# the paper's rule (every felt contact is an obstacle): the default rule takes a contact within
# 8 cm of the target's footprint for the target's (ContactRules.target_margin), and this
# neighbour stands closer than that
PAPER_RULE = EpisodeParams().replace(**{"contact.expected_contacts": False})
# one neighbour slot: the hidden one (p_hidden 1), no visible ones
OPTS = WorldOptions(clutter="dense", num_visible=(0, 0), p_hidden=1.0, perception="exact")
DRAWS = 2


@pytest.fixture(scope="module")
def planted():
    """The Can of Peas and a Nivea Shower gel (a flat bottle 17 cm tall, 8 cm wide, 3 cm deep,
    280 g): first where ``sample_worlds`` put the bottle (behind the can; the exact scene tells
    the planner so), to find where finger1's tip ends up, then the bottle stood 1 cm beyond that
    tip, away from the can, its broad face to the tip, while the planner still believes it
    behind the can."""
    specs = resolve_objects(["Can of Peas", "Nivea Shower gel"])
    ex = executor_for(specs, CFG, "auto", *OPTS.model_counts())
    w = sample_worlds(ex.model, specs, np.zeros(1, int), np.random.default_rng(0), OPTS)
    assert int(w.neighbour_index[0, 0]) == 1  # the bottle
    w = jax.tree.map(lambda x: jnp.repeat(x, DRAWS, axis=0), w)
    key = jax.random.key(0)
    clear = jax.device_get(ex(w, PAPER_RULE.replace(retry=False), key))
    pos, R = np.asarray(clear.grasp_position)[0, 0], np.asarray(clear.grasp_rotation)[0, 0]
    tip = pos + R @ np.asarray(ex.rig.hand.points[8])  # finger1's tip at the grasp pose
    centre = np.asarray(w.object_qpos)[0, :3]
    away = (tip[:2] - centre[:2]) / np.linalg.norm(tip[:2] - centre[:2])
    q = np.asarray(w.neighbour_qpos).copy()
    q[:, 0, :2] = tip[:2] + 0.01 * away
    # upright, turned about the vertical so that its width (body x) lies across the push and its
    # 3 cm depth (body y) along it
    turn = np.arctan2(away[1], away[0]) + 0.5 * np.pi
    q[:, 0, 3:] = [np.cos(turn / 2), 0.0, 0.0, np.sin(turn / 2)]
    planted = dataclasses.replace(w, neighbour_qpos=jnp.asarray(q))
    run = lambda params: jax.device_get(ex(planted, params, key))  # noqa: E731
    return clear, q, run


def _moved(start, out):
    return disturbance(start, np.asarray(out.neighbour_qpos), np.ones((DRAWS, 1), bool))


def test_the_blind_push_topples_the_neighbour_and_the_retry_leaves_it_standing(planted):
    clear, start, run = planted
    # behind the can the bottle is out of the fingers' way
    assert np.all(clear.success) and np.all(clear.collisions == 0)

    blind = run(PAPER_RULE.replace(retry=False))
    d_blind = _moved(start, blind)
    # finger1 felt it, the blind hand pressed on and pushed the bottle over
    assert np.all(np.asarray(blind.finger_collisions)[:, 1] >= 1), blind.finger_collisions
    assert np.all(blind.attempts == 1)
    assert np.all(d_blind["toppled"][:, 0]), d_blind["tilt_deg"]
    assert np.all(d_blind["moved"][:, 0]), d_blind["displacement"]
    assert np.all(np.asarray(blind.neighbour_peak_force)[:, 0] > 1.0)
    # ... with a phalanx, during the attempts (TOUCHED_BY: phalanx, palm, grip)
    by = np.asarray(blind.obstacle_contact_steps_by)
    assert np.all(by[:, 0] > 0), by
    for out in (clear, blind):  # each touching step is the attempts' (a phalanx or the palm) or
        by, total = (
            np.asarray(out.obstacle_contact_steps_by),
            np.asarray(out.obstacle_contact_steps),
        )
        assert np.all(np.maximum(by[:, 0], by[:, 1]) + by[:, 2] <= total), (by, total)
        assert np.all(by[:, 0] + by[:, 1] + by[:, 2] >= total), (by, total)  # the grip's

    retry = run(PAPER_RULE)
    d_retry = _moved(start, retry)
    # the same touch felt, the hand backed off and re-planned: the bottle stays standing in place
    assert np.all(np.asarray(retry.finger_collisions)[:, 1] >= 1), retry.finger_collisions
    assert np.all(retry.attempts >= 2), retry.attempts
    assert not np.any(d_retry["moved"] | d_retry["toppled"]), d_retry["displacement"]
    assert np.all(d_retry["tilt_deg"][:, 0] < 10.0), d_retry["tilt_deg"]
    assert np.all(d_retry["displacement"] < d_blind["displacement"] - 0.01)
    assert np.all(d_retry["displacement"][:, 0] < MOVED_M)
    assert np.all(retry.success), retry.success
