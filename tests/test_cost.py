import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import gaussgrasp as gg
from gaussgrasp.cost import candidate_cost, is_inclined, relevant_obstacles, row_costs
from gaussgrasp.plan import COST_CHUNK

from . import reference as ref

HAND = gg.HandModel.default()
PTS = np.asarray(HAND.points, np.float64)


def random_scene(rng, n_obs):
    table_z = float(rng.uniform(-0.1, 0.1))
    t_mean = np.array(
        [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), table_z + rng.uniform(0.02, 0.2)]
    )
    t_cov = ref.random_cov(rng)
    o_means = t_mean + rng.uniform(-0.35, 0.35, size=(n_obs, 3)) * np.array([1, 1, 0.3])
    o_covs = np.stack([ref.random_cov(rng) for _ in range(n_obs)]) if n_obs else np.zeros((0, 3, 3))
    scene = gg.Scene.create(t_mean, t_cov, o_means, o_covs, table_z, max_obstacles=8)
    return scene, (t_mean, t_cov, o_means, o_covs, table_z)


def ref_cost(raw, alpha, beta, delta, params):
    t_mean, t_cov, o_means, o_covs, table_z = raw
    return ref.cost(
        alpha,
        beta,
        delta,
        t_mean,
        t_cov,
        o_means,
        o_covs,
        table_z,
        PTS,
        delta_max=float(params.delta_max),
        delta_charge=float(params.delta_charge),
        table_clearance=float(params.table_clearance),
        charge_density=float(params.charge_density),
        approach_distance=float(params.approach_distance),
        approach_weight=float(params.approach_weight),
    )


@pytest.mark.parametrize("seed", range(12))
def test_candidate_cost_matches_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    scene, raw = random_scene(rng, n_obs=seed % 6)
    # odd seeds: the charge scaled by the target's peak density (their targets' peaks, 160 to
    # 1700 / m^3, lie on both sides of 500); every third seed the paper's cost without the
    # approach, the others the approach from 13 cm (weight 1) or 20 cm (weight 2.5)
    approach = [dict(approach_distance=0.0), {}, dict(approach_distance=0.2, approach_weight=2.5)]
    params = gg.CostParams.create(charge_density=500.0 * (seed % 2), **approach[seed % 3])
    cands = np.stack(
        [
            rng.uniform(0, math.pi / 2, 16),
            rng.uniform(-math.pi, math.pi, 16),
            rng.uniform(0.0, 0.25, 16),
        ],
        axis=1,
    )
    cands[:4, 0] = 0.0
    cands[4:8, 0] = math.pi / 2
    f = jax.jit(jax.vmap(candidate_cost, in_axes=(0, 0, 0, None, None, None)))
    terms = f(*(jnp.asarray(cands[:, i], jnp.float32) for i in range(3)), scene, HAND, params)
    n_feasible = 0
    for i, (a, b, d) in enumerate(cands):
        total, collision, feasible = ref_cost(raw, a, b, d, params)
        assert bool(terms.feasible[i]) == feasible
        np.testing.assert_allclose(float(terms.collision[i]), collision, rtol=2e-4, atol=1e-4)
        if seed % 3 == 0:
            assert float(terms.approach[i]) == 0.0
        if feasible:
            n_feasible += 1
            np.testing.assert_allclose(float(terms.total[i]), total, rtol=2e-4)
        else:
            assert math.isinf(float(terms.total[i]))
    assert n_feasible > 0


@pytest.mark.parametrize("seed", range(4))
def test_row_costs_equal_candidate_cost(seed):
    rng = np.random.default_rng(100 + seed)
    scene, _ = random_scene(rng, n_obs=3 + seed)
    params = gg.CostParams.create()
    deltas = jnp.linspace(0.02, 0.25, 31, dtype=jnp.float32)
    for alpha, beta in [(0.0, 0.3), (math.pi / 2, -1.1), (0.7, 2.0)]:
        a, b = jnp.float32(alpha), jnp.float32(beta)
        fast = np.asarray(row_costs(a, b, deltas, scene, HAND, params))
        slow = np.asarray(
            jax.vmap(lambda d, a=a, b=b: candidate_cost(a, b, d, scene, HAND, params).total)(deltas)
        )
        assert np.array_equal(np.isinf(fast), np.isinf(slow))
        ok = np.isfinite(slow)
        np.testing.assert_allclose(fast[ok], slow[ok], rtol=1e-4)


def test_near_obstacle_counts_far_obstacle_does_not():
    params = gg.CostParams.create()
    t = [0.0, 0.0, 0.1]
    cov = np.diag([0.03, 0.03, 0.06]) ** 2
    near = [0.07, 0.0, 0.1]  # touching the target: Eq. 11 with '>' would drop it
    far = [1.5, 0.0, 0.1]
    scene = gg.Scene.create(t, cov, [near, far], [cov, cov])
    assert np.asarray(relevant_obstacles(scene, HAND, params))[:2].tolist() == [True, False]
    # the reach grows with delta_max
    wide = gg.CostParams.create(delta_range=(0.02, 1.6))
    assert np.asarray(relevant_obstacles(scene, HAND, wide))[:2].tolist() == [True, True]
    # the far obstacle contributes exactly nothing, the near one something
    alone = gg.Scene.create(t, cov)
    with_far = gg.Scene.create(t, cov, [far], [cov])
    with_near = gg.Scene.create(t, cov, [near], [cov])
    args = (jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.1))
    c0 = candidate_cost(*args, alone, HAND, params).total
    assert float(candidate_cost(*args, with_far, HAND, params).total) == float(c0)
    assert float(candidate_cost(*args, with_near, HAND, params).total) > float(c0)


def test_an_obstacle_on_the_approach_is_charged_and_avoided():
    """A neighbour 14 cm in front of the target, on the way of the side grasp at beta = 0
    (approach +y): the grasp pose's density barely sees it, the approach does; the paper's cost
    (approach_distance = 0) still grasps from that side, the default turns the hand away."""
    t, cov = [0.0, 0.0, 0.1], np.diag([0.02, 0.04, 0.06]) ** 2
    scene = gg.Scene.create(t, cov, [[0.0, -0.14, 0.1]], [np.diag([0.02, 0.02, 0.05]) ** 2])
    alone = gg.Scene.create(t, cov)
    on = gg.CostParams.create()
    cand = (jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.04))
    with_obs, without = (
        candidate_cost(*cand, scene, HAND, on),
        candidate_cost(*cand, alone, HAND, on),
    )
    assert float(without.approach) == 0.0
    assert float(with_obs.approach) > 50 * float(with_obs.collision - without.collision)

    def approach_of(g):
        return float(candidate_cost(g.alpha, g.beta, g.delta, scene, HAND, on).approach)

    opts = dict(beta_range=(-0.6, 0.6), alpha_mode="paper")
    g_off = gg.plan(scene, HAND, approach_distance=0.0, **opts)
    g_on = gg.plan(scene, HAND, **opts)
    assert float(g_off.alpha) == 0.0 and abs(float(g_off.beta)) < 0.2
    assert approach_of(g_off) > 1000.0  # its fingers pass through the neighbour
    assert approach_of(g_on) < 0.01 * approach_of(g_off)


def test_table_rule_forbids_side_grasp_of_low_object():
    params = gg.CostParams.create()
    low = gg.Scene.create([0, 0, 0.025], np.diag([0.02, 0.02, 0.012]) ** 2)
    tall = gg.Scene.create([0, 0, 0.10], np.diag([0.02, 0.02, 0.06]) ** 2)
    side = (jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.1))
    assert not bool(candidate_cost(*side, low, HAND, params).feasible)
    assert bool(candidate_cost(*side, tall, HAND, params).feasible)
    # a top grasp that pushes the fingertips into the table is infeasible too
    top_deep = (jnp.float32(math.pi / 2), jnp.float32(0.0), jnp.float32(0.05))
    top_high = (jnp.float32(math.pi / 2), jnp.float32(0.0), jnp.float32(0.15))
    assert not bool(candidate_cost(*top_deep, low, HAND, params).feasible)
    assert bool(candidate_cost(*top_high, low, HAND, params).feasible)


def test_inclined_detection():
    tol = jnp.float32(math.radians(10))
    upright = gg.Gaussian.create([0, 0, 0], np.diag([0.02, 0.03, 0.08]) ** 2)
    c, s = math.cos(0.6), math.sin(0.6)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    tilted = gg.Gaussian.create([0, 0, 0], R @ np.diag([0.02, 0.03, 0.08]) ** 2 @ R.T)
    lying = gg.Gaussian.create(
        [0, 0, 0], np.diag([0.08, 0.03, 0.02]) ** 2
    )  # vertical is still a principal axis
    assert not bool(is_inclined(upright, tol))
    assert bool(is_inclined(tilted, tol))
    assert not bool(is_inclined(lying, tol))


def test_no_nan_for_flat_covariance_in_cost_or_gradient():
    flat = np.diag([0.04, 0.03, 0.0]) ** 2
    scene = gg.Scene.create([0, 0, 0.1], flat, [[0.05, 0.0, 0.1]], [np.zeros((3, 3))])
    params = gg.CostParams.create()

    def f(x):
        return candidate_cost(x[0], x[1], x[2], scene, HAND, params).total

    for x in [[0.0, 0.2, 0.05], [math.pi / 2, 1.0, 0.12], [0.0, 0.0, 0.0]]:
        x = jnp.asarray(x, jnp.float32)
        assert np.isfinite(float(f(x)))
        assert np.all(np.isfinite(np.asarray(jax.grad(f)(x))))
    g = gg.plan(scene)
    assert np.isfinite(float(g.cost)) and np.all(np.isfinite(np.asarray(g.finger_points)))


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    scene, _ = random_scene(rng, n_obs=2)
    params = gg.CostParams.create()
    with jax.numpy_dtype_promotion("standard"), jax.enable_x64(True):
        scene64 = jax.tree.map(
            lambda x: jnp.asarray(x, jnp.float64) if x.dtype == jnp.float32 else x, scene
        )
        hand64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), HAND)
        p64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), params)

        def f(b, d):
            return candidate_cost(jnp.float64(0.0), b, d, scene64, hand64, p64).collision

        check_grads(
            f, (jnp.float64(0.4), jnp.float64(0.09)), order=1, modes=["rev"], atol=1e-5, rtol=1e-5
        )


@pytest.mark.parametrize("seed", range(3))
def test_grasp_cost_grids_and_scattered_candidates_match_the_numpy_reference(seed):
    """``gg.grasp_cost`` takes a beta x delta grid as rows of the factored sweep and scattered
    candidates one by one: both give the float64 reference's cost (and its infeasible ones)."""
    rng = np.random.default_rng(200 + seed)
    scene, raw = random_scene(rng, n_obs=2 + seed)
    params = gg.CostParams.create()
    alpha = [0.0, math.pi / 2, 0.6][seed]
    betas = rng.uniform(-math.pi, math.pi, 6)
    deltas = np.linspace(0.0, 0.25, 7)
    grid = np.asarray(gg.grasp_cost(scene, alpha, betas[:, None], deltas[None, :], HAND))
    cands = np.stack(
        [rng.uniform(0, math.pi / 2, 9), rng.uniform(-math.pi, math.pi, 9), rng.uniform(0, 0.25, 9)]
    )
    scattered = np.asarray(gg.grasp_cost(scene, *cands, HAND))
    got = list(grid.ravel()) + list(scattered)
    want = [ref_cost(raw, alpha, b, d, params)[0] for b in betas for d in deltas]
    want += [ref_cost(raw, *c, params)[0] for c in cands.T]
    assert grid.shape == (6, 7) and scattered.shape == (9,)
    for g, w in zip(got, want, strict=True):
        if math.isinf(w):
            assert math.isinf(g)
        else:
            np.testing.assert_allclose(g, w, rtol=2e-4)
    assert np.isfinite(want).sum() > 10  # feasible candidates were compared
    if seed == 0:  # more candidates than a chunk: the last chunk padded, each as alone
        many = np.tile(cands, (1, 1821))[:, : COST_CHUNK + 5]
        out = np.asarray(gg.grasp_cost(scene, *many, HAND))
        np.testing.assert_allclose(out[-9:], np.asarray(gg.grasp_cost(scene, *many[:, -9:], HAND)))


def test_the_hands_charge_scale_multiplies_the_delta_charge_alone():
    """A hand's ``charge_scale`` multiplies the delta charge and nothing else: the cost of one
    candidate with scale 4 is the reference's with ``delta_charge`` four times as large."""
    import dataclasses

    rng = np.random.default_rng(7)
    scene, raw = random_scene(rng, n_obs=2)
    params = gg.CostParams.create(approach_distance=0.0)
    hand4 = dataclasses.replace(HAND, charge_scale=jnp.float32(4.0))
    four = gg.CostParams.create(approach_distance=0.0, delta_charge=4 * 600.0)
    for a, b, d in [(0.0, 0.4, 0.12), (math.pi / 2, -1.0, 0.08), (0.0, 2.0, 0.2)]:
        got = candidate_cost(jnp.float32(a), jnp.float32(b), jnp.float32(d), scene, hand4, params)
        want = ref_cost(raw, a, b, d, four)[0]
        if math.isinf(want):
            assert math.isinf(float(got.total))
        else:
            np.testing.assert_allclose(float(got.total), want, rtol=2e-4)
