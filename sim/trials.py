"""``sim.run_trials``: randomized grasp trials of named or custom objects, batched on device.

import sim
res = sim.run_trials(["Nivea shower gel", "Mug"], 20, seed=0)
print(res.to_markdown())
blind = sim.run_trials("table1", 20, seed=0, config=sim.TrialConfig(
    params=sim.EpisodeParams(retry=False)))
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Callable, Sequence

import jax
import numpy as np

from gaussgrasp.devices import resolve_devices

from .config import TrialConfig, check_seed, checked_config, executor_for, model_key
from .objects import ObjectSpec, resolve_objects
from .results import RoundView, TrialResults
from .rounds import BatchResult, run_batch
from .tasks import transport_worlds
from .world import sample_worlds

__all__ = ["run_trials", "batch_streams", "gather_batches"]


def batch_streams(seed: int, batch: int) -> tuple[np.random.Generator, jax.Array]:
    """``(rng, key)``: the random streams of a run's ``batch``-th batch (counted over the whole
    run): its worlds, camera noise and episode keys. The first batch's are the seed's own, so
    a run in one batch is what it always was; each later batch has streams of its own, so that
    runs that differ in rounds, retry or where a batch stopped early still draw the same
    worlds, noise and keys, batch by batch, and pair trial by trial."""
    if batch == 0:
        return np.random.default_rng(seed), jax.random.key(seed)
    return np.random.default_rng([seed, batch]), jax.random.fold_in(jax.random.key(seed), batch)


def gather_batches(mine: dict) -> dict:
    """Every process's ``{batch number: BatchResult}`` on every process (one process: ``mine``
    itself): each pickled, padded to the longest and gathered with
    ``jax.experimental.multihost_utils.process_allgather``."""
    if jax.process_count() == 1:
        return mine
    from jax.experimental import multihost_utils

    blob = np.frombuffer(pickle.dumps(mine), np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(np.array([blob.size], np.int64)))
    buf = np.zeros(int(sizes.max()), np.uint8)
    buf[: blob.size] = blob
    blobs = np.asarray(multihost_utils.process_allgather(buf))
    out: dict = {}
    for k, n in enumerate(sizes.reshape(-1)):
        out.update(pickle.loads(blobs[k, : int(n)].tobytes()))
    return out


def run_trials(
    objects: str | ObjectSpec | Sequence[str | ObjectSpec],
    trials_per_object: int,
    *,
    seed: int,
    config: TrialConfig | None = None,
    batch_size: int | None = None,
    on_round: Callable[[RoundView], None] | None = None,
    devices=None,
) -> TrialResults:
    """Run ``trials_per_object`` randomized grasp trials of each object.

    ``objects``: the paper's Table I names ('Nivea Shower gel' or 'nivea_shower_gel'; 'table1'
    for all 15; 'stand-ins' for the primitive set) and/or :class:`sim.ObjectSpec`. ``config``: the run's :class:`sim.TrialConfig` (default:
    the closed loop, one round). ``batch_size``: worlds per compiled batch (the last batch is
    padded; default: all trials of one model at once); each batch draws from streams of its own
    (:func:`batch_streams`), so that two runs of one batch size pair trial by trial whatever
    their rounds, but another batch size gives other worlds after the first batch. ``on_round``: a function called with a
    :class:`RoundView` after each round of each batch (the results are as without it).
    ``devices``: where the episodes run (default every device ``jax.devices()`` lists, ``1``
    one, or a list of ``jax.Device``): a batch's worlds are split over them
    (:meth:`sim.episode.Executor.__call__`); on a CPU each world's outcome is what one device
    gives it. The camera's perception splits its chunks of worlds
    (:data:`sim.camera.PERCEIVE_CHUNK`) over them the same way.

    Over several processes (``jax.distributed.initialize()`` first, e.g. one per host of a
    SLURM job): each runs only its share of the batches (batch ``b`` on process ``b %
    jax.process_count()``), sampling their worlds from their own streams, and every process
    returns the whole run's results, the same as one process gives (``timings`` are this
    process's)."""
    cfg = _checked_run(trials_per_object, batch_size, seed, config, on_round, devices)
    specs = resolve_objects(objects)
    t0 = time.perf_counter()
    timings = dict(worlds=0.0, perception=0.0, execution=0.0)
    groups: dict = {}
    for i, s in enumerate(specs):
        groups.setdefault(model_key(s), []).append(i)
    _level_processes()
    mine: dict[int, BatchResult] = {}  # this process's batches (all, in one process)
    order: list[int] = []
    n_batches = 0
    procs, me = jax.process_count(), jax.process_index()
    for members in groups.values():
        ex = executor_for(
            [specs[i] for i in members],
            cfg.episode,
            cfg.vectorize,
            *cfg.world.model_counts(),
            impl=cfg.impl,
        )
        index = np.repeat(np.asarray(members), trials_per_object)
        bs = len(index) if batch_size is None else int(batch_size)
        for start in range(0, len(index), bs):
            chunk = index[start : start + bs]
            b, offset = n_batches, len(order)
            n_batches += 1
            order.extend(chunk.tolist())
            if b % procs == me:  # else another process's batch
                mine[b] = _one_batch(
                    ex, specs, chunk, bs, b, offset, seed, cfg, timings, on_round, devices
                )
    every = gather_batches(mine)
    batches = [every[b] for b in range(n_batches)]
    both = jax.tree.map(lambda *xs: np.concatenate(xs), *batches)
    return TrialResults.from_batch(
        both,
        [specs[i] for i in order],
        cfg,
        seed=int(seed),
        wall_time_s=time.perf_counter() - t0,
        device=str(jax.devices()[0].device_kind),
        timings=timings,
        all_specs=specs,
    )


def _checked_run(trials_per_object, batch_size, seed, config, on_round, devices) -> TrialConfig:
    """:func:`run_trials`' arguments checked before anything compiles; its config (default
    :class:`TrialConfig`)."""
    if not isinstance(trials_per_object, (int, np.integer)) or trials_per_object < 1:
        raise ValueError(f"trials_per_object must be a positive integer; got {trials_per_object!r}")
    if batch_size is not None and (not isinstance(batch_size, (int, np.integer)) or batch_size < 1):
        raise ValueError(f"batch_size must be a positive integer or None; got {batch_size!r}")
    check_seed(seed)
    cfg = checked_config(config)
    if on_round is not None and not callable(on_round):
        raise TypeError(f"on_round must be a function of a RoundView or None; got {on_round!r}")
    resolve_devices(devices)  # a bad choice named before anything compiles
    return cfg


def _level_processes() -> None:
    """Over several processes, their first exchange while they are level (gloo gives a context
    30 s to form; the last one waits as long as the batches take)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.process_allgather(np.zeros(1, np.int32))


def _one_batch(ex, specs, chunk, bs, b, offset, seed, cfg, timings, on_round, devices):
    """Batch ``b``: the trials ``chunk`` (indices into ``specs``, padded to ``bs`` worlds with
    its first), its worlds drawn from its own streams (:func:`batch_streams`), through
    :func:`sim.rounds.run_batch`; ``offset``: its first trial's index in the run."""
    padded = np.concatenate([chunk, np.full(bs - len(chunk), chunk[0])])
    rng, key = batch_streams(seed, b)
    make = transport_worlds if cfg.task == "transport" else sample_worlds
    t_part = time.perf_counter()
    worlds = make(ex.model, specs, padded, rng, cfg.world)
    timings["worlds"] += time.perf_counter() - t_part
    batch_specs = [specs[i] for i in padded]
    return run_batch(
        ex, worlds, batch_specs, len(chunk), cfg, key, rng, timings, on_round, offset, devices
    )
