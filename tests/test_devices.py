"""Batches split over devices (``gaussgrasp.devices``, issue 39): on four CPU devices (forced
by ``XLA_FLAGS`` in a subprocess, as JAX's own tests do), ``plan_batch``, ``perceive_frames``,
``run_trials`` and its camera's ``perceive_worlds`` give what one device gives, bit for bit,
and a batch the devices divide comes back sharded over them. The bad choices of ``devices``
are named."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from gaussgrasp.devices import resolve_devices

from .cache import subprocess_env

SCRIPT = textwrap.dedent(
    """
    import jax, numpy as np
    import gaussgrasp as gg
    from gaussgrasp.objects import solid_covariance
    assert len(jax.devices()) == 4, jax.devices()

    def same(a, b):
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)

    rng = np.random.default_rng(0)

    def scene(i):
        t = [rng.uniform(0.4, 0.6), rng.uniform(-0.1, 0.1), 0.1]
        k = int(rng.integers(0, 4))
        obs = [[t[0] + rng.uniform(-0.15, 0.15), t[1] + rng.uniform(-0.15, 0.15), 0.06]
               for _ in range(k)]
        cov = solid_covariance("box", (0.06, 0.05 + 0.01 * (i % 5), 0.2))
        return gg.Scene.create(t, cov, np.reshape(obs, (-1, 3)),
                               np.reshape([np.eye(3) * 1e-3] * k, (-1, 3, 3)), 0.0)

    scenes = gg.Scene.stack([scene(i) for i in range(37)])
    one = gg.plan_batch(scenes, devices=1, chunk=8)
    four = gg.plan_batch(scenes, chunk=8)  # every device
    same(one, four)
    forty = gg.plan_batch(gg.Scene.stack([scene(i) for i in range(40)]), chunk=5)
    sh = forty.cost.sharding
    assert len(sh.device_set) == 4 and sh.spec == jax.sharding.PartitionSpec("batch")
    assert sorted(s.data.shape[0] for s in forty.cost.addressable_shards) == [10] * 4
    print("plan_batch ok")

    h, w = 40, 50
    frames = []
    for i in range(9):
        v, u = np.mgrid[0:h, 0:w]
        pts = np.stack([(u - w / 2) * 0.01, (v - h / 2) * 0.01, np.ones((h, w))], -1)
        pts[10 + i : 25 + i, 15:30, 2] = 0.92
        frames.append(pts.astype(np.float32))
    frames = np.stack(frames)
    kw = dict(min_points=50, min_plane_points=500, chunk=2)
    same(gg.perceive_frames(frames, devices=1, **kw), gg.perceive_frames(frames, **kw))
    print("perceive_frames ok")

    import sim
    from sim.episode import EpisodeConfig
    from sim.world import WorldOptions
    cfg = sim.TrialConfig(
        world=WorldOptions(perception="exact"),
        episode=EpisodeConfig(max_attempts=1, attempt_time=3.0, hold_time=0.5),
    )
    # one model (its compile is most of this test's time), 5 worlds: the 4 devices split it unevenly
    a = sim.run_trials(["Soda can"], 5, seed=4, config=cfg, devices=1)
    b = sim.run_trials(["Soda can"], 5, seed=4, config=cfg)
    for f in ("success", "attempts", "final_height", "contact_points", "obstacle_contact_steps"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    print("run_trials ok", int(np.sum(a.success)))

    # the camera's perception in run_trials: its chunks of worlds split over the devices
    from sim.camera import CameraOptions, perceive_worlds
    from sim.config import executor_for
    from sim.objects import resolve_objects
    from sim.world import sample_worlds
    tcfg = sim.TrialConfig()
    specs = resolve_objects(["Soda can"])
    ex = executor_for(specs, tcfg.episode, tcfg.vectorize, *tcfg.world.model_counts())
    worlds = sample_worlds(ex.model, specs, np.zeros(5, int), np.random.default_rng(1), tcfg.world)
    seen = [
        perceive_worlds(ex.model, worlds, jax.random.key(2), np.random.default_rng(3),
                        CameraOptions(), devices=d, chunk=2)
        for d in (1, 2)
    ]  # 3 chunks of 2 worlds: 2 on the first device, 1 on the second
    same(seen[0], seen[1])
    assert bool(np.all(np.asarray(seen[0][1])))  # every Soda can found
    print("perceive_worlds ok")
    """
)


def test_four_devices_give_what_one_gives():
    env = dict(subprocess_env(), XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env.pop("JAX_PLATFORMS", None)
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=Path(__file__).resolve().parents[1],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stdout + r.stderr[-4000:]
    assert "plan_batch ok" in r.stdout and "perceive_frames ok" in r.stdout
    assert "run_trials ok" in r.stdout and "perceive_worlds ok" in r.stdout


def test_bad_device_choices_are_named():
    with pytest.raises(ValueError, match="devices=5: this process has 1"):
        resolve_devices(5)
    with pytest.raises(ValueError, match="devices=0"):
        resolve_devices(0)
    with pytest.raises(TypeError, match="devices must be"):
        resolve_devices(True)
    with pytest.raises(TypeError, match="devices must be"):
        resolve_devices("gpu")
    with pytest.raises(TypeError, match="devices must be"):
        resolve_devices([])
    assert len(resolve_devices(None)) == 1 and len(resolve_devices(1)) == 1
