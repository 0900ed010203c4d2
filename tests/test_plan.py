import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.plan import SearchParams, make_grid, sweep, trace_count

from . import reference as ref

HAND = gg.HandModel.default()


def box_cov(w, d, h, yaw=0.0):
    """Covariance of a uniform box w x d x h (metres), turned by yaw about the vertical."""
    R = ref.rot_z(yaw)
    return R @ np.diag([w**2, d**2, h**2]) / 12 @ R.T


def cluttered(seed, n_obs=4):
    rng = np.random.default_rng(seed)
    t = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.09])
    o = t + np.c_[rng.uniform(-0.25, 0.25, (n_obs, 2)), np.zeros(n_obs)]
    covs = [box_cov(*rng.uniform(0.04, 0.09, 2), 0.18, rng.uniform(0, 3)) for _ in range(n_obs)]
    return gg.Scene.create(t, box_cov(0.07, 0.05, 0.18, rng.uniform(0, 3)), o, covs)


def closing_axis(g):
    return np.asarray(g.rotation)[:, 0]


@pytest.mark.parametrize("yaw", [0.0, 0.5, -1.0])
def test_tall_box_is_grasped_across_its_smaller_horizontal_extent(yaw):
    scene = gg.Scene.create([0.4, 0.1, 0.10], box_cov(0.10, 0.04, 0.20, yaw))
    g = gg.plan(scene, beta_range=(-math.pi, math.pi))
    minor = ref.rot_z(yaw) @ np.array([0.0, 1.0, 0.0])  # the 4 cm side
    assert float(g.alpha) == 0.0  # a side grasp: a top grasp needs the palm above 20 cm
    assert abs(closing_axis(g) @ minor) > math.cos(math.radians(25))
    assert bool(g.feasible)


def test_small_low_object_gets_a_top_grasp():
    scene = gg.Scene.create([0.4, 0.0, 0.025], box_cov(0.06, 0.05, 0.05))
    g = gg.plan(scene)
    assert float(g.alpha) == pytest.approx(math.pi / 2)
    assert bool(g.feasible)
    assert np.asarray(g.finger_points)[:, 2].min() >= 0.02 - 1e-6  # above table + clearance
    # the same object standing taller is grasped from the side
    assert float(gg.plan(gg.Scene.create([0.4, 0.0, 0.1], box_cov(0.06, 0.05, 0.2))).alpha) == 0.0


def test_obstacle_where_the_fingers_were_moves_the_grasp():
    t, cov = [0.4, 0.0, 0.10], box_cov(0.05, 0.05, 0.20)
    g0 = gg.plan(gg.Scene.create(t, cov))
    sigma = 0.015
    for finger_tip in (7, 8):  # the thumb tip, then one finger tip
        blocker = np.asarray(g0.finger_points)[finger_tip]
        scene = gg.Scene.create(t, cov, [blocker], [np.eye(3) * sigma**2])
        g1 = gg.plan(scene)
        # the old pose is now expensive, the new one keeps every hand point 3 sigma away
        old = float(gg.grasp_cost(scene, g0.alpha, g0.beta, g0.delta))
        assert float(g1.cost) < 0.5 * old
        d_new = np.linalg.norm(np.asarray(g1.finger_points) - blocker, axis=1).min()
        assert d_new > 3 * sigma


def test_far_obstacle_changes_nothing():
    t, cov = [0.4, 0.0, 0.10], box_cov(0.06, 0.05, 0.20)
    g0 = gg.plan(gg.Scene.create(t, cov))
    g1 = gg.plan(gg.Scene.create(t, cov, [[1.6, 0.9, 0.1]], [box_cov(0.1, 0.1, 0.2)]))
    for a, b in zip(jax.tree.leaves(g0), jax.tree.leaves(g1), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def rotate_scene(scene, theta):
    Rz = ref.rot_z(theta)
    m = np.asarray(scene.obstacle_mask)
    return gg.Scene.create(
        Rz @ np.asarray(scene.target.mean, np.float64),
        Rz @ np.asarray(scene.target.cov, np.float64) @ Rz.T,
        np.asarray(scene.obstacles.mean, np.float64)[m] @ Rz.T,
        Rz @ np.asarray(scene.obstacles.cov, np.float64)[m] @ Rz.T,
        float(scene.table_z),
    )


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("seed", [1, 2])
def test_rotating_the_scene_shifts_the_best_beta(seed):
    opts = dict(beta_range=(-math.pi, math.pi))
    scene = cluttered(seed)
    n_beta = make_grid(20_000, False).n_beta
    g0 = gg.plan(scene, **opts)
    for theta in (7 * 2 * math.pi / n_beta, 1.234):
        g1 = gg.plan(rotate_scene(scene, theta), **opts)
        assert float(g1.cost) == pytest.approx(float(g0.cost), rel=2e-3)
        assert float(g1.alpha) == float(g0.alpha)
        assert angle_diff(float(g1.beta), float(g0.beta) + theta) < 0.03
        assert float(g1.delta) == pytest.approx(float(g0.delta), abs=3e-3)


def test_translating_the_scene_changes_only_the_position():
    scene = cluttered(3)
    shift = np.array([0.31, -0.57, 0.42])
    m = np.asarray(scene.obstacle_mask)
    moved = gg.Scene.create(
        np.asarray(scene.target.mean) + shift,
        np.asarray(scene.target.cov),
        np.asarray(scene.obstacles.mean)[m] + shift,
        np.asarray(scene.obstacles.cov)[m],
        float(scene.table_z) + shift[2],
    )
    g0, g1 = gg.plan(scene), gg.plan(moved)
    assert float(g1.alpha) == float(g0.alpha)
    assert float(g1.beta) == pytest.approx(float(g0.beta), abs=1e-3)
    assert float(g1.delta) == pytest.approx(float(g0.delta), abs=1e-3)
    assert float(g1.cost) == pytest.approx(float(g0.cost), rel=1e-4)
    np.testing.assert_allclose(np.asarray(g1.position), np.asarray(g0.position) + shift, atol=2e-4)
    np.testing.assert_allclose(np.asarray(g1.rotation), np.asarray(g0.rotation), atol=1e-3)


def test_plan_batch_equals_a_loop_of_plan():
    scenes = [cluttered(s, n_obs=n) for s, n in [(4, 0), (5, 3), (6, 9)]]  # 9 > 16? no: pads to 16
    batched = gg.plan_batch(gg.Scene.stack(scenes))
    for i, s in enumerate(scenes):
        single = gg.plan(s)
        # the same candidate; the batched program's float32 rounding differs from the single
        # one's, and 25 Adam steps carry that to a few 1e-4 of beta (seen: 2.7e-4 rad) and, on
        # a small target's steep delta charge, 0.16% of the cost
        for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(batched), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=2e-3, atol=1e-3)


def test_no_recompile_when_only_numbers_change():
    gg.plan(cluttered(7, n_obs=2))
    before = trace_count()
    gg.plan(cluttered(8, n_obs=5))  # other numbers, other obstacle count, same slots
    gg.plan(cluttered(9, n_obs=0), delta_charge=40.0, delta_range=(0.03, 0.2), table_clearance=0.01)
    assert trace_count() == before


def test_grasp_cost_equals_plan_cost_and_broadcasts():
    scene = cluttered(10)
    g = gg.plan(scene)
    np.testing.assert_allclose(
        float(gg.grasp_cost(scene, g.alpha, g.beta, g.delta)), float(g.cost), rtol=1e-6
    )
    betas = np.linspace(-1, 1, 5)
    deltas = np.linspace(0.05, 0.2, 4)
    grid = np.asarray(gg.grasp_cost(scene, 0.0, betas[:, None], deltas[None, :]))
    assert grid.shape == (5, 4)
    assert float(grid[2, 1]) == pytest.approx(
        float(gg.grasp_cost(scene, 0.0, betas[2], deltas[1])), rel=1e-6
    )


def test_refinement_never_returns_a_worse_grasp():
    for seed in range(11, 15):
        scene = cluttered(seed)
        params = SearchParams.create()
        grid = make_grid(20_000, False)
        costs, _ = sweep(scene, HAND, params, grid)
        best_seed = float(jnp.min(costs))
        g = gg.plan(scene)
        assert float(g.cost) <= best_seed * (1 + 1e-5)
        g0 = gg.plan(scene, refine_steps=0)
        assert float(g0.cost) == pytest.approx(best_seed, rel=1e-4)


def test_inclined_target_sweeps_alpha_continuously():
    c, s = math.cos(0.8), math.sin(0.8)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    cov = R @ np.diag([0.02, 0.025, 0.1]) ** 2 @ R.T
    scene = gg.Scene.create([0.4, 0.0, 0.09], cov)
    auto, paper = gg.plan(scene), gg.plan(scene, alpha_mode="paper")
    assert float(auto.cost) <= float(paper.cost)
    assert 0.0 < float(auto.alpha) < math.pi / 2  # an intermediate approach wins for this pose
    upright = gg.Scene.create([0.4, 0.0, 0.09], np.diag([0.02, 0.025, 0.1]) ** 2)
    cont = gg.plan(upright, alpha_mode="continuous")
    assert float(cont.alpha) in (0.0, pytest.approx(math.pi / 2))  # intermediate alphas masked


def test_infeasible_scene_is_reported_not_nan():
    # the object lies below the table top: every candidate breaks the table rule
    g = gg.plan(gg.Scene.create([0, 0, -0.3], np.eye(3) * 1e-3, table_z=0.0))
    assert not bool(g.feasible) and math.isinf(float(g.cost))
    assert np.all(np.isfinite(np.asarray(g.position)))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(target_mean=[0, 0, math.nan]), "target_mean contains NaN"),
        (dict(target_mean=[0, 0]), r"target_mean must have shape"),
        (
            dict(target_cov=np.diag([1.0, -1.0, 1.0])),
            "target_cov must be symmetric positive definite",
        ),
        (
            dict(obstacle_means=[[0, 0, 0]], obstacle_covs=np.eye(3)),
            r"obstacle_covs must have shape \(1, 3, 3\)",
        ),
        (
            dict(obstacle_means=[[0, 0]], obstacle_covs=[np.eye(3)]),
            r"obstacle_means must have shape \(n, 3\)",
        ),
        (
            dict(obstacle_means=[[0, 0, 0]], obstacle_covs=[np.ones((3, 3)) * -1]),
            "obstacle_covs must be symmetric",
        ),
        (dict(table_z=math.inf), "table_z contains NaN or inf"),
    ],
)
def test_bad_scene_input_names_the_field(kwargs, match):
    args = dict(target_mean=[0, 0, 0.1], target_cov=np.eye(3) * 1e-3) | kwargs
    with pytest.raises(ValueError, match=match):
        gg.Scene.create(**args)


def test_bad_plan_options():
    scene = cluttered(0)
    with pytest.raises(ValueError, match="delta_range"):
        gg.plan(scene, delta_range=(0.2, 0.1))
    with pytest.raises(ValueError, match="beta_range"):
        gg.plan(scene, beta_range=(1.0, 1.0))
    with pytest.raises(ValueError, match="alpha_mode"):
        gg.plan(scene, alpha_mode="sideways")
    with pytest.raises(ValueError, match="num_candidates"):
        gg.plan(scene, num_candidates=0)
    with pytest.raises(ValueError, match="use plan_batch"):
        gg.plan(gg.Scene.stack([scene, scene]))
    with pytest.raises(TypeError, match="gaussgrasp.Scene"):
        gg.plan({"target": 1})
    with pytest.raises(ValueError, match="delta contains NaN"):
        gg.grasp_cost(scene, 0.0, 0.0, math.nan)


def test_add_obstacle_reuses_slots():
    scene = cluttered(0, n_obs=2)
    more = scene.add_obstacle([0.1, 0.1, 0.1], np.eye(3) * 1e-3)
    assert int(more.num_obstacles) == 3
    assert more.obstacle_mask.shape == scene.obstacle_mask.shape


def test_seeds_are_other_ways_to_grasp_and_the_first_is_the_plan():
    """plan_seeds (sim's fallbacks when the best grasp is out of the arm's reach): the grid's best
    candidate is among them and the first seed is gg.plan's grasp, and the others come from both
    alphas and from every beta sector (not the best's neighbours, as the grid's top 8 were),
    each its sector's grid minimum (brute force over the sweep)."""
    from gaussgrasp.plan import _seed_indices, plan_seeds

    scene = gg.Scene.create([0.4, 0.0, 0.06], box_cov(0.065, 0.065, 0.12))
    params = SearchParams.create()
    grid = make_grid(4096, continuous=False)  # as sim's executor
    costs = np.asarray(sweep(scene, HAND, params, grid)[0])
    ia, ib, id_ = (np.asarray(v) for v in _seed_indices(jnp.asarray(costs), grid))
    assert np.all(np.isfinite(costs[ia, ib, id_]))  # both alphas are feasible here
    assert (ia[0], ib[0], id_[0]) == np.unravel_index(np.argmin(costs), costs.shape)
    sectors = grid.num_seeds // grid.n_alpha
    seen = set()
    for a, b, d in zip(ia, ib, id_, strict=True):
        k = b * sectors // grid.n_beta
        in_sector = (np.arange(grid.n_beta) * sectors // grid.n_beta) == k
        assert costs[a, b, d] == costs[a][in_sector].min()  # its group's minimum
        seen.add((int(a), int(k)))
    assert len(seen) == grid.num_seeds  # one per alpha and beta sector
    seeds = jax.jit(plan_seeds, static_argnums=3)(scene, HAND, params, grid)  # eager: 20 s more
    best = gg.plan(scene, num_candidates=4096)
    assert np.all(np.diff(np.asarray(seeds.cost)) >= 0)
    np.testing.assert_allclose(float(seeds.cost[0]), float(best.cost), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(seeds.position[0]), np.asarray(best.position), atol=1e-6)


def test_the_grasp_pose_matrix_maps_the_hand_model_onto_its_points_and_gives_the_opening():
    """``Grasp.pose()`` is the float64 reference's frame at the grasp's (alpha, beta) with the
    palm at ``delta`` behind the target: it carries the hand model's points onto the grasp's
    finger points; ``closing='y'`` turns it so that its y axis is the closing axis; the opening
    is the hand model's tip opening. Batched grasps give a 4x4 per grasp."""
    scene = cluttered(3)
    hand = gg.HandModel.create(
        palm_width=0.08, finger_length=0.1, finger_spread=0.04, tip_opening=0.11
    )
    g = gg.plan(scene, hand=hand)
    T = np.asarray(g.pose(), np.float64)
    R = ref.rotation(float(g.alpha), float(g.beta))
    mu = np.asarray(scene.target.mean, np.float64)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-5)
    np.testing.assert_allclose(T[:3, 3], mu - float(g.delta) * R[:, 2], atol=1e-5)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    pts = np.asarray(hand.points, np.float64)
    world = pts @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(world, np.asarray(g.finger_points), atol=1e-5)
    Ty = np.asarray(g.pose(closing="y"))
    np.testing.assert_allclose(Ty[:3, 1], T[:3, 0], atol=1e-6)  # y closes
    np.testing.assert_allclose(Ty[:3, 2], T[:3, 2], atol=1e-6)  # same approach
    np.testing.assert_allclose(np.linalg.det(Ty[:3, :3]), 1.0, atol=1e-5)
    assert float(g.opening) == pytest.approx(0.11, abs=1e-5)
    batch = gg.plan_batch(gg.Scene.stack([scene, cluttered(4)]))
    assert batch.pose().shape == (2, 4, 4) and batch.opening.shape == (2,)
    with pytest.raises(ValueError, match="closing must be"):
        g.pose(closing="z")


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_a_parallel_jaw_gripper_closes_across_what_fits_between_its_jaws(yaw):
    """``HandModel.parallel_jaw()`` (8 cm opening, 5 cm fingers): the jaws are parallel, 8 cm
    apart from base to tip; on a tall 10 x 5 cm box it closes across the 5 cm side (the 10 cm
    side does not fit), from the side, with each jaw's tip beside the box, not in it."""
    hand = gg.HandModel.parallel_jaw()
    pts = np.asarray(hand.points)
    np.testing.assert_allclose(pts[[8, 9], 0] - pts[7, 0], 0.08, atol=1e-6)  # tips
    np.testing.assert_allclose(pts[[2, 3], 0] - pts[1, 0], 0.08, atol=1e-6)  # bases
    np.testing.assert_allclose(pts[7:, 2], 0.05, atol=1e-6)
    centre = np.array([0.4, 0.1, 0.10])
    scene = gg.Scene.create(centre, box_cov(0.10, 0.05, 0.20, yaw))
    g = gg.plan(scene, hand=hand, beta_range=(-math.pi, math.pi))
    minor = ref.rot_z(yaw) @ np.array([0.0, 1.0, 0.0])
    assert float(g.alpha) == 0.0 and bool(g.feasible)
    assert abs(closing_axis(g) @ minor) > math.cos(math.radians(20))
    tips = np.asarray(g.finger_points)[7:] - centre
    across = np.abs(tips @ minor)
    assert np.all(across > 0.025) and np.all(across < 0.045)  # beside the 2.5 cm half width
    assert float(g.opening) == pytest.approx(0.08, abs=1e-5)
