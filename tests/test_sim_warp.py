"""MJX's Warp backend (``impl='warp'``, MuJoCo Warp) on the arm-hand model against MuJoCo C:
the stand-ins among fixed obstacles, each world with its own model fields (as the episode
program sets them), vmapped: ``bench_sim --warp``'s rollout and controls. Needs ``pip install -e .[warp]``; skipped without warp-lang."""

import copy

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

pytest.importorskip("warp", reason="warp-lang is not installed (pip install -e .[warp])")

from benchmarks.bench_sim import _controls, warp_rollout  # noqa: E402
from sim._mjx import mjx  # noqa: E402
from sim.config import object_slots  # noqa: E402
from sim.episode import EpisodeConfig  # noqa: E402
from sim.episode.rig import Rig  # noqa: E402
from sim.models import arm_hand_model  # noqa: E402
from sim.objects import resolve_objects  # noqa: E402
from sim.world import WorldOptions, apply_to_model, sample_worlds, set_world_qpos  # noqa: E402

STEPS = 120
N = 3


def test_warp_steps_the_worlds_as_mujoco_c_does():
    """0.5 s under constant joint targets (the home pose plus up to 0.3 rad, fingers half
    closed): every joint of every world within 1e-4 of MuJoCo C's (float32 against float64;
    the JAX backend meets the same in tests/test_sim_models.py)."""
    specs = resolve_objects("stand-ins")
    model = arm_hand_model(object_slots=object_slots(specs), num_obstacles=3)
    worlds = sample_worlds(model, specs, np.arange(N), np.random.default_rng(0), WorldOptions())
    rig = Rig.from_model(model, EpisodeConfig())
    q_home = rig.q_home
    ctrl = _controls(model, q_home, N, np.random.default_rng(1))
    want = []
    for w in range(N):
        m = apply_to_model(copy.deepcopy(model), worlds, w)
        d = mujoco.MjData(m)
        d.qpos[:7] = q_home
        set_world_qpos(m, d, worlds, w)
        d.ctrl[:] = ctrl[w]
        for _ in range(STEPS):
            mujoco.mj_step(m, d)
        want.append(d.qpos.copy())

    rollout = warp_rollout(model, mjx.put_model(model, impl="warp"), rig, N, STEPS)
    got = np.asarray(rollout(worlds, jnp.asarray(ctrl)))
    want = np.stack(want)
    assert np.abs(want[:, :7] - q_home).max() > 0.05  # the arm moved
    np.testing.assert_allclose(got, want, atol=1e-4)
