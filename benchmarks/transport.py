"""Sec. VII's transport task in simulation: grasp each object (the closed loop of Table I), carry
it to a predefined place past one or two obstacles standing on the way, put it down, withdraw.

    python benchmarks/transport.py --trials 10 --seed 0 --json benchmarks/results/transport_cpu.json

Reports per object: grasped (held after the hold), placed (standing within ``drop_tolerance`` of
the place at the end), and carried trials in which the hand or the object touched an obstacle
(MuJoCo contacts with the obstacles during the carry and release), beside the grasp-only counts.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Literal

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
if __name__ == "__main__":  # --device before JAX starts (it reads JAX_PLATFORMS on import)
    from benchmarks.jax_platform import select_from_argv

    select_from_argv(sys.argv[1:])


def _table(d: dict) -> str:
    lines = [
        "| object | size (cm) | grasped | placed | carried with contact |",
        "|---|---|---|---|---|",
    ]
    for o in d["objects"]:
        size = " x ".join(f"{v:g}" for v in o["size_cm"])
        n = o["trials"]
        lines.append(
            f"| {o['name']} | {size} | {o['successes']}/{n} | {o['placed']}/{n} | "
            f"{o['carried_with_contact']}/{o['successes']} |"
        )
    t = d["total"]
    n = t["trials"]
    lines.append(
        f"| **total** | | {t['successes']}/{n} ({100 * t['successes'] / n:.0f}%) | "
        f"{t['placed']}/{n} ({100 * t['placed'] / n:.0f}%) | "
        f"{t['carried_with_contact']}/{t['successes']} |"
    )
    return "\n".join(lines)


def main(
    trials: int = 10,
    seed: int = 0,
    json: Path = Path("benchmarks/results/transport.json"),
    device: Literal["cpu", "gpu"] | None = None,
    objects: str = "table1",
    rounds: int = 2,
    hold_time: float = 10.0,
    transport_time: float = 5.0,
    batch_size: int | None = None,
) -> None:
    """Run the transport task and write its JSON and markdown.

    Args:
        trials: randomized trials per object.
        seed: seed of the worlds, noise and camera errors.
        json: JSON output; the markdown is written beside it.
        device: JAX platform (default: JAX's choice).
        objects: 'table1' (all 15) or comma-separated Table I names.
        rounds: a failed grasp repeats the whole action, perception included, up to this often.
        hold_time: seconds the object is held up before it is carried.
        transport_time: seconds of carrying (then up to 4 s to put it down and withdraw).
        batch_size: worlds per compiled batch (default: all trials at once).
    """
    import jax
    import mujoco

    import sim
    from benchmarks.common import compilation_cache, device_info, run_facts, write_results
    from sim.episode import EpisodeConfig
    from sim.tasks import DROP_POSITION, transport_config

    compilation_cache()
    info = device_info()
    names = "table1" if objects == "table1" else [s.strip() for s in objects.split(",")]
    t0 = time.perf_counter()
    res = sim.run_trials(
        names,
        trials,
        seed=seed,
        config=transport_config(
            rounds=rounds,
            episode=EpisodeConfig(hold_time=hold_time, transport_time=transport_time),
        ),
        batch_size=batch_size,
    )
    d = res.to_dict()
    del d["trials"]
    d.update(
        trials_per_object=trials,
        drop_position=list(DROP_POSITION),
        hold_time=hold_time,
        transport_time=transport_time,
        wall_time_s=time.perf_counter() - t0,
        **run_facts(info),
    )
    table = _table(d)
    md = [
        f"# Transport task in simulation on {d['hardware']}",
        "",
        f"{trials} trials per object, seed {seed}, {d['date']}, jax {jax.__version__}, mujoco "
        f"{mujoco.__version__}; {rounds} round(s); wall time {d['wall_time_s']:.0f} s, compile "
        f"included. Place {DROP_POSITION[:2]} (m, world); one or two obstacle cylinders on the "
        "way (sim.tasks.transport_worlds). 'placed' = standing within 5 cm of the place at the "
        "end; 'carried with contact' = grasped trials in which the hand or the object touched "
        "an obstacle during the carry and release.",
        "",
        table,
        "",
    ]
    print(table)
    write_results(json, d, md)


if __name__ == "__main__":
    tyro.cli(main)
