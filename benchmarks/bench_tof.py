"""Benchmark the simulated SR4000: frames per second of the ray cast (MuJoCo C ``mj_multiRay``
on one CPU thread, and ``mjx.ray`` vmapped over pixels and camera poses on the default JAX
device) plus the noise model, for a table with 3 objects. Compile time reported apart."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.common import sim_versions  # noqa: E402
from sim._mjx import mjx  # noqa: E402  (MJX without its Warp notice)
from sim.tof import (  # noqa: E402
    SR4000,
    TableObject,
    ToFNoise,
    apply_noise,
    cast_cpu,
    cast_mjx,
    geom_brightness,
    look_at,
    tabletop_model,
)


def main(
    batch: tuple[int, ...] = (1, 16, 64), json_path: Path = Path("benchmarks/results/tof_cpu.json")
) -> None:
    """Args:
    batch: numbers of camera poses cast at once on the JAX device.
    json_path: JSON output; markdown beside it.
    """
    objs = [
        TableObject("box", (0.06, 0.04, 0.20), (0.0, 0.0), 0.3),
        TableObject("cylinder", (0.07, 0.07, 0.12), (0.17, 0.05)),
        TableObject("box", (0.08, 0.08, 0.10), (-0.17, 0.08)),
    ]
    model = tabletop_model(objs)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    T = look_at([0.0, -0.7, 1.35], [0.0, 0.05, 0.78])
    cast_cpu(model, T, SR4000, data)
    t0 = time.perf_counter()
    n = 20
    for _ in range(n):
        cast_cpu(model, T, SR4000, data)
    rows = [
        dict(
            method="mujoco.mj_multiRay (CPU, 1 thread)",
            poses=1,
            frames_per_s=n / (time.perf_counter() - t0),
            compile_s=0.0,
        )
    ]
    m, d = mjx.put_model(model), mjx.put_data(model, data)
    bright = jnp.asarray(geom_brightness(model))
    noise = ToFNoise()

    def frames(Ts, key):
        # poses 8 at a time: the mesh ray test of every pixel is memory hungry
        dist, gid = jax.lax.map(lambda T: cast_mjx(m, d, T, SR4000), Ts, batch_size=8)
        keys = jax.random.split(key, Ts.shape[0])
        return jax.vmap(apply_noise, in_axes=(0, 0, 0, None, None, None))(
            keys, dist, gid, bright, noise, SR4000
        )

    fn = jax.jit(frames)
    rng = np.random.default_rng(0)
    for b in batch:
        Ts = jnp.asarray(
            np.stack(
                [look_at([rng.uniform(-0.3, 0.3), -0.7, 1.35], [0.0, 0.05, 0.78]) for _ in range(b)]
            ),
            jnp.float32,
        )
        t0 = time.perf_counter()
        jax.block_until_ready(fn(Ts, jax.random.PRNGKey(0)))
        comp = time.perf_counter() - t0
        reps = 5
        t0 = time.perf_counter()
        for i in range(reps):
            jax.block_until_ready(fn(Ts, jax.random.PRNGKey(i)))
        rows.append(
            dict(
                method=f"mjx.ray + noise ({jax.devices()[0].platform})",
                poses=b,
                frames_per_s=b * reps / (time.perf_counter() - t0),
                compile_s=comp,
            )
        )
        print(rows[-1], flush=True)
    dev = jax.devices()[0]
    out = dict(
        device=dict(platform=dev.platform, kind=dev.device_kind),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        versions=sim_versions(),
        image=[SR4000.width, SR4000.height],
        rows=rows,
    )
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(out, indent=2))
    md = [
        f"# bench_tof on {dev.platform} ({dev.device_kind}): simulated SR4000 176x144, table + 3 objects",
        "",
        "| method | poses at once | frames/s | compile s |",
        "|---|---:|---:|---:|",
    ]
    md += [
        f"| {r['method']} | {r['poses']} | {r['frames_per_s']:.1f} | {r['compile_s']:.1f} |"
        for r in rows
    ]
    json_path.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    tyro.cli(main)
