"""Throughput against device count, on whatever machine it runs on: planner scenes and
candidates per second (``plan_batch``), perception frames per second (``perceive_frames``) and
closed-loop trials per second (``sim.run_trials``), each on 1, 2, 4, ... of the visible devices,
with the speed-up over one device and its efficiency (speed-up / devices).

    python benchmarks/bench_scale.py --scenes 4096 --frames 512 --trials 8 \\
        --json benchmarks/results/scale_gpu.json

Each figure is the best of ``--repeats`` warm calls (the compile is its first call, reported
apart). On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` makes four devices of
the same cores: the figures then measure the splitting's overhead, not a speed-up.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Literal

if __name__ == "__main__":  # --device before JAX starts (it reads JAX_PLATFORMS on import)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.jax_platform import select_from_argv

    select_from_argv(sys.argv[1:])

import tyro  # noqa: E402


def _counts(n: int) -> list[int]:
    """1, 2, 4, ... up to ``n``, and ``n`` itself."""
    out, k = [], 1
    while k < n:
        out.append(k)
        k *= 2
    return out + [n]


def _scenes(n: int, seed: int = 0):
    import numpy as np

    import gaussgrasp as gg
    from gaussgrasp.objects import solid_covariance

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = [rng.uniform(0.4, 0.6), rng.uniform(-0.1, 0.1), 0.1]
        k = int(rng.integers(0, 5))
        obs = [
            [t[0] + rng.uniform(-0.2, 0.2), t[1] + rng.uniform(-0.2, 0.2), 0.06] for _ in range(k)
        ]
        cov = solid_covariance("box", (0.06, 0.05 + 0.01 * (i % 5), 0.2))
        out.append(
            gg.Scene.create(
                t, cov, np.reshape(obs, (-1, 3)), np.reshape([np.eye(3) * 1e-3] * k, (-1, 3, 3))
            )
        )
    return gg.Scene.stack(out)


def _frames(n: int, h: int = 144, w: int = 176):
    """Organized frames the SR4000's size: a table 1 m ahead, a box 8 cm proud of it."""
    import numpy as np

    v, u = np.mgrid[0:h, 0:w]
    base = np.stack([(u - w / 2) * 0.006, (v - h / 2) * 0.006, np.ones((h, w))], -1)
    frames = np.repeat(base[None], n, 0)
    for i in range(n):
        r, c = 40 + i % 30, 60 + (7 * i) % 50
        frames[i, r : r + 30, c : c + 35, 2] = 0.92
    return frames.astype(np.float32)


def _best(fn, repeats: int) -> tuple[float, float]:
    """``(first call's seconds, best warm call's)``."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best


def main(
    scenes: int = 1024,
    frames: int = 256,
    trials: int = 0,
    objects: tuple[str, ...] = ("Can of Peas", "Soup Box (Heisse Tasse)"),
    repeats: int = 3,
    json: Path = Path("benchmarks/results/scale.json"),
    device: Literal["cpu", "gpu"] | None = None,
) -> None:
    """Measure each part on 1, 2, 4, ... devices; print a table, write JSON and markdown.

    Args:
        scenes: scenes per ``plan_batch`` call.
        frames: frames per ``perceive_frames`` call.
        trials: closed-loop trials per object per ``run_trials`` call (0: skip the trials).
        objects: the objects of the trials.
        repeats: warm calls timed per figure (the best is kept).
        json: JSON output; the markdown is written beside it.
        device: JAX platform (default: JAX's choice).
    """
    for name, v in (("scenes", scenes), ("frames", frames), ("repeats", repeats)):
        if v < 1:
            raise SystemExit(f"--{name} must be at least 1; got {v}")
    import jax

    import gaussgrasp as gg
    from benchmarks.common import compilation_cache, device_info, run_facts, write_results
    from gaussgrasp.plan import make_grid

    compilation_cache()
    info = device_info()
    batch = _scenes(scenes)
    clouds = jax.device_put(_frames(frames))
    per_scene = make_grid(20_000, False).num_candidates
    rows = []
    for n in _counts(len(jax.devices())):
        row = dict(devices=n)
        first, best = _best(lambda n=n: gg.plan_batch(batch, devices=n), repeats)
        row.update(plan_first_s=first, plan_s=best, scenes_per_s=scenes / best)
        row["candidates_per_s"] = scenes * per_scene / best
        first, best = _best(
            lambda n=n: gg.perceive_frames(clouds, min_points=50, devices=n), repeats
        )
        row.update(frames_first_s=first, frames_s=best, frames_per_s=frames / best)
        if trials:
            import sim

            t0 = time.perf_counter()
            sim.run_trials(list(objects), trials, seed=0, devices=n)
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = sim.run_trials(list(objects), trials, seed=0, devices=n)
            best = time.perf_counter() - t0
            row.update(trials_first_s=first, trials_s=best, trials_per_s=len(res.success) / best)
        rows.append(row)
        print(row, flush=True)
    base = rows[0]
    for r in rows:
        for k in ("scenes_per_s", "frames_per_s", "trials_per_s"):
            if k in r:
                r[k.replace("_per_s", "_speedup")] = r[k] / base[k]
                r[k.replace("_per_s", "_efficiency")] = r[k] / base[k] / r["devices"]
    head = (
        "| devices | planner candidates/s (speed-up) | frames/s (speed-up) | trials/s (speed-up) |"
    )
    lines = [head, "|---:|---:|---:|---:|"]
    for r in rows:
        tr = f"{r['trials_per_s']:.2f} ({r['trials_speedup']:.2f}x)" if "trials_per_s" in r else "-"
        lines.append(
            f"| {r['devices']} | {r['candidates_per_s']:.3g} ({r['scenes_speedup']:.2f}x) | "
            f"{r['frames_per_s']:.3g} ({r['frames_speedup']:.2f}x) | {tr} |"
        )
    print("\n".join(lines))
    doc = dict(scenes=scenes, frames=frames, trials=trials, rows=rows, **run_facts(info))
    md = [
        f"# Throughput against device count on {doc['hardware']}",
        "",
        f"{len(jax.devices())} device(s) ({jax.devices()[0].device_kind}); {scenes} scenes, "
        f"{frames} frames, {trials} trial(s) per object of {', '.join(objects)}; best of "
        f"{repeats} warm calls; {doc['date']}, jax {jax.__version__}.",
        "",
        *lines,
        "",
    ]
    write_results(json, doc, md)


if __name__ == "__main__":
    tyro.cli(main)
