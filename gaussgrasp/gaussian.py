"""Math on one Gaussian (Eq. 1-2): log-density and density through a Cholesky factor.

The Mahalanobis term ``(x - mu)^T Sigma^-1 (x - mu)`` is ``|L^-1 (x - mu)|^2`` with ``L`` the
lower Cholesky factor of ``Sigma``, found by a triangular solve; ``Sigma`` is never inverted.
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float

from .types import Gaussian

__all__ = ["log_density", "density", "log_normalizer", "whitening"]

_LOG_2PI = 1.8378770664093453


def log_normalizer(g: Gaussian) -> Float[Array, ""]:
    """``log((2 pi)^(3/2) |Sigma|^(1/2))`` for one Gaussian."""
    chol = jnp.linalg.cholesky(g.cov)
    return jnp.asarray(1.5 * _LOG_2PI, g.cov.dtype) + jnp.sum(jnp.log(jnp.diagonal(chol)))


def log_density(p_world: Float[Array, "3"], g: Gaussian) -> Float[Array, ""]:
    """Eq. 1 in log form: ``log N(p; mu, Sigma)`` for one point and one Gaussian."""
    chol = jnp.linalg.cholesky(g.cov)
    u = jsl.solve_triangular(chol, p_world - g.mean, lower=True)
    return -0.5 * jnp.dot(u, u) - log_normalizer(g)


def density(p_world: Float[Array, "3"], g: Gaussian) -> Float[Array, ""]:
    """Eq. 1-2: the Gaussian density ``N(p; mu, Sigma)`` at one point, 1/m^3."""
    return jnp.exp(log_density(p_world, g))


def whitening(g: Gaussian) -> Float[Array, "3 3"]:
    """``W = L^-1`` (lower triangular) so that the Mahalanobis distance is ``|W (x - mu)|``.

    Found by a triangular solve against the identity; used by the sweep, which applies the same
    ``W`` to thousands of points.
    """
    chol = jnp.linalg.cholesky(g.cov)
    return jsl.solve_triangular(chol, jnp.eye(3, dtype=g.cov.dtype), lower=True)
