"""The parallel-jaw gripper in an MJX episode (issue 38): it lifts what fits between its jaws, not
what does not, and the jaw that meets a planted neighbour is the one that feels it.

CPU-sized: one compiled program (the paper's objects' part slots and one neighbour slot, the
parallel jaw on the arm), one world per check."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sim  # noqa: F401  (registers sim.collide and sim.newton)
from sim.clutter import disturbance
from sim.config import executor_for
from sim.episode import EpisodeConfig, EpisodeParams
from sim.objects import resolve_objects
from sim.world import WorldOptions, sample_worlds

CFG = EpisodeConfig(max_attempts=2, attempt_time=4.5, hold_time=1.0, gripper="parallel")
# the paper's rule (every felt contact is an obstacle): the default rule takes a contact within
# 8 cm of the target's footprint for the target's, and the planted neighbour stands closer
PAPER_RULE = EpisodeParams().replace(**{"contact.expected_contacts": False})
OPTS = WorldOptions(clutter="dense", num_visible=(0, 0), p_hidden=1.0, perception="exact")
NAMES = ["Can of Peas", "Nivea Shower gel", "Iced Tea"]


@pytest.fixture(scope="module")
def jaw():
    specs = resolve_objects(NAMES)
    ex = executor_for(specs, CFG, "auto", *OPTS.model_counts())
    # the can (the bottle hidden behind it) and the Iced Tea carton (10 x 10 cm across, wider
    # than the jaws' 8 cm opening)
    w = sample_worlds(ex.model, specs, np.array([0, 2]), np.random.default_rng(0), OPTS)
    return ex, w


def test_the_jaws_lift_what_fits_between_them_and_not_what_does_not(jaw):
    ex, w = jaw
    out = jax.device_get(ex(w, PAPER_RULE, jax.random.key(0)))
    assert ex.rig.gripper.kind == "parallel" and ex.rig.num_fingers == 2
    assert np.asarray(out.finger_collisions).shape == (2, 2)
    # the can (6.6 cm across): lifted at the first attempt, nothing felt, nothing touched
    assert bool(out.success[0]) and int(out.attempts[0]) == 1, (out.success, out.attempts)
    assert int(out.collisions[0]) == 0 and int(out.obstacle_contact_steps[0]) == 0
    q = np.asarray(out.object_qpos)[0]  # the object's pose at the end: held up
    assert q[2] > float(w.object_qpos[0, 2]) + 0.05
    # the carton: the jaws close on nothing that they can hold (not lifted)
    assert not bool(out.success[1])
    assert float(np.asarray(out.object_qpos)[1, 2]) < float(w.object_qpos[1, 2]) + 0.02


def test_the_jaw_that_meets_a_planted_neighbour_feels_it(jaw):
    """The bottle planted 1 cm beyond one jaw's tip at the grasp pose, away from the can, while
    the planner believes it behind the can: that jaw reports the collision, the other does
    not, and the blind grasp, pressing on, pushes the bottle away (over 2 cm)."""
    ex, w = jaw
    w = jax.tree.map(lambda x: x[:1], w)
    key = jax.random.key(0)
    clear = jax.device_get(ex(w, PAPER_RULE.replace(retry=False), key))
    pos, R = np.asarray(clear.grasp_position)[0, 0], np.asarray(clear.grasp_rotation)[0, 0]
    centre = np.asarray(w.object_qpos)[0, :3]
    for point, jaw_index in ((7, 0), (8, 1)):  # the left jaw's tip (P7), the right's (P8)
        tip = pos + R @ np.asarray(ex.rig.hand.points[point])
        away = (tip[:2] - centre[:2]) / np.linalg.norm(tip[:2] - centre[:2])
        q = np.asarray(w.neighbour_qpos).copy()
        q[:, 0, :2] = tip[:2] + 0.01 * away
        turn = np.arctan2(away[1], away[0]) + 0.5 * np.pi  # its broad face to the jaw
        q[:, 0, 3:] = [np.cos(turn / 2), 0.0, 0.0, np.sin(turn / 2)]
        planted = dataclasses.replace(w, neighbour_qpos=jnp.asarray(q))
        blind = jax.device_get(ex(planted, PAPER_RULE.replace(retry=False), key))
        fc = np.asarray(blind.finger_collisions)[0]
        assert fc[jaw_index] >= 1 and fc[1 - jaw_index] == 0, (point, fc)
        # ... where the simulation had it touch the bottle (MuJoCo's contact forces)
        peak = float(np.asarray(blind.neighbour_peak_force)[0, 0])
        moved = disturbance(q, np.asarray(blind.neighbour_qpos), np.ones((1, 1), bool))
        assert peak > 1.0 and bool(moved["moved"][0, 0]), (peak, moved["displacement"])


def test_a_grasp_given_by_another_planner_is_the_one_executed(jaw):
    """``Worlds.given_grasp`` (another planner's grasp, e.g. VGN's): the first attempt executes
    it, not the planner's. The can's planned grasp moved 1 cm back along its approach (the
    palm farther out, the 5 cm jaws still round the can) is executed as given and lifts the can;
    the same grasp 3 m away is unreachable, and nothing is lifted."""
    ex, w = jaw
    key = jax.random.key(0)
    one = jax.tree.map(lambda x: x[:1], w)
    planned = jax.device_get(ex(one, PAPER_RULE.replace(retry=False), key))
    pos, R = np.asarray(planned.grasp_position)[0, 0], np.asarray(planned.grasp_rotation)[0, 0]
    back = pos - 0.01 * R[:, 2]
    two = jax.tree.map(lambda x: jnp.concatenate([x[:1], x[:1]]), w)
    given = (
        jnp.asarray(np.stack([back, back + np.array([3.0, 0.0, 0.0])]), jnp.float32),
        jnp.asarray(np.stack([R, R]), jnp.float32),
    )
    out = jax.device_get(
        ex(dataclasses.replace(two, given_grasp=given), PAPER_RULE.replace(retry=False), key)
    )
    np.testing.assert_allclose(np.asarray(out.grasp_position)[0, 0], back, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.grasp_rotation)[0, 0], R, atol=1e-6)
    assert bool(out.success[0]) and int(out.attempts[0]) == 1, (out.success, out.attempts)
    assert bool(out.unreachable[1]) and not bool(out.success[1])
