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

from gaussgrasp.devices import resolve_devices, run_split

from ..meshes import convex_arrays, model_mesh
from ..world import MODEL_FIELDS, Worlds, geom_aabb
from .outcome import Outcome, outcome_of, shown_traces, traced
from .params import EpisodeConfig, EpisodeParams, as_arrays
from .replan import replan
from .rig import Rig
from .start import initial_state
from .state import Stage, keep
from .step import step

__all__ = ["Executor", "IMPLS", "geom_aabb", "subtree_mass", "warp_fields"]


def _require_warp():
    """MuJoCo Warp is importable, or a ``ModuleNotFoundError`` that says how to install it.
    Warp's line per kernel module loaded is silenced (``warp.config.quiet``)."""
    try:
        import warp
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            "impl='warp' needs MuJoCo Warp: pip install 'gaussgrasp[warp]'"
        ) from e
    warp.config.quiet = True


def _convex(*mesh) -> ConvexMesh:
    """:func:`sim.meshes.convex_arrays` of ``mesh`` as MJX's ``ConvexMesh``."""
    return ConvexMesh(*(jnp.asarray(a) for a in convex_arrays(*mesh)))


IMPLS = ("jax", "warp")
"""MJX's backends that the episode program runs on (:class:`Executor`'s ``impl``)."""


def subtree_mass(model: mujoco.MjModel, body_mass):
    """``(..., nbody)``: each body's mass with all its descendants' (MuJoCo's
    ``body_subtreemass``) for body masses ``body_mass`` (``(..., nbody)``) other than the
    model's. MuJoCo Warp reads the compiled field where MJX's JAX backend sums the masses each
    step: with the template's, each free body's centre of mass, which the spatial inertias are
    taken about, lies off the body by its mass ratio, and float32 loses a small object's own
    inertia beside the offset's (a salt shaker spun up in the pinch and flew off)."""
    ancestor = np.eye(model.nbody, dtype=np.float32)  # ancestor[a, b]: a is b or above it
    for b in range(1, model.nbody):
        ancestor[:, b] += ancestor[:, model.body_parentid[b]]  # parents come first
    return jnp.asarray(body_mass) @ jnp.asarray(ancestor.T)


def warp_fields(model: mujoco.MjModel, w: Worlds) -> dict:
    """The model fields that MuJoCo Warp reads as compiled where MJX's JAX backend derives them
    from the sizes and masses, for the worlds ``w`` (:func:`geom_aabb`, :func:`subtree_mass`):
    a world's Warp model is the shared one with :data:`sim.world.MODEL_FIELDS` and these."""
    return {
        "geom_aabb": geom_aabb(model, w.geom_size),
        "body_subtreemass": subtree_mass(model, w.body_mass),
    }


def _warp_sizes(model: mujoco.MjModel) -> tuple[int, int]:
    """A world's room in MuJoCo Warp's pools, ``(contacts, constraint rows)``: those the JAX
    backend gives every candidate pair of ``model``, doubled (a pair may make more contacts in
    MuJoCo Warp's collision than in MJX-JAX's; a contact past the pool is dropped)."""
    d = mjx.make_data(mjx.put_model(model))
    return 2 * d._impl.contact.dist.shape[0], 2 * d._impl.efc_J.shape[0]


class Executor:
    """The compiled episode program for one MuJoCo model (built once, reused for every batch of
    the same shape; the params are its arguments)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        config: EpisodeConfig | None = None,
        q_home=None,
        vectorize: str = "auto",
        impl: str = "jax",
    ):
        """``vectorize``: 'vmap' runs the worlds as one batch (the GPU's way), 'map' one after
        the other through a one-world program (on a CPU, XLA runs MJX's vmapped solver some 60x
        slower per world than a loop of unbatched steps), 'auto' picks by the default backend
        ('vmap' always with ``impl='warp'``). ``impl``: MJX's backend, 'jax' or 'warp' (MuJoCo
        Warp, ``pip install gaussgrasp[warp]``; its worlds run as one vmapped batch, whose
        contacts are one pool, on a GPU or, slowly, on a CPU)."""
        if impl not in IMPLS:
            raise ValueError(f"impl must be 'jax' or 'warp'; got {impl!r}")
        if vectorize == "auto":
            vectorize = "map" if jax.default_backend() == "cpu" and impl == "jax" else "vmap"
        if vectorize not in ("vmap", "map"):
            raise ValueError(f"vectorize must be 'auto', 'vmap' or 'map'; got {vectorize!r}")
        if impl == "warp" and vectorize != "vmap":
            raise ValueError(
                "impl='warp' runs the worlds as one vmapped batch; vectorize='map' needs impl='jax'"
            )
        mesh = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_mesh") >= 0
        if impl == "warp":
            _require_warp()
            if mesh:
                raise ValueError(
                    "impl='warp' does not run a mesh object (each world's mesh is set in MJX-JAX's "
                    "collision data, which MuJoCo Warp does not read); use impl='jax'"
                )
        self.vectorize = vectorize
        self.impl = impl
        config = EpisodeConfig() if config is None else config
        self.model = model
        self.config = config
        # on this process's first device (put_model's default, jax.devices()[0], may be another
        # process's)
        self.mx = mjx.put_model(model, device=jax.local_devices()[0], impl=impl)
        if mesh:
            # the mesh's collision data at the bounds every mesh world's has (sim.meshes)
            self.mx = self.mx.tree_replace({"_impl.mesh_convex": (_convex(*model_mesh(model)),)})
        self.rig = Rig.from_model(model, config, q_home)
        self.dt = self.rig.dt
        self._warp_pool = _warp_sizes(model) if impl == "warp" else None
        self._warp_data = {}
        self._jit = jax.jit(self._run_warp if impl == "warp" else self._run)
        self._jit_one = jax.jit(self._episode)

    def attempt_steps(self) -> int:
        """Simulation steps of the attempts (before the pinch, lift and hold)."""
        n, slots = self.rig.slots()
        return n * slots

    def total_slots(self) -> int:
        """Re-plan slots of the longest episode: the attempts' and those of the pinch, lift and
        hold (and the transport)."""
        n_slot, slots = self.rig.slots()
        return slots + -(-sum(self.rig.lengths()) // n_slot)

    def world_model(self, w: Worlds):
        """One world's MJX model: the shared one with the world's sizes, poses, masses and
        friction (and a mesh object's collision data)."""
        m = self.mx.tree_replace({name: getattr(w, name) for name in MODEL_FIELDS})
        if self.impl == "warp":
            m = m.tree_replace(warp_fields(self.model, w))
        if w.mesh_convex is not None:
            m = m.tree_replace({"_impl.mesh_convex": (ConvexMesh(*w.mesh_convex),)})
        return m

    def _episode(self, w: Worlds, p: EpisodeParams, key, world=0, d0=None, axis=None) -> Outcome:
        """One world's episode: the initial state, then re-plan slots (each a
        :func:`sim.episode.replan.replan` and a ``lax.scan`` of :func:`sim.episode.step.step`)
        until it is done. ``world``, ``d0``, ``axis``: under ``impl='warp'``, the world's index in
        its vmapped batch, the batch's initial MuJoCo Warp data (one contact pool) and the vmap's
        axis name: the loop then runs until every world of the batch is done (its condition
        reduced over the axis, so that the pool stays one), a done world keeping its state."""
        rig, cfg = self.rig, self.config
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            m = self.world_model(w)
            s = initial_state(self.mx, m, w, p, rig, key, world=world, d0=d0)
            n_slot, _ = rig.slots()
            total_slots = self.total_slots()
            vectorized = self.vectorize == "vmap"

            def scan_step(s, _):
                s = step(s, p, rig, m)
                return s, (traced(s, rig) if cfg.record else None)

            def going(c):
                k, s, _, _ = c
                return (k < total_slots) & (s.stage != Stage.DONE)

            def more(c):
                if axis is None:
                    return going(c)
                return jax.lax.psum(going(c).astype(jnp.int32), axis) > 0

            def body(c):
                k, s, fin, buf = c
                s = replan(s, p, rig, k, vectorized)
                s, tr = jax.lax.scan(scan_step, s, None, length=n_slot)
                fin = fin & jnp.all(jnp.isfinite(s.d.qpos))
                if cfg.record:
                    buf = jax.tree.map(lambda b, x: b.at[k].set(x), buf, tr)
                new = (k + 1, s, fin, buf)
                if axis is None:
                    return new
                # the batch goes on while any world does: a done world keeps its state
                return (k + 1,) + keep(~going(c), c[1:], new[1:])

            buf = None
            if cfg.record:
                vals = traced(s, rig)
                buf = tuple(jnp.broadcast_to(v, (total_slots, n_slot) + jnp.shape(v)) for v in vals)
            _, s, finite, buf = jax.lax.while_loop(more, body, (0, s, jnp.bool_(True), buf))
            traces = shown_traces(s, rig, buf) if cfg.record else None
            return outcome_of(s, p, rig, w.object_qpos[2], finite, traces)

    def _run_warp(self, worlds: Worlds, p: EpisodeParams, key, d0) -> Outcome:
        """The vmapped batch on MuJoCo Warp: ``d0`` (:meth:`_warp_start`) holds every world's
        contacts in one pool, which the vmap leaves unbatched."""
        n = worlds.object_qpos.shape[0]
        keys = jax.random.split(key, n)

        def one(w, k, i):
            return self._episode(w, p, k, world=i, d0=d0, axis="world")

        return jax.vmap(one, axis_name="world")(worlds, keys, jnp.arange(n))

    def _warp_start(self, n: int):
        """The initial MuJoCo Warp data of a batch of ``n`` worlds (cached by size): the contact
        pool has :func:`_warp_sizes`' room for each."""
        if n not in self._warp_data:
            contacts, rows = self._warp_pool
            self._warp_data[n] = mjx.make_data(
                self.model, impl="warp", naconmax=contacts * n, njmax=rows
            )
        return self._warp_data[n]

    def _run(self, batch, p: EpisodeParams) -> Outcome:
        """The vmapped batch ``(worlds, keys)``, a key per world: one program for its size."""
        worlds, keys = batch
        return jax.vmap(self._episode, in_axes=(0, None, 0))(worlds, p, keys)

    def __call__(
        self, worlds: Worlds, params: EpisodeParams, key, only=None, devices=None
    ) -> Outcome:
        """Run every world's episode; returns their outcomes (leading axis: world).

        ``only``: indices of the worlds whose outcomes are wanted (in that order), each run
        exactly as in the whole batch (its own key of the batch's). One world after the other
        (``vectorize='map'``) runs only those; a vmapped batch runs them all and takes those.
        ``devices``: where the worlds run (:func:`gaussgrasp.devices.resolve_devices`: default
        every device, ``1`` one, or a list). One world after the other, each device runs its
        share of the worlds through the one-world program (each world's outcome is what one
        device gives it); vmapped, each device runs one batch of its share (``impl='warp'``:
        one device only)."""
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
        devs = resolve_devices(devices)
        with jax.default_matmul_precision("highest"):
            if self.vectorize == "vmap":
                if self.impl == "warp":
                    if len(devs) > 1:
                        raise ValueError("impl='warp' runs its worlds on one device: devices=1")
                    out = self._jit(worlds, p, key, self._warp_start(n))
                else:
                    keys = jax.random.split(key, n)
                    chunk = -(-n // len(devs))
                    out = run_split(self._jit, (worlds, keys), n, chunk, devs, (p,))
                return out if only is None else jax.tree.map(lambda x: x[index], out)
            # one world after the other through the one-world program: the batch's size does
            # not recompile; the worlds' share of each device in order, the outcomes gathered
            # on the first
            keys = jax.random.split(key, n)
            outs = []
            for j, i in enumerate(index):
                dev = devs[j * len(devs) // len(index)]
                w_i, p_i, k_i = jax.device_put(
                    (jax.tree.map(lambda x, i=i: x[i], worlds), p, keys[i]), dev
                )
                outs.append(self._jit_one(w_i, p_i, k_i))
            if len(devs) > 1:
                outs = jax.device_put(outs, devs[0])
            return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)
