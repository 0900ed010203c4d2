import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import gaussgrasp as gg
from gaussgrasp import gaussian

from .reference import random_cov


@pytest.mark.parametrize("seed", range(5))
def test_density_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    mean = rng.uniform(-0.5, 0.5, 3)
    cov = random_cov(rng)
    g = gg.Gaussian.create(mean, cov)
    pts = mean + rng.normal(scale=0.08, size=(20, 3))
    ours = jax.vmap(gaussian.density, in_axes=(0, None))(jnp.asarray(pts, jnp.float32), g)
    ref = multivariate_normal(mean, cov).pdf(pts)
    np.testing.assert_allclose(np.asarray(ours), ref, rtol=2e-4, atol=1e-6 * ref.max())
    ours_log = jax.vmap(gaussian.log_density, in_axes=(0, None))(jnp.asarray(pts, jnp.float32), g)
    np.testing.assert_allclose(
        np.asarray(ours_log), multivariate_normal(mean, cov).logpdf(pts), atol=2e-3
    )


def test_whitening_gives_mahalanobis():
    rng = np.random.default_rng(0)
    cov = random_cov(rng)
    g = gg.Gaussian.create(np.zeros(3), cov)
    W = np.asarray(gaussian.whitening(g), np.float64)
    assert np.allclose(np.triu(W, 1), 0.0)
    d = rng.normal(size=3) * 0.05
    np.testing.assert_allclose(np.sum((W @ d) ** 2), d @ np.linalg.solve(cov, d), rtol=1e-4)


def test_flat_covariance_is_floored_to_min_std():
    # a thin box seen edge-on: zero variance along z
    g = gg.Gaussian.create([0, 0, 0], np.diag([0.01, 0.002, 0.0]))
    eig = np.linalg.eigvalsh(np.asarray(g.cov, np.float64))
    np.testing.assert_allclose(eig.min(), gg.MIN_STD**2, rtol=1e-4)
    np.testing.assert_allclose(sorted(eig)[1:], [0.002, 0.01], rtol=1e-5)
    assert np.isfinite(float(gaussian.density(jnp.zeros(3), g)))


@pytest.mark.parametrize(
    "mean, cov, match",
    [
        ([0, 0, np.nan], np.eye(3), "gaussian_mean contains NaN"),
        ([0, 0, 0], np.full((3, 3), np.inf), "gaussian_cov contains NaN or inf"),
        ([0, 0], np.eye(3), r"gaussian_cov must have shape \(2, 2\)|gaussian_mean must have shape"),
        ([0, 0, 0], np.eye(2), r"gaussian_cov must have shape \(3, 3\)"),
        ([0, 0, 0], [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], "not symmetric"),
        ([0, 0, 0], -np.eye(3), "symmetric positive definite; got eigenvalues"),
        ([0, 0, 0], "abc", "must be an array of numbers"),
    ],
)
def test_bad_gaussian_input_names_the_field(mean, cov, match):
    with pytest.raises(ValueError, match=match):
        gg.Gaussian.create(mean, cov)


def test_closed_form_cholesky_matches_lapack():
    rng = np.random.default_rng(3)
    covs = np.stack([random_cov(rng, 0.005, 0.2) for _ in range(50)])
    L = np.asarray(gaussian.cholesky3(jnp.asarray(covs, jnp.float32)), np.float64)
    np.testing.assert_allclose(L, np.linalg.cholesky(covs), rtol=2e-4, atol=1e-7)
    d = rng.normal(size=(50, 3))
    u = np.asarray(gaussian.solve_lower3(jnp.asarray(L, jnp.float32), jnp.asarray(d, jnp.float32)))
    np.testing.assert_allclose(u, np.linalg.solve(L, d[..., None])[..., 0], rtol=1e-4, atol=1e-4)
