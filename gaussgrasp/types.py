"""The planner's data: Gaussian, HandModel, Scene, Grasp (frozen pytree dataclasses).

Dimension names used in shape annotations across the package:

- ``batch``: any leading batch axes (scenes, candidates, worlds);
- ``obstacle``: the padded obstacle slots of a :class:`Scene` (see ``Scene.obstacle_mask``);
- ``point``: the hand points P0..P9 of :class:`HandModel` (10 of them);
- ``3``: a Cartesian axis x, y, z.

Frames: ``world`` is the table frame, z up, metres; the table top is the plane ``z = table_z``.
``hand`` is the hand frame of :mod:`gaussgrasp.hand`: origin at the palm centre, +z the approach
direction (palm towards fingertips), +x the closing direction (thumb towards the two fingers),
+y the spread of the two opposed fingers.

Every number a user might tune is an array leaf, so changing it never recompiles; only fields
that change shapes or Python control flow are static.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

__all__ = [
    "Gaussian",
    "HandModel",
    "Scene",
    "Grasp",
    "MIN_STD",
    "MAX_COORDINATE",
    "MAX_VARIANCE",
    "MAX_OBSTACLES",
    "pytree_dataclass",
    "static",
]

MIN_STD = 0.005
"""Smallest standard deviation along any axis of a Gaussian, metres (5 mm).

Covariances whose eigenvalues are smaller (a thin box seen edge-on, points on a plane) are floored
to ``MIN_STD**2`` along those axes by :meth:`Gaussian.create`, so that densities, Cholesky factors
and gradients stay finite."""


MAX_COORDINATE = 1e4
"""Largest |coordinate| of a mean or a table height that :meth:`Scene.create` accepts, metres
(10 km: anything farther is a unit or sensor error). The values are stored in float32, whose
squares overflow from about 1.8e19: a bound this far inside keeps every density finite."""
MAX_VARIANCE = 1e6
"""Largest covariance entry :meth:`Gaussian.create` accepts, square metres (a 1 km std)."""
MAX_OBSTACLES = 4096
"""Most obstacle slots :meth:`Scene.create` pads to (``max_obstacles``)."""
MAX_HAND_SIZE = 10.0
"""Largest dimension :meth:`HandModel.create` accepts, metres."""


def static(**kwargs: Any) -> Any:
    """A dataclass field that is static (part of the tree structure, not a leaf)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type) -> type:
    """Frozen dataclass registered as a pytree; fields made with :func:`static` are metadata."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def check_number(name: str, val: Any) -> float:
    """``val`` as a float; a ``TypeError`` naming ``name`` unless it is a real number (a bool,
    a string, an array of several numbers or None is not)."""
    if isinstance(val, (bool, np.bool_, str, bytes)) or val is None or np.ndim(val) != 0:
        raise TypeError(f"{name} must be a number; got {val!r}")
    try:
        out = float(val)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name} must be a number; got {val!r}") from e
    if isinstance(val, complex) or np.iscomplexobj(val):
        raise TypeError(f"{name} must be a real number; got {val!r}")
    return out


def check_non_negative(limit: float = math.inf, **values: Any) -> None:
    """Raise a ValueError naming the first of ``values`` that is not a finite number in
    ``[0, limit]`` (the check of every parameter set's ``create``; a ``TypeError`` for a value
    that is not a number)."""
    for key, val in values.items():
        if not isinstance(val, numbers.Real):
            val = check_number(key, val)
        if not (math.isfinite(val) and val >= 0):
            raise ValueError(f"{key} must be a finite number >= 0; got {val!r}")
        if val > limit:
            raise ValueError(f"{key} must be at most {limit:g}; got {val!r}")


def check_count(name: str, val: Any, lo: int, hi: int) -> int:
    """``val`` as an int in ``[lo, hi]``: a ``TypeError`` naming ``name`` unless it is an
    integer (not a bool), a ``ValueError`` outside the range."""
    if isinstance(val, (bool, np.bool_)) or not isinstance(val, (numbers.Integral, np.integer)):
        raise TypeError(f"{name} must be an integer; got {val!r}")
    if not lo <= val <= hi:
        raise ValueError(f"{name} must be an integer from {lo} to {hi}; got {val!r}")
    return int(val)


def _as_float_array(
    name: str, value: Any, shape: tuple[int, ...] | None, limit: float = math.inf
) -> np.ndarray:
    """``value`` as float64, checked: numbers (not None, not complex), of ``shape`` if given,
    finite and at most ``limit`` in magnitude."""
    if value is None:
        raise TypeError(f"{name} must be an array of numbers; got None")
    if np.iscomplexobj(value):
        raise TypeError(f"{name} must hold real numbers; got complex values")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be an array of numbers; got {value!r}") from e
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf: {arr.tolist()}")
    if arr.size and float(np.max(np.abs(arr))) > limit:
        raise ValueError(
            f"{name} must lie within +-{limit:g} (metres, or square metres for a covariance); "
            f"got a value of {float(np.max(np.abs(arr))):.3g}"
        )
    return arr


def _check_min_std(min_std: Any) -> float:
    """``min_std`` (metres) as a float in (0, 1]."""
    v = check_number("min_std", min_std)
    if not (math.isfinite(v) and 0 < v <= 1.0):
        raise ValueError(f"min_std must be a positive number of metres, at most 1; got {min_std!r}")
    return v


def _floor_covariance(name: str, cov: np.ndarray, min_std: float) -> np.ndarray:
    """Check that ``cov`` (…, 3, 3) is symmetric positive semidefinite and floor its spectrum."""
    scale = max(float(np.max(np.abs(cov))), min_std**2)
    asym = float(np.max(np.abs(cov - np.swapaxes(cov, -1, -2))))
    if asym > 1e-6 * scale:
        raise ValueError(
            f"{name} must be symmetric positive definite; it is not symmetric "
            f"(largest |cov - cov.T| = {asym:.3g})"
        )
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    eigval, eigvec = np.linalg.eigh(sym)
    if np.any(eigval < -1e-9 * scale):
        raise ValueError(
            f"{name} must be symmetric positive definite; got eigenvalues {eigval.tolist()}"
        )
    eigval = np.maximum(eigval, min_std**2)
    return np.einsum("...ij,...j,...kj->...ik", eigvec, eigval, eigvec)


@pytree_dataclass
class Gaussian:
    """A 3-D Gaussian (an object's point distribution), or a stack of them along leading axes.

    Build one from host data with :meth:`create`, which validates and floors the covariance.
    """

    mean: Float[Array, "*batch 3"]
    """Mean, metres, world frame."""
    cov: Float[Array, "*batch 3 3"]
    """Covariance, square metres, world frame; symmetric positive definite."""

    @staticmethod
    def create(
        mean: Any, cov: Any, *, min_std: float = MIN_STD, name: str = "gaussian"
    ) -> Gaussian:
        """Validate plain numbers (lists, numpy) into a Gaussian; ``mean (*batch, 3)``.

        Raises ``ValueError`` naming ``{name}_mean`` / ``{name}_cov`` for wrong shapes, NaN or
        inf, or a covariance that is not symmetric positive semidefinite. Eigenvalues below
        ``min_std**2`` are raised to it (see :data:`MIN_STD`).
        """
        m = _as_float_array(f"{name}_mean", mean, None, MAX_COORDINATE)
        c = _as_float_array(f"{name}_cov", cov, None, MAX_VARIANCE)
        min_std = _check_min_std(min_std)
        if m.ndim < 1 or m.shape[-1] != 3:
            raise ValueError(f"{name}_mean must have shape (..., 3); got shape {m.shape}")
        if c.shape != m.shape + (3,):
            raise ValueError(f"{name}_cov must have shape {m.shape + (3,)}; got shape {c.shape}")
        c = _floor_covariance(f"{name}_cov", c, min_std)
        return Gaussian(mean=jnp.asarray(m, jnp.float32), cov=jnp.asarray(c, jnp.float32))


@pytree_dataclass
class HandModel:
    """The simplified hand of the paper's Fig. 7: 10 points in the hand frame.

    Points, in the order used everywhere (``point`` axis):

    ====  =====================================================
    P0    palm centre (the hand frame's origin)
    P1    thumb base        P2, P3  finger bases (the two opposed fingers)
    P4    thumb middle      P5, P6  finger middles
    P7    thumb tip         P8, P9  finger tips
    ====  =====================================================
    """

    points: Float[Array, "point 3"]
    """The hand points P0..P9, metres, hand frame."""
    finger_length: Float[Array, ""]
    """Distance from the palm plane to the fingertips along the approach axis, metres."""
    palm_width: Float[Array, ""]
    """Distance between the thumb base and the finger bases along the closing axis, metres."""
    charge_scale: Float[Array, ""] = 1.0
    """Multiplies the cost's delta charge (:func:`gaussgrasp.cost.charge_slope`) for this hand.
    A hand with short fingers must bring its palm nearer the object to enclose it, where the
    object's density at the palm is higher, so it needs a steeper charge to come in: 1 for the
    pinch hands of :meth:`create`, ``(0.10 / finger_depth)^2`` for :meth:`parallel_jaw`."""

    @staticmethod
    def default() -> HandModel:
        """A 3-finger pinch hand shaped like the paper's DLR-HIT hand in pre-grasp.

        Dimensions (metres): palm width 0.08 (thumb base to finger bases), finger length 0.10,
        the two opposed fingers 0.04 apart, fingertips opened to 0.13 apart (so objects up to
        about 11 cm across fit between thumb and fingers; with 0.11 the planner backed the hand
        off 8-8.5 cm wide cans and mugs until the fingertips stopped short of them).
        """
        return HandModel.create(
            palm_width=0.08, finger_length=0.10, finger_spread=0.04, tip_opening=0.13
        )

    @staticmethod
    def parallel_jaw(
        opening: float = 0.08, finger_depth: float = 0.05, pad_width: float = 0.02
    ) -> HandModel:
        """A parallel-jaw gripper (defaults: a Franka Hand's 8 cm opening and 5 cm fingers, 2 cm
        pads), in the 10 points of Fig. 7 so that every part reads it as it reads the pinch hand:
        the jaws stand ``opening`` apart from base to tip (the fingers are parallel), the palm
        centre between their bases; one jaw is sampled along its centre line (P1, P4, P7, the
        thumb's points), the other along its pad's two edges ``pad_width`` apart (P2/P3, P5/P6,
        P8/P9, the two fingers' points). The cost charges the Gaussians' density where the jaws
        and the palm would be, as for the hand, and its delta charge is ``charge_scale =
        (0.10 / finger_depth)^2`` times the hand's (4 for 5 cm fingers: with the hand's charge the
        planner held a Franka Hand's fingertips 4 cm short of a 10 x 5 x 20 cm box; with 4x
        they reach its centre line, the pads along its sides). A different gripper: its own
        dimensions here."""
        hand = HandModel.create(
            palm_width=opening,
            finger_length=finger_depth,
            finger_spread=pad_width,
            tip_opening=opening,
        )
        scale = (0.10 / float(finger_depth)) ** 2
        return dataclasses.replace(hand, charge_scale=jnp.asarray(scale, jnp.float32))

    @staticmethod
    def create(
        *, palm_width: float, finger_length: float, finger_spread: float, tip_opening: float
    ) -> HandModel:
        """A pinch hand from its dimensions (metres; see :meth:`default` for their meaning)."""
        for key, val in dict(
            palm_width=palm_width,
            finger_length=finger_length,
            finger_spread=finger_spread,
            tip_opening=tip_opening,
        ).items():
            val = check_number(f"hand {key}", val)
            if not (np.isfinite(val) and 0 < val <= MAX_HAND_SIZE):
                raise ValueError(
                    f"hand {key} must be a positive number of metres, at most "
                    f"{MAX_HAND_SIZE:g}; got {val!r}"
                )
        palm_width, finger_length = float(palm_width), float(finger_length)
        finger_spread, tip_opening = float(finger_spread), float(tip_opening)
        w, L, s, o = palm_width / 2, finger_length, finger_spread / 2, tip_opening / 2
        mid = 0.5 * (w + o)
        pts = np.array(
            [
                [0.0, 0.0, 0.0],  # P0 palm centre
                [-w, 0.0, 0.0],  # P1 thumb base
                [w, s, 0.0],  # P2 finger base
                [w, -s, 0.0],  # P3 finger base
                [-mid, 0.0, L / 2],  # P4 thumb middle
                [mid, s, L / 2],  # P5 finger middle
                [mid, -s, L / 2],  # P6 finger middle
                [-o, 0.0, L],  # P7 thumb tip
                [o, s, L],  # P8 finger tip
                [o, -s, L],  # P9 finger tip
            ]
        )
        return HandModel(
            points=jnp.asarray(pts, jnp.float32),
            finger_length=jnp.asarray(finger_length, jnp.float32),
            palm_width=jnp.asarray(palm_width, jnp.float32),
            charge_scale=jnp.asarray(1.0, jnp.float32),
        )


def _pad_count(n: int, minimum: int) -> int:
    """Obstacle slots for ``n`` obstacles: ``minimum``, or the next power of two above it."""
    size = max(minimum, 1)
    while size < n:
        size *= 2
    return size


@pytree_dataclass
class Scene:
    """What the robot saw: one target Gaussian, padded obstacle Gaussians, the table height.

    Obstacles are padded to a fixed number of slots (``Scene.create``'s ``max_obstacles``) with
    ``obstacle_mask`` telling the real ones, so scenes with different obstacle counts share one
    compiled planner. Scenes stack along a leading axis (:meth:`stack`) for ``plan_batch``.
    """

    target: Gaussian
    """The object to grasp (``mean (*batch, 3)``)."""
    obstacles: Gaussian
    """Obstacle objects, ``mean (*batch, obstacle, 3)``; padded slots hold a unit Gaussian."""
    obstacle_mask: Bool[Array, "*batch obstacle"]
    """True for real obstacles, False for padding."""
    table_z: Float[Array, "*batch"]
    """Height of the table top, metres, world frame."""

    @property
    def num_obstacles(self) -> Array:
        """Number of real obstacles."""
        return jnp.sum(self.obstacle_mask, axis=-1)

    @staticmethod
    def create(
        target_mean: Any,
        target_cov: Any,
        obstacle_means: Any = (),
        obstacle_covs: Any = (),
        table_z: float = 0.0,
        *,
        max_obstacles: int = 16,
        min_std: float = MIN_STD,
    ) -> Scene:
        """A scene from plain numbers (lists or numpy), validated at this boundary.

        Args:
            target_mean: ``(3,)`` metres, world frame.
            target_cov: ``(3, 3)`` square metres, symmetric positive (semi)definite.
            obstacle_means: ``(n, 3)``, or empty for none.
            obstacle_covs: ``(n, 3, 3)``.
            table_z: height of the table top, metres.
            max_obstacles: obstacle slots to pad to (the next power of two if ``n`` is larger).
            min_std: covariance floor, metres (see :data:`MIN_STD`).

        Raises:
            ValueError: naming the field, for wrong shapes, NaN/inf or a covariance that is not
            symmetric positive semidefinite.
        """
        max_obstacles = check_count("max_obstacles", max_obstacles, 1, MAX_OBSTACLES)
        min_std = _check_min_std(min_std)
        target = Gaussian.create(target_mean, target_cov, min_std=min_std, name="target")
        if target.mean.shape != (3,):
            raise ValueError(f"target_mean must have shape (3,); got shape {target.mean.shape}")
        om = _as_float_array("obstacle_means", obstacle_means, None, MAX_COORDINATE)
        oc = _as_float_array("obstacle_covs", obstacle_covs, None, MAX_VARIANCE)
        n = 0 if om.size == 0 else om.shape[0]
        if n == 0:
            if oc.size != 0:
                raise ValueError("obstacle_covs given without obstacle_means")
            om, oc = np.zeros((0, 3)), np.zeros((0, 3, 3))
        if om.ndim != 2 or om.shape[1] != 3:
            raise ValueError(f"obstacle_means must have shape (n, 3); got shape {om.shape}")
        if oc.shape != (n, 3, 3):
            raise ValueError(f"obstacle_covs must have shape ({n}, 3, 3); got shape {oc.shape}")
        if n > MAX_OBSTACLES:
            raise ValueError(f"a scene holds at most {MAX_OBSTACLES} obstacles; got {n}")
        tz = _as_float_array("table_z", table_z, (), MAX_COORDINATE)
        if n:
            oc = _floor_covariance("obstacle_covs", oc, min_std)
        slots = _pad_count(n, max_obstacles)
        means = np.zeros((slots, 3))
        covs = np.broadcast_to(np.eye(3), (slots, 3, 3)).copy()
        means[:n], covs[:n] = om, oc
        mask = np.arange(slots) < n
        return Scene(
            target=target,
            obstacles=Gaussian(jnp.asarray(means, jnp.float32), jnp.asarray(covs, jnp.float32)),
            obstacle_mask=jnp.asarray(mask),
            table_z=jnp.asarray(tz, jnp.float32),
        )

    @staticmethod
    def stack(scenes: Sequence[Scene]) -> Scene:
        """Stack unbatched scenes along a new leading axis, padding obstacles to a common count."""
        if isinstance(scenes, Scene) or not isinstance(scenes, Sequence):
            raise TypeError(
                f"Scene.stack takes a list or tuple of Scenes; got {type(scenes).__name__}"
            )
        if len(scenes) == 0:
            raise ValueError("Scene.stack needs at least one scene")
        for i, s in enumerate(scenes):
            if not isinstance(s, Scene):
                raise TypeError(f"Scene.stack: item {i} is a {type(s).__name__}, not a Scene")
        slots = max(s.obstacle_mask.shape[-1] for s in scenes)
        padded = []
        for s in scenes:
            if s.target.mean.ndim != 1:
                raise ValueError("Scene.stack takes unbatched scenes (target_mean of shape (3,))")
            extra = slots - s.obstacle_mask.shape[-1]
            if extra:
                s = Scene(
                    target=s.target,
                    obstacles=Gaussian(
                        jnp.concatenate([s.obstacles.mean, jnp.zeros((extra, 3))]),
                        jnp.concatenate(
                            [s.obstacles.cov, jnp.broadcast_to(jnp.eye(3), (extra, 3, 3))]
                        ),
                    ),
                    obstacle_mask=jnp.concatenate([s.obstacle_mask, jnp.zeros(extra, bool)]),
                    table_z=s.table_z,
                )
            padded.append(s)
        return jax.tree.map(lambda *xs: jnp.stack(xs), *padded)

    def add_obstacle(self, mean: Any, cov: Any) -> Scene:
        """This scene with one more obstacle (Eq. 13: a felt contact becomes an obstacle).

        Fills the first free slot, so the compiled planner is reused; doubles the slots when full.
        Host-side and unbatched, like :meth:`create`.
        """
        g = Gaussian.create(mean, cov, name="obstacle")
        mask = np.asarray(self.obstacle_mask)
        if mask.ndim != 1:
            raise ValueError("add_obstacle works on an unbatched scene")
        n = int(mask.sum())
        means = np.asarray(self.obstacles.mean)[mask]
        covs = np.asarray(self.obstacles.cov)[mask]
        return Scene.create(
            np.asarray(self.target.mean),
            np.asarray(self.target.cov),
            np.concatenate([means, np.asarray(g.mean)[None]]).reshape(n + 1, 3),
            np.concatenate([covs, np.asarray(g.cov)[None]]).reshape(n + 1, 3, 3),
            float(self.table_z),
            max_obstacles=mask.shape[0],
        )


@pytree_dataclass
class Grasp:
    """A hand pose chosen by the planner, with its cost; batched along leading axes by
    ``plan_batch``."""

    alpha: Float[Array, "*batch"]
    """Approach steepness, radians: 0 approaches horizontally (side grasp), pi/2 from above."""
    beta: Float[Array, "*batch"]
    """Rotation of the hand about the vertical axis, radians (see :func:`gaussgrasp.hand.hand_rotation`)."""
    delta: Float[Array, "*batch"]
    """Distance from the palm centre to the target's mean along the approach axis, metres."""
    cost: Float[Array, "*batch"]
    """Total cost that was minimized (Eq. 12-13 plus the delta charge); inf if infeasible."""
    collision_cost: Float[Array, "*batch"]
    """The density sum alone (target plus relevant obstacles at the 10 hand points)."""
    position: Float[Array, "*batch 3"]
    """Palm centre, metres, world frame (``p_world_palm``)."""
    rotation: Float[Array, "*batch 3 3"]
    """``R_world_hand``: columns are the hand's x (closing), y (spread), z (approach) axes."""
    finger_points: Float[Array, "*batch point 3"]
    """The 10 hand points P0..P9, metres, world frame."""
    feasible: Bool[Array, "*batch"]
    """False if no candidate passed the table rule (Eq. 9); the cost is then inf."""

    def pose(self, closing: str = "x") -> Float[Array, "*batch 4 4"]:
        """The grasp as a 4x4 transform ``T_world_hand``: the palm centre, approach along the
        hand's +z (palm to fingertips), closing along +x (thumb to fingers; the frame of
        :func:`gaussgrasp.hand.hand_rotation`). ``closing='y'``: the frame turned about z so
        that the fingers close along +y, the convention of a Franka Hand's TCP and of the learned
        detectors that use it (VGN, GIGA): ``x_y = -y_x``, ``y_y = x_x``, ``z_y = z_x``."""
        if closing not in ("x", "y"):
            raise ValueError(f"closing must be 'x' or 'y'; got {closing!r}")
        R = self.rotation
        if closing == "y":
            R = jnp.stack([-R[..., 1], R[..., 0], R[..., 2]], axis=-1)
        top = jnp.concatenate([R, self.position[..., :, None]], axis=-1)
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], R.dtype), top.shape[:-2] + (1, 4))
        return jnp.concatenate([top, bottom], axis=-2)

    @property
    def opening(self) -> Float[Array, "*batch"]:
        """Metres: the gripper opening at the grasp, the thumb tip (P7) to the finger tips
        (P8, P9) along the closing axis (the hand model's ``tip_opening``)."""
        x = self.rotation[..., :, 0]
        tips = self.finger_points[..., 8:10, :].mean(axis=-2) - self.finger_points[..., 7, :]
        return jnp.abs(jnp.sum(tips * x, axis=-1))
