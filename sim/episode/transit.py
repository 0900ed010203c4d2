"""The way to the pre-grasp pose: the repellers the vector field uses, and the floor that keeps
the hand over the perceived obstacles near its way (:attr:`TransitParams.clearance`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

import gaussgrasp as gg

__all__ = ["CORRIDOR", "footprint", "repellers", "transit_floor", "hand_floor"]

CORRIDOR = 0.06
"""Metres: an obstacle's footprint this close to the transit's horizontal line is on its way."""


def footprint(g: gg.Gaussian) -> tuple[Array, Array]:
    """``(radius, top)`` of Gaussians (any leading axes): the radius of the 2-sigma footprint (a
    circle of the horizontal standard deviations' mean) and the height of the 2-sigma top."""
    c = g.cov
    r = 2.0 * jnp.sqrt(jnp.maximum(0.5 * (c[..., 0, 0] + c[..., 1, 1]), 0.0))
    return r, g.mean[..., 2] + 2.0 * jnp.sqrt(jnp.maximum(c[..., 2, 2], 0.0))


def repellers(sc: gg.Scene) -> tuple[Array, Array]:
    """Centres and precisions of the repellers: the obstacles and, in transit, the target."""
    centres = jnp.concatenate([sc.obstacles.mean, sc.target.mean[None]])
    prec = jnp.linalg.inv(
        jnp.concatenate([sc.obstacles.cov, sc.target.cov[None]]) + 1e-8 * jnp.eye(3)
    )
    return centres, prec


def transit_floor(pos, goal, scene: gg.Scene, clearance) -> Array:
    """The height the hand's lowest point keeps in transit: ``clearance`` above the 2-sigma top
    of the highest perceived obstacle whose 2-sigma footprint comes within :data:`CORRIDOR` of
    the horizontal line from ``pos`` to ``goal``; -inf if none does."""
    ob = scene.obstacles
    r, top = footprint(ob)
    a, b = pos[:2], goal[:2]
    ab = b - a
    t = jnp.clip((ob.mean[:, :2] - a[None]) @ ab / jnp.maximum(ab @ ab, 1e-9), 0.0, 1.0)
    off = ob.mean[:, :2] - (a[None] + t[:, None] * ab[None])
    near = scene.obstacle_mask & (jnp.sqrt(jnp.sum(off**2, axis=-1)) < r + CORRIDOR)
    return jnp.max(jnp.where(near, top + clearance, -jnp.inf))


def hand_floor(pos, points, goal, scene: gg.Scene, clearance) -> Array:
    """:func:`transit_floor` of the palm's way (``pos`` to ``goal``) and of each of ``points``
    (the finger sites: they lead the palm by up to 12 cm, off its line) to where it would be with
    the palm at the goal, the hand not turning; the highest."""
    way = jnp.concatenate([pos[None], points])
    floors = jax.vmap(lambda a: transit_floor(a, a + goal - pos, scene, clearance))
    return jnp.max(floors(way))
