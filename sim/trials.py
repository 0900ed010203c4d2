"""``sim.run_trials``: randomized grasp trials of named or custom objects, batched on device.

import sim
res = sim.run_trials(["Nivea shower gel", "mug"], trials_per_object=20, seed=0)
print(res.to_markdown())
res.to_json("trials.json")
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import gaussgrasp as gg

from .camera import CameraOptions, perceive_worlds
from .execute import ExecConfig, ExecParams, Executor
from .models import arm_hand_model
from .objects import ObjectSpec, resolve_objects
from .tasks import DROP_POSITION, transport_worlds
from .world import WorldOptions, posed_covariance, sample_worlds

__all__ = [
    "TrialResults",
    "run_trials",
    "executor_for",
    "next_round_worlds",
    "run_pending",
    "RoundView",
    "FAILURE_REASONS",
]

FAILURE_REASONS = (
    "not perceived",  # the camera's frame showed no target (perception 'tof')
    "wrong object",  # ... it took another object's cluster for the target (none of its pixels)
    "non-finite",  # NaN or inf in the simulation
    "no reachable grasp",  # the last approach never reached a grasp pose; no candidate was
    "grasp pose not reached",  # ... reachable / the attempts' time ran out first
    "knocked over",  # the hand reached a grasp pose; the object ended tilted > 45 degrees
    "dropped",  # ... the object was held up during the hold, not at its end
    "not lifted",  # ... the object was never held up (the pinch missed or slipped at once)
)
"""The failure reasons of :meth:`TrialResults.failure_reasons`, in the order they are tested."""

_EXECUTORS: dict[Any, Executor] = {}
_FIELDS_CONFIG = {f.name for f in dataclasses.fields(ExecConfig)}
_FIELDS_WORLD = {f.name for f in dataclasses.fields(WorldOptions)}
_FIELDS_PARAMS = set(inspect.signature(ExecParams.create).parameters)
_FIELDS_CAMERA = {f.name for f in dataclasses.fields(CameraOptions)} - {"calibration_deg"}


@dataclasses.dataclass(frozen=True)
class RoundView:
    """What ``run_trials(..., on_round=f)`` shows ``f`` after each round of each batch: enough
    to explain any trial of it as ``benchmarks/diagnose.py --like-table1`` does (with
    ``record=True``, ``outcome.traces`` holds the round's steps). Arrays are per world of the
    batch (its padding included)."""

    round: int
    """0 for the first round."""
    executor: Executor
    params: ExecParams
    trial: np.ndarray
    """Each world's index in the returned :class:`TrialResults` (-1: the last batch's padding)."""
    specs: list[ObjectSpec]
    """Each world's object."""
    worlds: Any
    """The round's :class:`sim.world.Worlds`; ``scene`` is what the planner was given."""
    ran: np.ndarray
    """The worlds that ran this round: all in the first, the failed ones after it."""
    outcome: Any
    """This round's :class:`sim.execute.Outcome` (the worlds that did not run keep the
    last one's); ``success`` and ``first_attempt_success`` need the target perceived."""
    perceived: np.ndarray | None = None
    """The camera found the target (perception 'tof'; None otherwise)."""
    camera: dict | None = None
    """``perceive_worlds``' third result (per-pixel ``labels``, the true camera poses
    ``T_true``, ``found_objects``), perception 'tof'; None otherwise."""


@dataclasses.dataclass
class TrialResults:
    """One row per trial, plus the run's facts. ``traces`` (with ``record=True``) holds per-step
    ``raw_torque`` / ``filtered_torque`` ``(trial, step, 6)``, ``phase``, ``object_z`` and ``qpos``
    ``(trial, step, nq)``."""

    object: list[str]
    size_m: list[tuple[float, float, float]]
    success: np.ndarray
    attempts: np.ndarray
    first_attempt_success: np.ndarray
    collisions: np.ndarray
    finger_collisions: np.ndarray
    final_height: np.ndarray
    """Object centre above its start at the end, metres."""
    reached: np.ndarray
    unreachable: np.ndarray
    finite: np.ndarray
    contact_points: np.ndarray
    retry: bool
    seed: int
    wall_time_s: float
    device: str
    traces: dict[str, np.ndarray] | None = None
    threshold: float = 0.0
    perceived: np.ndarray | None = None
    """With perception='tof': the target was found in the first round's camera frame (a round
    where it was not is a failure; ``totals()['not_perceived']`` counts these). None for the
    other perception modes."""
    last_perceived: np.ndarray | None = None
    """With perception='tof': the target was found in the frame of the last round the trial
    ran (what :meth:`failure_reasons`, the last round's, looks at). None: as ``perceived``."""
    wrong_object: np.ndarray | None = None
    """With perception='tof': in the last round the trial ran, the cluster taken for the target
    held none of the pixels that truly saw it (the target was not clustered and another object's
    cluster lay within ``CameraOptions.target_radius``: the hand went for that object). None:
    not known (the other perception modes)."""
    perception: str = "front_view"
    rounds: np.ndarray | None = None
    """Rounds of the whole action (capture, perceive, plan, execute) each trial took: the round
    that succeeded, or all of them (``max_rounds``) for a failure."""
    max_rounds: int = 1
    task: str = "grasp"
    """'grasp' (Table I) or 'transport' (carry the object to a place past obstacles)."""
    placed: np.ndarray | None = None
    """Transport: the object was put down standing at the place."""
    transport_contact_steps: np.ndarray | None = None
    """Transport: 240 Hz steps of the carry and release with the hand or the object touching an
    obstacle (``> 0``: a collision on the way)."""
    obstacle_contact_steps: np.ndarray | None = None
    """240 Hz steps of the attempts, pinch, lift and hold (every round's, summed) in which the
    hand touched an obstacle, seen or hidden (``Outcome.obstacle_contact_steps``). A success with
    0 is a *clean* grasp: lifted without the hand ever touching anything but the target and the
    table (the obstacles are static in the simulation: a real one pushed would fall over)."""
    obstacle_peak_force: np.ndarray | None = None
    """Newtons: the hardest single hand-obstacle contact in those steps, over every round
    (``Outcome.obstacle_peak_force``)."""
    obstacle_impulse: np.ndarray | None = None
    """Newton-seconds: the hand-obstacle contacts' normal forces integrated over those steps,
    every round's summed (``Outcome.obstacle_impulse``): how hard and how long the hand pushed."""
    first_round_obstacle_impulse: np.ndarray | None = None
    """The first round's part of ``obstacle_impulse`` (the blind grasp has one round: this is
    what compares the re-plan with it, apart from the repetition)."""
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    """Seconds of the run's parts, summed over batches and rounds: 'worlds' (sampling them),
    'perception' (the simulated camera and ``perceive_frames``), 'execution' (the MJX program;
    its first call includes its compile), and 'execution_round_N' (round N's part of it: a
    later round runs only the failed trials, one world at a time on the CPU; a vmapped batch
    runs the same compiled program on the whole batch again, so there round 1 less round 2 is
    about the compile)."""
    held_up: np.ndarray | None = None
    """The object was above half the lift height at some step of the pinch, lift and hold."""
    object_qpos: np.ndarray | None = None
    """``(trial, 7)``: the object's free joint at the end (centre, quaternion w x y z)."""
    first_round_failure: list[str] | None = None
    """Why each trial's first round failed ('' where it succeeded; see :data:`FAILURE_REASONS`):
    :meth:`failure_reasons` tells the last round's, after a first failure has moved or tipped
    the object. None where it was not recorded."""

    def failure_reasons(self) -> list[str]:
        """Why each trial failed ('' for a success), from its last round, the first that applies:
        see :data:`FAILURE_REASONS`."""
        return failure_reasons_of(
            self.success,
            self.finite,
            self.reached,
            self.unreachable,
            self.perceived if self.last_perceived is None else self.last_perceived,
            self.held_up,
            self.object_qpos,
            self.wrong_object,
        )

    def __len__(self) -> int:
        return len(self.object)

    def per_object(self) -> list[dict[str, Any]]:
        rows = []
        reasons = np.asarray(self.failure_reasons())
        for name in dict.fromkeys(self.object):
            idx = np.array([o == name for o in self.object])
            rows.append(
                dict(
                    name=name,
                    size_cm=[round(100 * s, 1) for s in self.size_m[int(np.argmax(idx))]],
                    trials=int(idx.sum()),
                    successes=int(self.success[idx].sum()),
                    first_attempt_successes=int(self.first_attempt_success[idx].sum()),
                    mean_attempts=float(self.attempts[idx].mean()),
                    collisions=int(self.collisions[idx].sum()),
                    first_round_successes=int(self._first_round()[idx].sum()),
                    failures=self._failure_counts(reasons[idx]),
                    **self._first_round_counts(idx),
                    **self._transport_counts(idx),
                    **self._contact_counts(idx),
                )
            )
        return rows

    @staticmethod
    def _failure_counts(reasons: np.ndarray) -> dict[str, int]:
        return {r: int(np.sum(reasons == r)) for r in FAILURE_REASONS if np.any(reasons == r)}

    def _transport_counts(self, idx) -> dict[str, int]:
        """Transport: put down at the place, and carried trials that touched an obstacle."""
        if self.placed is None:
            return {}
        hit = self.success & (self.transport_contact_steps > 0)
        return dict(placed=int(self.placed[idx].sum()), carried_with_contact=int(hit[idx].sum()))

    def _contact_counts(self, idx) -> dict[str, int]:
        """Trials whose hand touched an obstacle before the carry, and clean successes (lifted,
        no such touch); {} where not recorded."""
        if self.obstacle_contact_steps is None:
            return {}
        counts = dict(
            obstacle_touched=int((self.obstacle_contact_steps > 0)[idx].sum()),
            clean_successes=int(self.clean_success()[idx].sum()),
        )
        if self.obstacle_impulse is not None:
            peak = self.obstacle_peak_force[idx]
            counts.update(
                obstacle_impulse_ns=float(self.obstacle_impulse[idx].sum()),
                obstacle_peak_force_n=float(peak.max()) if peak.size else 0.0,
            )
        return counts

    def clean_success(self) -> np.ndarray:
        """Per trial: lifted and the hand never touched an obstacle (see
        ``obstacle_contact_steps``). Raises where that was not recorded."""
        if self.obstacle_contact_steps is None:
            raise ValueError("these results have no obstacle_contact_steps")
        return self.success & (self.obstacle_contact_steps == 0)

    def _first_round(self) -> np.ndarray:
        if self.rounds is None:
            return self.success
        return self.success & (self.rounds == 1)

    def _first_round_counts(self, idx) -> dict[str, Any]:
        if self.first_round_failure is None:
            return {}
        return dict(
            first_round_failures=self._failure_counts(np.asarray(self.first_round_failure)[idx])
        )

    def totals(self) -> dict[str, Any]:
        return dict(
            trials=len(self),
            successes=int(self.success.sum()),
            first_attempt_successes=int(self.first_attempt_success.sum()),
            mean_attempts=float(self.attempts.mean()) if len(self) else 0.0,
            collisions=int(self.collisions.sum()),
            non_finite=int((~self.finite).sum()),
            not_perceived=0 if self.perceived is None else int((~self.perceived).sum()),
            max_rounds=self.max_rounds,
            first_round_successes=int(self._first_round().sum()),
            failures=self._failure_counts(np.asarray(self.failure_reasons())),
            mean_rounds=float(self.rounds.mean()) if self.rounds is not None and len(self) else 1.0,
            **self._first_round_counts(slice(None)),
            **self._transport_counts(slice(None)),
            **self._contact_counts(slice(None)),
        )

    def to_dict(self) -> dict[str, Any]:
        reasons = self.failure_reasons()
        trials = [
            dict(
                object=self.object[i],
                success=bool(self.success[i]),
                attempts=int(self.attempts[i]),
                first_attempt_success=bool(self.first_attempt_success[i]),
                collisions=int(self.collisions[i]),
                finger_collisions=[int(v) for v in self.finger_collisions[i]],
                final_height_m=float(self.final_height[i]),
                perceived=None if self.perceived is None else bool(self.perceived[i]),
                rounds=1 if self.rounds is None else int(self.rounds[i]),
                failure=reasons[i],
                **(
                    {}
                    if self.obstacle_contact_steps is None
                    else dict(obstacle_contact_steps=int(self.obstacle_contact_steps[i]))
                ),
                **(
                    {}
                    if self.obstacle_impulse is None
                    else dict(
                        obstacle_peak_force_n=float(self.obstacle_peak_force[i]),
                        obstacle_impulse_ns=float(self.obstacle_impulse[i]),
                    )
                ),
                **(
                    {}
                    if self.first_round_failure is None
                    else dict(first_round_failure=self.first_round_failure[i])
                ),
                **(
                    {}
                    if self.placed is None
                    else dict(
                        placed=bool(self.placed[i]),
                        transport_contact_steps=int(self.transport_contact_steps[i]),
                    )
                ),
            )
            for i in range(len(self))
        ]
        return dict(
            task=self.task,
            retry=self.retry,
            perception=self.perception,
            seed=self.seed,
            device=self.device,
            wall_time_s=self.wall_time_s,
            timings_s=self.timings,
            objects=self.per_object(),
            total=self.totals(),
            trials=trials,
        )

    def to_json(self, path: str | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            with open(path, "w") as f:
                f.write(text + "\n")
        return text

    def to_markdown(self) -> str:
        lines = [
            "| object | size (cm) | success | first attempt | mean attempts | collisions |",
            "|---|---|---|---|---|---|",
        ]
        for r in self.per_object():
            size = " x ".join(f"{v:g}" for v in r["size_cm"])
            lines.append(
                f"| {r['name']} | {size} | {r['successes']}/{r['trials']} | "
                f"{r['first_attempt_successes']}/{r['trials']} | {r['mean_attempts']:.2f} | "
                f"{r['collisions']} |"
            )
        t = self.totals()
        lines.append(
            f"| **total** | | {t['successes']}/{t['trials']} | "
            f"{t['first_attempt_successes']}/{t['trials']} | {t['mean_attempts']:.2f} | "
            f"{t['collisions']} |"
        )
        return "\n".join(lines)


def _model_key(spec: ObjectSpec):
    return ("mesh", id(spec.mesh)) if spec.shape == "mesh" else ("primitive",)


def failure_reasons_of(
    success,
    finite,
    reached,
    unreachable,
    perceived=None,
    held_up=None,
    object_qpos=None,
    wrong_object=None,
) -> list[str]:
    """Why each trial failed ('' for a success), the first of :data:`FAILURE_REASONS` that
    applies, from its outcome's arrays (``perceived`` None: every target found; ``held_up``
    None: never held up; ``object_qpos`` None: no tilt known; ``wrong_object`` None: the
    target found was the target)."""
    success = np.asarray(success, bool)
    n = len(success)
    tilt = np.zeros(n)
    if object_qpos is not None:
        q = np.asarray(object_qpos, float)
        cos = 1.0 - 2.0 * (q[:, 4] ** 2 + q[:, 5] ** 2)  # the object's z axis against world z
        tilt = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    perceived = np.ones(n, bool) if perceived is None else np.asarray(perceived, bool)
    held_up = np.zeros(n, bool) if held_up is None else np.asarray(held_up, bool)
    wrong = np.zeros(n, bool) if wrong_object is None else np.asarray(wrong_object, bool)
    reached, unreachable = np.asarray(reached, bool), np.asarray(unreachable, bool)
    conditions = [  # in the order of FAILURE_REASONS, after the success
        success,
        ~perceived,
        wrong,
        ~np.asarray(finite, bool),
        ~reached & unreachable,
        ~reached,
        tilt > 45.0,
        held_up,
    ]
    reasons = np.select(conditions, ["", *FAILURE_REASONS[:-1]], FAILURE_REASONS[-1])
    return [str(r) for r in reasons]


def executor_for(
    spec: ObjectSpec, config: ExecConfig, vectorize: str = "auto", num_obstacles: int = 3
) -> Executor:
    """The compiled program for this object's model and config (cached: built once a process).
    Configs that differ only in ``retry`` or ``hold_step_factor`` share one model and one
    compiled program (both are arguments of it): the blind executor, or one whose hold takes
    longer steps, is a copy of the closed loop's with its config."""
    key = (_model_key(spec), config, vectorize, num_obstacles)
    if key not in _EXECUTORS:
        closed = dataclasses.replace(config, retry=True, hold_step_factor=1)
        base = (_model_key(spec), closed, vectorize, num_obstacles)
        if base not in _EXECUTORS:
            model = arm_hand_model(
                object_mesh=spec.mesh,
                num_obstacles=num_obstacles,
                # the carried object must not pass through an obstacle
                object_hits_obstacles=config.transport_time > 0 or config.object_hits_obstacles,
            )
            _EXECUTORS[base] = Executor(model, closed, vectorize=vectorize)
        if key != base:
            ex = copy.copy(_EXECUTORS[base])  # the same jitted functions, its own config
            ex.config = config
            _EXECUTORS[key] = ex
    return _EXECUTORS[key]


def check_seed(seed) -> None:
    """A ``ValueError`` naming the seed unless it is a non-negative integer (NumPy's and JAX's
    generators both take it)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer; got {seed!r}")


def run_trials(
    objects: str | ObjectSpec | Sequence[str | ObjectSpec],
    trials_per_object: int,
    *,
    seed: int,
    retry: bool = True,
    batch_size: int | None = None,
    **options: Any,
) -> TrialResults:
    """Run ``trials_per_object`` randomized grasp trials of each object.

    ``objects``: Table I names ('Nivea shower gel' or 'nivea_shower_gel'; 'table1' for all 15)
    and/or :class:`sim.ObjectSpec`. ``batch_size``: worlds per compiled batch (the last batch is
    padded; default: all trials of one model at once). Options (keyword): any field of
    :class:`sim.execute.ExecConfig` (max_attempts, hold_time, record, ...), of
    :class:`sim.world.WorldOptions` (p_hidden, ...; ``perception`` defaults here to 'tof': the
    simulated SR4000 and ``perceive_frames`` give the planner its scenes, :mod:`sim.camera`;
    'front_view' and 'exact' are the ablations), of :class:`sim.camera.CameraOptions` (support,
    view_correction, target_radius, ...), or of
    :meth:`sim.execute.ExecParams.create` (torque_threshold, filter_tau, ...); ``vectorize``
    ('auto', 'vmap', 'map'); ``rounds`` (default 1): a failed trial repeats the whole action, the
    capture and perception included, from where the object ended up, up to ``rounds`` times in all
    (the paper's suggestion; perception 'tof' or 'exact'); ``remember_contacts`` (default
    False; with 'tof'): a later round's perceived scene also holds the earlier rounds' felt
    contacts as obstacles (:func:`remember_felt_contacts`); ``task``: 'grasp' (default, Table I)
    or 'transport' (Sec. VII: one or two obstacles on the way to ``drop_position``,
    :func:`sim.tasks.transport_worlds`; the grasped object is carried there, put down and let go,
    ``transport_time`` 5 s unless given; ``TrialResults.placed`` and
    ``transport_contact_steps``); ``on_round``: a function called with a :class:`RoundView`
    after each round of each batch (the results are as without it; its time counts in
    ``wall_time_s``).
    """
    if not isinstance(trials_per_object, (int, np.integer)) or trials_per_object < 1:
        raise ValueError(f"trials_per_object must be a positive integer; got {trials_per_object!r}")
    if batch_size is not None and (not isinstance(batch_size, (int, np.integer)) or batch_size < 1):
        raise ValueError(f"batch_size must be a positive integer or None; got {batch_size!r}")
    check_seed(seed)
    unknown = (set(options) - _FIELDS_CONFIG - _FIELDS_WORLD - _FIELDS_PARAMS - _FIELDS_CAMERA) - {
        "vectorize",
        "rounds",
        "remember_contacts",
        "task",
        "on_round",
    }
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}")
    specs = resolve_objects(objects)
    options = {"perception": "tof", **options}  # the closed loop unless told otherwise
    vectorize = options.pop("vectorize", "auto")
    rounds = options.pop("rounds", 1)
    remember = options.pop("remember_contacts", False)
    if not isinstance(remember, (bool, np.bool_)):
        raise TypeError(f"remember_contacts must be True or False; got {remember!r}")
    on_round = options.pop("on_round", None)
    if on_round is not None and not callable(on_round):
        raise TypeError(f"on_round must be a function of a RoundView or None; got {on_round!r}")
    task = options.pop("task", "grasp")
    if task not in ("grasp", "transport"):
        raise ValueError(f"task must be 'grasp' or 'transport'; got {task!r}")
    if task == "transport":
        options = {"transport_time": 5.0, "drop_position": DROP_POSITION, **options}
        if options["transport_time"] <= 0:
            raise ValueError("the transport task needs transport_time > 0")
    if not isinstance(rounds, (int, np.integer)) or rounds < 1:
        raise ValueError(f"rounds must be a positive integer; got {rounds!r}")
    if rounds > 1 and options["perception"] == "front_view":
        raise ValueError("rounds > 1 needs perception 'tof' or 'exact' (a new view of the object)")
    wopts = WorldOptions(**{k: v for k, v in options.items() if k in _FIELDS_WORLD})
    config, params, camera_opts = _execution_options(options, wopts, retry=retry)
    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    t0 = time.perf_counter()

    groups: dict[Any, list[int]] = {}
    for i, s in enumerate(specs):
        groups.setdefault(_model_key(s), []).append(i)
    collected: dict[str, list] = {}
    order: list[int] = []
    timings = dict(worlds=0.0, perception=0.0, execution=0.0)
    for members in groups.values():
        ex = executor_for(specs[members[0]], config, vectorize, wopts.num_obstacles)
        index = np.repeat(np.asarray(members), trials_per_object)
        bs = len(index) if batch_size is None else int(batch_size)
        for start in range(0, len(index), bs):
            chunk = index[start : start + bs]
            padded = np.concatenate([chunk, np.full(bs - len(chunk), chunk[0])])
            make = transport_worlds if task == "transport" else sample_worlds
            t_part = time.perf_counter()
            worlds = make(ex.model, specs, padded, rng, wopts)
            timings["worlds"] += time.perf_counter() - t_part
            out, used = None, np.ones(bs, int)
            # every round's felt contacts (world, contact, 3), NaN: none
            felt = np.zeros((bs, 0, 3))
            for r in range(rounds):
                if r > 0:  # the failed trials start again from where their object ended up
                    worlds = next_round_worlds(
                        worlds, out.object_qpos, [specs[i] for i in padded], wopts
                    )
                key, sub, k_cam = jax.random.split(key, 3)
                found, extra, wrong = None, None, None
                t_part = time.perf_counter()
                if wopts.perception == "tof":
                    scene, found, extra = perceive_worlds(ex.model, worlds, k_cam, rng, camera_opts)
                    # another object's cluster taken for the target (a stand-in camera: never)
                    wrong = (
                        np.zeros(len(found), bool)
                        if extra is None
                        else np.asarray(extra["wrong_object"])
                    )
                    if on_round is None:  # the frames' clouds: not held on device through the run
                        extra = None
                    if r > 0 and remember:  # what the hand felt, the camera may not see
                        scene = remember_felt_contacts(
                            scene, felt, float(params.contact_std), ~np.asarray(out.success)
                        )
                    worlds = dataclasses.replace(worlds, scene=scene)
                    found = np.asarray(found)  # waits for the device
                    timings["perception"] += time.perf_counter() - t_part
                t_part = time.perf_counter()
                if r == 0:
                    new = jax.device_get(ex(worlds, params, sub))
                else:  # only the failed trials run again (one world at a time: only they run)
                    pending = ~np.asarray(out.success)
                    new = run_pending(ex, worlds, params, sub, out, pending)
                dt = time.perf_counter() - t_part
                timings["execution"] += dt
                per_round = f"execution_round_{r + 1}"
                timings[per_round] = timings.get(per_round, 0.0) + dt
                if found is not None:
                    if r == 0:
                        collected.setdefault("perceived", []).append(found[: len(chunk)])
                        last_found, last_wrong = found.copy(), wrong.copy()
                    else:  # the worlds that ran this round: this frame's
                        last_found = np.where(pending, found, last_found)
                        last_wrong = np.where(pending, wrong, last_wrong)
                    # a target the camera did not find cannot be grasped on purpose
                    new = dataclasses.replace(
                        new,
                        success=np.asarray(new.success) & found,
                        first_attempt_success=np.asarray(new.first_attempt_success) & found,
                    )
                felt = np.concatenate([felt, np.asarray(new.contact_points, np.float64)], axis=1)
                if on_round is not None:
                    trial = np.full(bs, -1)
                    trial[: len(chunk)] = len(order) + np.arange(len(chunk))
                    ran = np.ones(bs, bool) if r == 0 else pending.copy()
                    on_round(
                        RoundView(
                            round=r,
                            executor=ex,
                            params=params,
                            trial=trial,
                            specs=[specs[i] for i in padded],
                            worlds=worlds,
                            ran=ran,
                            outcome=new,
                            perceived=found,
                            camera=extra,
                        )
                    )
                if r == 0:
                    out = new
                    first_push = np.asarray(new.obstacle_impulse)
                    first_failure = failure_reasons_of(
                        new.success,
                        new.finite,
                        new.reached,
                        new.unreachable,
                        found,
                        new.held_up,
                        new.object_qpos,
                        wrong,
                    )
                else:
                    used = used + pending
                    out = _merge_round(out, new, pending)
                if np.all(np.asarray(out.success)[: len(chunk)]):
                    break
            collected.setdefault("rounds", []).append(used[: len(chunk)])
            if found is not None:
                collected.setdefault("last_perceived", []).append(last_found[: len(chunk)])
                collected.setdefault("last_wrong", []).append(last_wrong[: len(chunk)])
            collected.setdefault("first_round_push", []).append(first_push[: len(chunk)])
            collected.setdefault("first_failure", []).append(
                np.asarray(first_failure)[: len(chunk)]
            )
            for name in (
                "success",
                "attempts",
                "first_attempt_success",
                "collisions",
                "finger_collisions",
                "object_height",
                "object_qpos",
                "held_up",
                "reached",
                "unreachable",
                "finite",
                "contact_points",
                "placed",
                "transport_contact_steps",
                "obstacle_contact_steps",
                "obstacle_peak_force",
                "obstacle_impulse",
            ):
                collected.setdefault(name, []).append(np.asarray(getattr(out, name))[: len(chunk)])
            if config.record:
                for name, arr in out.traces.items():
                    collected.setdefault("trace_" + name, []).append(np.asarray(arr)[: len(chunk)])
            order.extend(chunk.tolist())
    cat = {k: np.concatenate(v) for k, v in collected.items()}
    traces = (
        {k[len("trace_") :]: v for k, v in cat.items() if k.startswith("trace_")}
        if config.record
        else None
    )
    return TrialResults(
        object=[specs[i].name for i in order],
        size_m=[specs[i].size_m for i in order],
        success=cat["success"].astype(bool),
        attempts=cat["attempts"].astype(int),
        first_attempt_success=cat["first_attempt_success"].astype(bool),
        collisions=cat["collisions"].astype(int),
        finger_collisions=cat["finger_collisions"].astype(int),
        final_height=cat["object_height"].astype(float),
        object_qpos=cat["object_qpos"].astype(float),
        held_up=cat["held_up"].astype(bool),
        timings=timings,
        reached=cat["reached"].astype(bool),
        unreachable=cat["unreachable"].astype(bool),
        finite=cat["finite"].astype(bool),
        contact_points=cat["contact_points"],
        retry=retry,
        seed=int(seed),
        wall_time_s=time.perf_counter() - t0,
        device=str(jax.devices()[0].device_kind),
        traces=traces,
        threshold=float(params.torque_threshold),
        perceived=cat["perceived"].astype(bool) if "perceived" in cat else None,
        last_perceived=cat["last_perceived"].astype(bool) if "last_perceived" in cat else None,
        wrong_object=cat["last_wrong"].astype(bool) if "last_wrong" in cat else None,
        perception=wopts.perception,
        rounds=cat["rounds"].astype(int),
        first_round_failure=[str(r) for r in cat["first_failure"]],
        max_rounds=int(rounds),
        task=task,
        placed=cat["placed"].astype(bool) if task == "transport" else None,
        transport_contact_steps=(
            cat["transport_contact_steps"].astype(int) if task == "transport" else None
        ),
        obstacle_contact_steps=cat["obstacle_contact_steps"].astype(int),
        obstacle_peak_force=cat["obstacle_peak_force"].astype(float),
        obstacle_impulse=cat["obstacle_impulse"].astype(float),
        first_round_obstacle_impulse=cat["first_round_push"].astype(float),
    )


def _execution_options(options: dict, wopts: WorldOptions, **config):
    """``(ExecConfig, ExecParams, CameraOptions)`` from the keyword options that name their fields
    (``config``: further ExecConfig fields; the camera's calibration error is ``wopts``')."""
    config = ExecConfig(**config, **{k: v for k, v in options.items() if k in _FIELDS_CONFIG})
    params = ExecParams.create(**{k: v for k, v in options.items() if k in _FIELDS_PARAMS})
    camera = CameraOptions(
        calibration_deg=wopts.calibration_deg,
        **{k: v for k, v in options.items() if k in _FIELDS_CAMERA},
    )
    return config, params, camera


def remember_felt_contacts(
    scene: gg.Scene, contacts: np.ndarray, std: float, pending: np.ndarray | None = None
) -> gg.Scene:
    """The batched ``scene`` with each world's felt contacts (``contacts (world, k, 3)``, world
    frame, NaN rows: none) added as obstacle Gaussians of standard deviation ``std`` (Eq. 13) in
    its first free obstacle slots, in order: a later round's perception sees again what the
    camera saw, not the obstacle the hand felt behind the target (a felt contact is what the
    contact rule took for an obstacle: under the paper's rule also a touch of the target, which
    may have moved since). Only the ``pending`` worlds
    (boolean, default all); a world whose slots are full keeps the contacts that fit (the slots
    are ``Scene.create``'s, 16 by default)."""
    c = np.asarray(contacts, np.float64)
    mask = np.array(scene.obstacle_mask, bool)
    n = mask.shape[0]
    if c.ndim != 3 or c.shape[0] != n or c.shape[2] != 3:
        raise ValueError(f"contacts must have shape ({n}, k, 3); got {c.shape}")
    if not (np.isfinite(std) and std > 0):
        raise ValueError(f"std must be a positive number of metres; got {std!r}")
    pending = np.ones(n, bool) if pending is None else np.asarray(pending, bool)
    means = np.array(scene.obstacles.mean, np.float64)
    covs = np.array(scene.obstacles.cov, np.float64)
    for w in np.flatnonzero(pending):
        felt = c[w][np.all(np.isfinite(c[w]), axis=1)]
        free = np.flatnonzero(~mask[w])[: len(felt)]
        means[w, free] = felt[: len(free)]
        covs[w, free] = std**2 * np.eye(3)
        mask[w, free] = True
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return dataclasses.replace(
        scene,
        obstacles=gg.Gaussian(f32(means), f32(covs)),
        obstacle_mask=jnp.asarray(mask),
    )


def run_pending(ex, worlds, params, key, last, pending: np.ndarray):
    """A later round of the whole action: only the ``pending`` worlds (boolean, one per world)
    run again (``Executor(..., only=)``); the others keep ``last``, the previous round's outcome
    (on the host). Returns the outcome of every world, as ``ex`` would."""
    index = np.flatnonzero(pending)
    part = jax.device_get(ex(worlds, params, key, only=index))

    def put(a, b):
        a = np.array(a)
        a[index] = np.asarray(b)
        return a

    return jax.tree.map(put, last, part)


def _merge_round(out, new, pending: np.ndarray):
    """The outcome after another round: the pending (failed so far) worlds take the new round's
    result, their attempts, collisions, steps and simulated time add up; the first attempt stays
    the first round's."""
    pick = lambda a, b: np.where(pending.reshape((-1,) + (1,) * (np.ndim(a) - 1)), b, a)  # noqa: E731
    return dataclasses.replace(
        out,
        success=pick(np.asarray(out.success), np.asarray(new.success)),
        attempts=np.asarray(out.attempts) + pending * np.asarray(new.attempts),
        collisions=np.asarray(out.collisions) + pending * np.asarray(new.collisions),
        finger_collisions=np.asarray(out.finger_collisions)
        + pending[:, None] * np.asarray(new.finger_collisions),
        object_height=pick(np.asarray(out.object_height), np.asarray(new.object_height)),
        object_qpos=pick(np.asarray(out.object_qpos), np.asarray(new.object_qpos)),
        reached=pick(np.asarray(out.reached), np.asarray(new.reached)),
        unreachable=np.asarray(out.unreachable) | (pending & np.asarray(new.unreachable)),
        finite=np.asarray(out.finite) & (~pending | np.asarray(new.finite)),
        lifted=pick(np.asarray(out.lifted), np.asarray(new.lifted)),
        held_up=pick(np.asarray(out.held_up), np.asarray(new.held_up)),
        placed=pick(np.asarray(out.placed), np.asarray(new.placed)),
        transport_contact_steps=np.asarray(out.transport_contact_steps)
        + pending * np.asarray(new.transport_contact_steps),
        obstacle_contact_steps=np.asarray(out.obstacle_contact_steps)
        + pending * np.asarray(new.obstacle_contact_steps),
        obstacle_peak_force=np.maximum(
            np.asarray(out.obstacle_peak_force), pending * np.asarray(new.obstacle_peak_force)
        ),
        obstacle_impulse=np.asarray(out.obstacle_impulse)
        + pending * np.asarray(new.obstacle_impulse),
        steps=np.asarray(out.steps) + pending * np.asarray(new.steps),
        sim_time=np.asarray(out.sim_time) + pending * np.asarray(new.sim_time),
    )


def next_round_worlds(worlds, object_qpos, specs: list[ObjectSpec], wopts: WorldOptions):
    """The worlds of the next round: the object at ``object_qpos`` ``(world, 7)``, where the last
    round left it (the arm starts at home again; a non-finite pose keeps the old one). With
    'exact' perception the planner is told the object's new Gaussian."""
    q = np.asarray(object_qpos, np.float64)
    ok = np.all(np.isfinite(q), axis=1)
    q = np.where(ok[:, None], q, np.asarray(worlds.object_qpos))
    true_t = worlds.true_scene.target
    means, covs = np.array(true_t.mean), np.array(true_t.cov)
    for w, spec in enumerate(specs):
        means[w], covs[w] = q[w, :3], posed_covariance(spec, q[w, 3:])
    target = gg.Gaussian(jnp.asarray(means, jnp.float32), jnp.asarray(covs, jnp.float32))
    true_scene = dataclasses.replace(worlds.true_scene, target=target)
    scene = true_scene if wopts.perception == "exact" else worlds.scene
    return dataclasses.replace(
        worlds,
        object_qpos=jnp.asarray(q, jnp.float32),
        true_scene=true_scene,
        scene=scene,
    )
