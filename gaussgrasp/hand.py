"""The hand frame and hand points of ONE grasp candidate (Eq. 3).

A candidate is ``(alpha, beta, delta)``:

- ``alpha`` in [0, pi/2], the approach steepness: 0 approaches horizontally, pi/2 from above;
- ``beta``, the rotation of the hand about the vertical world axis;
- ``delta`` >= 0, metres: the palm centre sits ``delta`` behind the target's mean along the
  approach axis, ``p_world_palm = mu_target - delta * z_hand``.

**Choice (Eq. 3).** As printed, Eq. 3's frame at alpha = 0 is not a rotation (its x axis
``(cos b, sin b, 0)`` is not orthogonal to its approach ``(sin b, cos b, 0)``). We keep Eq. 3's
closing axis ``x_hand = (cos b, sin b, 0)`` for every alpha, so the hand always closes
horizontally, as it must for an upright object, and tilt the approach about that axis:

    x_hand = (cos b, sin b, 0)                          closing axis (thumb -> fingers)
    z_hand = cos a (-sin b, cos b, 0) + sin a (0, 0, -1) approach (palm -> fingertips)
    y_hand = z_hand x x_hand = (sin a sin b, -sin a cos b, -cos a)

This is a proper rotation for every (a, b) and equals Eq. 3 at alpha = pi/2 (top grasp: approach
straight down, closing along ``(cos b, sin b, 0)``). At alpha = 0 the hand approaches along
``(-sin b, cos b, 0)``: with beta in [-pi/2, pi/2) that covers the approaches with a positive
world y component, i.e. a robot standing on the -y side of the table. Rotating the world about
the vertical axis by theta maps the hand at beta to the hand at beta + theta.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .types import HandModel

__all__ = ["hand_rotation", "hand_position", "hand_points"]


def hand_rotation(alpha: Float[Array, ""], beta: Float[Array, ""]) -> Float[Array, "3 3"]:
    """``R_world_hand`` for one candidate; columns are the hand's x, y, z axes in the world."""
    ca, sa, cb, sb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)
    zero = jnp.zeros_like(ca)
    x = jnp.stack([cb, sb, zero])
    y = jnp.stack([sa * sb, -sa * cb, -ca])
    z = jnp.stack([-ca * sb, ca * cb, -sa])
    return jnp.stack([x, y, z], axis=-1)


def hand_position(
    alpha: Float[Array, ""],
    beta: Float[Array, ""],
    delta: Float[Array, ""],
    p_world_target: Float[Array, "3"],
) -> Float[Array, "3"]:
    """``p_world_palm``: the palm centre, ``delta`` behind the target's mean along the approach."""
    return p_world_target - delta * hand_rotation(alpha, beta)[:, 2]


def hand_points(
    alpha: Float[Array, ""],
    beta: Float[Array, ""],
    delta: Float[Array, ""],
    p_world_target: Float[Array, "3"],
    hand: HandModel,
) -> Float[Array, "point 3"]:
    """Eq. 3: the 10 hand points P0..P9 of one candidate, metres, world frame."""
    R_world_hand = hand_rotation(alpha, beta)
    p_world_palm = p_world_target - delta * R_world_hand[:, 2]
    # R @ p for each point as multiply-and-sum (exact float32 on GPUs, where a dot may use TF32)
    return p_world_palm[None] + jnp.sum(R_world_hand[None] * hand.points[:, None, :], axis=-1)
