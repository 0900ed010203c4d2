"""The paper's Table I in simulation: the 15 kitchen objects x N randomized trials of the closed
loop (simulated SR4000 -> perceive -> plan -> MJX execution with torque-sensed retries), printed
in the paper's format beside the paper's column, written as JSON, markdown and a bar plot.

    python benchmarks/table1.py --trials 20 --seed 0 --json benchmarks/results/table1_cpu.json
    python benchmarks/table1.py --trials 100 --ablation --device gpu   # + blind and exact rows
    python benchmarks/table1.py --trials 8 --world.p-hidden 1 --params.contact.target-margin 0.06

The objects are the paper's 15 (``sim.paper_objects``), in Table I's order; the paper column is
Table I's successes/trials on the real robot (48/59 in all). ``--objects stand-ins`` runs the
project's earlier primitive set (no paper column for them).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import tyro

if __name__ == "__main__":  # --device before JAX starts; benchmarks.* importable as a script
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.jax_platform import join_from_argv, select_from_argv

    select_from_argv(sys.argv[1:])
    join_from_argv(sys.argv[1:])  # several processes: joined before sim starts a backend

import sim  # noqa: E402
from benchmarks.common import TABLE1_BATCH, table1_hand, table1_params  # noqa: E402
from benchmarks.jax_platform import select as _select_device  # noqa: E402, F401
from sim.config import TrialConfig  # noqa: E402
from sim.episode import EpisodeConfig  # noqa: E402
from sim.paper_objects import PAPER_OBJECTS  # noqa: E402
from sim.world import WorldOptions  # noqa: E402

PAPER = {p.name: (p.successes, p.trials) for p in PAPER_OBJECTS}
"""Table I's successes/trials per object, as printed."""


def paper_row(name: str) -> tuple[int, int] | None:
    """Table I's successes/trials of the object named ``name`` (ignoring case, spaces and
    punctuation: the stand-in 'Nivea shower gel' of earlier runs is the paper's too), or None."""
    key = lambda n: "".join(c for c in n.lower() if c.isalnum())  # noqa: E731
    return next((v for k, v in PAPER.items() if key(k) == key(name)), None)


PAPER_TOTAL = (48, 59)


def _row_table(runs: dict[str, dict]) -> str:
    main = next(iter(runs.values()))
    head = "| object | size (cm) | paper |"
    sep = "|---|---|---|"
    clean = {label: "neighbours" in r["total"] for label, r in runs.items()}
    for label in runs:
        head += f" {label}: success | first attempt | mean attempts |"
        sep += "---|---|---|"
        if clean[label]:  # free clutter: the clean successes and the neighbours disturbed
            head += " clean success | neighbours toppled / moved |"
            sep += "---|---|"
    lines = [head, sep]
    by_name = {label: {o["name"]: o for o in r["objects"]} for label, r in runs.items()}
    for o in main["objects"]:
        name = o["name"]
        size = " x ".join(f"{v:g}" for v in o["size_cm"])
        row = paper_row(name)
        paper = "{}/{}".format(*row) if row else "n/a"
        line = f"| {name} | {size} | {paper} |"
        for label in runs:
            r = by_name[label][name]
            line += (
                f" {r['successes']}/{r['trials']} | {r['first_attempt_successes']}/{r['trials']} |"
                f" {r['mean_attempts']:.2f} |"
            )
            if clean[label]:
                line += _clutter_cells(r)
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
        if "neighbours" in t:
            line += _clutter_cells(t)
    lines.append(line)
    return "\n".join(lines)


def _clutter_cells(r: dict) -> str:
    """A row's clean successes and neighbours toppled / moved (of those that stood)."""
    return (
        f" {r['clean_successes']}/{r['trials']} ({100 * r['clean_successes'] / r['trials']:.0f}%)"
        f" | {r['neighbours_toppled']} / {r['neighbours_moved']} of {r['neighbours']} |"
    )


def _plot(runs: dict[str, dict], path: Path, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [o["name"] for o in next(iter(runs.values()))["objects"]]
    x = np.arange(len(names))
    width = 0.8 / (len(runs) + 1)
    fig, ax = plt.subplots(figsize=(12, 4.5))
    paper = [(lambda r: r[0] / r[1] if r else np.nan)(paper_row(n)) for n in names]
    ax.bar(x - 0.4 + width / 2, paper, width, label="paper (real robot)", color="0.6")
    for i, (label, r) in enumerate(runs.items()):
        by = {o["name"]: o for o in r["objects"]}
        rate = [by[n]["successes"] / by[n]["trials"] for n in names]
        bars = ax.bar(x - 0.4 + width * (i + 1.5), rate, width, label=label)
        if "clean_successes" in by[names[0]] and "neighbours" in by[names[0]]:
            clean = [by[n]["clean_successes"] / by[n]["trials"] for n in names]
            ax.bar(
                x - 0.4 + width * (i + 1.5),
                clean,
                width * 0.5,
                color=bars.patches[0].get_facecolor(),
                edgecolor="black",
                hatch="//",
                label=f"{label}: clean",
            )
    ax.set_xticks(x, names, rotation=40, ha="right", fontsize=8)
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1.05)
    ax.set_title(title or "Table I in simulation beside the paper's real robot")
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
    is better); the same for clean grasps (``TrialResults.clean_success``) and, with free
    neighbours, for the trials that left every neighbour standing in place
    (``TrialResults.disturbed``) where both runs have them, and the pushes on the obstacles (all
    rounds', the first round's): in how many touched trials each pushed less.
    Empty with one run, or without per-trial results (older JSON)."""
    labels = list(runs)
    lines = []
    for key, what in (
        ("success", "lifted"),
        ("clean", "clean"),
        ("undisturbed", "left every neighbour standing in place"),
    ):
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
            "Trial by trial (the same worlds; 'clean' = lifted and, among free neighbours, none "
            "toppled (tilted over 30 degrees or off the table) or moved (over 2 cm), among fixed "
            "obstacles the hand never touched one, seen or hidden, before the carry; the push: "
            "the hand's contacts with obstacles and neighbours, normal forces integrated over the "
            "attempts, pinch, lift and hold):",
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
            where = (
                f" (with a phalanx during the attempts in {t['obstacle_touched_phalanx']}, the "
                f"palm in {t['obstacle_touched_palm']}, during the pinch, lift and hold in "
                f"{t['obstacle_touched_grip']})"
                if "obstacle_touched_phalanx" in t
                else ""
            )
            dist = (
                f"; of the {t['trials_disturbing']} trials that disturbed a neighbour, touched "
                f"by a phalanx in the attempts {t['disturbing_touched_phalanx']}, by the palm "
                f"{t['disturbing_touched_palm']}, in the grip {t['disturbing_touched_grip']}, "
                f"not at all {t['disturbing_untouched']}"
                if "disturbing_touched_phalanx" in t
                else ""
            )
            parts.append(
                f"**{label}** touched an obstacle in {t['obstacle_touched']}/{t['trials']}"
                f"{where}, clean successes {t['clean_successes']}/{t['trials']}{push}{dist}"
            )
    if not parts:
        return ""
    return "Obstacle contact (the hand against an obstacle, seen or hidden): " + "; ".join(parts)


def table1_config() -> TrialConfig:
    """Table I's run: the closed loop (simulated SR4000 -> perceive_frames -> plan -> MJX) among
    free neighbours (the 'dense' preset: 2-3 other objects of the set 0.5-3 cm off the target and
    maybe one hidden behind it, which the hand can push over; ``--world.clutter fixed``: the
    static obstacle cylinders of the runs before 2026-12-23), two rounds, the hold after the
    lift in 1/120 s steps (adopted by ``benchmarks/results/preregistration_gpu_hold120.md``;
    ``--params.grip.hold-step-factor 1``: the 240 Hz hold of the runs before 2026-12-22), and
    a touch nearer a believed neighbour than the target a collision
    (:attr:`sim.episode.ContactRules.nearest_contact`, chosen by the sweep in
    ``benchmarks/results/sweep36_*``: among dense neighbours more clean successes and fewer
    disturbed than the 8 cm margin alone; ``--params.contact.no-nearest-contact``: the runs
    before 2026-12-24), and the hand pre-shaped for the believed width
    (``GripParams.preshape``, ``benchmarks/results/preregistration_issue35_preshape_ramp.md``;
    ``--params.grip.no-preshape``: the runs before 2026-12-25), and the fingertips' torsional
    friction (:func:`benchmarks.common.table1_hand`,
    ``benchmarks/results/preregistration_issue35_tipcondim.md``; ``--episode.hand.tip-condim 3``:
    the point contacts of the runs before 2026-12-25 07:00 UTC)."""
    return TrialConfig(
        world=WorldOptions(perception="tof", clutter="dense"),
        episode=EpisodeConfig(hand=table1_hand()),
        rounds=2,
        params=table1_params(),
    )


TABLE1 = table1_config()


def _flip(cfg: TrialConfig, **camera) -> TrialConfig:
    return dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, **camera))


def comparisons(base: TrialConfig) -> tuple[list, list]:
    """``(ablations, variants)``: each ``(label, config)`` run on the same worlds as ``base``.
    The ablations, the most telling first (a run cut short by a time limit keeps these): the
    blind grasp (no re-plan, one round), exact Gaussians, the paper's contact rule, the other
    round count, the standing-object model switched; the variants: each perception switch, the
    old perception, the old grip and the other hold."""
    p, cam = base.params, base.camera
    other_rounds = 1 if base.rounds > 1 else 2
    ablations = [
        ("blind", dataclasses.replace(base, params=p.replace(retry=False), rounds=1)),
        (
            "exact",
            dataclasses.replace(base, world=dataclasses.replace(base.world, perception="exact")),
        ),
        (
            "paper contacts",
            dataclasses.replace(
                base,
                params=p.replace(**{"contact.expected_contacts": not p.contact.expected_contacts}),
            ),
        ),
        (
            f"{other_rounds} round{'s' * (other_rounds > 1)}",
            dataclasses.replace(base, rounds=other_rounds),
        ),
    ]
    if base.world.perception == "tof":  # the support model is the camera's
        ablations.append(
            ("no support" if cam.support else "support", _flip(base, support=not cam.support))
        )
    flying = 0.0 if cam.flying_jump > 0 else 0.01
    factor = p.grip.hold_step_factor
    variants = [
        (
            "no front strip" if cam.front_strip else "front strip",
            _flip(base, front_strip=not cam.front_strip),
        ),
        ("no level" if cam.level else "level", _flip(base, level=not cam.level)),
        (
            "no table edge" if cam.table_edge else "table edge",
            _flip(base, table_edge=not cam.table_edge, level=True),
        ),
        (
            "flying pixels kept" if cam.flying_jump > 0 else "flying pixels dropped",
            _flip(base, flying_jump=flying),
        ),
        (
            "no top depth" if cam.top_depth else "top depth",
            _flip(base, top_depth=not cam.top_depth),
        ),
        (
            "old perception" if cam.flying_jump > 0 and cam.top_depth else "new perception",
            _flip(base, flying_jump=flying, top_depth=not cam.top_depth),
        ),
        # the pinch before the balanced thumb and the latched grip (sim.episode.GripParams)
        (
            "old grip",
            dataclasses.replace(
                base, params=p.replace(**{"grip.thumb_ratio": 1.0, "grip.latch": False})
            ),
        ),
        (
            "hold at 240 Hz" if factor > 1 else "hold at 120 Hz",
            dataclasses.replace(
                base, params=p.replace(**{"grip.hold_step_factor": 1 if factor > 1 else 2})
            ),
        ),
    ]
    return ablations, variants


def config_dict(obj):
    """A config tree as JSON-ready nested dicts (tuples as lists; the control and search
    parameter arrays are named by ``--param`` alone, not written)."""
    if dataclasses.is_dataclass(obj):
        return {
            f.name: config_dict(getattr(obj, f.name))
            for f in dataclasses.fields(obj)
            if f.name not in ("control", "search")
        }
    if isinstance(obj, tuple):
        return [config_dict(v) for v in obj]
    return obj


def main(
    trials: int = 20,
    seed: int = 0,
    json: Path = Path("benchmarks/results/table1.json"),
    device: Literal["cpu", "gpu"] | None = None,
    config: Annotated[TrialConfig, tyro.conf.arg(name="")] = TABLE1,
    ablation: bool = False,
    variants: bool = False,
    compare: tuple[str, ...] = (),
    objects: tuple[str, ...] = (),
    param: tuple[str, ...] = (),
    batch_size: int | None = TABLE1_BATCH,
    devices: int | None = None,
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    distributed: bool = False,
) -> None:
    """Run Table I in simulation and write its JSON, markdown and plot.

    Args:
        trials: randomized trials per object.
        seed: seed of the worlds, noise and camera errors (the same for every run compared).
        json: JSON output; the markdown and the bar plot (PNG) are written beside it.
        device: JAX platform (default: JAX's choice; as a script it is set before JAX starts).
        config: the run (``sim.TrialConfig``; default :func:`table1_config`): ``--world.p-hidden
            1`` (an occluded obstacle in every world), ``--world.perception exact``,
            ``--params.no-retry`` (the blind grasp), ``--params.contact.no-expected-contacts``
            (the paper's contact rule), ``--camera.no-support``, ``--rounds 1``, ...
        ablation: also run the same trials blind (no retry, one round), with exact perception,
            with the paper's contact rule, with the other round count, and with the
            standing-object model switched (:func:`comparisons`).
        variants: also run the same trials with each perception switch flipped, the old
            perception, the old grip and the other hold.
        compare: further runs, after the main run, on the same worlds: by their label (those of
            ``ablation`` and ``variants``, e.g. 'blind', 'old perception'), or ``"LABEL:
            PATH=NUMBER ..."``, the main run with ``--param``-like overrides (a sweep, e.g.
            ``"margin 2 cm: contact.target_margin=0.02"``, ``"oracle: contact.oracle=1"``).
        objects: objects or sets to run (default: the paper's 15), e.g. ``--objects "Tape roll"
            "Nivea Shower gel"`` or ``--objects stand-ins``;
            the same seed gives the same worlds as in a run of the same objects.
        param: ``PATH=NUMBER`` overrides of ``config.params`` in every run (the main one and
            those compared): a dotted path (``contact.target_margin=0.08``,
            ``benchmarks.common.param_paths``), ``control.NAME=NUMBER`` for
            :meth:`sim.control.ControlParams.create` or ``cost.NAME=NUMBER`` for the planner's
            :meth:`gaussgrasp.cost.CostParams.create`, e.g. ``--param cost.obstacle_weight=3``.
        batch_size: worlds per compiled batch (``benchmarks.common.TABLE1_BATCH``; None: all at
            once); runs of one batch size draw the same worlds.
        devices: how many of the visible devices run the episodes (default: all;
            ``sim.run_trials``' ``devices``).
        coordinator: over several processes, ``jax.distributed.initialize``'s coordinator
            address (``host:port``), with ``num_processes`` and this one's ``process_id``; each
            process runs its share of the batches and process 0 writes the results.
        num_processes: see ``coordinator``.
        process_id: see ``coordinator``.
        distributed: ``jax.distributed.initialize()`` from the cluster's environment (SLURM,
            Open MPI), without ``coordinator``.
    """
    import jax
    import mujoco

    from benchmarks.jax_platform import join_processes

    join_processes(coordinator, num_processes, process_id, distributed)  # as a script: joined
    if device is not None and jax.default_backend() != device:
        raise SystemExit(
            f"--device {device}: JAX runs on {jax.default_backend()} (the platform is chosen "
            "before JAX starts: run table1.py as a script, or set JAX_PLATFORMS)"
        )

    from benchmarks.common import (
        apply_params,
        compilation_cache,
        device_info,
        hardware_name,
        parse_exec_params,
        resolve_objects_or_exit,
        sim_versions,
    )

    compilation_cache()
    if objects:  # a misspelt name stops here, before any run
        resolve_objects_or_exit(objects)
    overrides = parse_exec_params(param)  # a bad one stops here, before any run
    base = dataclasses.replace(config, params=apply_params(overrides, config.params))
    info = device_info()
    plan = _run_plan(base, ablation, variants, compare)  # a bad --compare stops here
    runs: dict[str, dict] = {}
    t_all = time.perf_counter()
    for label, cfg in plan:
        t0 = time.perf_counter()
        res = sim.run_trials(
            list(objects) or "table1",
            trials,
            seed=seed,
            batch_size=batch_size,
            config=cfg,
            devices=devices,
        )
        runs[label] = _run_record(res, cfg, overrides, time.perf_counter() - t0)
        print(_run_line(label, runs[label]), flush=True)
        facts = dict(
            info=info,
            hardware=hardware_name(info),
            versions=sim_versions(),
            jax=jax.__version__,
            mujoco=mujoco.__version__,
            wall_time_s=time.perf_counter() - t_all,
        )
        if jax.process_index() == 0:  # every process has the results; one writes them
            table = _write(json, runs, base, overrides, trials, seed, facts)
    if jax.process_index() != 0:
        return
    print(table)
    if contact := _contact_line(runs):
        print(contact)
    if paired := _paired_table(runs):
        print(paired)
    print(f"wrote {json}, {json.with_suffix('.md')}, {json.with_suffix('.png')}")


def _run_plan(
    base: TrialConfig, ablation: bool, variants: bool, compare: tuple[str, ...]
) -> list[tuple[str, TrialConfig]]:
    """The runs of one call, in order, each label once: the main run (labelled by its
    perception, 'blind' added without re-plans), then :func:`comparisons`' ablations and
    variants where asked, then each ``--compare`` item (:func:`_compare_run`)."""
    tag = base.world.perception + ("" if base.params.retry else " blind")
    ablations, others = comparisons(base)
    known = dict(ablations + others)
    plan = [(tag, base)]
    if ablation:
        plan += ablations
    if variants:
        plan += others
    plan += [_compare_run(item, known, base) for item in compare]
    return list(dict(plan).items())


def _run_line(label: str, run: dict) -> str:
    """One run's line as it ends: lifted, first attempt, its wall time and where it went."""
    t = run["total"]
    return (
        f"{label}: {t['successes']}/{t['trials']} success, "
        f"{t['first_attempt_successes']}/{t['trials']} first attempt, "
        f"{run['wall_time_s']:.1f} s (compile included; "
        + ", ".join(f"{k} {v:.1f} s" for k, v in run["timings_s"].items())
        + ")"
    )


def _compare_run(item: str, known: dict, base: TrialConfig) -> tuple[str, TrialConfig]:
    """``(label, config)`` of one ``--compare`` item: a known label, or ``"LABEL: PATH=NUMBER
    ..."`` (``base`` with those parameter overrides; :func:`benchmarks.common.parse_exec_params`
    checks them, a SystemExit before anything runs)."""
    from benchmarks.common import apply_params, parse_exec_params

    if item in known:
        return item, known[item]
    label, colon, rest = item.partition(":")
    if not colon:
        raise SystemExit(
            f"unknown --compare run {item!r}; known: {sorted(known)}, or 'LABEL: PATH=NUMBER ...'"
        )
    label, items = label.strip(), rest.split()
    if not label or not items:
        raise SystemExit(f"--compare {item!r}: expected 'LABEL: PATH=NUMBER ...' with both")
    if label in known:
        raise SystemExit(f"--compare {item!r}: {label!r} is a known run's label; choose another")
    params = apply_params(parse_exec_params(items), base.params)
    return label, dataclasses.replace(base, params=params)


def _run_record(res, cfg: TrialConfig, overrides: dict, wall_time_s: float) -> dict:
    """One run's JSON record: its results, options (the config and ``--param``), and per trial,
    in run order (the same worlds in every run of one call), the series the paired comparison
    needs."""
    d = res.to_dict()
    d["wall_time_s"] = wall_time_s
    d["options"] = dict(config=config_dict(cfg), param=overrides)
    d["per_trial"] = {
        key: "".join("1" if t[key] else "0" for t in d["trials"])
        for key in ("success", "first_attempt_success")
    }
    if res.obstacle_contact_steps is not None:
        d["per_trial"]["clean"] = "".join("1" if c else "0" for c in res.clean_success())
    if res.neighbour_used is not None:
        d["per_trial"]["undisturbed"] = "".join("0" if c else "1" for c in res.disturbed())
        d["per_trial"]["obstacle_contact_steps"] = res.obstacle_contact_steps.tolist()
        if res.obstacle_contact_steps_by is not None:  # sim.episode.outcome.TOUCHED_BY's columns
            d["per_trial"]["obstacle_contact_steps_by"] = res.obstacle_contact_steps_by.tolist()
    if res.obstacle_impulse is not None:
        d["per_trial"]["obstacle_impulse_ns"] = [round(float(v), 4) for v in res.obstacle_impulse]
        d["per_trial"]["obstacle_peak_force_n"] = [
            round(float(v), 3) for v in res.obstacle_peak_force
        ]
    if res.first_round_obstacle_impulse is not None:
        d["per_trial"]["first_round_obstacle_impulse_ns"] = [
            round(float(v), 4) for v in res.first_round_obstacle_impulse
        ]
    del d["trials"]
    return d


def _write(json_path: Path, runs, base: TrialConfig, overrides, trials, seed, facts) -> str:
    """JSON, markdown and plot of the runs so far (after every run: a run cut short by a time
    limit keeps what it measured). Returns the table."""
    table = _row_table(runs)
    cam, world, p = base.camera, base.world, base.params
    hold = p.grip.hold_step_factor
    doc = dict(
        trials_per_object=trials,
        seed=seed,
        # the main run's switches, named as the files before 2026-12-22 name them
        support=cam.support,
        expected_contacts=p.contact.expected_contacts,
        rounds=base.rounds,
        front_strip=cam.front_strip,
        level=cam.level,
        table_edge=cam.table_edge,
        flying_jump=cam.flying_jump,
        top_depth=cam.top_depth,
        p_hidden=world.p_hidden,
        object_hits_obstacles=base.episode.object_hits_obstacles,
        remember_contacts=base.remember_contacts,
        hold_step_factor=hold,
        config=config_dict(base),
        params=overrides,
        device=facts["info"],
        hardware=facts["hardware"],
        versions=facts["versions"],
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        wall_time_s=facts["wall_time_s"],
        paper=dict(per_object={k: list(v) for k, v in PAPER.items()}, total=list(PAPER_TOTAL)),
        runs=runs,
    )
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(_json_dumps(doc))
    md = [
        f"# Table I in simulation on {facts['hardware']}",
        "",
        _intro(base, overrides, trials, seed, facts, doc["date"]),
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
    json_path.with_suffix(".md").write_text("\n".join(md))
    _plot(runs, json_path.with_suffix(".png"))
    return table


def _intro(base: TrialConfig, overrides: dict, trials: int, seed: int, facts: dict, date) -> str:
    """The markdown's first paragraph: what was run (the main run's options that differ from
    Table I's usual ones), when, on what, and the legend of the run labels."""
    world, hold = base.world, base.params.grip.hold_step_factor
    said = ", ".join(f"{k}={_num(v)}" for k, v in overrides.items())
    return (
        f"{trials} trials per object, seed {seed}, "
        + (
            f"a hidden obstacle with probability {world.p_hidden:g}, "
            if world.p_hidden != 0.5
            else ""
        )
        + (
            "the target colliding with the obstacles, "
            if base.episode.object_hits_obstacles
            else ""
        )
        + ("later rounds remembering the felt contacts, " if base.remember_contacts else "")
        + (
            f"clutter '{world.clutter}', "
            if world.clutter != "fixed"
            else "fixed obstacle cylinders, "
        )
        + f"the hold in steps of {hold}/240 s, "
        + f"{date}, jax {facts['jax']}, mujoco {facts['mujoco']}; wall time "
        f"{facts['wall_time_s']:.0f} s, compile included. "
        + _LEGEND
        + (f" Every run with EpisodeParams {said}." if overrides else "")
    )


_LEGEND = (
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
)


def _num(v) -> str:
    """A ``--param`` value as written: a number, or numbers joined by commas."""
    return ",".join(f"{x:g}" for x in v) if isinstance(v, tuple) else f"{v:g}"


def _json_dumps(doc) -> str:
    return json.dumps(doc, indent=2) + "\n"


if __name__ == "__main__":
    tyro.cli(main)
