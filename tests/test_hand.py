import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gaussgrasp as gg
from gaussgrasp.hand import hand_points, hand_rotation

from . import reference as ref

ANGLES = [
    (a, b) for a in (0.0, 0.3, math.pi / 4, 1.2, math.pi / 2) for b in (-1.5, -0.4, 0.0, 0.9, 3.0)
]


@pytest.mark.parametrize("alpha, beta", ANGLES)
def test_rotation_is_proper_and_matches_reference(alpha, beta):
    R = np.asarray(hand_rotation(jnp.float32(alpha), jnp.float32(beta)), np.float64)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(R, ref.rotation(alpha, beta), atol=1e-6)


@pytest.mark.parametrize("beta", [-1.2, 0.0, 0.7])
def test_top_grasp_agrees_with_eq3(beta):
    R = np.asarray(hand_rotation(jnp.float32(math.pi / 2), jnp.float32(beta)))
    np.testing.assert_allclose(
        R[:, 0], [math.cos(beta), math.sin(beta), 0.0], atol=1e-6
    )  # Eq. 3 x axis
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-6)  # approach straight down


def test_side_grasp_is_horizontal_and_closing_axis_always_horizontal():
    for alpha, beta in ANGLES:
        R = np.asarray(hand_rotation(jnp.float32(alpha), jnp.float32(beta)))
        assert abs(R[2, 0]) < 1e-6
        if alpha == 0.0:
            assert abs(R[2, 2]) < 1e-6


def test_rotation_about_vertical_shifts_beta():
    theta = 0.83
    for alpha, beta in ANGLES:
        lhs = ref.rot_z(theta) @ np.asarray(
            hand_rotation(jnp.float32(alpha), jnp.float32(beta)), np.float64
        )
        rhs = np.asarray(hand_rotation(jnp.float32(alpha), jnp.float32(beta + theta)))
        np.testing.assert_allclose(lhs, rhs, atol=2e-6)


def test_hand_points_match_reference_and_default_dimensions():
    hand = gg.HandModel.default()
    pts = np.asarray(hand.points, np.float64)
    assert pts.shape == (10, 3)
    np.testing.assert_allclose(pts[0], 0.0)
    np.testing.assert_allclose(pts[7:, 2], float(hand.finger_length))
    np.testing.assert_allclose(pts[2, 0] - pts[1, 0], float(hand.palm_width), rtol=1e-6)
    assert pts[8, 0] - pts[7, 0] == pytest.approx(0.13, rel=1e-6)  # tip opening
    mu = np.array([0.3, -0.2, 0.15])
    for alpha, beta in ANGLES:
        ours = hand_points(
            jnp.float32(alpha),
            jnp.float32(beta),
            jnp.float32(0.12),
            jnp.asarray(mu, jnp.float32),
            hand,
        )
        np.testing.assert_allclose(
            np.asarray(ours), np.array(ref.hand_points(alpha, beta, 0.12, mu, pts)), atol=1e-6
        )


def test_hand_rotation_vmaps():
    a = jnp.linspace(0.0, 1.5, 7, dtype=jnp.float32)
    b = jnp.linspace(-1.0, 1.0, 7, dtype=jnp.float32)
    batched = jax.vmap(hand_rotation)(a, b)
    loop = jnp.stack([hand_rotation(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(np.asarray(batched), np.asarray(loop), atol=1e-7)


@pytest.mark.parametrize("key", ["palm_width", "finger_length", "finger_spread", "tip_opening"])
def test_bad_hand_dimensions(key):
    dims = dict(palm_width=0.08, finger_length=0.1, finger_spread=0.04, tip_opening=0.11)
    dims[key] = -1.0
    with pytest.raises(ValueError, match=f"hand {key}"):
        gg.HandModel.create(**dims)
