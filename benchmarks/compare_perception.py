"""The closed loop on a few objects with the default perception and with the perception before
the flying-pixel filter and the top-face depth (``flying_jump=0, top_depth=False``): the same
worlds, camera poses and noise (one seed), success and failure reasons per object.

    python benchmarks/compare_perception.py --trials 12 --seed 33 \
        --json benchmarks/results/perception_change_cpu.json
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import tyro

WEAKEST = ("Sponge", "Butter box", "Salt shaker", "Nivea shower gel", "Cereal box")


def main(
    trials: int = 12,
    seed: int = 33,
    objects: tuple[str, ...] = WEAKEST,
    json_path: Path = Path("benchmarks/results/perception_change_cpu.json"),
) -> None:
    """Args:
    trials: trials per object and perception.
    seed: the worlds' seed (both runs see the same worlds).
    objects: Table I names (default: the weakest of stop 14's GPU run, and the Cereal box).
    json_path: JSON output; a markdown table beside it.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax

    import sim
    from benchmarks.common import device_info, hardware_name

    jax.config.update(
        "jax_compilation_cache_dir", str(Path(__file__).resolve().parents[1] / ".jax_cache")
    )
    info = device_info()
    out = {}
    for label, kw in [("new", {}), ("old", dict(flying_jump=0.0, top_depth=False))]:
        t = time.perf_counter()
        res = sim.run_trials(list(objects), trials, seed=seed, rounds=2, **kw)
        d = res.to_dict()
        out[label] = dict(
            options=kw,
            total=d["total"],
            objects=[
                {
                    k: o[k]
                    for k in ("name", "trials", "successes", "first_attempt_successes", "failures")
                }
                for o in d["objects"]
            ],
            wall_time_s=time.perf_counter() - t,
        )
        t_ = d["total"]
        print(
            f"{label}: {t_['successes']}/{t_['trials']}, first {t_['first_attempt_successes']}",
            flush=True,
        )
    doc = dict(hardware=hardware_name(info), device=info, trials=trials, seed=seed, runs=out)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(doc, indent=2) + "\n")
    lines = [
        f"# Perception before and after the flying-pixel filter and the top-face depth ({hardware_name(info)})",
        "",
        f"`python benchmarks/compare_perception.py --trials {trials} --seed {seed}`: the closed loop "
        "(simulated SR4000, 2 rounds), the same worlds for both.",
        "",
        "| object | new: success | first attempt | failures | old: success | first attempt | failures |",
        "|---|---|---|---|---|---|---|",
    ]
    fmt = lambda f: ", ".join(f"{k} {v}" for k, v in f.items()) or "-"  # noqa: E731
    for a, b in zip(out["new"]["objects"], out["old"]["objects"], strict=True):
        lines.append(
            f"| {a['name']} | {a['successes']}/{a['trials']} | {a['first_attempt_successes']} | "
            f"{fmt(a['failures'])} | {b['successes']}/{b['trials']} | {b['first_attempt_successes']} | "
            f"{fmt(b['failures'])} |"
        )
    for label in ("new", "old"):
        t_ = out[label]["total"]
        lines.append(
            f"\n**{label}**: {t_['successes']}/{t_['trials']}, first attempt "
            f"{t_['first_attempt_successes']}/{t_['trials']}, {out[label]['wall_time_s']:.0f} s"
        )
    json_path.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    tyro.cli(main)
