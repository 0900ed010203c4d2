"""Where free clutter's MJX cost goes: ``mjx.step`` of the paper's objects among 'fixed'
obstacles or free neighbours, whole, with contacts disabled, and the collision alone, on the
default device (each a vmapped scan of ``--steps`` steps from the resting worlds).

    python benchmarks/profile_clutter.py --clutter dense --worlds 1024 --steps 20
"""

from __future__ import annotations

import fcntl
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim import newton  # noqa: E402
from sim._mjx import mjx  # noqa: E402
from sim.config import object_slots  # noqa: E402
from sim.models import arm_hand_model  # noqa: E402
from sim.objects import resolve_objects  # noqa: E402
from sim.world import MODEL_FIELDS, WorldOptions, sample_worlds  # noqa: E402


def main(
    clutter: str = "dense",
    worlds: int = 1024,
    steps: int = 20,
    parts: tuple[str, ...] = ("step", "no contacts", "collision"),
    json_path: Path | None = None,
    max_contact_points: int | None = None,
    cone: str = "elliptic",
    mjx_newton: bool = False,
    lock: Path | None = None,
) -> None:
    """Time MJX's step (or its parts) on the paper's objects among fixed or free clutter.

    Args:
        clutter: ``WorldOptions.clutter`` ('fixed', 'dense', 'sparse').
        worlds: worlds stepped at once.
        steps: steps per rollout.
        parts: what to time: 'step' (``mjx.step``), 'no contacts' (``mjx.step`` with contacts
            disabled: the dynamics and an empty solver), 'collision' (``mjx.collision`` alone).
        json_path: JSON output (default: print only).
        max_contact_points: MJX's contact slots (default: ``arm_hand_xml``'s, 72 for dense).
        cone: friction cone, 'elliptic' or 'pyramidal'.
        mjx_newton: MJX's own elliptic Newton step (its rows x rows matrix) instead of
            ``sim.newton``'s per contact block.
        lock: a file locked around each timed run, so that several of these processes compile side
            by side and time one at a time.
    """
    if mjx_newton:
        newton.unregister()
    specs = resolve_objects("table1")
    opts = WorldOptions(clutter=clutter, perception="exact")
    n_obs, n_nb = opts.model_counts()
    m = arm_hand_model(
        object_slots=object_slots(specs),
        num_obstacles=n_obs,
        num_neighbours=n_nb,
        max_contact_points=max_contact_points,
        cone=cone,
    )
    mx = mjx.put_model(m)
    w = sample_worlds(m, specs, np.arange(worlds) % 15, np.random.default_rng(0), opts)
    obj = int(m.jnt_qposadr[m.joint("object").id])
    nbq = [int(m.jnt_qposadr[m.joint(f"neighbour{k}").id]) for k in range(n_nb)]
    no_contact = mx.opt.disableflags | mjx.DisableBit.CONTACT
    fns = {
        "step": lambda mm, d: mjx.step(mm, d),
        "no contacts": lambda mm, d: mjx.step(
            mm.replace(opt=mm.opt.replace(disableflags=no_contact)), d
        ),
        # the contacts feed the state, so that the collision is not optimized away
        "collision": lambda mm, d: d.replace(
            qpos=d.qpos + 1e-12 * jnp.sum(mjx.collision(mm, d)._impl.contact.dist)
        ),
    }

    def rollout(f):
        def one(wi):
            with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
                mm = mx.tree_replace({k: getattr(wi, k) for k in MODEL_FIELDS})
                d = mjx.make_data(mm)
                q = d.qpos.at[:7].set(jnp.array([math.pi / 2, 0, 0, 0, 0, 0, 0]))
                q = q.at[obj : obj + 7].set(wi.object_qpos)
                for k, a in enumerate(nbq):
                    q = q.at[a : a + 7].set(wi.neighbour_qpos[k])
                d = d.replace(
                    qpos=q, mocap_pos=wi.mocap_pos, ctrl=jnp.concatenate([q[:7], jnp.zeros(6)])
                )
                d = mjx.forward(mm, d)
                return jax.lax.fori_loop(0, steps, lambda _, d: f(mm, d), d).qpos

        return jax.jit(jax.vmap(one))

    rows = []
    for name in parts:
        g = rollout(fns[name])
        t0 = time.perf_counter()
        g = g.lower(w).compile()
        compile_s = time.perf_counter() - t0
        with open(lock or "/dev/null", "a") as held:
            if lock is not None:
                fcntl.flock(held, fcntl.LOCK_EX)
            jax.block_until_ready(g(w))  # warm
            t0 = time.perf_counter()
            jax.block_until_ready(g(w))
            dt = time.perf_counter() - t0
        rows.append(
            dict(part=name, steps_per_s=worlds * steps / dt, seconds=dt, compile_s=compile_s)
        )
        print(clutter, cone, "mjx newton" if mjx_newton else "sim.newton", rows[-1], flush=True)
    doc = dict(
        clutter=clutter,
        cone=cone,
        newton="mjx" if mjx_newton else "sim.newton",
        worlds=worlds,
        steps=steps,
        device=str(jax.devices()[0].device_kind),
        model=dict(nv=m.nv, ngeom=m.ngeom, ncon=int(mjx.make_data(mx)._impl.contact.dist.shape[0])),
        rows=rows,
    )
    if json_path is not None:
        json_path.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    tyro.cli(main)
