"""Where the time of ``perceive_frames`` goes on one Kinect frame (a profiling aid): the RANSAC
plane, the grid components, and the whole frame, each jitted and timed apart on the default
device."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gaussgrasp as gg  # noqa: E402
from gaussgrasp.clusters import grid_components  # noqa: E402
from gaussgrasp.plane import fit_plane  # noqa: E402
from tests.realdata import REAL  # noqa: E402


def t(fn, reps=20):
    jax.block_until_ready(fn())
    t0 = time.perf_counter()
    for _ in range(reps):
        jax.block_until_ready(fn())
    return 1e3 * (time.perf_counter() - t0) / reps


def main() -> None:
    cloud = gg.load_cloud(REAL / "mosd" / "test11.pcd")
    flat = cloud.reshape(-1, 3)
    valid = np.all(np.isfinite(flat), 1)
    clean = jnp.asarray(np.where(valid[:, None], flat, 0), jnp.float32)
    v = jnp.asarray(valid)
    args = (
        clean,
        v,
        jax.random.PRNGKey(0),
        jnp.float32(0.01),
        jnp.asarray([0, 0, 1.0], jnp.float32),
        jnp.asarray(True),
        jnp.float32(-1),
        jnp.asarray([-np.inf, np.inf], jnp.float32),
    )
    print(f"fit_plane: {t(lambda: fit_plane(*args, num_hypotheses=256, num_samples=8192)):.2f} ms")
    cand = jnp.asarray(gg.perceive(cloud).labels > 0)
    grid = clean.reshape(480, 640, 3)
    print(f"grid_components: {t(lambda: grid_components(grid, cand, jnp.float32(0.015))):.2f} ms")
    dev = jax.device_put(cloud[None])
    print(f"perceive_frames (batch 1): {t(lambda: gg.perceive_frames(dev)):.2f} ms")
    dev16 = jax.device_put(np.stack([cloud] * 16))
    print(
        f"perceive_frames (batch 16, per frame): {t(lambda: gg.perceive_frames(dev16), 5) / 16:.2f} ms"
    )


if __name__ == "__main__":
    main()
