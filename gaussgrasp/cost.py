"""The cost of ONE grasp candidate (Eq. 1-13).

``candidate_cost(alpha, beta, delta, scene, hand, params)`` is the contract; ``plan.py`` sweeps
it (through the algebraically identical :func:`row_costs`) and refines with its gradient.

The cost of a candidate with hand points ``p_i`` (Eq. 3) is

    C = sum_i [ N(p_i; target) + w_obs * sum_{o relevant} N(p_i; o) ]      (Eq. 12-13)
        + w_app * mean_f sum_i w_obs * sum_{o relevant} N(p_i - f d_app z; o)  (the approach)
        + a_delta(delta)                                                     (delta charge)

and ``inf`` if the candidate breaks the table rule (Eq. 9). Choices where the paper is ambiguous:

- **Eq. 7-8 (alpha).** The planner chooses alpha for the whole hand per candidate, never per
  point: every point of a candidate uses the same frame. For a target with a vertical principal
  axis (Eq. 4's Sigma_z) alpha is 0 or pi/2; ``plan`` also sweeps intermediate alphas for an
  inclined target (see :func:`is_inclined`).
- **Eq. 9 (table rule).** The paper forbids side grasps of objects too small for the fingers to
  pass beside them above the table. We apply that as a feasibility test of the whole candidate:
  it is infeasible if any of its 10 points is lower than ``table_z + table_clearance``. For a side
  grasp that is exactly "the object is too low"; it also rejects top grasps that would drive the
  fingertips into the table. Infeasible candidates cost ``inf`` (a constant, so gradients stay 0,
  not NaN).
- **Eq. 10-11 (relevant obstacles).** Eq. 11's ">" would drop the obstacles nearest to the target,
  the ones most likely to be hit. We read "conflicts with the arm trajectory" as "can be touched by
  the hand of some candidate": the hand points of every candidate lie in a ball of radius
  ``delta_max + max_i |P_i|`` about the target's mean, so an obstacle counts when its
  ``reach_sigmas``-sigma region (radius ``reach_sigmas * sqrt(trace Sigma_o)``, a bound on its
  largest axis) enters that ball. Other obstacles contribute exactly nothing.
- **The approach (not in the paper).** The hand reaches the grasp along its approach axis ``z``
  from the pre-grasp pose ``approach_distance`` (``d_app``, 13 cm) behind it. The paper's cost
  scores the grasp pose alone, so a grasp whose pre-grasp pose puts a finger into a neighbour
  costs what a clear one does, and a contact felt there (Eq. 13 adds it as an obstacle) leaves
  the cost of that grasp unchanged: the re-plan chose the same grasp and hit the same neighbour
  again (simulated Table I, 2-core CPU, seed 6: 5 of 15 failures). The obstacles' density at the
  hand points moved back by ``f d_app`` for ``f`` in :data:`APPROACH_FRACTIONS` (half way and the
  pre-grasp) is charged, averaged over the two poses and weighted by ``approach_weight``; the
  target's own density there is not (the fingers pass beside it). ``approach_distance = 0``:
  the paper's cost. Eq. 11's reach grows by ``approach_distance``.
- **a_delta.** "Charges for a further delta": ``a_delta = delta_charge * n_points * delta``, linear
  in delta and in the number of hand points (so it keeps its weight against the density sum, which
  also grows with the number of points). ``delta_charge`` is in density units per metre per point.
  The default, 600, was chosen on the built-in kitchen objects (4-9 cm wide, 4-25 cm tall): with
  100 the hand backs off until its fingertips stop short of the object (the Gaussian tails beside
  the object cost more than 7 cm of delta); with 600 the fingertips reach past the target's centre
  (measured with the default hand's 13 cm fingertip opening). The density beside a small or
  flat target is higher (it scales with the target's peak density, ``1 / ((2 pi)^1.5 |Sigma|^0.5)``),
  so with a fixed charge the hand hovers: a top grasp of the 4.5 cm Butter box kept its fingertips
  above the box in 4 of 6 simulated trials. ``charge_density`` (default 2000 / m^3, a little
  below the peak of the largest Table I object, the 8 x 6 x 25 cm Cereal box) raises the slope
  in proportion to the peak above it (:func:`charge_slope`): larger objects keep 600, the
  Cereal box gets 660, the Pringles can 820, the Butter box (peak 10 900) 3 260. On simulated
  Table I trials (2-core CPU, seed 8, 4 per object, 2 rounds), the seven objects with a peak above
  4000 lifted 17/28 with the fixed charge, 19/28 with 4000 and 24/28 with 2000; the other eight
  29/32 with 4000 (their fixed charge) and 28/32 with 2000.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from . import gaussian
from .hand import hand_points, hand_rotation
from .types import Gaussian, HandModel, Scene, check_non_negative, pytree_dataclass

__all__ = [
    "CostParams",
    "CostTerms",
    "candidate_cost",
    "relevant_obstacles",
    "is_inclined",
    "vertical_tilt",
    "row_costs",
    "candidate_costs",
    "charge_slope",
]


APPROACH_FRACTIONS = (0.5, 1.0)
"""Where on the approach (fractions of ``CostParams.approach_distance`` behind the grasp) the
obstacles' density at the hand points is charged."""


MAX_WEIGHT = 1e9
"""Largest charge, density, weight or distance :meth:`CostParams.create` accepts: the cost is
summed in float32, and a charge of 1e38 overflowed it to inf while still called feasible."""
MAX_DELTA = 10.0
"""Metres: the largest delta (palm to the target's centre) a candidate may have."""


@pytree_dataclass
class CostParams:
    """The tunable numbers of the cost; all array leaves, so changing them never recompiles."""

    delta_min: Float[Array, ""]
    """Smallest palm-to-target distance swept, metres."""
    delta_max: Float[Array, ""]
    """Largest palm-to-target distance swept, metres (also sets the obstacle reach, Eq. 11)."""
    delta_charge: Float[Array, ""]
    """``a_delta`` slope, density units (1/m^3) per metre of delta per hand point."""
    charge_density: Float[Array, ""]
    """1/m^3. A target whose peak density exceeds this (a small or flat object: the density
    beside it is that much higher) has its ``delta_charge`` raised in proportion, so that the
    charge keeps its weight against the density sum. 0: the charge is ``delta_charge`` for every
    target."""
    table_clearance: Float[Array, ""]
    """Eq. 9: how far above the table every hand point must stay, metres."""
    obstacle_weight: Float[Array, ""]
    """Weight of obstacle densities relative to the target's (1 in the paper)."""
    reach_sigmas: Float[Array, ""]
    """Eq. 11: an obstacle's extent in standard deviations when testing if the hand can reach it."""
    upright_tolerance: Float[Array, ""]
    """Tilt (radians) of the target's vertical principal axis above which alpha is swept
    continuously (see :func:`is_inclined`)."""
    approach_distance: Float[Array, ""]
    """Metres: the hand comes in along its approach axis from this far behind the grasp (the
    pre-grasp pose). The obstacles' density at the hand points on that way (half way and at the
    pre-grasp) is charged too (``approach_weight``). 0: the paper's cost, the grasp pose alone."""
    approach_weight: Float[Array, ""]
    """Weight of the mean obstacle density sum over the approach's two poses."""

    @staticmethod
    def create(
        *,
        delta_range: tuple[float, float] = (0.02, 0.25),
        delta_charge: float = 600.0,
        charge_density: float = 2000.0,
        table_clearance: float = 0.02,
        obstacle_weight: float = 1.0,
        reach_sigmas: float = 3.0,
        upright_tolerance_deg: float = 10.0,
        approach_distance: float = 0.13,
        approach_weight: float = 1.0,
    ) -> CostParams:
        """Validated parameters; ``ValueError`` names the field that is out of range."""
        try:
            lo, hi = (float(v) for v in delta_range)
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"delta_range must be two numbers (min, max); got {delta_range!r}"
            ) from e
        if hi > MAX_DELTA:
            raise ValueError(f"delta_range's max must be at most {MAX_DELTA:g} m; got {hi}")
        if not (jnp.isfinite(lo) and jnp.isfinite(hi)) or lo < 0 or hi <= lo:
            raise ValueError(
                f"delta_range must satisfy 0 <= min < max (metres); got ({lo}, {hi}), which is empty"
            )
        check_non_negative(
            limit=MAX_WEIGHT,
            delta_charge=delta_charge,
            charge_density=charge_density,
            table_clearance=table_clearance,
            obstacle_weight=obstacle_weight,
            reach_sigmas=reach_sigmas,
            upright_tolerance_deg=upright_tolerance_deg,
            approach_distance=approach_distance,
            approach_weight=approach_weight,
        )
        f32 = jnp.float32
        return CostParams(
            delta_min=jnp.asarray(lo, f32),
            delta_max=jnp.asarray(hi, f32),
            delta_charge=jnp.asarray(delta_charge, f32),
            charge_density=jnp.asarray(charge_density, f32),
            table_clearance=jnp.asarray(table_clearance, f32),
            obstacle_weight=jnp.asarray(obstacle_weight, f32),
            reach_sigmas=jnp.asarray(reach_sigmas, f32),
            upright_tolerance=jnp.deg2rad(jnp.asarray(upright_tolerance_deg, f32)),
            approach_distance=jnp.asarray(approach_distance, f32),
            approach_weight=jnp.asarray(approach_weight, f32),
        )


@pytree_dataclass
class CostTerms:
    """The parts of one candidate's cost."""

    total: Float[Array, "*batch"]
    """``collision + a_delta``, or inf where infeasible; what the planner minimizes."""
    collision: Float[Array, "*batch"]
    """The density sum (Eq. 12-13) alone, at the grasp pose."""
    approach: Float[Array, "*batch"]
    """The approach's charge: ``approach_weight`` times the mean obstacle density sum at the
    approach's poses (0 with ``approach_distance = 0``)."""
    feasible: Bool[Array, "*batch"]
    """Whether the candidate passes the table rule (Eq. 9)."""


def relevant_obstacles(
    scene: Scene, hand: HandModel, params: CostParams
) -> Bool[Array, " obstacle"]:
    """Eq. 10-11: which obstacles the hand can touch (see the module docstring), unbatched."""
    hand_radius = jnp.max(jnp.linalg.norm(hand.points, axis=-1))
    reach = params.delta_max + params.approach_distance + hand_radius
    d = scene.obstacles.mean - scene.target.mean[None]
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    extent = params.reach_sigmas * jnp.sqrt(jnp.trace(scene.obstacles.cov, axis1=-2, axis2=-1))
    return scene.obstacle_mask & (dist - extent <= reach)


def vertical_tilt(cov: Any, xp: Any = jnp) -> Any:
    """Angle (radians) between ``Sigma e_z`` and ``e_z``: zero exactly when the vertical is a
    principal axis of ``Sigma``. ``xp`` is ``jax.numpy`` or ``numpy`` (the host-side check)."""
    col = cov[..., :, 2]
    horiz = xp.sqrt(col[..., 0] ** 2 + col[..., 1] ** 2)
    return xp.arctan2(horiz, xp.abs(col[..., 2]))


def is_inclined(g: Gaussian, tolerance: Float[Array, ""]) -> Bool[Array, ""]:
    """Whether the vertical is NOT a principal axis of ``g`` within ``tolerance`` radians.

    Eq. 7-8's alpha in {0, pi/2} holds for Eq. 4's Sigma_z (an upright or flat-lying object); an
    inclined object also gets intermediate approach angles. See :func:`vertical_tilt`.
    """
    return vertical_tilt(g.cov) > tolerance


def _obstacle_weights(
    scene: Scene, hand: HandModel, params: CostParams
) -> Float[Array, " obstacle"]:
    rel = relevant_obstacles(scene, hand, params)
    return jnp.where(rel, params.obstacle_weight, jnp.zeros_like(params.obstacle_weight))


def _approach_weight(params: CostParams) -> Float[Array, ""]:
    """``approach_weight``, or 0 without an approach (``approach_distance = 0``)."""
    return jnp.where(params.approach_distance > 0, params.approach_weight, 0.0)


def charge_slope(target: Gaussian, params: CostParams, hand: HandModel) -> Float[Array, ""]:
    """``a_delta``'s slope per hand point for this target and hand: ``delta_charge``, times the
    target's peak density over ``charge_density`` where that is above 1 (and
    ``charge_density > 0``), times the hand's ``charge_scale``."""
    peak = jnp.exp(-gaussian.log_normalizer(target))
    cd = params.charge_density
    ratio = jnp.where(cd > 0, peak / jnp.where(cd > 0, cd, 1.0), 1.0)
    return params.delta_charge * jnp.maximum(ratio, 1.0) * hand.charge_scale


def candidate_cost(
    alpha: Float[Array, ""],
    beta: Float[Array, ""],
    delta: Float[Array, ""],
    scene: Scene,
    hand: HandModel,
    params: CostParams,
) -> CostTerms:
    """Eq. 1-13 for one candidate and one (unbatched) scene."""
    p_world = hand_points(alpha, beta, delta, scene.target.mean, hand)
    weights = _obstacle_weights(scene, hand, params)

    def obstacle_density(p):
        obs = jax.vmap(gaussian.density, in_axes=(None, 0))(p, scene.obstacles)
        return jnp.sum(weights * obs)

    own = jax.vmap(gaussian.density, in_axes=(0, None))(p_world, scene.target)
    collision = jnp.sum(own) + jnp.sum(jax.vmap(obstacle_density)(p_world))
    z_hand = hand_rotation(alpha, beta)[:, 2]
    approach = jnp.zeros_like(collision)
    for frac in APPROACH_FRACTIONS:  # the hand points further back along the approach axis
        back = p_world - (frac * params.approach_distance) * z_hand[None]
        approach = approach + jnp.sum(jax.vmap(obstacle_density)(back))
    approach = _approach_weight(params) * approach / len(APPROACH_FRACTIONS)
    charge = charge_slope(scene.target, params, hand) * float(hand.points.shape[0]) * delta
    feasible = jnp.min(p_world[:, 2]) >= scene.table_z + params.table_clearance
    total = jnp.where(feasible, collision + approach + charge, jnp.inf)
    return CostTerms(total=total, collision=collision, approach=approach, feasible=feasible)


def _whitened_gaussians(scene: Scene, hand: HandModel, params: CostParams):
    """The target's and the obstacles' Gaussians (G = 1 + obstacle slots) as the factored costs
    use them: ``means (G, 3)``, whitenings ``W (G, 3, 3)`` and ``log_c (G,)``, each one's log
    weight (1 for the target, ``obstacle_weight`` for a relevant obstacle, -inf for the others)
    minus its log normalizer."""
    means = jnp.concatenate([scene.target.mean[None], scene.obstacles.mean])
    covs = jnp.concatenate([scene.target.cov[None], scene.obstacles.cov])
    gs = Gaussian(means, covs)
    W = jax.vmap(gaussian.whitening)(gs)
    weights = jnp.concatenate([jnp.ones((1,), means.dtype), _obstacle_weights(scene, hand, params)])
    log_w = jnp.where(weights > 0, jnp.log(jnp.where(weights > 0, weights, 1.0)), -jnp.inf)
    return means, W, log_w - jax.vmap(gaussian.log_normalizer)(gs)


def row_costs(
    alpha: Float[Array, ""],
    beta: Float[Array, ""],
    deltas: Float[Array, " delta"],
    scene: Scene,
    hand: HandModel,
    params: CostParams,
) -> Float[Array, " delta"]:
    """``candidate_cost(alpha, beta, d).total`` for every ``d`` in ``deltas``, at one (alpha, beta).

    The same Eq. 1-13, rearranged for speed: every hand point moves by ``-delta * z_hand`` as
    delta changes, so its whitened offset from Gaussian g is ``a - delta * b`` and its log-density
    is the quadratic ``A + delta * B + delta^2 * C`` in delta. The per-(alpha, beta) coefficients
    (10 points x G Gaussians) are found once; each delta then costs 2 multiply-adds and one exp
    per point and Gaussian. The table rule is the same for all points up to the common shift, so
    it is one comparison per delta.
    """
    R_world_hand = hand_rotation(alpha, beta)
    z_hand = R_world_hand[:, 2]
    q_world = hand_points(alpha, beta, jnp.zeros_like(alpha), scene.target.mean, hand)  # delta = 0
    means, W, log_c = _whitened_gaussians(scene, hand, params)

    # Matrix products written as broadcast multiply-and-sum: for 3x3 blocks XLA fuses these into
    # the elementwise kernel, where a dot would call a (TF32 by default on GPUs) GEMM.
    a = jnp.sum(W[:, None] * (q_world[None] - means[:, None])[:, :, None, :], axis=-1)  # (G, P, 3)
    b = jnp.sum(W * z_hand[None, None], axis=-1)  # (G, 3)
    A = log_c[:, None] - 0.5 * jnp.sum(a * a, axis=-1)  # (G, P)
    B = jnp.sum(a * b[:, None], axis=-1)
    C = jnp.broadcast_to(-0.5 * jnp.sum(b * b, axis=-1)[:, None], A.shape)
    A, B, C = A.reshape(-1), B.reshape(-1), C.reshape(-1)

    d = deltas[:, None]
    collision = jnp.sum(jnp.exp(A[None] + d * (B[None] + d * C[None])), axis=-1)
    # the approach: the obstacles' rows (not the target's) at delta + frac * approach_distance
    P = q_world.shape[0]
    Ao, Bo, Co = A[P:][None], B[P:][None], C[P:][None]
    approach = jnp.zeros_like(collision)
    for frac in APPROACH_FRACTIONS:
        e = d + frac * params.approach_distance
        approach = approach + jnp.sum(jnp.exp(Ao + e * (Bo + e * Co)), axis=-1)
    collision = collision + _approach_weight(params) * approach / len(APPROACH_FRACTIONS)
    charge = charge_slope(scene.target, params, hand) * float(hand.points.shape[0]) * deltas
    lowest = jnp.min(q_world[:, 2]) - deltas * z_hand[2]
    feasible = lowest >= scene.table_z + params.table_clearance
    return jnp.where(feasible, collision + charge, jnp.inf)


def candidate_costs(
    alpha: Float[Array, " n"],
    beta: Float[Array, " n"],
    delta: Float[Array, " n"],
    scene: Scene,
    hand: HandModel,
    params: CostParams,
) -> Float[Array, " n"]:
    """``candidate_cost(...).total`` for ``n`` scattered candidates at once, the same Eq. 1-13
    laid out with the candidates along the last axis of every array (points x Gaussians x
    candidates), which a CPU's vector units run along: the candidates share no (alpha, beta)
    row, so :func:`row_costs`' factoring does not apply. Each Gaussian's whitening is found
    once for all candidates."""
    R = hand_rotation(alpha, beta)  # (3, n, 3): per candidate, columns x, y, z
    x_hand, y_hand, z_hand = R[..., 0], R[..., 1], R[..., 2]  # (3, n) each
    P = hand.points  # (point, 3), hand frame
    # world points (3, point, n): the palm delta behind the target's mean, then R @ P
    palm = scene.target.mean[:, None] - delta[None] * z_hand
    pts = palm[:, None] + (
        x_hand[:, None] * P[None, :, 0, None]
        + y_hand[:, None] * P[None, :, 1, None]
        + z_hand[:, None] * P[None, :, 2, None]
    )
    means, W, log_c = _whitened_gaussians(scene, hand, params)
    log_c = log_c[:, None, None]  # (G, 1, 1)

    Wc = W[:, :, :, None, None]  # (G, 3, 3, 1, 1)

    def densities(q):  # (3, point, n) -> (G, point, n), the 3x3 products written out
        o = [q[j][None] - means[:, j, None, None] for j in range(3)]  # 3 x (G, point, n)
        quad = 0.0
        for i in range(3):  # W is lower triangular
            u = sum(Wc[:, i, j] * o[j] for j in range(i + 1))
            quad = quad + u * u
        return jnp.exp(log_c - 0.5 * quad)

    collision = jnp.sum(densities(pts), axis=(0, 1))
    approach = jnp.zeros_like(collision)
    for frac in APPROACH_FRACTIONS:
        back = pts - (frac * params.approach_distance) * z_hand[:, None]
        approach = approach + jnp.sum(densities(back)[1:], axis=(0, 1))
    approach = _approach_weight(params) * approach / len(APPROACH_FRACTIONS)
    charge = charge_slope(scene.target, params, hand) * float(P.shape[0]) * delta
    feasible = jnp.min(pts[2], axis=0) >= scene.table_z + params.table_clearance
    return jnp.where(feasible, collision + approach + charge, jnp.inf)
