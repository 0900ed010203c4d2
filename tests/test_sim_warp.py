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


def test_warp_contacts_read_as_mujoco_c_gives_them():
    """The contacts the episode reads from MuJoCo Warp's one pool for the whole batch
    (:func:`sim.episode.contact.contacts_of`, each world's slots by their world id): after 0.3 s
    of two dense Table I worlds (the objects resting on the table and on one another), each world's
    penetrating geom pairs are MuJoCo C's on the same world, and the normal force between them
    is C's ``mj_contactForce`` summed over the pair's contacts (within 2% and 0.05 N)."""
    from sim.episode.contact import contacts_of, normal_forces

    specs = resolve_objects("table1")
    opts = WorldOptions(clutter="dense", perception="exact")
    model = arm_hand_model(object_slots=object_slots(specs), **_counts(opts))
    n, steps = 2, 72
    worlds = sample_worlds(model, specs, np.array([0, 7]), np.random.default_rng(2), opts)
    rig = Rig.from_model(model, EpisodeConfig())
    ctrl = np.tile(np.concatenate([rig.q_home, np.zeros(6)]), (n, 1))
    ng = model.ngeom

    def pair_forces(d, world):
        geom, dist, _, _, mine, _ = contacts_of(d, world)
        f = normal_forces(d, rig.pyramidal, world)
        on = (dist < 0.0) & mine
        g1, g2 = jnp.minimum(geom[:, 0], geom[:, 1]), jnp.maximum(geom[:, 0], geom[:, 1])
        count = jnp.zeros((ng, ng)).at[g1, g2].add(on.astype(jnp.float32))
        return count, jnp.zeros((ng, ng)).at[g1, g2].add(jnp.where(on, f, 0.0))

    rollout = warp_rollout(model, mjx.put_model(model, impl="warp"), rig, n, steps, pair_forces)
    count, force = (np.asarray(a) for a in rollout(worlds, jnp.asarray(ctrl)))
    out = np.zeros(6)
    for w in range(n):
        m = apply_to_model(copy.deepcopy(model), worlds, w)
        d = mujoco.MjData(m)
        d.qpos[:7] = rig.q_home
        set_world_qpos(m, d, worlds, w)
        d.ctrl[:] = ctrl[w]
        for _ in range(steps):
            mujoco.mj_step(m, d)
        want = np.zeros((ng, ng))
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < 0.0:
                mujoco.mj_contactForce(m, d, i, out)
                want[min(c.geom), max(c.geom)] += out[0]
        assert (want > 0).sum() >= 3  # objects on the table (and on one another)
        np.testing.assert_array_equal(count[w] > 0, want > 0)
        np.testing.assert_allclose(force[w], want, rtol=0.02, atol=0.05)


def _counts(opts):
    k, nb = opts.model_counts()
    return dict(num_obstacles=k, num_neighbours=nb)


def test_the_episode_under_warp_grasps_as_under_jax():
    """The whole trial program with ``impl='warp'`` (one vmapped batch, one contact pool) on
    three stand-ins (exact perception, fixed obstacles): every world stays finite and lifts
    where MJX's JAX backend lifts it on the same worlds, to within 1.5 cm of its height. The
    Salt shaker (lighter than the template's object) spun up in the pinch and flew off while the
    episode read the template's ``body_subtreemass``."""
    import sim
    from sim.config import TrialConfig

    objs = ["Soda can", "Butter box", "Salt shaker"]
    out = {}
    for impl in ("warp", "jax"):
        cfg = TrialConfig(
            world=WorldOptions(perception="exact"),
            impl=impl,
            vectorize="vmap" if impl == "warp" else "map",
        )
        out[impl] = sim.run_trials(objs, 1, seed=5, config=cfg)
    warp, ref = out["warp"], out["jax"]
    assert np.all(warp.finite) and np.all(ref.finite)
    assert np.all(ref.success)  # each lifted: the comparison means something
    np.testing.assert_array_equal(warp.success, ref.success)
    np.testing.assert_allclose(warp.final_height, ref.final_height, atol=0.015)
