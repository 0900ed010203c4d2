"""The sweep and the refinement: the one place that vmaps and jits the cost.

``plan`` evaluates a dense grid of (alpha, beta, delta) candidates in one jitted, vmapped call
(about 20k by default), takes the best few as seeds, refines their beta and delta with a short
optax Adam run on :func:`gaussgrasp.cost.candidate_cost`, and returns the best candidate seen,
which is never worse than the best seed.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from .cost import (
    MAX_DELTA,
    CostParams,
    candidate_cost,
    candidate_costs,
    is_inclined,
    row_costs,
    vertical_tilt,
)
from .devices import default_chunk, resolve_devices, run_split
from .gaussian import whitening
from .hand import hand_points, hand_position, hand_rotation
from .types import Gaussian, Grasp, HandModel, Scene, check_count, pytree_dataclass

__all__ = [
    "way_in_clear",
    "plan",
    "plan_batch",
    "grasp_cost",
    "sweep",
    "plan_seeds",
    "SearchParams",
    "GridConfig",
    "make_grid",
    "trace_count",
]


_trace_count = 0
"""Times the planner was traced (compiled); tests read it to prove there is no recompilation."""


@dataclasses.dataclass(frozen=True)
class GridConfig:
    """The static shape of a search: grid sizes and the refinement's length."""

    n_alpha: int
    """2 for the paper's alpha in {0, pi/2}; more for a continuous sweep of [0, pi/2]."""
    n_beta: int
    n_delta: int
    num_seeds: int = 8
    refine_steps: int = 25

    @property
    def num_candidates(self) -> int:
        return self.n_alpha * self.n_beta * self.n_delta


def make_grid(
    num_candidates: int, continuous: bool, num_seeds: int = 8, refine_steps: int = 25
) -> GridConfig:
    """Grid sizes for about ``num_candidates`` candidates (beta gets 1.6x the delta samples;
    a continuous alpha sweep uses 8 alphas)."""
    if not (isinstance(num_candidates, int) and num_candidates >= 16):
        raise ValueError(f"num_candidates must be an integer >= 16; got {num_candidates!r}")
    if not (isinstance(num_seeds, int) and num_seeds >= 1):
        raise ValueError(f"num_seeds must be an integer >= 1; got {num_seeds!r}")
    if not (isinstance(refine_steps, int) and refine_steps >= 0):
        raise ValueError(f"refine_steps must be an integer >= 0; got {refine_steps!r}")
    n_alpha = 8 if continuous else 2
    per_alpha = num_candidates / n_alpha
    n_beta = max(4, round(math.sqrt(per_alpha * 1.6)))
    n_delta = max(2, round(per_alpha / n_beta))
    seeds = min(num_seeds, n_alpha * n_beta * n_delta)
    return GridConfig(n_alpha, n_beta, n_delta, seeds, refine_steps)


@pytree_dataclass
class SearchParams:
    """The numbers of a search (array leaves: changing them never recompiles)."""

    cost: CostParams
    beta_min: Float[Array, ""]
    """Start of the beta sweep, radians (included)."""
    beta_max: Float[Array, ""]
    """End of the beta sweep, radians (excluded)."""

    @staticmethod
    def create(
        beta_range: tuple[float, float] = (-math.pi / 2, math.pi / 2), **cost_options: Any
    ) -> SearchParams:
        try:
            lo, hi = (float(v) for v in beta_range)
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"beta_range must be two numbers (min, max); got {beta_range!r}"
            ) from e
        if (
            not (math.isfinite(lo) and math.isfinite(hi))
            or hi <= lo
            or hi - lo > 2 * math.pi + 1e-9
        ):
            raise ValueError(f"beta_range must satisfy min < max <= min + 2 pi; got ({lo}, {hi})")
        return SearchParams(
            cost=CostParams.create(**cost_options),
            beta_min=jnp.asarray(lo, jnp.float32),
            beta_max=jnp.asarray(hi, jnp.float32),
        )


def _axes(grid: GridConfig, params: SearchParams):
    f32 = jnp.float32
    if grid.n_alpha == 2:
        alphas = jnp.array([0.0, math.pi / 2], f32)
    else:
        alphas = jnp.linspace(0.0, math.pi / 2, grid.n_alpha, dtype=f32)
    span = params.beta_max - params.beta_min
    betas = params.beta_min + span * (jnp.arange(grid.n_beta, dtype=f32) / grid.n_beta)
    c = params.cost
    deltas = c.delta_min + (c.delta_max - c.delta_min) * jnp.linspace(
        0.0, 1.0, grid.n_delta, dtype=f32
    )
    return alphas, betas, deltas


def sweep(scene: Scene, hand: HandModel, params: SearchParams, grid: GridConfig):
    """Total cost of every grid candidate of one unbatched scene, ``(n_alpha, n_beta, n_delta)``,
    with the grid's alpha, beta and delta axes. Intermediate alphas cost inf unless the target is
    inclined (:func:`gaussgrasp.cost.is_inclined`)."""
    alphas, betas, deltas = _axes(grid, params)
    rows = jax.vmap(
        jax.vmap(row_costs, in_axes=(None, 0, None, None, None, None)),
        in_axes=(0, None, None, None, None, None),
    )(alphas, betas, deltas, scene, hand, params.cost)
    paper_alpha = (alphas == 0.0) | (alphas == jnp.float32(math.pi / 2))
    allowed = paper_alpha | is_inclined(scene.target, params.cost.upright_tolerance)
    return jnp.where(allowed[:, None, None], rows, jnp.inf), (alphas, betas, deltas)


def _refine(scene, hand, params: SearchParams, grid: GridConfig, alpha, beta, delta):
    """Adam on (beta, delta) of one seed; returns the best (beta, delta, cost) seen, seed included."""
    c = params.cost
    beta_step = (params.beta_max - params.beta_min) / grid.n_beta
    delta_step = (c.delta_max - c.delta_min) / max(grid.n_delta - 1, 1)
    scale = jnp.stack([beta_step, delta_step])

    def loss(u):
        x = u * scale
        return candidate_cost(alpha, x[0], x[1], scene, hand, c).total

    def project(u):
        x = u * scale
        x = jnp.stack(
            [
                jnp.clip(x[0], params.beta_min, params.beta_max),
                jnp.clip(x[1], c.delta_min, c.delta_max),
            ]
        )
        return x / scale

    u0 = jnp.stack([beta, delta]) / scale
    best0 = (u0, loss(u0))
    if grid.refine_steps == 0:
        return u0 * scale, best0[1]
    opt = optax.adam(optax.cosine_decay_schedule(0.3, grid.refine_steps))
    value_and_grad = jax.value_and_grad(loss)

    def step(carry, _):
        u, state, best_u, best_v = carry
        _, g = value_and_grad(u)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        with jax.numpy_dtype_promotion("standard"):  # optax mixes its int step count with floats
            upd, state = opt.update(g, state, u)
        u = project(optax.apply_updates(u, upd))
        v = loss(u)
        better = v < best_v
        return (u, state, jnp.where(better, u, best_u), jnp.where(better, v, best_v)), None

    with jax.numpy_dtype_promotion("standard"):
        init = (u0, opt.init(u0), *best0)
    (_, _, best_u, best_v), _ = jax.lax.scan(step, init, None, length=grid.refine_steps)
    return best_u * scale, best_v


def _grasp_at(scene, hand, params, alpha, beta, delta) -> Grasp:
    terms = candidate_cost(alpha, beta, delta, scene, hand, params.cost)
    return Grasp(
        alpha=alpha,
        beta=beta,
        delta=delta,
        cost=terms.total,
        collision_cost=terms.collision,
        position=hand_position(alpha, beta, delta, scene.target.mean),
        rotation=hand_rotation(alpha, beta),
        finger_points=hand_points(alpha, beta, delta, scene.target.mean, hand),
        feasible=terms.feasible,
    )


def _seed_indices(costs, grid: GridConfig):
    """The seeds' grid indices ``(alpha, beta, delta)``: the grid's best candidate in each of
    ``num_seeds`` groups, each alpha's beta sweep cut into ``num_seeds / n_alpha`` sectors (at
    least one), the rest of the seeds (if the groups are fewer) the next best overall. The best
    candidate is always a seed; the others are other ways to grasp, not its neighbours: the
    grid's eight best are as a rule one grasp a few beta or delta steps apart, so when it is out
    of the arm's reach all of them were (simulated Soda can behind a hidden obstacle: eight top
    grasps 1.7 cm beyond IK's reach, none to fall back on)."""
    n_a, n_b, n_d = costs.shape
    sectors = max(1, min(n_b, grid.num_seeds // n_a))
    sector = (jnp.arange(n_b) * sectors) // n_b
    groups = []
    for a in range(n_a):
        for k in range(sectors):
            c = jnp.where((sector == k)[:, None], costs[a], jnp.inf).reshape(-1)
            groups.append(a * n_b * n_d + jnp.argmin(c))
    flat = costs.reshape(-1)
    idx = jnp.stack(groups)
    if idx.shape[0] < grid.num_seeds:  # fewer groups than seeds: the next best fill in
        taken = jnp.zeros(flat.shape, bool).at[idx].set(True)
        _, more = jax.lax.top_k(-jnp.where(taken, jnp.inf, flat), grid.num_seeds - idx.shape[0])
        idx = jnp.concatenate([idx, more])
    idx = idx[jnp.argsort(flat[idx])][: grid.num_seeds]  # best first (more groups: the best)
    ia, rem = jnp.divmod(idx, n_b * n_d)
    ib, id_ = jnp.divmod(rem, n_d)
    return ia, ib, id_


def plan_seeds(scene: Scene, hand: HandModel, params: SearchParams, grid: GridConfig) -> Grasp:
    """All ``grid.num_seeds`` refined candidates of one scene, best first (a Grasp with a leading
    seed axis); ``plan`` returns the first. Traceable: ``sim`` calls it inside its rollout to
    fall back on the next candidate when the best one is out of the arm's reach."""
    costs, (alphas, betas, deltas) = sweep(scene, hand, params, grid)
    ia, ib, id_ = _seed_indices(costs, grid)
    seed_a, seed_b, seed_d = alphas[ia], betas[ib], deltas[id_]
    x, v = jax.vmap(_refine, in_axes=(None, None, None, None, 0, 0, 0))(
        scene, hand, params, grid, seed_a, seed_b, seed_d
    )
    order = jnp.argsort(v)
    return jax.vmap(_grasp_at, in_axes=(None, None, None, 0, 0, 0))(
        scene, hand, params, seed_a[order], x[order, 0], x[order, 1]
    )


def way_in_clear(seeds: Grasp, scene: Scene, clearance) -> Array:
    """``(seed,)``: the approach to each candidate of ``seeds`` (a Grasp with a leading seed axis,
    as :func:`plan_seeds` gives) keeps its hand points at least ``clearance`` (Mahalanobis) from
    every perceived obstacle: the hand points moved back 3, 6, 9 and 12 cm along the approach
    axis, where the approach passes (the paper's cost looks at the grasp pose only). 0: all
    clear."""
    ob = scene.obstacles
    mask = scene.obstacle_mask
    cov = jnp.where(mask[:, None, None], ob.cov, jnp.eye(3, dtype=ob.cov.dtype))
    W = whitening(Gaussian(ob.mean, cov))  # (K, 3, 3)
    back = jnp.array([0.03, 0.06, 0.09, 0.12], jnp.float32)
    z = seeds.rotation[:, :, 2]  # (S, 3)
    pts = seeds.finger_points[:, None] - back[None, :, None, None] * z[:, None, None]
    d = pts[:, :, :, None, :] - ob.mean[None, None, None]  # (S, B, P, K, 3)
    u = jnp.einsum("kij,sbpkj->sbpki", W, d)
    dist = jnp.sqrt(jnp.sum(u * u, -1))
    near = jnp.any((dist < clearance) & mask[None, None, None], axis=(1, 2, 3))
    return ~near


def _plan_one(scene: Scene, hand: HandModel, params: SearchParams, grid: GridConfig) -> Grasp:
    return jax.tree.map(lambda x: x[0], plan_seeds(scene, hand, params, grid))


def _plan_impl(scene, hand, params, grid):
    global _trace_count
    _trace_count += 1
    batch = scene.target.mean.ndim - 1
    fn = _plan_one
    for _ in range(batch):
        fn = jax.vmap(fn, in_axes=(0, None, None, None))
    return fn(scene, hand, params, grid)


_plan_jit = jax.jit(_plan_impl, static_argnums=(3,))


def trace_count() -> int:
    """How many times the planner has been traced (compiled) in this process; a diagnostic for
    checking that new scenes and numeric options reuse the compiled program."""
    return _trace_count


def _check_scene(scene: Any, batched: bool) -> np.ndarray:
    """Validate a scene on the host; returns the target covariance as numpy."""
    if not isinstance(scene, Scene):
        raise TypeError(
            f"scene must be a gaussgrasp.Scene (see Scene.create); got {type(scene).__name__}"
        )
    ndim = np.ndim(scene.target.mean)
    if not batched and ndim != 1:
        raise ValueError(
            f"plan takes one scene (target.mean of shape (3,)); got shape {np.shape(scene.target.mean)}: "
            "use plan_batch for stacked scenes"
        )
    if batched and ndim != 2:
        raise ValueError(
            "plan_batch takes scenes stacked along one leading axis (Scene.stack); "
            f"got target.mean of shape {np.shape(scene.target.mean)}"
        )
    if batched and np.shape(scene.target.mean)[0] == 0:
        raise ValueError("plan_batch needs at least one scene; got a batch of 0")
    names = ("target.mean", "target.cov", "obstacles.mean", "obstacles.cov", "table_z")
    arrays = jax.device_get(
        (
            scene.target.mean,
            scene.target.cov,
            scene.obstacles.mean,
            scene.obstacles.cov,
            scene.table_z,
        )
    )
    for name, arr in zip(names, arrays, strict=True):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"scene.{name} contains NaN or inf")
    return arrays[1]


@functools.lru_cache(maxsize=64)
def _cached_params(items: tuple[tuple[str, Any], ...]) -> SearchParams:
    return SearchParams.create(**dict(items))


@functools.lru_cache(maxsize=1)
def _default_hand() -> HandModel:
    return HandModel.default()


def _search_params(options: dict[str, Any]) -> SearchParams:
    """SearchParams for ``options``, cached (device arrays are made once per set of options)."""
    items = tuple(sorted(options.items()))
    try:
        hash(items)
    except TypeError:
        return SearchParams.create(**options)
    return _cached_params(items)


MAX_CANDIDATES = 2**24
"""The largest sweep :func:`plan` takes (``num_candidates``): 16.8M candidates, about 1.5 GB."""
_GRID_BOUNDS = dict(
    num_candidates=(1, MAX_CANDIDATES), num_seeds=(1, 1024), refine_steps=(0, 10_000)
)


def _check_hand(hand: Any) -> HandModel:
    if hand is None:
        return _default_hand()
    if not isinstance(hand, HandModel):
        raise TypeError(
            f"hand must be a gaussgrasp.HandModel (HandModel.default() or HandModel.create); "
            f"got {hand!r}"
        )
    return hand


@functools.cache
def _known_options() -> frozenset[str]:
    """The options :func:`plan` takes (read once from ``CostParams.create``'s signature)."""
    cost = inspect.signature(CostParams.create).parameters
    return frozenset({"alpha_mode", "beta_range", *_GRID_BOUNDS, *cost})


def _check_options(options: dict[str, Any]) -> None:
    known = _known_options()
    unknown = sorted(set(options) - known)
    if unknown:
        raise TypeError(f"unknown option(s) {unknown}; the options are {sorted(known)}")


def _setup(scene: Scene, batched: bool, hand: HandModel | None, options: dict[str, Any]):
    target_cov = _check_scene(scene, batched)
    hand = _check_hand(hand)
    _check_options(options)
    alpha_mode = options.pop("alpha_mode", "auto")
    grid_opts = {
        k: check_count(k, options.pop(k), *_GRID_BOUNDS[k]) for k in _GRID_BOUNDS if k in options
    }
    params = _search_params(options)
    if alpha_mode == "auto":
        tilt = vertical_tilt(np.asarray(target_cov, np.float64), np)
        continuous = bool(np.any(tilt > float(params.cost.upright_tolerance)))
    elif alpha_mode in ("paper", "continuous"):
        continuous = alpha_mode == "continuous"
    else:
        raise ValueError(f"alpha_mode must be 'auto', 'paper' or 'continuous'; got {alpha_mode!r}")
    grid = make_grid(
        grid_opts.get("num_candidates", 20_000),
        continuous,
        grid_opts.get("num_seeds", 8),
        grid_opts.get("refine_steps", 25),
    )
    return hand, params, grid


def plan(scene: Scene, hand: HandModel | None = None, **options: Any) -> Grasp:
    """The grasp the paper's optimizer chooses for ``scene`` (one, unbatched).

    Options (keyword only; each has a default):
        num_candidates (20000): size of the dense grid swept at once.
        alpha_mode ('auto'): 'paper' sweeps alpha in {0, pi/2}; 'continuous' sweeps 8 alphas in
            [0, pi/2] (intermediate ones only for an inclined target); 'auto' picks 'continuous'
            when the target is inclined (:func:`gaussgrasp.cost.is_inclined`), else 'paper'.
        beta_range ((-pi/2, pi/2)): radians, end excluded.
        delta_range ((0.02, 0.25)): metres.
        num_seeds (8), refine_steps (25): the refinement (seeds: the best of each alpha and beta
            sector of the grid, see ``plan_seeds``).
        delta_charge, charge_density, table_clearance, obstacle_weight, reach_sigmas,
            upright_tolerance_deg, approach_distance (0.13; 0: the paper's cost), approach_weight:
            see :class:`gaussgrasp.cost.CostParams`.

    Returns a :class:`Grasp` whose ``cost`` equals ``grasp_cost`` at its own (alpha, beta, delta).
    Only the grid sizes are static: scenes and numeric options of the same shapes reuse one
    compiled program.
    """
    hand, params, grid = _setup(scene, False, hand, dict(options))
    return _plan_jit(scene, hand, params, grid)


PLAN_CHUNK = (64, 2048)
"""Scenes one compiled planner call takes by default, on a CPU and on a GPU (``plan_batch``'s
``chunk``)."""


def plan_batch(
    scenes: Scene,
    hand: HandModel | None = None,
    *,
    devices: Any = None,
    chunk: int | None = None,
    **options: Any,
) -> Grasp:
    """:func:`plan` for scenes stacked along a leading axis (``Scene.stack``); returns a Grasp
    with the same leading axis. In 'auto' alpha mode the whole batch sweeps continuous alphas if
    any target is inclined (upright targets still only get alpha in {0, pi/2}).

    The scenes run in chunks of ``chunk`` (default :data:`PLAN_CHUNK`: 64 on a CPU, 2048 on a
    GPU), split over ``devices`` (default: every device of this process, ``jax.local_devices()``; ``1``: one;
    or a list of ``jax.Device``); the result is sharded over them where their number divides
    the padded batch (:func:`gaussgrasp.devices.run_split`). A scene's grasp depends on the
    chunk size, never on the device count."""
    hand, params, grid = _setup(scenes, True, hand, dict(options))
    devs = resolve_devices(devices)
    if chunk is None:
        chunk = default_chunk(*PLAN_CHUNK)
    chunk = check_count("chunk", chunk, 1, 1 << 20)
    n = int(np.shape(scenes.target.mean)[0])
    return run_split(_plan_jit, scenes, n, chunk, devs, (hand, params, grid))


COST_CHUNK = 16384
"""Candidates :func:`grasp_cost` evaluates at once (about 9.4 KB of working memory each): a larger
request runs in chunks of this many, so 4M candidates need some 150 MB, not 40 GB."""


def _factors(alpha_shape, beta_shape, delta_shape, shape) -> bool:
    """Whether a ``grasp_cost`` request is rows of one delta sweep: alpha and beta constant along
    the last axis of the broadcast ``shape``, delta varying along it alone."""
    n = shape[-1] if shape else 1
    along = all(len(s) == 0 or s[-1] == 1 for s in (alpha_shape, beta_shape))
    return n > 1 and along and math.prod(delta_shape) == n


@jax.jit
def _grasp_cost_impl(scene, hand, cost_params, alpha, beta, delta):
    """The costs of a grid whose deltas run along the last axis through
    :func:`gaussgrasp.cost.row_costs` (the plan's factored sweep, a delta row per (alpha,
    beta)); of any other request through :func:`gaussgrasp.cost.candidate_costs`; in chunks of
    about :data:`COST_CHUNK` candidates."""
    shape = jnp.broadcast_shapes(alpha.shape, beta.shape, delta.shape)

    def rows(a, b, deltas):
        def one(ab):
            return row_costs(ab[0], ab[1], deltas, scene, hand, cost_params)

        per = max(1, COST_CHUNK // deltas.shape[0])
        if a.shape[0] <= per:
            return jax.vmap(one)((a, b))
        return jax.lax.map(one, (a, b), batch_size=per)

    if _factors(alpha.shape, beta.shape, delta.shape, shape):
        head = shape[:-1] + (1,)
        a, b = (jnp.broadcast_to(x, head).reshape(-1) for x in (alpha, beta))
        return rows(a, b, delta.reshape(-1)).reshape(shape)
    a, b, d = (jnp.broadcast_to(x, shape).reshape(-1) for x in (alpha, beta, delta))
    n = a.shape[0]
    if n <= COST_CHUNK:
        return candidate_costs(a, b, d, scene, hand, cost_params).reshape(shape)
    pad = -n % COST_CHUNK  # whole chunks, the padding's costs dropped
    chunks = [jnp.pad(x, (0, pad)).reshape(-1, COST_CHUNK) for x in (a, b, d)]

    def chunk(abd):
        return candidate_costs(*abd, scene, hand, cost_params)

    return jax.lax.map(chunk, tuple(chunks)).reshape(-1)[:n].reshape(shape)


def grasp_cost(
    scene: Scene,
    alpha: Any,
    beta: Any,
    delta: Any,
    hand: HandModel | None = None,
    **cost_options: Any,
) -> Array:
    """The total cost (Eq. 1-13 and the delta charge; inf if infeasible) of candidates of one scene,
    broadcasting over array-valued ``alpha``, ``beta``, ``delta``. ``cost_options`` are those of
    :class:`gaussgrasp.cost.CostParams` and must match the ones given to :func:`plan`.

    A grid whose deltas run along the last axis (``beta[:, None]``, ``delta[None, :]``; alpha
    and beta constant along it) is evaluated as the plan's own sweep does, one delta row per
    (alpha, beta) (:func:`gaussgrasp.cost.row_costs`), the fastest way; any other request as
    scattered candidates (:func:`gaussgrasp.cost.candidate_costs`). Each new shape compiles
    once."""
    _check_scene(scene, False)
    hand = _check_hand(hand)
    params = CostParams.create(**cost_options)
    arrays = []
    for name, x, limit in (
        ("alpha", alpha, 10.0),
        ("beta", beta, 100.0),
        ("delta", delta, MAX_DELTA),
    ):
        if x is None or np.iscomplexobj(x):
            raise TypeError(f"{name} must be real numbers; got {x!r}")
        arr = np.asarray(x, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or inf")
        if arr.size and float(np.max(np.abs(arr))) > limit:
            raise ValueError(
                f"{name} must lie within +-{limit:g}; got {float(np.max(np.abs(arr))):.3g}"
            )
        arrays.append(jnp.asarray(arr, jnp.float32))
    try:
        np.broadcast_shapes(*(a.shape for a in arrays))
    except ValueError as e:
        raise ValueError(
            f"alpha, beta and delta must broadcast together; got shapes {[a.shape for a in arrays]}"
        ) from e
    return _grasp_cost_impl(scene, hand, params, *arrays)
