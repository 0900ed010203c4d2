"""The closed loop's ray cast (``sim.camera.cast_worlds``: one SR4000 frame of 176 x 144 rays per
world) on three scenes, frames per second on the default JAX device, the compile apart:

* 'primitive': the stand-ins' model (a box and a cylinder slot, three obstacle cylinders): the
  work the caster did before the paper's objects (box and cylinder objects only);
* 'compound': the paper's objects' model (14 part slots: 6 boxes, 3 cylinders, 4 capsules, a
  sphere);
* 'mesh': generated meshes (each hull padded to 60 triangles).

    python benchmarks/bench_cast.py --worlds 1024 --json-path benchmarks/results/cast_gpu.json
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _scene(kind: str, n: int, folder: Path):
    import sim
    from benchmarks.meshes import specs as mesh_specs
    from sim.meshes import TEMPLATE_MESH
    from sim.models import COMPOUND_SLOTS, arm_hand_model
    from sim.world import sample_worlds

    if kind == "primitive":
        model, specs = arm_hand_model(), list(sim.stand_in_objects())
    elif kind == "compound":
        model, specs = arm_hand_model(object_slots=COMPOUND_SLOTS), list(sim.table_i_objects())
    else:
        model = arm_hand_model(object_mesh=TEMPLATE_MESH)
        specs = [s for _, s in mesh_specs(2, 0, folder)]
    rng = np.random.default_rng(0)
    worlds = sample_worlds(model, specs, np.arange(n) % len(specs), rng)
    return model, worlds, rng


def main(worlds: int = 1024, repeats: int = 5, json_path: Path | None = None) -> None:
    """Time ``cast_worlds`` for ``worlds`` frames at once, ``repeats`` times, per scene."""
    from sim import camera

    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("primitive", "compound", "mesh"):
            model, w, rng = _scene(kind, worlds, Path(tmp))
            geometry = camera.world_geometry(model, w)
            T, _ = camera.camera_poses(worlds, rng)
            cast = jax.jit(camera.cast_worlds)
            t0 = time.perf_counter()
            jax.block_until_ready(cast(geometry, T))
            compile_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in range(repeats):
                jax.block_until_ready(cast(geometry, T))
            per = (time.perf_counter() - t0) / repeats
            rows[kind] = dict(
                frames_per_s=round(worlds / per, 1),
                batch_s=round(per, 4),
                compile_s=round(compile_s, 2),
            )
            print(
                f"{kind:>9}: {worlds / per:10.1f} frames/s ({per * 1e3:.1f} ms a batch of {worlds}; compile {compile_s:.1f} s)"
            )
    device = jax.devices()[0].device_kind
    print(f"on {device}, jax {jax.__version__}")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(
            json.dumps(dict(worlds=worlds, repeats=repeats, device=device, scenes=rows), indent=1)
        )


if __name__ == "__main__":
    tyro.cli(main)
