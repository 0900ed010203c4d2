"""The compiled episode program for one MuJoCo model: the initial state, the loop of re-plan
slots (each a :func:`sim.episode.replan.replan` then a ``lax.scan`` of
:func:`sim.episode.step.step`), and the driver that runs a batch of worlds one after the other
(a CPU) or as one vmapped batch (a GPU).

Nothing returns to Python per step. On a CPU the worlds run through one program of one world,
whatever the batch's size; on a GPU as one vmapped batch, whose loop runs until its last world
is done (the others keep their state).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src.types import ConvexMesh

from ..meshes import convex_arrays, model_mesh
from ..world import MODEL_FIELDS, Worlds
from .outcome import Outcome, outcome_of, shown_traces, traced
from .params import EpisodeConfig, EpisodeParams, as_arrays
from .replan import replan
from .rig import Rig
from .start import initial_state
from .state import Stage
from .step import step

__all__ = ["Executor"]


def _convex(*mesh) -> ConvexMesh:
    """:func:`sim.meshes.convex_arrays` of ``mesh`` as MJX's ``ConvexMesh``."""
    return ConvexMesh(*(jnp.asarray(a) for a in convex_arrays(*mesh)))


class Executor:
    """The compiled episode program for one MuJoCo model (built once, reused for every batch of
    the same shape; the params are its arguments)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        config: EpisodeConfig | None = None,
        q_home=None,
        vectorize: str = "auto",
    ):
        """``vectorize``: 'vmap' runs the worlds as one batch (the GPU's way), 'map' one after
        the other through a one-world program (on a CPU, XLA runs MJX's vmapped solver some 60x
        slower per world than a loop of unbatched steps), 'auto' picks by the default backend."""
        if vectorize == "auto":
            vectorize = "map" if jax.default_backend() == "cpu" else "vmap"
        if vectorize not in ("vmap", "map"):
            raise ValueError(f"vectorize must be 'auto', 'vmap' or 'map'; got {vectorize!r}")
        self.vectorize = vectorize
        config = EpisodeConfig() if config is None else config
        self.model = model
        self.config = config
        self.mx = mjx.put_model(model)
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_mesh") >= 0:
            # the mesh's collision data at the bounds every mesh world's has (sim.meshes)
            self.mx = self.mx.tree_replace({"_impl.mesh_convex": (_convex(*model_mesh(model)),)})
        self.rig = Rig.from_model(model, config, q_home)
        self.dt = self.rig.dt
        self._jit = jax.jit(self._run)
        self._jit_one = jax.jit(self._episode)

    def attempt_steps(self) -> int:
        """Simulation steps of the attempts (before the pinch, lift and hold)."""
        n, slots = self.rig.slots()
        return n * slots

    def world_model(self, w: Worlds):
        """One world's MJX model: the shared one with the world's sizes, poses, masses and
        friction (and a mesh object's collision data)."""
        m = self.mx.tree_replace({name: getattr(w, name) for name in MODEL_FIELDS})
        if w.mesh_convex is not None:
            m = m.tree_replace({"_impl.mesh_convex": (ConvexMesh(*w.mesh_convex),)})
        return m

    def _episode(self, w: Worlds, p: EpisodeParams, key) -> Outcome:
        rig, cfg = self.rig, self.config
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            m = self.world_model(w)
            s = initial_state(self.mx, m, w, p, rig, key)
            n_slot, slots = rig.slots()
            n_after = sum(rig.lengths())  # steps from the pinch on
            total_slots = slots + -(-n_after // n_slot)
            vectorized = self.vectorize == "vmap"

            def scan_step(s, _):
                s = step(s, p, rig, m)
                return s, (traced(s, rig) if cfg.record else None)

            def more(c):
                k, s, _, _ = c
                return (k < total_slots) & (s.stage != Stage.DONE)

            def body(c):
                k, s, fin, buf = c
                s = replan(s, p, rig, k, vectorized)
                s, tr = jax.lax.scan(scan_step, s, None, length=n_slot)
                fin = fin & jnp.all(jnp.isfinite(s.d.qpos))
                if cfg.record:
                    buf = jax.tree.map(lambda b, x: b.at[k].set(x), buf, tr)
                return k + 1, s, fin, buf

            buf = None
            if cfg.record:
                vals = traced(s, rig)
                buf = tuple(jnp.broadcast_to(v, (total_slots, n_slot) + jnp.shape(v)) for v in vals)
            _, s, finite, buf = jax.lax.while_loop(more, body, (0, s, jnp.bool_(True), buf))
            traces = shown_traces(s, rig, buf) if cfg.record else None
            return outcome_of(s, p, rig, w.object_qpos[2], finite, traces)

    def _run(self, worlds: Worlds, p: EpisodeParams, key) -> Outcome:
        """The vmapped batch: one program for the batch's size."""
        keys = jax.random.split(key, worlds.object_qpos.shape[0])
        return jax.vmap(self._episode, in_axes=(0, None, 0))(worlds, p, keys)

    def __call__(self, worlds: Worlds, params: EpisodeParams, key, only=None) -> Outcome:
        """Run every world's episode; returns their outcomes (leading axis: world).

        ``only``: indices of the worlds whose outcomes are wanted (in that order), each run
        exactly as in the whole batch (its own key of the batch's). One world after the other
        (``vectorize='map'``) runs only those; a vmapped batch runs them all and takes those."""
        if not isinstance(params, EpisodeParams):
            raise TypeError(
                f"params must be a sim.episode.EpisodeParams; got {type(params).__name__}"
            )
        f = params.grip.hold_step_factor
        if self.config.record and not (isinstance(f, int) and f == 1):
            raise ValueError(
                "GripParams.hold_step_factor > 1 cannot be recorded: the traces are one per "
                f"model step; got {f!r}"
            )
        p = as_arrays(params)
        n = worlds.object_qpos.shape[0]
        index = np.arange(n) if only is None else np.asarray(only, dtype=int).reshape(-1)
        if only is not None and not index.size:
            raise ValueError("only: no world to run")
        if index.size and (index.min() < 0 or index.max() >= n):
            raise IndexError(f"only: world indices must lie in [0, {n}); got {index.tolist()}")
        with jax.default_matmul_precision("highest"):
            if self.vectorize == "vmap":
                out = self._jit(worlds, p, key)
                return out if only is None else jax.tree.map(lambda x: x[index], out)
            # one world after the other through the one-world program: the batch's size does
            # not recompile
            keys = jax.random.split(key, n)
            outs = [
                self._jit_one(jax.tree.map(lambda x, i=i: x[i], worlds), p, keys[i]) for i in index
            ]
            return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)
