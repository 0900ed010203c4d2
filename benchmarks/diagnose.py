"""Why do trials fail? A round of the closed loop for a few objects (``--rounds``: more, for the
trials that failed), every trial explained.

    python benchmarks/diagnose.py --objects "Salt shaker" "Butter box" --trials 8 --seed 1

Samples the worlds, captures and perceives them (the simulated SR4000), runs one round of the MJX
program with ``record=True``, then replays the recorded joints in MuJoCo C to say, for each
trial: which obstacle was hidden behind the target; the target's perceived centre error and its
pixels (how many the camera saw, in which perceived clusters); the phases with their durations;
what the arm and hand touched where each approach ended and each back-off began (and where
the palm was: how far from that attempt's pre-grasp pose); the true and
perceived obstacles; where no candidate was reachable at some plan, each plan's candidates with
IK's errors to their grasp and pre-grasp poses; each attempt's felt contact; the fingertips in
the object's frame at the end; and the failure reason of :meth:`sim.TrialResults.failure_reasons`.
Each object's worlds are this script's own, from the seed and the object's name (the same
whichever other objects are listed), not those of a Table I run with the same seed (that one
samples them in its own order); ``--like-table1`` runs the Table I trials themselves:

    python benchmarks/diagnose.py --like-table1 --objects "Nivea shower gel" --trials 8 --seed 8
"""

from __future__ import annotations

import dataclasses
import sys
import zlib
from pathlib import Path
from typing import Annotated

import jax
import mujoco
import numpy as np
import tyro

import sim

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.*
from benchmarks.common import (  # noqa: E402
    TABLE1_BATCH,
    apply_params,
    parse_exec_params,
    resolve_objects_or_exit,
    table1_hand,
    table1_params,
)
from sim.camera import CameraOptions, cast_worlds, perceive_worlds, world_geometry
from sim.config import executor_for
from sim.episode import PHASE_NAMES, EpisodeConfig, EpisodeParams, Phase
from sim.episode.contact import finger_torque
from sim.episode.params import as_arrays
from sim.episode.replan import reach_seeds, with_felt_contact
from sim.grippers import HandDims
from sim.results import RoundView, failure_reasons_of
from sim.rounds import next_round_worlds, run_pending
from sim.world import WorldOptions, apply_to_model, sample_worlds


@dataclasses.dataclass
class Args:
    objects: Annotated[tuple[str, ...], tyro.conf.arg(aliases=["-o"])] = ("Salt shaker",)
    """Table I names (or 'table1' for all 15)."""
    trials: int = 8
    """Worlds per object."""
    seed: int = 1
    failures_only: bool = False
    """Print only the trials that did not succeed at the first attempt."""
    touched_only: bool = False
    """Print only the trials whose hand touched an obstacle (seen or hidden) during the attempts,
    pinch, lift or hold (``Outcome.obstacle_contact_steps``)."""
    timeline: bool = False
    """Print every printed trial's state every 0.25 s: phase, the palm's distance to and rotation
    from the attempt's pre-grasp pose and height, arm joints at a limit, the object's height and
    tilt, what the arm and hand touch, and the fingers' filtered torques (mN m, starred above
    the threshold) where one is above the collision threshold."""
    plans: bool = False
    """Print every printed trial's plans (each plan's candidates with their costs and IK
    errors), not only those of the trials where no candidate was reachable."""
    rounds: int | None = None
    """Rounds of the whole action (as ``table1.py``'s): the trials that failed a round are
    captured, perceived and run again from where their object ended up, and explained again
    (default 1; with ``--like-table1`` 2, as ``table1.py``'s)."""
    like_table1: bool = False
    """Explain the trials of a Table I run itself: all 15 objects run as ``table1.py --trials
    --seed --world.p-hidden --param`` (its other options at their defaults) runs them, in its order and
    from its random stream, and the listed objects' trials are explained, each named by its
    index in the JSON's ``per_trial`` strings (it ends by printing the run's
    ``per_trial.success``). It runs the whole table: 15 x 8 on the 2-core CPU takes minutes.
    The hold is the 240 Hz one (the recorded traces are one per 1/240 s step), as ``table1.py
    --params.grip.hold-step-factor 1`` runs it; ``table1.py``'s default hold in 1/120 s steps can end a
    trial otherwise (8 of the H100's 1500 worlds of seed 0 were lifted by one hold only; a
    first round is the same up to the end of its lift)."""
    clutter: str = "dense"
    """The target's surroundings (``sim.world.WorldOptions.clutter``), as ``table1.py
    --world.clutter``: free neighbours ('dense', Table I's, or 'sparse') or 'fixed' obstacle
    cylinders."""
    p_hidden: float = 0.5
    """Probability of an occluded obstacle right behind the target
    (``sim.world.WorldOptions.p_hidden``; 1: every world), as ``table1.py --world.p-hidden``."""
    tip_condim: int | None = None
    """The fingertips' contact dimensionality (``sim.grippers.HandDims.tip_condim``): default 3
    (the library's) in diagnose's own worlds, Table I's (``benchmarks.common.table1_hand``: 4)
    with ``--like-table1``, as ``table1.py --episode.hand.tip-condim``."""
    param: tuple[str, ...] = ()
    """``PATH=VALUE`` for :class:`sim.episode.EpisodeParams` by its dotted path, e.g.
    ``--param contact.target_margin=0.06``; ``control.NAME=VALUE`` for
    :meth:`sim.control.ControlParams.create`, e.g. ``--param control.repel_margin=0.06``;
    ``cost.NAME=VALUE`` for the planner's :meth:`gaussgrasp.cost.CostParams.create`."""


def _cm(v) -> list[float]:
    """A vector in metres as centimetres, one decimal (plain floats: no float32 digits)."""
    return [round(100 * float(x), 1) for x in np.ravel(v)]


def _body_of_geom(model: mujoco.MjModel, g: int) -> str:
    body = model.body(model.geom_bodyid[g]).name
    return "table" if body == "world" else body


def _touching(model, data, hand_bodies: set[int]) -> list[str]:
    """'hand body - other' for every contact between the hand/arm and something else."""
    out = set()
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if (b1 in hand_bodies) == (b2 in hand_bodies):
            continue
        h, o = (c.geom1, c.geom2) if b1 in hand_bodies else (c.geom2, c.geom1)
        out.add(f"{model.body(model.geom_bodyid[h]).name}-{_body_of_geom(model, o)}")
    return sorted(out)


def _plans(ex, scene, w: int, phase, qpos, contacts, sensing):
    """``(time s, joints, scene)`` of each plan of world ``w``: the first from the home joints and
    the perceived scene, then one per re-plan (a back-off's end: WAIT -> the next phase) with the
    felt contacts so far added as obstacles, as ``Executor``'s slot end does (Eq. 13,
    ``sim.episode.replan.with_felt_contact``)."""
    one = jax.tree.map(lambda a: np.asarray(a[w]), scene)
    out = [(0.0, np.asarray(ex.rig.q_home), one)]
    p = phase[w]
    steps = np.flatnonzero((p[:-1] == Phase.WAIT) & (p[1:] != Phase.WAIT))
    felt = [c for c in contacts[w] if np.all(np.isfinite(c))]
    sc = one
    for t, c in zip(steps, felt[: len(steps)], strict=False):
        sc = jax.device_get(
            with_felt_contact(sc, c, float(sensing.contact_std), bool(sensing.contact_column))
        )
        out.append(((t + 1) * ex.dt, qpos[w, t + 1, :7], sc))
    return out


def _print_reach(reach, params, plans, centre) -> None:
    """Each plan's candidates (best first) and IK's errors to their grasp and pre-grasp poses;
    ``reach``: the executor's ``reach_seeds``, jitted."""
    for t, q, sc in plans:
        seeds, info = jax.device_get(reach(params, sc, q.astype(np.float32)))
        print(
            f"    plan at {t:.2f} s ({int(sc.obstacle_mask.sum())} obstacles): "
            f"{int(info['ok'].sum())}/{len(seeds.cost)} candidates reachable"
        )
        for i in range(len(seeds.cost)):
            rel = _cm(seeds.position[i] - centre)
            print(
                f"      {'ok ' if info['ok'][i] else '-- '} cost {seeds.cost[i]:.3g} alpha "
                f"{np.degrees(seeds.alpha[i]):.0f} beta {np.degrees(seeds.beta[i]):.0f} delta "
                f"{100 * seeds.delta[i]:.1f} cm at {rel} cm; IK error grasp "
                f"{1000 * info['grasp_err'][i]:.1f} mm {info['grasp_rot_err'][i]:.3f} rad, pre "
                f"{1000 * info['pre_err'][i]:.1f} mm {info['pre_rot_err'][i]:.3f} rad"
                + ("" if info["clear"][i] else "; way in blocked by an obstacle")
            )


def _palm_at(m, d, p, t: int, qpos_t, out, w: int, params):
    """World ``w`` at step ``t`` (``p``: its phases; ``d`` is set to the joints ``qpos_t``):
    ``(attempt index, grasp rotation, pre-grasp position, palm position, palm's rotation from the
    grasp's in degrees)``; the attempt is one more for each re-plan (back-off's end) before t."""
    d.qpos[:] = qpos_t
    mujoco.mj_forward(m, d)
    a = int(np.sum((p[:t] == Phase.WAIT) & np.isin(p[1 : t + 1], (Phase.VIA, Phase.STUCK))))
    g_pos, g_rot = np.asarray(out.grasp_position[w, a]), np.asarray(out.grasp_rotation[w, a])
    pre = g_pos - float(params.approach.pre_distance) * g_rot[:, 2]
    palm = m.site("P0").id
    x, R = d.site_xpos[palm].copy(), d.site_xmat[palm].reshape(3, 3)
    turn = np.degrees(np.arccos(np.clip((np.trace(g_rot.T @ R) - 1) / 2, -1, 1)))
    return a, g_rot, pre, x, turn


def _print_timeline(
    m, d, p, qpos, out, w: int, params, centre, dt: float, hand, tips, kept
) -> None:
    """World ``w``'s palm every 0.25 s of the attempts (``p``: its phases, ``qpos``: its joints,
    at the trace steps ``kept``, those that are not paused):
    phase, distance to its attempt's pre-grasp pose, rotation from the grasp's, height above the
    target's centre, arm joints at a limit, the object's height and tilt, what the arm and hand
    (the bodies ``hand``) touch, and while they touch the object the fingertips' (the sites
    ``tips``) heights above the object's centre, and each finger's filtered torque (the larger
    of its two joints', mN m; starred above ``params.sensing.torque_threshold``) where one is above it."""
    every = max(1, round(0.25 / dt))
    per_finger = np.asarray(finger_torque(out.traces["filtered_torque"][w][kept]))  # (step, 3)
    threshold = float(params.sensing.torque_threshold)
    ob = m.body("object").id
    lim = m.jnt_range[:7]
    for t in range(0, len(p), every):
        a, _, pre, x, turn = _palm_at(m, d, p, t, qpos[t], out, w, params)
        q = qpos[t, :7]
        at = [j + 1 for j in range(7) if min(q[j] - lim[j, 0], lim[j, 1] - q[j]) < 0.05]
        tilt = np.degrees(np.arccos(np.clip(d.xmat[ob][8], -1, 1)))
        print(
            f"      {t * dt:5.2f} s {PHASE_NAMES[p[t]]:>9} attempt {a + 1}: palm "
            f"{100 * np.linalg.norm(x - pre):5.1f} cm from pre-grasp, {turn:3.0f} deg, "
            f"height {100 * (x[2] - centre[2]):5.1f} cm; object up "
            f"{100 * (d.xpos[ob][2] - centre[2]):4.1f} cm, tilt {tilt:3.0f} deg"
            + (f", joints {at} at a limit" if at else "")
            + (f"; touching {', '.join(touch)}" if (touch := _touching(m, d, hand)) else "")
            + (
                f"; fingertips {_cm(d.site_xpos[tips][:, 2] - d.xpos[ob][2])} cm above its centre"
                if any(c.endswith("-object") for c in touch)
                else ""
            )
            + _torques(per_finger[t], threshold)
        )


def _torques(per, threshold: float) -> str:
    """``'; torque [a, b*, c] mN m'`` (``per``: each finger's larger |filtered torque| of its
    joints, a star above ``threshold``) when one is above it, else ''."""
    if not np.any(per > threshold):
        return ""
    said = ", ".join(f"{1000 * v:.0f}" + ("*" if v > threshold else "") for v in per)
    return f"; torque [{said}] mN m"


def parse_params(items: tuple[str, ...]) -> EpisodeParams:
    """``EpisodeParams`` with the ``PATH=VALUE`` overrides (SystemExit naming a bad one)."""
    return apply_params(parse_exec_params(items))


def _reach(ex):
    """``reach_seeds`` of ``ex``'s rig, jitted: ``(params, scene, q) -> (seeds, info)``."""
    jitted = jax.jit(lambda p, sc, q: reach_seeds(p, ex.rig, sc, q))
    return lambda p, sc, q: jitted(as_arrays(p), sc, q)


def diagnose(args: Args) -> None:
    """Run and print (see the module docstring); bad arguments stop before any compile."""
    if args.trials < 1:
        raise SystemExit(f"--trials must be at least 1; got {args.trials}")
    if args.rounds is not None and args.rounds < 1:
        raise SystemExit(f"--rounds must be at least 1; got {args.rounds}")
    if not 0.0 <= args.p_hidden <= 1.0:  # also NaN
        raise SystemExit(f"--p-hidden must be in [0, 1]; got {args.p_hidden}")
    _hand(args, HandDims())  # a bad --tip-condim stops here
    specs = resolve_objects_or_exit(args.objects)
    params = parse_params(args.param)
    if args.like_table1:
        _like_table1(args, specs)
        return
    rounds = 1 if args.rounds is None else args.rounds
    wopts = WorldOptions(perception="tof", clutter=args.clutter, p_hidden=args.p_hidden)
    config = EpisodeConfig(record=True, hand=_hand(args, HandDims()))
    for spec in specs:
        # each object's worlds from its own stream: the same whichever objects are listed
        rng = np.random.default_rng([args.seed, zlib.crc32(spec.name.encode())])
        key = jax.random.key(rng.integers(2**31))
        ex = executor_for(spec, config, "auto", *wopts.model_counts())
        reach = _reach(ex)  # once per executor: a jit per world would trace again
        index = np.zeros(args.trials, int)
        worlds = sample_worlds(ex.model, [spec], index, rng, wopts)
        pending, out = np.ones(args.trials, bool), None
        for r in range(rounds):
            if r > 0:  # the failed trials again from where their object ended up
                worlds = next_round_worlds(
                    worlds, out.object_qpos, [spec] * args.trials, wopts, out.neighbour_qpos
                )
                key = jax.random.fold_in(key, r)
            view = _round(spec, ex, params, worlds, rng, key, pending, r, out)
            success = _explain(args, view, reach, pending)
            out = view.outcome
            pending &= ~success
            if not pending.any():
                break


def _hand(args: Args, default: HandDims) -> HandDims:
    """``default`` with ``--tip-condim`` where given (``HandDims`` checks it)."""
    if args.tip_condim is None:
        return default
    try:
        return dataclasses.replace(default, tip_condim=args.tip_condim)
    except ValueError as e:
        raise SystemExit(f"--tip-condim: {e}") from e


def _like_table1(args: Args, specs) -> None:
    """``--like-table1``: ``sim.run_trials`` of all 15 objects as ``table1.py --trials --seed
    --world.p-hidden --world.clutter --param`` runs them (its other options at their defaults, its batches; ``--rounds``, default
    2, as its ``--rounds``), recorded, each round of the listed objects' trials explained as it
    ends (``run_trials(on_round=)``); then the run's lifted trials as the JSON's
    ``per_trial.success`` string, to check them against a Table I JSON of the same options."""
    names = {s.name for s in specs}
    reach: dict[int, object] = {}

    def explain(view: RoundView) -> None:
        show = view.ran & (view.trial >= 0) & np.array([s.name in names for s in view.specs])
        if not show.any():
            return
        ex = view.executor
        if id(ex) not in reach:
            reach[id(ex)] = _reach(ex)
        print(
            f"\n## round {view.round + 1} of {sorted({s.name for s in np.array(view.specs)[show]})}"
        )
        _explain(args, view, reach[id(ex)], show)

    res = sim.run_trials(
        "table1",
        args.trials,
        seed=args.seed,
        config=sim.TrialConfig(
            world=WorldOptions(perception="tof", clutter=args.clutter, p_hidden=args.p_hidden),
            episode=EpisodeConfig(record=True, hand=_hand(args, table1_hand())),
            # Table I's numbers but the hold, recorded in 1/240 s steps
            params=apply_params(
                parse_exec_params(args.param),
                table1_params().replace(**{"grip.hold_step_factor": 1}),
            ),
            rounds=2 if args.rounds is None else args.rounds,
        ),
        on_round=explain,
        batch_size=TABLE1_BATCH,
    )
    t = res.totals()
    print(
        f"\nthe run: {t['successes']}/{t['trials']} lifted, first attempt "
        f"{t['first_attempt_successes']}; per_trial.success "
        + "".join("1" if v else "0" for v in res.success)
    )


def _round(spec, ex, params, worlds, rng, key, pending, r: int, last=None) -> RoundView:
    """One round of the closed loop: every world is seen and perceived; after the first round
    only the ``pending`` ones (not yet lifted) run (``Executor(..., only=)``, as ``run_trials``'
    rounds; the others keep ``last``, the previous round's outcome)."""
    k_cam, k_run = jax.random.split(key)
    scene, found, extra = perceive_worlds(ex.model, worlds, k_cam, rng, CameraOptions())
    worlds = dataclasses.replace(worlds, scene=scene)
    if last is None:
        out = jax.device_get(ex(worlds, params, k_run))
    else:
        out = run_pending(ex, worlds, params, k_run, last, pending)
    found = np.asarray(found)
    out = dataclasses.replace(
        out,
        success=np.asarray(out.success) & found,
        first_attempt_success=np.asarray(out.first_attempt_success) & found,
    )
    n = len(found)
    return RoundView(
        round=r,
        executor=ex,
        params=params,
        trial=np.arange(n),
        specs=[spec] * n,
        worlds=worlds,
        ran=pending.copy(),
        outcome=out,
        perceived=found,
        camera=extra,
    )


@dataclasses.dataclass
class _Record:
    """One round's record, as :func:`_explain`'s printers read it (numpy arrays, per world)."""

    view: RoundView
    res: object
    """The round's outcome on the host (``jax.device_get``)."""
    reasons: list
    """Each world's failure reason ('' where lifted)."""
    seen: np.ndarray
    """Per pixel, the geom the true camera's ray hit."""
    labels: np.ndarray
    """Per pixel, its perceived label (-1 none, 0 table, k: cluster k)."""
    phase: np.ndarray
    qpos: np.ndarray
    paused: np.ndarray
    """The recorded steps that repeat the attempts' last state until their time is up."""
    arm_and_hand: set
    """The bodies of the arm and the hand."""


def _explain(args: Args, view: RoundView, reach, show: np.ndarray) -> np.ndarray:
    """Print the round's trials ``show`` (boolean per world; less those ``--failures-only`` /
    ``--touched-only`` leave out; ``--like-table1`` names each by its Table I index, else by its
    world); returns each world's success."""
    rec = _record(view)
    res, pending = rec.res, view.ran
    if not args.like_table1:
        _print_round_header(view, res)
    touch = np.asarray(res.obstacle_contact_steps) * view.executor.dt  # seconds, per world
    for w in range(len(view.specs)):
        touch_s = float(touch[w])
        if not (show[w] and pending[w]) or (args.failures_only and res.first_attempt_success[w]):
            continue
        if args.touched_only and touch_s == 0:
            continue
        _print_world(args, rec, reach, w, touch_s)
    return res.success


def _record(view: RoundView) -> _Record:
    """What :func:`_explain` prints from: the outcome, the failure reasons, what each pixel
    truly saw (the same rays from the true camera poses) and the recorded traces."""
    model, worlds, extra, out = view.executor.model, view.worlds, view.camera, view.outcome
    _, seen = cast_worlds(world_geometry(model, worlds), extra["T_true"])
    res = jax.device_get(out)  # the round's outcome, numpy arrays
    reasons = failure_reasons_of(
        res.success,
        res.finite,
        res.reached,
        res.unreachable,
        view.perceived,
        res.held_up,
        res.object_qpos,
        np.asarray(extra["wrong_object"]),
    )
    return _Record(
        view=view,
        res=res,
        reasons=reasons,
        seen=np.asarray(seen),
        labels=np.asarray(extra["labels"]),
        phase=np.asarray(out.traces["phase"]),
        qpos=np.asarray(out.traces["qpos"]),
        paused=np.asarray(out.traces["paused"]),
        arm_and_hand={b for b in range(1, model.nbody) if b < model.body("object").id},
    )


def _print_round_header(view: RoundView, res) -> None:
    """The object's line for diagnose's own worlds: lifted and first attempt (a later round:
    of the trials it ran)."""
    name, n, pending = view.specs[0].name, len(view.specs), view.ran
    if view.round == 0:
        print(
            f"\n## {name}: {int(res.success.sum())}/{n} lifted, "
            f"first attempt {int(res.first_attempt_success.sum())}"
        )
    else:
        print(
            f"\n## {name}, round {view.round + 1}: {int(res.success[pending].sum())} of the "
            f"{int(pending.sum())} trials not lifted before lifted, first attempt "
            f"{int(res.first_attempt_success[pending].sum())}"
        )


def _print_world(args: Args, rec: _Record, reach, w: int, touch_s: float) -> None:
    """One trial, explained (the module's docstring lists what)."""
    view, res = rec.view, rec.res
    ex, params, worlds, out = view.executor, view.params, view.worlds, view.outcome
    model, scene = ex.model, worlds.scene
    hidden = np.flatnonzero(np.asarray(worlds.hidden[w])).tolist() or "none"
    centre = np.asarray(worlds.true_scene.target.mean[w])
    err = np.linalg.norm(np.asarray(scene.target.mean[w]) - centre)
    who = f"trial {view.trial[w]} ({view.specs[w].name})" if args.like_table1 else f"world {w}"
    print(
        f"- {who}: {'OK ' if res.success[w] else 'FAIL'} "
        f"{'first' if res.first_attempt_success[w] else '     '} attempts "
        f"{res.attempts[w]} collisions {res.collisions[w]} fingers "
        f"{res.finger_collisions[w].tolist()} hidden obstacle {hidden} perceived "
        f"{bool(view.perceived[w])} centre error {100 * err:.1f} cm reached "
        f"{bool(res.reached[w])} unreachable {bool(res.unreachable[w])} final height "
        f"{100 * res.object_height[w]:.1f} cm obstacle contact {touch_s:.2f} s (pushed "
        f"{float(out.obstacle_impulse[w]):.1f} N s, hardest "
        f"{float(out.obstacle_peak_force[w]):.1f} N)"
        + (f" reason: {rec.reasons[w]}" if rec.reasons[w] else "")
    )
    target_geoms = [model.geom("object_box").id, model.geom("object_cyl").id]
    on_target = np.isin(rec.seen[w], target_geoms)
    lab, cnt = np.unique(rec.labels[w][on_target], return_counts=True)
    print(
        f"    target pixels seen {int(on_target.sum())}, by perceived label "
        f"(-1 none, 0 table, k: cluster k) {dict(zip(lab.tolist(), cnt.tolist(), strict=True))}"
        f"; clusters found {int(np.asarray(view.camera['found_objects'][w]).sum())}"
    )
    # the traces repeat the attempts' last state until the attempts' time is up: leave those
    # steps out, so that the times printed are the world's own (its pinch began at once)
    kept = np.flatnonzero(~rec.paused[w])
    p, qpos_w = rec.phase[w][kept], rec.qpos[w][kept]
    m = apply_to_model(model, worlds, w)
    d = mujoco.MjData(m)
    d.mocap_pos[:] = np.asarray(worlds.mocap_pos[w])
    _print_phases(rec, m, d, w, p, qpos_w, centre)
    if args.timeline:
        _print_timeline(
            m,
            d,
            p,
            qpos_w,
            out,
            w,
            params,
            centre,
            ex.dt,
            rec.arm_and_hand,
            ex.rig.site_ids[7:],
            kept,
        )
    for label, sc in (("true", worlds.true_scene), ("perceived", scene)):
        for k in np.flatnonzero(np.asarray(sc.obstacle_mask[w])):
            rel = np.asarray(sc.obstacles.mean[w, k]) - centre
            std = np.sqrt(np.diag(np.asarray(sc.obstacles.cov[w, k])))
            print(f"    {label} obstacle {k}: at {_cm(rel)} cm, std {_cm(std)} cm")
    if res.unreachable[w] or args.plans:
        plans = _plans(ex, scene, w, rec.phase, rec.qpos, res.contact_points, params.sensing)
        _print_reach(reach, params, plans, centre)
    for k, c in enumerate(np.asarray(res.contact_points[w])):
        if np.all(np.isfinite(c)):
            rel = c - centre
            print(f"    attempt {k + 1}: felt at {_cm(rel)} cm from the target's centre")
    _print_end(rec, m, d, w)


def _print_phases(rec: _Record, m, d, w: int, p, qpos_w, centre) -> None:
    """The phases with their durations, and what the arm and hand touched where each approach
    ended and each back-off began (the palm against that attempt's pre-grasp pose)."""
    ex, params, out = rec.view.executor, rec.view.params, rec.view.outcome
    cut = np.flatnonzero(np.diff(p)) + 1
    runs = [
        (PHASE_NAMES[p[a]], (b - a) * ex.dt)
        for a, b in zip(np.r_[0, cut], np.r_[cut, len(p)], strict=True)
    ]
    print("    phases: " + ", ".join(f"{n} {s:.2f} s" for n, s in runs))
    # the steps that end an approach or start a back-off (a felt collision)
    ends = np.flatnonzero(
        ((p[:-1] == Phase.APPROACH) | (p[1:] == Phase.RETREAT)) & (p[1:] != p[:-1])
    )
    for t in ends:
        _, g_rot, pre, x, turn = _palm_at(m, d, p, t, qpos_w[t], out, w, params)
        print(
            f"    step {t} ({t * ex.dt:.2f} s) {PHASE_NAMES[p[t]]} -> {PHASE_NAMES[p[t + 1]]}: "
            f"touching {_touching(m, d, rec.arm_and_hand) or 'nothing'}; palm at "
            f"{_cm(x - centre)} cm, {100 * np.linalg.norm(x - pre):.1f} cm from the "
            f"pre-grasp pose {_cm(pre - centre)} cm (approach axis "
            f"{np.round(g_rot[:, 2], 2).tolist()}), {turn:.0f} degrees from its rotation"
        )


def _print_end(rec: _Record, m, d, w: int) -> None:
    """The fingertips in the object's frame at the end of the recording, and what the arm and
    hand touch there."""
    d.qpos[:] = rec.qpos[w, -1]
    mujoco.mj_forward(m, d)
    ob = m.body("object").id
    R, x = d.xmat[ob].reshape(3, 3), d.xpos[ob]
    tips = (d.site_xpos[rec.view.executor.rig.site_ids[7:]] - x) @ R
    print(
        f"    end: fingertips in the object's frame (cm) {[_cm(t) for t in tips]}"
        f" touching {_touching(m, d, rec.arm_and_hand) or 'nothing'}"
    )


if __name__ == "__main__":
    diagnose(tyro.cli(Args))
