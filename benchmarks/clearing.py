"""Sec. VII's cluttered table in simulation: pick every object of a random clutter one after the
other, capturing and perceiving the table anew before each pick (``sim.tasks.clear_tables``);
report the objects cleared per scene over many random clutters.

    python benchmarks/clearing.py --scenes 20 --objects 4 --seed 0 --json benchmarks/results/clearing_cpu.json
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Literal

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
if __name__ == "__main__":  # --device before JAX starts (it reads JAX_PLATFORMS on import)
    from benchmarks.jax_platform import select_from_argv

    select_from_argv(sys.argv[1:])


def main(
    scenes: int = 20,
    objects: int = 4,
    seed: int = 0,
    passes: int = 2,
    json: Path = Path("benchmarks/results/clearing.json"),
    device: Literal["cpu", "gpu"] | None = None,
    hold_time: float = 10.0,
) -> None:
    """Clear random cluttered tables and write the JSON and markdown.

    Args:
        scenes: random clutters, all run at once.
        objects: objects per clutter (drawn from the paper's Table I set, at their own size).
        seed: seed of the layouts, worlds, noise and camera errors.
        passes: failed grasps in a row that end a clutter.
        json: JSON output; the markdown is written beside it.
        device: JAX platform (default: JAX's choice).
        hold_time: seconds each picked object is held up (success: still held at the end).
    """
    import jax
    import mujoco

    import sim
    from benchmarks.common import compilation_cache, device_info, run_facts, write_results
    from sim.episode import EpisodeConfig
    from sim.tasks import clear_tables

    compilation_cache()
    info = device_info()
    config = sim.TrialConfig(episode=EpisodeConfig(hold_time=hold_time))
    res = clear_tables(scenes, objects, seed=seed, passes=passes, progress=True, config=config)
    d = res.to_dict()
    d.update(run_facts(info))
    table = res.to_markdown()
    md = [
        f"# Clearing a cluttered table in simulation on {d['hardware']}",
        "",
        f"{scenes} random clutters of {objects} of Table I's objects, seed {seed}, "
        f"{passes} failure(s) in a row end a clutter, {d['date']}, jax {jax.__version__}, "
        f"mujoco {mujoco.__version__}; wall time {res.wall_time_s:.0f} s, compile included. Each "
        "pick: head camera capture, perceive_frames, plan, MJX execution with felt-contact "
        "re-plans; the front-most reachable object first; a picked object leaves the table; "
        "every object a free body (sim.removal).",
        "",
        table,
        "",
    ]
    print(table)
    write_results(json, d, md)


if __name__ == "__main__":
    tyro.cli(main)
