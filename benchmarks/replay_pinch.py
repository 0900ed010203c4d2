"""Which physics agrees with MuJoCo C where the hand closes on an object: one closed-loop
episode per world under MJX-JAX (stepped from Python, every step's controls recorded), then its
pinch, lift and hold replayed open loop, from the same state with the same controls, in MuJoCo C,
MJX-JAX and (with ``--warp``) MJX-Warp. Prints, per world and physics, the object's height and
tilt and its distance from MuJoCo C's object over the replay.

    python benchmarks/replay_pinch.py --objects "Paper cup" --seed 3 --trials 6 --worlds 0 4 --warp

Exact perception and no clutter (one parked obstacle slot), so that only the pinch differs. Slow
on a CPU: about two minutes a world for the recorded episode (a jitted step per call)."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import jax
import numpy as np
import tyro

__all__ = ["Args", "main"]


@dataclass(frozen=True)
class Args:
    objects: tuple[str, ...] = ("Paper cup",)
    """The object (the first name; the others are ignored)."""
    seed: int = 3
    trials: int = 6
    """Worlds sampled, as ``run_trials`` samples them for one object and this seed."""
    worlds: tuple[int, ...] = (0,)
    """Which of them to replay."""
    seconds: float = 3.0
    """Seconds replayed from the pinch's first step."""
    warp: bool = False
    """Also replay in MJX-Warp (needs ``pip install -e '.[warp]'``)."""


def steppers(ex):
    """``(init, plan, one)``: ex's episode start, re-plan slot and step (with its time step
    factor), each jitted once for :func:`record`'s worlds."""
    from sim.episode.replan import replan
    from sim.episode.start import initial_state
    from sim.episode.step import step, step_factor

    rig = ex.rig
    init = jax.jit(lambda w, p, k: initial_state(ex.mx, ex.world_model(w), w, p, rig, k))
    plan = jax.jit(lambda s, p, k: replan(s, p, rig, k, False))
    one = jax.jit(lambda s, p, w: (step(s, p, rig, ex.world_model(w)), step_factor(s, p, rig)))
    return init, plan, one


def record(ex, compiled, w, params, key):
    """World ``w``'s closed loop under ex's MJX backend, one jitted step per call
    (``compiled``: :func:`steppers`'): per step the state before it (``qpos``, ``qvel``,
    ``act``, ``mocap``), the controls it applied, its time step factor and its stage after."""
    from sim.episode.state import Stage

    init, plan, one = compiled
    rig = ex.rig
    n_slot, _ = rig.slots()
    s = init(w, params, key)
    rec = []
    for k in range(ex.total_slots()):
        s = plan(s, params, k)
        for _ in range(n_slot):
            before = jax.device_get((s.d.qpos, s.d.qvel, s.d.act, s.d.mocap_pos))
            s, factor = one(s, params, w)
            rec.append(
                dict(
                    qpos=before[0],
                    qvel=before[1],
                    act=before[2],
                    mocap=before[3],
                    ctrl=np.asarray(s.d.ctrl),
                    factor=float(factor),
                    stage=int(s.stage),
                    qpos_after=np.asarray(s.d.qpos),
                )
            )
        if int(s.stage) == int(Stage.DONE):
            break
    return rec


def replay_c(model, worlds, i, rec):
    """``rec``'s controls in MuJoCo C on world ``i``'s model from ``rec[0]``'s state."""
    import mujoco

    from sim.world import apply_to_model

    m = apply_to_model(copy.copy(model), worlds, i)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.mocap_pos[:] = rec[0]["qpos"], rec[0]["qvel"], rec[0]["mocap"]
    if m.na:
        d.act[:] = rec[0]["act"]
    base = m.opt.timestep
    out = []
    for r in rec:
        d.ctrl[:] = r["ctrl"]
        m.opt.timestep = base * r["factor"]
        mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


@jax.jit
def _scan(m, d, ctrl, factor):
    from mujoco import mjx

    def body(d, cf):
        c, f = cf
        d = mjx.step(m.tree_replace({"opt.timestep": m.opt.timestep * f}), d.replace(ctrl=c))
        return d, d.qpos

    return jax.lax.scan(body, d, (ctrl, factor))[1]


def replay_mjx(m, d, rec):
    """``rec``'s controls through ``mjx.step`` on the MJX model ``m`` from data ``d`` (set to
    ``rec[0]``'s state), in one ``lax.scan``."""
    import jax.numpy as jnp

    r0 = rec[0]
    d = d.replace(
        qpos=jnp.asarray(r0["qpos"]),
        qvel=jnp.asarray(r0["qvel"]),
        act=jnp.asarray(r0["act"]),
        mocap_pos=jnp.asarray(r0["mocap"]),
    )
    ctrl = jnp.asarray(np.stack([r["ctrl"] for r in rec]))
    factor = jnp.asarray(np.array([r["factor"] for r in rec], np.float32))
    return np.asarray(_scan(m, d, ctrl, factor))


def summary(name: str, qs: np.ndarray, adr: int, ref: np.ndarray | None, hz: int) -> str:
    from sim.clutter import tilt_deg

    z = qs[:, adr + 2]
    upright = np.tile([1.0, 0.0, 0.0, 0.0], (len(qs), 1))
    tilt = tilt_deg(upright, qs[:, adr + 3 : adr + 7])
    at = [min(int(t * hz), len(qs) - 1) for t in (0.5, 1.0, 2.0)] + [len(qs) - 1]
    line = f"{name:16s} z " + " ".join(f"{z[k]:.3f}" for k in at)
    line += f" | tilt max {tilt.max():3.0f} end {tilt[-1]:3.0f}"
    if ref is not None:
        dist = np.linalg.norm(qs[:, adr : adr + 3] - ref[:, adr : adr + 3], axis=1)
        line += " | from C " + " ".join(f"{dist[: k + 1].max():.3f}" for k in at)
    return line


def main(args: Args) -> None:
    from mujoco import mjx

    import sim
    from sim.config import executor_for
    from sim.episode.params import as_arrays
    from sim.episode.state import Stage
    from sim.objects import resolve_objects
    from sim.trials import batch_streams
    from sim.world import WorldOptions, sample_worlds

    opts = WorldOptions(perception="exact", num_obstacles=1, max_visible=0, p_hidden=0.0)
    cfg = sim.TrialConfig(world=opts)
    spec = resolve_objects(list(args.objects[:1]))
    ex = executor_for(spec, cfg.episode, "map", *opts.model_counts())
    ex_warp = (
        executor_for(spec, cfg.episode, "vmap", *opts.model_counts(), impl="warp")
        if args.warp
        else None
    )
    compiled = steppers(ex)
    rng, key = batch_streams(args.seed, 0)
    worlds = sample_worlds(ex.model, spec * args.trials, np.zeros(args.trials, int), rng, opts)
    _, sub, _ = jax.random.split(key, 3)  # run_batch's first round: (key, episode, camera)
    keys = jax.random.split(sub, args.trials)
    params = as_arrays(cfg.params)
    adr, hz = ex.rig.obj_qadr, round(1 / ex.model.opt.timestep)
    print(
        f"{spec[0].name}, seed {args.seed}: the object's height (m) at 0.5 / 1 / 2 s / the end of "
        f"{args.seconds} s from the pinch, its tilt (deg), its distance from MuJoCo C's (max so far)"
    )
    for i in args.worlds:
        w = jax.tree.map(lambda x, i=i: x[i], worlds)
        with (
            jax.default_matmul_precision("highest"),
            jax.numpy_dtype_promotion("standard"),
            jax.numpy_rank_promotion("allow"),
        ):
            rec = record(ex, compiled, w, params, keys[i])
            stages = np.array([r["stage"] for r in rec])
            t0 = int(np.argmax(stages == int(Stage.HOLDING)))
            part = rec[t0 : t0 + int(args.seconds * hz)]
            ref = replay_c(ex.model, worlds, i, part)
            print(f"world {i}: the pinch from step {t0}")
            print(summary("MuJoCo C", ref, adr, None, hz))
            loop = np.array([r["qpos_after"] for r in part])
            print(summary("MJX-JAX, its loop", loop, adr, ref, hz))
            d = mjx.make_data(ex.model)
            print(summary("MJX-JAX", replay_mjx(ex.world_model(w), d, part), adr, ref, hz))
            if args.warp:
                dw = mjx.make_data(ex.model, impl="warp", naconmax=200, njmax=600)
                print(
                    summary("MJX-Warp", replay_mjx(ex_warp.world_model(w), dw, part), adr, ref, hz)
                )


if __name__ == "__main__":
    main(tyro.cli(Args))
