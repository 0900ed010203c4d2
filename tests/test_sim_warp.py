"""MJX's Warp backend (``impl='warp'``, MuJoCo Warp) on the arm-hand model against MuJoCo C:
the stand-ins among fixed obstacles, each world with its own model fields (as the episode
program sets them), vmapped. Needs ``pip install -e .[warp]``; skipped without warp-lang."""

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

pytest.importorskip("warp", reason="warp-lang is not installed (pip install -e .[warp])")

from sim._mjx import mjx  # noqa: E402
from sim.config import object_slots  # noqa: E402
from sim.models import arm_hand_model  # noqa: E402
from sim.objects import resolve_objects  # noqa: E402
from sim.world import (  # noqa: E402
    MODEL_FIELDS,
    WorldOptions,
    apply_to_model,
    home_qpos,
    sample_worlds,
    set_world_qpos,
)

STEPS = 120
N = 3


def test_warp_steps_the_worlds_as_mujoco_c_does():
    """0.5 s under constant joint targets (the home pose plus up to 0.3 rad, fingers half
    closed): every joint of every world within 1e-4 of MuJoCo C's (float32 against float64;
    the JAX backend meets the same in tests/test_sim_models.py)."""
    specs = resolve_objects("stand-ins")
    model = arm_hand_model(object_slots=object_slots(specs), num_obstacles=3)
    worlds = sample_worlds(model, specs, np.arange(N), np.random.default_rng(0), WorldOptions())
    rng = np.random.default_rng(1)
    q_home = home_qpos(model)
    ctrl = np.zeros((N, model.nu), np.float32)
    ctrl[:, :7] = q_home + rng.uniform(-0.3, 0.3, (N, 7))
    ctrl[:, 7:] = rng.uniform(0.0, 1.0, (N, 6))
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

    mw = mjx.put_model(model, impl="warp")
    # MuJoCo Warp keeps one contact pool for all worlds: room for each world's pairs
    d0 = mjx.make_data(model, impl="warp", naconmax=64 * N, njmax=256)
    qadr = int(model.jnt_qposadr[model.joint("object").id])

    def one(w, c):
        m = mw.tree_replace({name: getattr(w, name) for name in MODEL_FIELDS})
        qpos = d0.qpos.at[:7].set(jnp.asarray(q_home, jnp.float32))
        qpos = qpos.at[qadr : qadr + 7].set(w.object_qpos)
        d = d0.replace(qpos=qpos, mocap_pos=w.mocap_pos, ctrl=c)
        d, _ = jax.lax.scan(lambda d, _: (mjx.step(m, d), None), d, None, length=STEPS)
        return d.qpos

    got = np.asarray(jax.jit(jax.vmap(one))(worlds, jnp.asarray(ctrl)))
    want = np.stack(want)
    assert np.abs(want[:, :7] - q_home).max() > 0.05  # the arm moved
    np.testing.assert_allclose(got, want, atol=1e-4)
