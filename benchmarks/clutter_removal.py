"""Clutter removal on the protocol that VGN and GIGA report (``sim.removal``): rounds of a packed
table cleared grasp by grasp, over several seeds; grasp success rate (GSR) and declutter rate
(DR), mean and standard deviation over the seeds, beside the numbers the GIGA paper published.

    python benchmarks/clutter_removal.py --rounds 100 --seeds 0 1 2 3 4 --device gpu \\
        --json benchmarks/results/removal_packed_gpu.json

The published rows are an anchor, not a like-for-like result: their objects are 40 test meshes
(not fetchable here), their gripper a free-floating Panda hand, their simulator PyBullet; ours
are the paper's objects (scaled as theirs), its 3-finger hand on the arm, MJX
(``sim.removal``'s docstring lists every difference).

VGN beside it, on the same seeded scenes, the same jaw and the same MJX execution (its released
weights, BSD-3-Clause, ETH Zurich ASL, from a path you give; reading the .pth needs the ``peer``
extra):

    python benchmarks/clutter_removal.py --planner vgn --gripper parallel \
        --vgn.weights vgn_conv.pth --vgn.views side --rounds 10 --seeds 0 1 2 3 4
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Literal

if __name__ == "__main__":  # --device before JAX starts (it reads JAX_PLATFORMS on import)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.jax_platform import select_from_argv

    select_from_argv(sys.argv[1:])

import tyro  # noqa: E402

from sim.camera import CameraOptions  # noqa: E402
from sim.grippers import ParallelJawDims  # noqa: E402
from sim.peers.planner import VGNOptions  # noqa: E402

DEFAULT_CAMERA = CameraOptions()
DEFAULT_JAW = ParallelJawDims()
DEFAULT_VGN = VGNOptions()

ANCHORS = {
    "GPD": {"packed": (35.4, 30.7), "pile": (17.7, 9.2)},
    "VGN": {"packed": (74.5, 79.2), "pile": (60.7, 44.0)},
    "GIGA": {"packed": (83.5, 84.3), "pile": (69.3, 49.8)},
    "GIGA-HR": {"packed": (87.9, 86.0), "pile": (69.8, 51.1)},
}
"""GSR / DR (%) of the GIGA paper's Table I (Jiang et al., RSS 2021; simulation, single view,
their 40 test meshes): the anchors beside which our rows are printed."""


def summarize(totals: list[dict]) -> dict:
    """Mean and standard deviation (over seeds, population: NumPy's default) of GSR and DR, in
    percent, with the counts summed."""
    import numpy as np

    gsr = np.array([100.0 * t["gsr"] for t in totals])
    dr = np.array([100.0 * t["dr"] for t in totals])
    return dict(
        seeds=len(totals),
        gsr_mean=float(gsr.mean()),
        gsr_std=float(gsr.std()),
        dr_mean=float(dr.mean()),
        dr_std=float(dr.std()),
        grasps=int(sum(t["grasps"] for t in totals)),
        successes=int(sum(t["successes"] for t in totals)),
        objects=int(sum(t["objects"] for t in totals)),
    )


def table(scene: str, ours: dict, label: str) -> list[str]:
    """The markdown table: the anchors' rows, then ours."""
    lines = [
        "| method | GSR (%) | DR (%) | source |",
        "|---|---:|---:|---|",
    ]
    for name, rows in ANCHORS.items():
        g, d = rows[scene]
        lines.append(
            f"| {name} | {g:.1f} | {d:.1f} | GIGA paper, Table I ({scene}, their meshes) |"
        )
    lines.append(
        f"| {label} | {ours['gsr_mean']:.1f} ± {ours['gsr_std']:.1f} | "
        f"{ours['dr_mean']:.1f} ± {ours['dr_std']:.1f} | measured here, {ours['seeds']} seed(s): "
        f"{ours['successes']}/{ours['grasps']} grasps, {ours['objects']} objects |"
    )
    return lines


def _plot(scene: str, ours: dict, label: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [*ANCHORS, label]
    gsr = [ANCHORS[n][scene][0] for n in ANCHORS] + [ours["gsr_mean"]]
    dr = [ANCHORS[n][scene][1] for n in ANCHORS] + [ours["dr_mean"]]
    err = [0.0] * len(ANCHORS)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(x - 0.2, gsr, 0.4, yerr=err + [ours["gsr_std"]], label="GSR")
    ax.bar(x + 0.2, dr, 0.4, yerr=err + [ours["dr_std"]], label="DR")
    ax.set_xticks(x, names, rotation=15, ha="right")
    ax.set_ylabel("%")
    ax.set_ylim(0, 100)
    ax.set_title(f"Clutter removal, {scene} (anchors: GIGA paper; last: measured here)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _check_vgn(gripper: str, vgn: VGNOptions) -> None:
    """Exit naming what ``--planner vgn`` lacks: the parallel jaw, or the weights' file."""
    if gripper != "parallel":
        raise SystemExit("--planner vgn plans for a parallel jaw: add --gripper parallel")
    if not vgn.weights:
        raise SystemExit(
            "--planner vgn needs --vgn.weights PATH: VGN's vgn_conv.pth (ethz-asl/vgn "
            "commit b47ab53, assets/models/), or its .npz (python -m sim.peers.vgn)"
        )
    if not Path(vgn.weights).is_file():
        raise SystemExit(f"--vgn.weights {vgn.weights}: no such file")


def main(
    scene: Literal["packed", "pile"] = "packed",
    rounds: int = 20,
    seeds: tuple[int, ...] = (0,),
    gripper: Literal["pinch3", "parallel"] = "pinch3",
    objects: tuple[str, ...] = ("table1",),
    objects_per_round: int = 5,
    scale: tuple[float, float] | None = None,
    pick: Literal["cost", "front"] = "cost",
    view: Literal["head", "side"] = "head",
    json: Path = Path("benchmarks/results/removal.json"),
    device: Literal["cpu", "gpu"] | None = None,
    impl: Literal["jax", "warp"] = "jax",
    camera: CameraOptions = DEFAULT_CAMERA,
    jaw: ParallelJawDims = DEFAULT_JAW,
    planner: Literal["gaussgrasp", "vgn"] = "gaussgrasp",
    vgn: VGNOptions = DEFAULT_VGN,
    hold_time: float = 10.0,
    from_here: bool = False,
    devices: int | None = None,
) -> None:
    """Run clutter removal over seeds; print the table beside the anchors; write JSON, markdown
    and a plot (PNG) beside the JSON.

    Args:
        scene: 'packed' (VGN's packed scenes) or 'pile' (dropped into a box, then the box
            taken away).
        rounds: rounds per seed, all run at once.
        seeds: one run per seed (VGN and GIGA report 5 seeds of 100 rounds).
        gripper: 'pinch3' (the paper's 3-finger hand on the arm) or 'parallel' (a Franka
            Hand sized parallel jaw on the arm, ``sim.grippers.ParallelJawDims``, planned with
            ``gaussgrasp.HandModel.parallel_jaw()``'s points).
        objects: the set drawn from (names, 'table1', 'stand-ins').
        objects_per_round: objects drawn per round (VGN: 5).
        scale: size factor range (default: the protocol's, 0.7-0.9 packed, 0.8-1.0 pile).
        pick: which cluster is grasped: the cheapest reachable grasp ('cost') or the reachable
            cluster nearest the robot ('front').
        view: the camera: 'head' (the robot's head camera, about 1.3 m away) or 'side' (GIGA's
            single side view, 60 cm from the workspace's centre at 60 degrees).
        json: JSON output; the markdown and the plot are written beside it.
        device: JAX platform (default: JAX's choice).
        impl: MJX's backend.
        camera: the simulated capture and the perception (``--camera.min-points 20``).
        jaw: the parallel jaw's dimensions with ``--gripper parallel`` (``--jaw.opening 0.1``).
        planner: who chooses the grasps: 'gaussgrasp' (its camera, perception and planner) or
            'vgn' (VGN's released network on its own views, ``--vgn.weights vgn_conv.pth``;
            needs ``--gripper parallel``), executed the same way.
        vgn: VGN's weights, views ('side': GIGA's single side view, 'six': VGN's six) and
            thresholds (``sim.peers.planner.VGNOptions``).
        hold_time: seconds the object is held after the 10 cm lift before the grasp is judged:
            the paper's 10 s by default, stricter than VGN's and GIGA's protocol, which judges
            right after the lift; with ``--hold-time 1`` an episode lasts 17 simulated seconds
            instead of 26 (the attempts' 13.5, the close 1, the lift 1.5).
        from_here: gaussgrasp's grasps only where IK reaches them from the arm's current
            joints (``sim.episode.ApproachParams.from_here``; VGN's grasps always are).
        devices: how many of the visible devices run the episodes (default: all;
            ``sim.clutter_removal``'s ``devices``).
    """
    if not seeds:
        raise SystemExit("--seeds needs at least one seed")
    if planner == "vgn":
        _check_vgn(gripper, vgn)

    import sim
    from benchmarks.common import (
        compilation_cache,
        device_info,
        resolve_objects_or_exit,
        run_facts,
        table1_hand,
        table1_params,
        write_results,
    )
    from sim.removal import RemovalOptions, clutter_removal

    compilation_cache()
    pool = resolve_objects_or_exit(list(objects))
    try:
        opts = RemovalOptions(
            scene=scene, objects_per_round=objects_per_round, scale=scale, pick=pick, view=view
        )
    except ValueError as e:
        raise SystemExit(str(e)) from e
    info = device_info()
    # Table I's execution numbers among free neighbours (nearest contact; the hold in 1/120 s)
    # and its 3-finger hand (the fingertips' torsional friction)
    config = sim.TrialConfig(
        impl=impl,
        params=table1_params().replace(**{"approach.from_here": from_here}),
        camera=camera,
        episode=sim.EpisodeConfig(
            gripper=gripper, jaw=jaw, hand=table1_hand(), hold_time=hold_time
        ),
    )
    runs = []
    for seed in seeds:
        res = clutter_removal(
            rounds,
            seed=seed,
            objects=pool,
            options=opts,
            config=config,
            peer=vgn if planner == "vgn" else None,
            devices=devices,
        )
        print(_seed_line(seed, res), flush=True)
        runs.append(res.to_dict())
    ours = summarize([r["total"] for r in runs])
    label = _row_label(planner, vgn, gripper, objects)
    lines = table(scene, ours, label)
    print("\n".join(lines))
    doc = dict(
        task="clutter_removal",
        scene=scene,
        gripper=gripper,
        view=view,
        planner=planner,
        vgn=dataclasses.asdict(vgn) if planner == "vgn" else None,
        jaw=dataclasses.asdict(jaw) if gripper == "parallel" else None,
        objects=list(objects),
        camera=dataclasses.asdict(camera),
        summary=ours,
        anchors=ANCHORS,
        runs=runs,
        **run_facts(info),
    )
    md = [
        f"# Clutter removal ({scene}) on {doc['hardware']}",
        "",
        _intro(doc, opts, rounds, impl),
        "",
        *lines,
        "",
    ]
    write_results(json, doc, md)
    _plot(scene, ours, label, json.with_suffix(".png"))


def _seed_line(seed: int, res) -> str:
    """One seed's line as it ends: GSR, DR, its time, how the rounds ended, why grasps failed
    and, where measured, the planning time a scene."""
    t = res.totals()
    return (
        f"seed {seed}: GSR {100 * t['gsr']:.1f}% ({t['successes']}/{t['grasps']}), "
        f"DR {100 * t['dr']:.1f}% of {t['objects']} objects, {res.wall_time_s:.0f} s; "
        f"round ends {t['round_ends']}; failures {t['failure_reasons']}"
        + (
            f"; planning {1e3 * res.timings['planning_per_scene_mean']:.0f} ms a scene"
            if "planning_per_scene_mean" in res.timings
            else ""
        )
    )


def _row_label(planner: str, vgn: VGNOptions, gripper: str, objects: tuple[str, ...]) -> str:
    """Our row's label in the table beside the anchors."""
    if planner == "vgn":
        return f"VGN, released weights, measured here ({vgn.views} views; {','.join(objects)})"
    return f"gaussgrasp ({gripper}, {','.join(objects)})"


def _intro(doc: dict, opts, rounds: int, impl: str) -> str:
    """The markdown's first paragraph, from the run's ``doc`` (its seeds' runs, planner, gripper,
    objects and camera) and options: what ran, on what, when, and what the anchors are."""
    import jax
    import mujoco

    runs, vgn = doc["runs"], doc["vgn"]
    return (
        f"{len(runs)} seed(s) x {rounds} rounds of up to {opts.objects_per_round} objects from "
        f"{', '.join(doc['objects'])}, planner '{doc['planner']}'"
        + (f" (VGN's '{vgn['views']}' views, its released weights)" if vgn else "")
        + f", gripper '{doc['gripper']}', camera '{opts.view}', scale "
        f"{opts.scale_range()}, pick '{opts.pick}', impl '{impl}', "
        f"min_points {doc['camera']['min_points']}; "
        f"{doc['date']}, jax {jax.__version__}, mujoco {mujoco.__version__}; wall time "
        f"{sum(r['wall_time_s'] for r in runs):.0f} s, compile included. The anchors are the GIGA "
        "paper's (their meshes, gripper and simulator): not a like-for-like comparison."
    )


if __name__ == "__main__":
    tyro.cli(main)
