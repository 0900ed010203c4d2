"""The paper's Table I in simulation: the 15 kitchen objects x N randomized trials of the closed
loop (simulated SR4000 -> perceive -> plan -> MJX execution with torque-sensed retries), printed
in the paper's format beside the paper's column, written as JSON, markdown and a bar plot.

    python benchmarks/table1.py --trials 20 --seed 0 --json benchmarks/results/table1_cpu.json
    python benchmarks/table1.py --trials 100 --ablation --device gpu   # + blind and exact rows

The paper's per-object results were not available to this project except the Nivea shower gel
(1/8) and the total (48/59 on the real robot); other rows of the paper column read 'n/a'.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Literal

import tyro

PAPER = {"Nivea shower gel": (1, 8)}
PAPER_TOTAL = (48, 59)


def _select_device(device: str | None) -> None:
    if device == "cpu":
        os.environ["JAX_PLATFORMS"] = "cpu"
    elif device == "gpu":
        os.environ["JAX_PLATFORMS"] = "cuda"


def _row_table(runs: dict[str, dict]) -> str:
    main = next(iter(runs.values()))
    head = "| object | size (cm) | paper |"
    sep = "|---|---|---|"
    for label in runs:
        head += f" {label}: success | first attempt | mean attempts |"
        sep += "---|---|---|"
    lines = [head, sep]
    by_name = {label: {o["name"]: o for o in r["objects"]} for label, r in runs.items()}
    for o in main["objects"]:
        name = o["name"]
        size = " x ".join(f"{v:g}" for v in o["size_cm"])
        paper = "{}/{}".format(*PAPER[name]) if name in PAPER else "n/a"
        line = f"| {name} | {size} | {paper} |"
        for label in runs:
            r = by_name[label][name]
            line += (
                f" {r['successes']}/{r['trials']} | {r['first_attempt_successes']}/{r['trials']} |"
                f" {r['mean_attempts']:.2f} |"
            )
        lines.append(line)
    line = "| **total** | | {}/{} |".format(*PAPER_TOTAL)
    for r in runs.values():
        t = r["total"]
        line += (
            f" {t['successes']}/{t['trials']} ({100 * t['successes'] / t['trials']:.0f}%) |"
            f" {t['first_attempt_successes']}/{t['trials']}"
            f" ({100 * t['first_attempt_successes'] / t['trials']:.0f}%) |"
            f" {t['mean_attempts']:.2f} |"
        )
    lines.append(line)
    return "\n".join(lines)


def _plot(runs: dict[str, dict], path: Path, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [o["name"] for o in next(iter(runs.values()))["objects"]]
    x = np.arange(len(names))
    width = 0.8 / (len(runs) + 1)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    paper = [PAPER[n][0] / PAPER[n][1] if n in PAPER else np.nan for n in names]
    ax.bar(x - 0.4 + width / 2, paper, width, label="paper (real robot)", color="0.6")
    for i, (label, r) in enumerate(runs.items()):
        by = {o["name"]: o for o in r["objects"]}
        rate = [by[n]["successes"] / by[n]["trials"] for n in names]
        ax.bar(x - 0.4 + width * (i + 1.5), rate, width, label=label)
    ax.set_xticks(x, names, rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.set_title(
        title or "Table I in simulation (paper: only the Nivea gel's row and the total known)"
    )
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _failure_table(runs: dict[str, dict]) -> str:
    """Why the failed trials failed (``sim.TrialResults.failure_reasons``), per run and object."""
    lines = ["Failures by reason (the last round's; `sim.results.FAILURE_REASONS`):", ""]
    for label, r in runs.items():
        parts = [
            f"{o['name']}: " + ", ".join(f"{k} {v}" for k, v in o.get("failures", {}).items())
            for o in r["objects"]
            if o.get("failures")
        ]
        total = ", ".join(f"{k} {v}" for k, v in r["total"].get("failures", {}).items())
        lines.append(f"- **{label}** ({total or 'none'}): " + "; ".join(parts))
        first = r["total"].get("first_round_failures")
        if first is not None and r["total"].get("max_rounds", 1) > 1:
            said = ", ".join(f"{k} {v}" for k, v in first.items())
            lines.append(f"  - its first rounds' failures: {said or 'none'}")
    return "\n".join(lines)


def _series_pairs(runs: dict[str, dict], key: str):
    """``(label, first, other)`` for each run after the first whose per-trial series ``key``
    pairs with the first run's (both recorded, the same trials)."""
    labels = list(runs)
    main = runs[labels[0]].get("per_trial", {}).get(key)
    for label in labels[1:]:
        other = runs[label].get("per_trial", {}).get(key)
        if main is not None and other is not None and len(other) == len(main):
            yield label, main, other


def _sign_test(wins: int, losses: int) -> tuple[int, float]:
    """``(n, p)``: the ``n = wins + losses`` trials that differ and the two-sided sign test's p
    on them (``scipy.stats.binomtest``; 1 when none differ)."""
    from scipy.stats import binomtest

    n = wins + losses
    return n, (binomtest(wins, n).pvalue if n else 1.0)


def _paired_table(runs: dict[str, dict]) -> str:
    """Each run against the first, trial by trial (one call's runs share their worlds): how many
    both lifted, neither, only the one or only the other, and a two-sided sign test on the trials
    where they differ (``scipy.stats.binomtest``: how likely so uneven a split is if neither run
    is better); the same for clean grasps (lifted, the hand never touching an obstacle:
    ``TrialResults.obstacle_contact_steps``) where both runs have them, and the pushes on the
    obstacles (all rounds', the first round's): in how many touched trials each pushed less.
    Empty with one run, or without per-trial results (older JSON)."""
    labels = list(runs)
    lines = []
    for key, what in (("success", "lifted"), ("clean", "clean")):
        for label, main, other in _series_pairs(runs, key):
            pairs = list(zip(main, other, strict=True))
            both, neither = pairs.count(("1", "1")), pairs.count(("0", "0"))
            only_main, only_other = pairs.count(("1", "0")), pairs.count(("0", "1"))
            n, p = _sign_test(only_main, only_other)
            lines.append(
                f"- **{labels[0]}** against **{label}**, {what}: both {both}, neither {neither}, "
                f"only {labels[0]} {only_main}, only {label} {only_other} (two-sided sign test "
                f"on the {n} that differ: p = {p:.3g})"
            )
    for key, what in (
        ("obstacle_impulse_ns", "the push on the obstacles"),
        ("first_round_obstacle_impulse_ns", "the first round's push"),
    ):
        for label, main, other in _series_pairs(runs, key):
            pairs = [(a, b) for a, b in zip(main, other, strict=True) if a > 0 or b > 0]
            less = sum(a < b for a, b in pairs)
            more = sum(a > b for a, b in pairs)
            n, p = _sign_test(less, more)
            lines.append(
                f"- **{labels[0]}** against **{label}**, {what} (N s): of the "
                f"{len(pairs)} trials where either touched one, {labels[0]} pushed less in "
                f"{less}, more in {more} (sign test: p = {p:.3g}); summed "
                f"{sum(a for a, _ in pairs):.1f} against {sum(b for _, b in pairs):.1f}"
            )
    if not lines:
        return ""
    return "\n".join(
        [
            "Trial by trial (the same worlds; 'clean' = lifted and the hand never touched an "
            "obstacle, seen or hidden, before the carry; the push: the hand-obstacle contacts' "
            "normal forces integrated over the attempts, pinch, lift and hold):",
            "",
            *lines,
        ]
    )


def _contact_line(runs: dict[str, dict]) -> str:
    """Per run: trials whose hand touched an obstacle (the attempts, pinch, lift, hold) and clean
    successes; empty where no run recorded them."""
    parts = []
    for label, r in runs.items():
        t = r["total"]
        if "obstacle_touched" in t:
            push = (
                f", pushed {t['obstacle_impulse_ns']:.1f} N s in all (hardest contact "
                f"{t['obstacle_peak_force_n']:.1f} N)"
                if "obstacle_impulse_ns" in t
                else ""
            )
            parts.append(
                f"**{label}** touched an obstacle in {t['obstacle_touched']}/{t['trials']}, "
                f"clean successes {t['clean_successes']}/{t['trials']}{push}"
            )
    if not parts:
        return ""
    return "Obstacle contact (the hand against an obstacle, seen or hidden): " + "; ".join(parts)


def trial_config(o: dict, overrides: dict):
    """The :class:`sim.TrialConfig` of one run: its options ``o`` (the flags of :func:`main`)
    and the ``--param`` overrides (``benchmarks.common.apply_params``)."""
    import sim
    from benchmarks.common import apply_params
    from sim.camera import CameraOptions
    from sim.episode import EpisodeConfig, GripParams
    from sim.world import WorldOptions

    grip = GripParams()
    params = apply_params(overrides).replace(
        **{
            "retry": o["retry"],
            "contact.expected_contacts": o["expected_contacts"],
            "grip.hold_step_factor": o["hold_step_factor"],
            "grip.thumb_ratio": o.get("thumb_ratio", grip.thumb_ratio),
            "grip.latch": o.get("latch", grip.latch),
        }
    )
    camera = CameraOptions(**{k: o[k] for k in _CAMERA_FLAGS})
    return sim.TrialConfig(
        world=WorldOptions(perception=o["perception"], p_hidden=o["p_hidden"]),
        camera=camera,
        episode=EpisodeConfig(object_hits_obstacles=o["object_hits_obstacles"]),
        params=params,
        rounds=o["rounds"],
        remember_contacts=o["remember_contacts"],
    )


_CAMERA_FLAGS = ("support", "front_strip", "level", "table_edge", "flying_jump", "top_depth")


def main(
    trials: int = 20,
    seed: int = 0,
    json: Path = Path("benchmarks/results/table1.json"),
    no_retry: bool = False,
    device: Literal["cpu", "gpu"] | None = None,
    perception: Literal["tof", "front_view", "exact"] = "tof",
    ablation: bool = False,
    batch_size: int | None = None,
    support: bool = True,
    expected_contacts: bool = True,
    rounds: int = 2,
    front_strip: bool = True,
    level: bool = True,
    table_edge: bool = True,
    flying_jump: float = 0.01,
    top_depth: bool = True,
    p_hidden: float = 0.5,
    object_hits_obstacles: bool = False,
    remember_contacts: bool = False,
    hold_step_factor: int = 2,
    variants: bool = False,
    compare: tuple[str, ...] = (),
    objects: tuple[str, ...] = (),
    param: tuple[str, ...] = (),
) -> None:
    """Run Table I in simulation and write its JSON, markdown and plot.

    Args:
        trials: randomized trials per object.
        seed: seed of the worlds, noise and camera errors (the same for every run of an ablation).
        json: JSON output; the markdown and the bar plot (PNG) are written beside it.
        no_retry: a blind grasp (a felt collision does not trigger a re-plan).
        device: JAX platform (default: JAX's choice).
        perception: the planner's input: the simulated ToF camera + perceive_frames (the closed loop),
            the front-view degradation model, or the exact Gaussians.
        ablation: also run the same trials blind (no retry, one round), with exact perception,
            with the paper's contact rule (every felt contact an obstacle), with one round (or
            two), and without the standing-object model (or with it).
        batch_size: worlds per compiled batch (default: all trials of the run at once).
        support: the perception's standing-object model (``sim.camera.CameraOptions.support``).
        expected_contacts: a finger touching the believed target is not a collision
            (``sim.episode.ContactRules.expected_contacts``); off: the paper's rule.
        rounds: a failed trial repeats the whole action, perception included, up to this many
            times in all (the paper's suggestion; 1: no repetition).
        front_strip: the support model's front face from the median depth of the cluster's
            middle (``sim.camera.CameraOptions.front_strip``); off: its 5% depth quantile.
        level: level the perceived scene by the fitted table plane (``CameraOptions.level``).
        table_edge: with level, also undo the yaw of the table's far edge
            (``CameraOptions.table_edge``: the table's pose is known).
        flying_jump: metres: the perception drops the ToF camera's flying pixels
            (``sim.camera.CameraOptions.flying_jump``); 0: keeps them.
        top_depth: the support model measures the object's depth from its top face
            (``CameraOptions.top_depth``); off: as deep as it is wide.
        p_hidden: probability of an occluded obstacle right behind the target, which the
            fingers meet unexpectedly (``sim.world.WorldOptions.p_hidden``; 1: every world, the
            worlds where the re-plan has work to do).
        object_hits_obstacles: the target collides with the obstacles
            (``sim.episode.EpisodeConfig.object_hits_obstacles``); off: only the hand touches them, a
            target pushed into the obstacle behind it passes through.
        remember_contacts: a later round's scene keeps the earlier rounds' felt contacts as
            obstacles (``sim.rounds.remember_felt_contacts``); off: the new perception alone.
        hold_step_factor: the 10 s hold in physics steps this many times 1/240 s
            (``sim.episode.GripParams.hold_step_factor``; 2, the default since 2026-12-22 by
            ``benchmarks/results/preregistration_gpu_hold120.md``: 1200 steps of 1/120 s
            instead of 2400; 1: the 240 Hz hold of every run before, and of ``diagnose.py
            --like-table1``, whose recorded traces need it).
        variants: also run the same trials with the other front_strip, level, table_edge,
            flying_jump and top_depth settings, and the old grip.
        compare: further runs by their label (those of ``ablation`` and ``variants``, e.g.
            'blind', 'old perception'), after the main run.
        objects: Table I names to run (default: all 15), e.g. ``--objects "Salt shaker" Sponge``;
            the same seed gives the same worlds as in a run of the same objects.
        param: ``PATH=NUMBER`` for :class:`sim.episode.EpisodeParams` by its dotted path, in
            every run (the main one and those compared), e.g. ``--param
            contact.target_margin=0.08`` (``benchmarks.common.param_paths``);
            ``control.NAME=NUMBER`` for :meth:`sim.control.ControlParams.create`, e.g.
            ``--param control.repel_margin=0.06``; ``cost.NAME=NUMBER`` for the planner's
            :meth:`gaussgrasp.cost.CostParams.create`, e.g. ``--param cost.obstacle_weight=3``.

    """
    _select_device(device)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax
    import mujoco

    import sim
    from benchmarks.common import (
        device_info,
        hardware_name,
        parse_exec_params,
        resolve_objects_or_exit,
        sim_versions,
    )

    cache = Path(__file__).resolve().parents[1] / ".jax_cache"
    jax.config.update("jax_compilation_cache_dir", str(cache))
    if objects:  # a misspelt name stops here, before any run
        resolve_objects_or_exit(objects)
    overrides = parse_exec_params(param)  # a bad one stops here, before any run
    if not 0.0 <= p_hidden <= 1.0:  # also NaN
        raise SystemExit(f"--p-hidden must be in [0, 1]; got {p_hidden}")
    info = device_info()
    base = dict(
        retry=not no_retry,
        perception=perception,
        expected_contacts=expected_contacts,
        rounds=rounds,
        support=support,
        front_strip=front_strip,
        level=level,
        table_edge=table_edge,
        flying_jump=flying_jump,
        top_depth=top_depth,
        p_hidden=p_hidden,
        object_hits_obstacles=object_hits_obstacles,
        remember_contacts=remember_contacts,
        hold_step_factor=hold_step_factor,
    )
    tag = perception + (" blind" if no_retry else "")
    other_rounds = 1 if rounds > 1 else 2
    ablations = [  # the most telling first: a run cut short by a time limit keeps these
        ("blind", dict(base, retry=False, rounds=1)),
        ("exact", dict(base, perception="exact")),
        ("paper contacts", dict(base, expected_contacts=not expected_contacts)),
        (f"{other_rounds} round{'s' * (other_rounds > 1)}", dict(base, rounds=other_rounds)),
        ("no support" if support else "support", dict(base, support=not support)),
    ]
    if perception != "tof":  # the support model is the camera's
        ablations = [p for p in ablations if "support" not in p[0]]
    others = [
        (
            "no front strip" if front_strip else "front strip",
            dict(base, front_strip=not front_strip),
        ),
        ("no level" if level else "level", dict(base, level=not level)),
        (
            "no table edge" if table_edge else "table edge",
            dict(base, table_edge=not table_edge, level=True),
        ),
        (
            "flying pixels kept" if flying_jump > 0 else "flying pixels dropped",
            dict(base, flying_jump=0.0 if flying_jump > 0 else 0.01),
        ),
        ("no top depth" if top_depth else "top depth", dict(base, top_depth=not top_depth)),
        (
            "old perception" if flying_jump > 0 and top_depth else "new perception",
            dict(base, flying_jump=0.0 if flying_jump > 0 else 0.01, top_depth=not top_depth),
        ),
        # the pinch before the balanced thumb and the latched grip (sim.episode.GripParams)
        ("old grip", dict(base, thumb_ratio=1.0, latch=False)),
        (
            "hold at 240 Hz" if hold_step_factor > 1 else "hold at 120 Hz",
            dict(base, hold_step_factor=1 if hold_step_factor > 1 else 2),
        ),
    ]
    known = dict(ablations + others)
    plan = [(tag, base)]
    if ablation:
        plan += ablations
    if variants:
        plan += others
    for label in compare:
        if label not in known:
            raise SystemExit(f"unknown --compare run {label!r}; known: {sorted(known)}")
        plan.append((label, known[label]))
    plan = list(dict(plan).items())

    def write() -> str:
        """JSON, markdown and plot of the runs so far (after every run: a run cut short by a
        time limit keeps what it measured)."""
        table = _row_table(runs)
        doc = dict(
            trials_per_object=trials,
            seed=seed,
            support=support,
            expected_contacts=expected_contacts,
            rounds=rounds,
            front_strip=front_strip,
            level=level,
            table_edge=table_edge,
            flying_jump=flying_jump,
            top_depth=top_depth,
            p_hidden=p_hidden,
            object_hits_obstacles=object_hits_obstacles,
            remember_contacts=remember_contacts,
            hold_step_factor=hold_step_factor,
            params=overrides,
            device=info,
            hardware=hardware_name(info),
            versions=sim_versions(),
            date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            wall_time_s=time.perf_counter() - t_all,
            paper=dict(per_object={k: list(v) for k, v in PAPER.items()}, total=list(PAPER_TOTAL)),
            runs=runs,
        )
        json.parent.mkdir(parents=True, exist_ok=True)
        json.write_text(_json_dumps(doc))
        md = [
            f"# Table I in simulation on {hardware_name(info)}",
            "",
            f"{trials} trials per object, seed {seed}, "
            + (f"a hidden obstacle with probability {p_hidden:g}, " if p_hidden != 0.5 else "")
            + ("the target colliding with the obstacles, " if object_hits_obstacles else "")
            + ("later rounds remembering the felt contacts, " if remember_contacts else "")
            + f"the hold in steps of {hold_step_factor}/240 s, "
            + f"{doc['date']}, jax {jax.__version__}, "
            f"mujoco {mujoco.__version__}; wall time {doc['wall_time_s']:.0f} s, compile included. "
            "'tof' = the closed loop (simulated SR4000 -> perceive_frames -> plan -> execution); "
            "'blind' = no re-plan after a felt collision; 'exact' = the true Gaussians; "
            "'paper contacts' = every felt contact is an obstacle (also a finger touching the "
            "target); 'support' = the standing-object perception model; 'front strip' = its "
            "front face from the median depth of the cluster's middle; 'level' = the scene "
            "levelled by the fitted table plane; 'table edge' = also turned so that the table's "
            "far edge runs along x (its pose known); 'flying pixels' = the ToF camera's mixed "
            "pixels at edges (dropped by default); 'top depth' = the object's depth from its top "
            "face (off: as deep as wide); 'old grip' = the thumb closing with the fingers' torque "
            "and the fingers' servo targets following the joints during the hold; 'hold at 120 Hz' = the "
            "10 s hold (after the lift) in physics steps of 1/120 s; 'N rounds' = a failed "
            "trial repeats the whole action, perception included. Options of each run are in the "
            "JSON."
            + (
                f" Every run with EpisodeParams {', '.join(f'{k}={_num(v)}' for k, v in overrides.items())}."
                if overrides
                else ""
            ),
            "",
            table,
            "",
            _failure_table(runs),
            "",
        ]
        if contact := _contact_line(runs):
            md += [contact, ""]
        if paired := _paired_table(runs):
            md += [paired, ""]
        json.with_suffix(".md").write_text("\n".join(md))
        _plot(runs, json.with_suffix(".png"))
        return table

    runs: dict[str, dict] = {}
    t_all = time.perf_counter()
    for label, kw in plan:
        t0 = time.perf_counter()
        res = sim.run_trials(
            list(objects) or "table1",
            trials,
            seed=seed,
            batch_size=batch_size,
            config=trial_config(kw, overrides),
        )
        d = res.to_dict()
        d["wall_time_s"] = time.perf_counter() - t0
        # the options as given (--param's control.* as the numbers, not the ControlParams)
        d["options"] = dict(kw, **overrides)
        # per trial, in run order (the same worlds in every run of one call): lifted and lifted
        # at the first attempt, as strings of 0 and 1 (what the paired comparison needs)
        d["per_trial"] = {
            key: "".join("1" if t[key] else "0" for t in d["trials"])
            for key in ("success", "first_attempt_success")
        }
        if res.obstacle_contact_steps is not None:
            d["per_trial"]["clean"] = "".join("1" if c else "0" for c in res.clean_success())
            d["per_trial"]["obstacle_contact_steps"] = res.obstacle_contact_steps.tolist()
        if res.obstacle_impulse is not None:
            d["per_trial"]["obstacle_impulse_ns"] = [
                round(float(v), 4) for v in res.obstacle_impulse
            ]
            d["per_trial"]["obstacle_peak_force_n"] = [
                round(float(v), 3) for v in res.obstacle_peak_force
            ]
        if res.first_round_obstacle_impulse is not None:
            d["per_trial"]["first_round_obstacle_impulse_ns"] = [
                round(float(v), 4) for v in res.first_round_obstacle_impulse
            ]
        del d["trials"]
        runs[label] = d
        t = d["total"]
        print(
            f"{label}: {t['successes']}/{t['trials']} success, "
            f"{t['first_attempt_successes']}/{t['trials']} first attempt, "
            f"{d['wall_time_s']:.1f} s (compile included; "
            + ", ".join(f"{k} {v:.1f} s" for k, v in d["timings_s"].items())
            + ")",
            flush=True,
        )
        table = write()
    print(table)
    if contact := _contact_line(runs):
        print(contact)
    if paired := _paired_table(runs):
        print(paired)
    print(f"wrote {json}, {json.with_suffix('.md')}, {json.with_suffix('.png')}")


def _num(v) -> str:
    """A ``--param`` value as written: a number, or numbers joined by commas."""
    return ",".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"


def _json_dumps(doc) -> str:
    return json.dumps(doc, indent=2) + "\n"


if __name__ == "__main__":
    tyro.cli(main)
