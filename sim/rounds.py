"""One batch of worlds through the rounds of the whole action (capture, perceive, plan,
execute): :func:`run_batch`. A failed trial repeats from where its object ended up; only the
failed trials run again (:func:`run_pending`), and each outcome field combines over the rounds
by its own rule (:func:`sim.episode.outcome.combine_rounds`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import gaussgrasp as gg
from gaussgrasp.types import pytree_dataclass

from .camera import perceive_worlds
from .config import TrialConfig
from .episode import Executor, Outcome
from .episode.outcome import combine_rounds
from .episode.replan import felt_obstacle
from .objects import ObjectSpec
from .parts import quat_matrix
from .results import RoundView, failure_reasons_of
from .world import WorldOptions, Worlds, posed_covariance

__all__ = [
    "BatchResult",
    "run_batch",
    "run_pending",
    "next_round_worlds",
    "remember_felt_contacts",
]


@pytree_dataclass
class BatchResult:
    """One batch's trials after their rounds (leading axis: trial; the padding cut)."""

    outcome: Outcome
    """Every round's, combined (:func:`sim.episode.outcome.combine_rounds`)."""
    rounds: np.ndarray
    """Rounds each trial took."""
    first_round_failure: np.ndarray
    """Why the first round failed ('' where it succeeded)."""
    first_round_obstacle_impulse: np.ndarray
    neighbour_start: np.ndarray
    """``(trial, neighbour, 7)``: the free neighbours' poses where the trial began."""
    neighbour_index: np.ndarray
    """``(trial, neighbour)``: their objects (indices into the run's list; -1: unused)."""
    perceived: np.ndarray | None
    """The camera found the target in the first round (perception 'tof'; else None)."""
    last_perceived: np.ndarray | None
    """... in the last round the trial ran."""
    wrong_object: np.ndarray | None
    """... in that round, the cluster taken for the target held none of its pixels."""


@dataclasses.dataclass
class _Seen:
    """What the camera found over a batch's rounds (perception 'tof'; all None otherwise):
    this round's target ``found`` and ``wrong`` object (a cluster holding none of its pixels),
    the first round's ``first``, and each world's ``last`` and ``last_wrong`` of the last round
    it ran."""

    found: np.ndarray | None = None
    wrong: np.ndarray | None = None
    first: np.ndarray | None = None
    last: np.ndarray | None = None
    last_wrong: np.ndarray | None = None

    def ran(self, r: int, pending: np.ndarray) -> None:
        """This round's frame counts for the worlds that ran it (all in the first)."""
        if self.found is None:
            return
        if r == 0:
            self.first, self.last, self.last_wrong = (
                self.found,
                self.found.copy(),
                self.wrong.copy(),
            )
        else:
            self.last = np.where(pending, self.found, self.last)
            self.last_wrong = np.where(pending, self.wrong, self.last_wrong)

    def grasped_on_purpose(self, new: Outcome) -> Outcome:
        """``new`` with no success where the camera did not find the target: a target it did not
        see cannot be grasped on purpose."""
        if self.found is None:
            return new
        return dataclasses.replace(
            new,
            success=np.asarray(new.success) & self.found,
            first_attempt_success=np.asarray(new.first_attempt_success) & self.found,
        )


def _perceive_round(
    ex: Executor,
    worlds: Worlds,
    key,
    rng,
    cfg: TrialConfig,
    felt,
    pending,
    r,
    seen,
    timings,
    devices,
):
    """The round's camera frame through the perception (perception 'tof', its chunks split over
    ``devices``; else the worlds as they are), with the felt contacts of earlier rounds added to
    the pending worlds' scenes (``TrialConfig.remember_contacts``). Sets ``seen.found`` and
    ``seen.wrong``, adds its seconds to ``timings['perception']``; returns ``(worlds, extra)``
    (the frames' clouds, or None)."""
    if cfg.world.perception != "tof":
        return worlds, None
    t0 = time.perf_counter()
    scene, found, extra = perceive_worlds(
        ex.model, worlds, key, rng, cfg.camera_options(), devices=devices
    )
    seen.found = np.asarray(found)
    # another object's cluster taken for the target (a stand-in camera: never)
    seen.wrong = np.zeros(len(found), bool) if extra is None else np.asarray(extra["wrong_object"])
    if r > 0 and cfg.remember_contacts:  # what the hand felt, the camera may not see
        sn = cfg.params.sensing
        scene = remember_felt_contacts(
            scene, felt, float(sn.contact_std), pending, bool(sn.contact_column)
        )
    _timed(timings, "perception", t0)
    return dataclasses.replace(worlds, scene=scene), extra


def _timed(timings: dict[str, float], name: str, t0: float) -> float:
    """Adds the seconds since ``t0`` to ``timings[name]``; returns them."""
    dt = time.perf_counter() - t0
    timings[name] = timings.get(name, 0.0) + dt
    return dt


def _execute_round(ex: Executor, worlds: Worlds, params, key, out, pending, r, devices):
    """Round ``r``'s episodes, on the host: every world in the first round, after it only the
    ``pending`` (failed) ones (:func:`run_pending`; ``out``: the rounds so far)."""
    if r == 0:
        return jax.device_get(ex(worlds, params, key, devices=devices))
    return run_pending(ex, worlds, params, key, out, pending, devices)


def run_batch(
    ex: Executor,
    worlds: Worlds,
    specs: list[ObjectSpec],
    n_real: int,
    cfg: TrialConfig,
    key,
    rng: np.random.Generator,
    timings: dict[str, float],
    on_round: Callable[[RoundView], None] | None = None,
    trial_offset: int = 0,
    devices=None,
) -> BatchResult:
    """The rounds of one batch of worlds (``specs``: each world's object; the first ``n_real``
    are trials, the rest padding), from the batch's own ``key`` and ``rng``
    (:func:`sim.trials.batch_streams`). Adds the parts' seconds to ``timings``. ``devices``:
    where the episodes run (:meth:`sim.episode.Executor.__call__`) and the perception's chunks
    (:func:`sim.camera.perceive_worlds`)."""
    params, bs = cfg.params, len(specs)
    out, used, seen = None, np.ones(bs, int), _Seen()
    felt = np.zeros((bs, 0, 3))  # every round's felt contacts (world, contact, 3), NaN: none
    neighbour_start = np.asarray(worlds.neighbour_qpos)
    for r in range(cfg.rounds):
        if r > 0:  # the failed trials start again from where their object ended up
            worlds = next_round_worlds(
                worlds, out.object_qpos, specs, cfg.world, out.neighbour_qpos
            )
        key, sub, k_cam = jax.random.split(key, 3)
        pending = np.ones(bs, bool) if r == 0 else ~np.asarray(out.success)
        worlds, extra = _perceive_round(
            ex, worlds, k_cam, rng, cfg, felt, pending, r, seen, timings, devices
        )
        if on_round is None:  # the frames' clouds: not held on device through the run
            extra = None
        t0 = time.perf_counter()
        new = _execute_round(ex, worlds, params, sub, out, pending, r, devices)
        timings["execution"] += _timed(timings, f"execution_round_{r + 1}", t0)
        seen.ran(r, pending)
        new = seen.grasped_on_purpose(new)
        felt = np.concatenate([felt, np.asarray(new.contact_points, np.float64)], axis=1)
        if on_round is not None:
            trial = np.full(bs, -1)
            trial[:n_real] = trial_offset + np.arange(n_real)
            on_round(
                RoundView(
                    r, ex, params, trial, specs, worlds, pending.copy(), new, seen.found, extra
                )
            )
        if r == 0:
            out, first_push = new, np.asarray(new.obstacle_impulse)
            first_failure = failure_reasons_of(
                new.success,
                new.finite,
                new.reached,
                new.unreachable,
                seen.found,
                new.held_up,
                new.object_qpos,
                seen.wrong,
            )
        else:
            used = used + pending
            out = combine_rounds(out, new, pending)
        if np.all(np.asarray(out.success)[:n_real]):
            break
    cut = lambda a: None if a is None else np.asarray(a)[:n_real]  # noqa: E731
    return BatchResult(
        outcome=jax.tree.map(cut, out),
        rounds=cut(used),
        first_round_failure=cut(np.asarray(first_failure)),
        first_round_obstacle_impulse=cut(first_push),
        neighbour_start=cut(neighbour_start),
        neighbour_index=cut(worlds.neighbour_index),
        perceived=cut(seen.first),
        last_perceived=cut(seen.last),
        wrong_object=cut(seen.last_wrong),
    )


def remember_felt_contacts(
    scene: gg.Scene,
    contacts: np.ndarray,
    std: float,
    pending: np.ndarray | None = None,
    column: bool = False,
) -> gg.Scene:
    """The batched ``scene`` with each world's felt contacts (``contacts (world, k, 3)``, world
    frame, NaN rows: none) added as obstacle Gaussians of standard deviation ``std`` (Eq. 13;
    with ``column`` the column below each down to the table,
    :func:`sim.episode.replan.felt_obstacle`) in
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
    # every contact's Gaussian at once (NaN rows stay NaN and are not taken)
    felt_mean, felt_cov = (
        np.asarray(a) for a in felt_obstacle(c, np.asarray(scene.table_z)[:, None], std, column)
    )
    for w in np.flatnonzero(pending):
        rows = np.flatnonzero(np.all(np.isfinite(c[w]), axis=1))
        free = np.flatnonzero(~mask[w])[: len(rows)]
        rows = rows[: len(free)]
        means[w, free], covs[w, free] = felt_mean[w, rows], felt_cov[w, rows]
        mask[w, free] = True
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return dataclasses.replace(
        scene,
        obstacles=gg.Gaussian(f32(means), f32(covs)),
        obstacle_mask=jnp.asarray(mask),
    )


def run_pending(ex, worlds, params, key, last, pending: np.ndarray, devices=None):
    """A later round of the whole action: only the ``pending`` worlds (boolean, one per world)
    run again (``Executor(..., only=)``); the others keep ``last``, the previous round's outcome
    (on the host). Returns the outcome of every world, as ``ex`` would."""
    index = np.flatnonzero(pending)
    part = jax.device_get(ex(worlds, params, key, only=index, devices=devices))

    def put(a, b):
        a = np.array(a)
        a[index] = np.asarray(b)
        return a

    return jax.tree.map(put, last, part)


def next_round_worlds(
    worlds, object_qpos, specs: list[ObjectSpec], wopts: WorldOptions, neighbour_qpos=None
):
    """The worlds of the next round: the object at ``object_qpos`` ``(world, 7)`` and the free
    neighbours at ``neighbour_qpos`` ``(world, neighbour, 7)`` (default: where they were), where
    the last round left them (the arm starts at home again; a non-finite pose keeps the old
    one). With 'exact' perception the planner is told the objects' new Gaussians."""
    q = np.asarray(object_qpos, np.float64)
    ok = np.all(np.isfinite(q), axis=1)
    q = np.where(ok[:, None], q, np.asarray(worlds.object_qpos))
    true_t = worlds.true_scene.target
    means, covs = np.array(true_t.mean), np.array(true_t.cov)
    for w, spec in enumerate(specs):
        means[w], covs[w] = q[w, :3], posed_covariance(spec, q[w, 3:])
    target = gg.Gaussian(jnp.asarray(means, jnp.float32), jnp.asarray(covs, jnp.float32))
    true_scene = dataclasses.replace(worlds.true_scene, target=target)
    nq = np.asarray(worlds.neighbour_qpos, np.float64)
    if neighbour_qpos is not None and nq.shape[1]:
        new = np.asarray(neighbour_qpos, np.float64)
        new = np.where(np.all(np.isfinite(new), axis=2, keepdims=True), new, nq)
        true_scene = _moved_neighbours(true_scene, worlds.neighbour_index, nq, new)
        nq = new
    scene = true_scene if wopts.perception == "exact" else worlds.scene
    return dataclasses.replace(
        worlds,
        object_qpos=jnp.asarray(q, jnp.float32),
        neighbour_qpos=jnp.asarray(nq, jnp.float32),
        true_scene=true_scene,
        scene=scene,
    )


def _moved_neighbours(true_scene: gg.Scene, index, before, after) -> gg.Scene:
    """``true_scene`` with each used neighbour's Gaussian (the obstacles in slot order) moved
    from pose ``before`` to ``after`` (``(world, neighbour, 7)``)."""
    means = np.array(true_scene.obstacles.mean, np.float64)
    covs = np.array(true_scene.obstacles.cov, np.float64)
    for w, row in enumerate(np.asarray(index)):
        for i, k in enumerate(np.flatnonzero(row >= 0)):
            R = quat_matrix(after[w, k, 3:]) @ quat_matrix(before[w, k, 3:]).T
            means[w, i] = after[w, k, :3]
            covs[w, i] = R @ covs[w, i] @ R.T
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return dataclasses.replace(true_scene, obstacles=gg.Gaussian(f32(means), f32(covs)))
