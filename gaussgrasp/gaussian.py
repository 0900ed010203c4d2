"""Math on one Gaussian (Eq. 1-2): log-density and density through a Cholesky factor.

The Mahalanobis term ``(x - mu)^T Sigma^-1 (x - mu)`` is ``|L^-1 (x - mu)|^2`` with ``L`` the
lower Cholesky factor of ``Sigma``, applied by forward substitution; ``Sigma`` is never inverted.
The 3x3 factor is written out in closed form (elementwise arithmetic), so that on a GPU it fuses
with the rest of the cost instead of calling a batched LAPACK/cuSOLVER kernel for every point.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .types import Gaussian

__all__ = ["cholesky3", "solve_lower3", "whitening", "log_normalizer", "log_density", "density"]

_LOG_2PI = 1.8378770664093453
_TINY = 1e-20
"""Lower bound under the square roots of the factorization, so that a covariance that bypassed
:meth:`Gaussian.create`'s floor gives huge densities rather than NaN."""


def cholesky3(cov: Float[Array, "*batch 3 3"]) -> Float[Array, "*batch 3 3"]:
    """Lower Cholesky factor ``L`` (``L L^T = cov``) of symmetric positive definite 3x3 matrices."""
    c = cov
    l00 = jnp.sqrt(jnp.maximum(c[..., 0, 0], _TINY))
    l10 = c[..., 1, 0] / l00
    l20 = c[..., 2, 0] / l00
    l11 = jnp.sqrt(jnp.maximum(c[..., 1, 1] - l10 * l10, _TINY))
    l21 = (c[..., 2, 1] - l20 * l10) / l11
    l22 = jnp.sqrt(jnp.maximum(c[..., 2, 2] - l20 * l20 - l21 * l21, _TINY))
    zero = jnp.zeros_like(l00)
    return jnp.stack(
        [
            jnp.stack([l00, zero, zero], -1),
            jnp.stack([l10, l11, zero], -1),
            jnp.stack([l20, l21, l22], -1),
        ],
        -2,
    )


def solve_lower3(
    L: Float[Array, "*batch 3 3"], d: Float[Array, "*batch 3"]
) -> Float[Array, "*batch 3"]:
    """``L^-1 d`` by forward substitution, for lower triangular 3x3 ``L``."""
    u0 = d[..., 0] / L[..., 0, 0]
    u1 = (d[..., 1] - L[..., 1, 0] * u0) / L[..., 1, 1]
    u2 = (d[..., 2] - L[..., 2, 0] * u0 - L[..., 2, 1] * u1) / L[..., 2, 2]
    return jnp.stack([u0, u1, u2], -1)


def whitening(g: Gaussian) -> Float[Array, "*batch 3 3"]:
    """``W = L^-1`` (lower triangular), so that the Mahalanobis distance is ``|W (x - mu)|``.

    Found by forward substitution of the identity's columns; used by the sweep, which applies the
    same ``W`` to thousands of points.
    """
    L = cholesky3(g.cov)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=L.dtype), L.shape)
    cols = [solve_lower3(L, eye[..., :, k]) for k in range(3)]
    return jnp.stack(cols, -1)


def log_normalizer(g: Gaussian) -> Float[Array, "*batch"]:
    """``log((2 pi)^(3/2) |Sigma|^(1/2))``."""
    L = cholesky3(g.cov)
    return 1.5 * _LOG_2PI + jnp.sum(jnp.log(jnp.diagonal(L, axis1=-2, axis2=-1)), axis=-1)


def log_density(p_world: Float[Array, "3"], g: Gaussian) -> Float[Array, ""]:
    """Eq. 1 in log form: ``log N(p; mu, Sigma)`` for one point and one Gaussian."""
    L = cholesky3(g.cov)
    u = solve_lower3(L, p_world - g.mean)
    return -0.5 * jnp.dot(u, u) - (1.5 * _LOG_2PI + jnp.sum(jnp.log(jnp.diagonal(L))))


def density(p_world: Float[Array, "3"], g: Gaussian) -> Float[Array, ""]:
    """Eq. 1-2: the Gaussian density ``N(p; mu, Sigma)`` at one point, 1/m^3."""
    return jnp.exp(log_density(p_world, g))
