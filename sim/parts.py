"""The convex parts an object is built of, and the mass properties of their union.

A :class:`Part` is one MuJoCo primitive (box, cylinder, capsule or sphere) at a pose in the
object's frame. MJX's JAX backend collides each of them with the table plane and with the hand's
capsules (it has no cylinder-box or cylinder-mesh collision: the hand is all capsules, so no such
pair arises). :func:`mass_properties` samples the union on a 2 mm grid (parts may overlap) for
its volume, centroid, second moment and inertia at uniform density.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import mujoco
import numpy as np

__all__ = ["Part", "PartKind", "PART_KINDS", "MassProperties", "mass_properties", "extent"]

PartKind = Literal["box", "cylinder", "capsule", "sphere"]
PART_KINDS: tuple[PartKind, ...] = ("box", "cylinder", "capsule", "sphere")
"""In the order of the model's part slots (``sim.models.ObjectSlots``)."""


def quat_matrix(q) -> np.ndarray:
    """The rotation matrix of the quaternion ``q`` (w x y z, normalized first), MuJoCo's
    ``mju_quat2Mat``."""
    R = np.zeros(9)
    q = np.asarray(q, np.float64)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
    return R.reshape(3, 3)


def _mat_to_quat(R) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, np.float64).reshape(-1))
    return q


def _axis_quat(axis) -> tuple[float, float, float, float]:
    """The rotation taking +z to ``axis`` (shortest arc)."""
    a = np.asarray(axis, float)
    n = np.linalg.norm(a)
    if not (np.all(np.isfinite(a)) and n > 0):
        raise ValueError(f"a part's axis must be a non-zero finite vector; got {axis!r}")
    a = a / n
    c = float(a[2])
    if c < -1 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    v = np.cross([0.0, 0.0, 1.0], a)
    w = 1.0 + c
    q = np.array([w, *v])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)


@dataclasses.dataclass(frozen=True)
class Part:
    """One convex part: ``kind``, its MuJoCo ``size`` (box: half extents; cylinder and capsule:
    radius, half length of the axis; sphere: radius; metres) and its pose in the object's frame
    (``pos``, unit quaternion ``quat`` w x y z; a cylinder's or capsule's axis is its local z).
    Make one with :meth:`box`, :meth:`cylinder`, :meth:`capsule` or :meth:`sphere`."""

    kind: PartKind
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        want = dict(box=3, cylinder=2, capsule=2, sphere=1)
        if self.kind not in want:
            raise ValueError(f"a part's kind must be one of {PART_KINDS}; got {self.kind!r}")
        size = np.asarray(self.size, float)
        if size.shape != (want[self.kind],) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(
                f"a {self.kind} part's size must be {want[self.kind]} positive metres; "
                f"got {self.size!r}"
            )
        pos, quat = np.asarray(self.pos, float), np.asarray(self.quat, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"a part's pos must be three finite metres; got {self.pos!r}")
        if quat.shape != (4,) or not np.all(np.isfinite(quat)) or np.linalg.norm(quat) < 1e-9:
            raise ValueError(f"a part's quat must be a non-zero quaternion; got {self.quat!r}")

    @staticmethod
    def box(width: float, depth: float, height: float, at=(0.0, 0.0, 0.0), yaw: float = 0.0):
        """A box ``width x depth x height`` (metres) centred at ``at``, turned by ``yaw``
        (radians) about the object's z."""
        q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        return Part("box", (width / 2, depth / 2, height / 2), tuple(map(float, at)), q)

    @staticmethod
    def cylinder(diameter: float, length: float, at=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0)):
        """A cylinder (metres) centred at ``at``, its axis along ``axis`` (default: upright)."""
        return Part("cylinder", (diameter / 2, length / 2), tuple(map(float, at)), _axis_quat(axis))

    @staticmethod
    def capsule(diameter: float, start, end):
        """A capsule of ``diameter`` whose axis runs from ``start`` to ``end`` (the caps reach
        one radius beyond them)."""
        a, b = np.asarray(start, float), np.asarray(end, float)
        half = float(np.linalg.norm(b - a)) / 2
        if not half > 0:
            raise ValueError(f"a capsule needs start != end; got {start!r}, {end!r}")
        mid = tuple(float(v) for v in (a + b) / 2)
        return Part("capsule", (diameter / 2, half), mid, _axis_quat(b - a))

    @staticmethod
    def sphere(diameter: float, at=(0.0, 0.0, 0.0)):
        return Part("sphere", (diameter / 2,), tuple(map(float, at)))

    def rotation(self) -> np.ndarray:
        return quat_matrix(self.quat)

    def moved(self, offset) -> Part:
        """The part shifted by ``offset`` (metres, the object's frame)."""
        return dataclasses.replace(self, pos=tuple(float(p) for p in np.add(self.pos, offset)))

    def half_extent(self) -> np.ndarray:
        """Half extents of the part's axis-aligned bounding box in the object's frame."""
        R = self.rotation()
        s = self.size
        if self.kind == "box":
            return np.abs(R) @ np.asarray(s, float)
        if self.kind == "sphere":
            return np.full(3, s[0])
        r, h = s
        axis = R[:, 2]
        if self.kind == "capsule":
            return np.abs(axis) * h + r
        return np.abs(axis) * h + r * np.sqrt(np.maximum(1 - axis * axis, 0.0))

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Which points ``p (N, 3)`` (the object's frame) lie inside the part."""
        q = (p - np.asarray(self.pos)) @ self.rotation()
        s = self.size
        if self.kind == "box":
            return np.all(np.abs(q) <= np.asarray(s), -1)
        if self.kind == "sphere":
            return np.sum(q * q, -1) <= s[0] ** 2
        r, h = s
        if self.kind == "cylinder":
            return (np.abs(q[:, 2]) <= h) & (q[:, 0] ** 2 + q[:, 1] ** 2 <= r * r)
        z = np.clip(q[:, 2], -h, h)
        return q[:, 0] ** 2 + q[:, 1] ** 2 + (q[:, 2] - z) ** 2 <= r * r


def extent(parts) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned bounding box ``(lo, hi)`` of ``parts`` in their frame."""
    lo = np.min([np.asarray(p.pos) - p.half_extent() for p in parts], 0)
    hi = np.max([np.asarray(p.pos) + p.half_extent() for p in parts], 0)
    return lo, hi


@dataclasses.dataclass(frozen=True)
class MassProperties:
    """A solid of uniform density: volume (m^3), centroid (its frame, m), the covariance of its
    points about the centroid (m^2; its true Gaussian), and for a mass of 1 kg the principal
    moments of inertia about the centroid (kg m^2) and the quaternion of their axes."""

    volume: float
    centroid: np.ndarray
    covariance: np.ndarray
    unit_inertia: np.ndarray
    inertia_quat: np.ndarray
    footprint_radius: float
    """The largest horizontal distance of a point of the solid from the centroid (m)."""


def mass_properties(
    parts: tuple[Part, ...], spacing: float = 0.002, contains=None
) -> MassProperties:
    """The union of ``parts`` (or the region ``contains(points) -> bool``, in ``parts``' box)
    sampled on a grid of ``spacing`` metres (cell centres)."""
    lo, hi = extent(parts)
    axes = [np.arange(a + spacing / 2, b, spacing) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    if contains is None:
        inside = np.zeros(len(grid), bool)
        for p in parts:
            inside |= p.contains(grid)
    else:
        inside = contains(grid)
    pts = grid[inside]
    if len(pts) < 8:
        raise ValueError(f"the parts hold almost no volume at a {spacing * 1000:g} mm grid")
    c = pts.mean(0)
    d = pts - c
    cov = d.T @ d / len(pts) + np.eye(3) * spacing**2 / 12
    inertia = np.trace(cov) * np.eye(3) - cov  # per kg
    moments, axes_ = np.linalg.eigh(inertia)
    if np.linalg.det(axes_) < 0:
        axes_[:, 0] *= -1
    return MassProperties(
        volume=float(len(pts) * spacing**3),
        centroid=c,
        covariance=cov,
        unit_inertia=moments,
        inertia_quat=_mat_to_quat(axes_),
        footprint_radius=float(np.max(np.linalg.norm(d[:, :2], axis=1)) + spacing / 2),
    )
