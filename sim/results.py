"""The results of a run of trials: :class:`TrialResults` (one row per trial, built from the
episode's :class:`sim.episode.Outcome`), the per-round view a caller can watch
(:class:`RoundView`), and why a trial failed (:data:`FAILURE_REASONS`)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from .clutter import disturbance, tilt_deg
from .episode import EpisodeParams, Executor
from .episode.outcome import TOUCHED_BY
from .objects import ObjectSpec

__all__ = ["TrialResults", "RoundView", "FAILURE_REASONS", "failure_reasons_of"]

_BY = tuple(enumerate(TOUCHED_BY))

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


@dataclasses.dataclass(frozen=True)
class RoundView:
    """What ``run_trials(..., on_round=f)`` shows ``f`` after each round of each batch: enough
    to explain any trial of it as ``benchmarks/diagnose.py --like-table1`` does (with
    ``record=True``, ``outcome.traces`` holds the round's steps). Arrays are per world of the
    batch (its padding included)."""

    round: int
    """0 for the first round."""
    executor: Executor
    params: EpisodeParams
    trial: np.ndarray
    """Each world's index in the returned :class:`TrialResults` (-1: the last batch's padding)."""
    specs: list[ObjectSpec]
    """Each world's object."""
    worlds: Any
    """The round's :class:`sim.world.Worlds`; ``scene`` is what the planner was given."""
    ran: np.ndarray
    """The worlds that ran this round: all in the first, the failed ones after it."""
    outcome: Any
    """This round's :class:`sim.episode.Outcome` (the worlds that did not run keep the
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
    obstacle_contact_steps_by: np.ndarray | None = None
    """``(trial, 3)``: those steps by where the hand touched, every round's summed
    (``Outcome.obstacle_contact_steps_by``, :data:`sim.episode.outcome.TOUCHED_BY`): a phalanx
    during the attempts (what the finger torques may feel), the palm during the attempts (no
    torque feels it), the hand during the pinch, lift and hold."""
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
    neighbour_objects: list[list[str]] | None = None
    """Free clutter: per trial, the objects standing beside the target ('' for an unused
    neighbour slot). None for 'fixed' obstacles."""
    neighbour_used: np.ndarray | None = None
    """``(trial, neighbour)``: the neighbour stood in the world."""
    neighbour_displacement: np.ndarray | None = None
    """``(trial, neighbour)`` metres: how far its centre ended from where the trial began."""
    neighbour_tilt_deg: np.ndarray | None = None
    """``(trial, neighbour)`` degrees: how far its up direction turned (``sim.clutter``)."""
    neighbour_toppled: np.ndarray | None = None
    """``(trial, neighbour)``: tilted over 30 degrees or fell off the table."""
    neighbour_moved: np.ndarray | None = None
    """``(trial, neighbour)``: displaced over 2 cm."""
    neighbour_fell_off: np.ndarray | None = None
    neighbour_peak_force: np.ndarray | None = None
    """``(trial, neighbour)`` Newtons: the hardest single hand contact with it (every round)."""
    target_peak_force: np.ndarray | None = None
    """Newtons: the hardest single hand contact with the target (every round)."""

    @staticmethod
    def from_batch(
        b,
        specs: list[ObjectSpec],
        cfg,
        *,
        seed: int,
        wall_time_s: float,
        device: str,
        timings,
        all_specs: list[ObjectSpec] | None = None,
    ) -> TrialResults:
        """The results of a run from its trials' :class:`sim.rounds.BatchResult` (all batches
        joined, in trial order), their objects, the run's :class:`sim.TrialConfig` and the
        run's object list (``all_specs``: what the neighbours' indices name)."""
        o = b.outcome
        transport = cfg.task == "transport"
        as_bool = lambda a: None if a is None else np.asarray(a, bool)  # noqa: E731
        clutter = {}
        index = np.asarray(b.neighbour_index)
        if cfg.world.free and index.shape[1]:
            dist = disturbance(b.neighbour_start, o.neighbour_qpos, index >= 0)
            names = [s.name for s in (all_specs or specs)]
            clutter = dict(
                neighbour_objects=[[names[i] if i >= 0 else "" for i in row] for row in index],
                neighbour_used=dist["used"],
                neighbour_displacement=dist["displacement"],
                neighbour_tilt_deg=dist["tilt_deg"],
                neighbour_toppled=dist["toppled"],
                neighbour_moved=dist["moved"],
                neighbour_fell_off=dist["fell_off"],
                neighbour_peak_force=np.asarray(o.neighbour_peak_force, float),
            )
        return TrialResults(
            **clutter,
            target_peak_force=np.asarray(o.target_peak_force, float),
            object=[s.name for s in specs],
            size_m=[s.size_m for s in specs],
            success=as_bool(o.success),
            attempts=np.asarray(o.attempts, int),
            first_attempt_success=as_bool(o.first_attempt_success),
            collisions=np.asarray(o.collisions, int),
            finger_collisions=np.asarray(o.finger_collisions, int),
            final_height=np.asarray(o.object_height, float),
            object_qpos=np.asarray(o.object_qpos, float),
            held_up=as_bool(o.held_up),
            timings=timings,
            reached=as_bool(o.reached),
            unreachable=as_bool(o.unreachable),
            finite=as_bool(o.finite),
            contact_points=np.asarray(o.contact_points),
            retry=bool(cfg.params.retry),
            seed=seed,
            wall_time_s=wall_time_s,
            device=device,
            traces=None if o.traces is None else {k: np.asarray(v) for k, v in o.traces.items()},
            threshold=float(cfg.params.sensing.torque_threshold),
            perceived=as_bool(b.perceived),
            last_perceived=as_bool(b.last_perceived),
            wrong_object=as_bool(b.wrong_object),
            perception=cfg.world.perception,
            rounds=np.asarray(b.rounds, int),
            first_round_failure=[str(r) for r in b.first_round_failure],
            max_rounds=int(cfg.rounds),
            task=cfg.task,
            placed=as_bool(o.placed) if transport else None,
            transport_contact_steps=(
                np.asarray(o.transport_contact_steps, int) if transport else None
            ),
            obstacle_contact_steps=np.asarray(o.obstacle_contact_steps, int),
            obstacle_contact_steps_by=np.asarray(o.obstacle_contact_steps_by, int),
            obstacle_peak_force=np.asarray(o.obstacle_peak_force, float),
            obstacle_impulse=np.asarray(o.obstacle_impulse, float),
            first_round_obstacle_impulse=np.asarray(b.first_round_obstacle_impulse, float),
        )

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
                    **self._clutter_counts(idx),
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
        if self.obstacle_contact_steps_by is not None:  # trials touched so, by TOUCHED_BY
            by = self.obstacle_contact_steps_by[idx] > 0
            counts.update({f"obstacle_touched_{k}": int(by[:, j].sum()) for j, k in _BY})
        if self.obstacle_impulse is not None:
            peak = self.obstacle_peak_force[idx]
            counts.update(
                obstacle_impulse_ns=float(self.obstacle_impulse[idx].sum()),
                obstacle_peak_force_n=float(peak.max()) if peak.size else 0.0,
            )
        return counts

    def clean_success(self) -> np.ndarray:
        """Per trial: a success that left the clutter as it stood. With free neighbours: no
        neighbour toppled or moved (:meth:`disturbed`). With 'fixed' obstacles, which nothing
        moves: the hand never touched one (``obstacle_contact_steps``). Raises where neither
        was recorded."""
        if self.neighbour_used is not None:
            return self.success & ~self.disturbed()
        if self.obstacle_contact_steps is None:
            raise ValueError("these results have no obstacle_contact_steps")
        return self.success & (self.obstacle_contact_steps == 0)

    def disturbed(self) -> np.ndarray:
        """Per trial: some free neighbour toppled or moved (all False without free ones)."""
        if self.neighbour_used is None:
            return np.zeros(len(self), bool)
        return np.any(self.neighbour_toppled | self.neighbour_moved, axis=1)

    def _clutter_counts(self, idx) -> dict[str, Any]:
        """Free neighbours: how many stood, toppled, moved; trials that disturbed one; the
        targets knocked over; the hardest hand contacts; {} without free neighbours."""
        if self.neighbour_used is None:
            return {}
        used = self.neighbour_used[idx]
        peak = self.neighbour_peak_force[idx][used]
        reasons = np.asarray(self.failure_reasons())[idx]
        return dict(
            neighbours=int(used.sum()),
            neighbours_toppled=int(self.neighbour_toppled[idx].sum()),
            neighbours_moved=int(self.neighbour_moved[idx].sum()),
            neighbours_fell_off=int(self.neighbour_fell_off[idx].sum()),
            trials_disturbing=int(self.disturbed()[idx].sum()),
            **self._disturbing_by(idx),
            target_knocked_over=int(np.sum(reasons == "knocked over")),
            neighbour_peak_force_n=float(peak.max()) if peak.size else 0.0,
            target_peak_force_n=float(self.target_peak_force[idx].max())
            if self.target_peak_force[idx].size
            else 0.0,
        )

    def _disturbing_by(self, idx) -> dict[str, int]:
        """Of the trials that disturbed a neighbour: how many the hand touched an obstacle in, by
        :data:`sim.episode.outcome.TOUCHED_BY` (a trial may count in several), and in how many
        it touched none (the target, knocked over or lifted, moved the neighbour); {} where the
        touches are not recorded by part."""
        if self.obstacle_contact_steps_by is None:
            return {}
        dist = self.disturbed()[idx]
        by = self.obstacle_contact_steps_by[idx][dist] > 0
        out = {f"disturbing_touched_{k}": int(by[:, j].sum()) for j, k in _BY}
        out["disturbing_untouched"] = int((self.obstacle_contact_steps[idx][dist] == 0).sum())
        return out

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
            **self._clutter_counts(slice(None)),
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
                    if self.obstacle_contact_steps_by is None
                    else dict(
                        obstacle_contact_steps_by=dict(
                            zip(
                                TOUCHED_BY, map(int, self.obstacle_contact_steps_by[i]), strict=True
                            )
                        )
                    )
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
                **({} if self.neighbour_used is None else self._trial_clutter(i)),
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

    def _trial_clutter(self, i: int) -> dict[str, Any]:
        """Trial ``i``'s clean success and, per neighbour that stood, what happened to it."""
        used = np.flatnonzero(self.neighbour_used[i])
        return dict(
            clean_success=bool(self.clean_success()[i]),
            target_peak_force_n=round(float(self.target_peak_force[i]), 3),
            neighbours=[
                dict(
                    object=self.neighbour_objects[i][k],
                    displacement_m=round(float(self.neighbour_displacement[i, k]), 5),
                    tilt_deg=round(float(self.neighbour_tilt_deg[i, k]), 2),
                    toppled=bool(self.neighbour_toppled[i, k]),
                    moved=bool(self.neighbour_moved[i, k]),
                    fell_off=bool(self.neighbour_fell_off[i, k]),
                    hand_peak_force_n=round(float(self.neighbour_peak_force[i, k]), 3),
                )
                for k in used
            ],
        )

    def to_json(self, path: str | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            with open(path, "w") as f:
                f.write(text + "\n")
        return text

    def to_markdown(self) -> str:
        """One row per object and the total: success, first attempt, mean attempts, collisions
        felt, and with free clutter the clean successes and the neighbours toppled / moved."""
        free = self.neighbour_used is not None
        extra_head = " clean success | neighbours toppled / moved |" if free else ""
        lines = [
            "| object | size (cm) | success | first attempt | mean attempts | collisions |"
            + extra_head,
            "|---|---|---|---|---|---|" + ("---|---|" if free else ""),
        ]

        def row(name, size, r):
            line = (
                f"| {name} | {size} | {r['successes']}/{r['trials']} | "
                f"{r['first_attempt_successes']}/{r['trials']} | {r['mean_attempts']:.2f} | "
                f"{r['collisions']} |"
            )
            if free:
                line += (
                    f" {r['clean_successes']}/{r['trials']} | {r['neighbours_toppled']} / "
                    f"{r['neighbours_moved']} of {r['neighbours']} |"
                )
            return line

        for r in self.per_object():
            lines.append(row(r["name"], " x ".join(f"{v:g}" for v in r["size_cm"]), r))
        lines.append(row("**total**", "", self.totals()))
        return "\n".join(lines)


def failure_reasons_of(
    success,
    finite,
    reached,
    unreachable,
    perceived=None,
    held_up=None,
    object_qpos=None,
    wrong_object=None,
    start_qpos=None,
) -> list[str]:
    """Why each trial failed ('' for a success), the first of :data:`FAILURE_REASONS` that
    applies, from its outcome's arrays (``perceived`` None: every target found; ``held_up``
    None: never held up; ``object_qpos`` None: no tilt known; ``wrong_object`` None: the
    target found was the target; ``start_qpos`` None: the object stood upright at the start,
    else its tilt is measured from that pose, :func:`sim.clutter.tilt_deg`)."""
    success = np.asarray(success, bool)
    n = len(success)
    tilt = np.zeros(n)
    if object_qpos is not None and start_qpos is not None:
        tilt = tilt_deg(np.asarray(start_qpos, float)[:, 3:], np.asarray(object_qpos, float)[:, 3:])
    elif object_qpos is not None:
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
