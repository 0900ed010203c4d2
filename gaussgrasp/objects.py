"""Built-in kitchen objects as solid primitives, and their Gaussians.

These 15 are stand-ins the project made before it had the paper's Table I: upright boxes, bottles
and cans a 3-finger pinch hand can hold (the planning demo's table; the simulation's
``'stand-ins'``). The paper's own 15 objects, built of convex parts, are ``sim.paper_objects``.
Dimensions are in centimetres as width x depth x height (a cylinder's width and depth are its
diameter). The Gaussian of a solid of uniform density is its mean and
second moment: ``diag(w^2, d^2, h^2) / 12`` for a box, ``diag(r^2/4, r^2/4, h^2/12)`` for a
cylinder of radius r.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

__all__ = ["KitchenObject", "KITCHEN_OBJECTS", "find_object", "solid_covariance"]


@dataclasses.dataclass(frozen=True)
class KitchenObject:
    name: str
    shape: Literal["box", "cylinder"]
    size_cm: tuple[float, float, float]
    """Width x depth x height, centimetres (a cylinder: diameter x diameter x height)."""

    def covariance(self, yaw: float = 0.0) -> np.ndarray:
        """Covariance of the solid standing upright, turned by ``yaw`` radians, square metres."""
        return solid_covariance(self.shape, tuple(s / 100 for s in self.size_cm), yaw)

    @property
    def height(self) -> float:
        """Height, metres."""
        return self.size_cm[2] / 100


def solid_covariance(
    shape: str, size_m: tuple[float, float, float], yaw: float = 0.0
) -> np.ndarray:
    """Covariance of a uniform box or cylinder of ``size_m`` (w, d, h metres) turned by ``yaw``."""
    w, d, h = size_m
    if shape == "box":
        var = np.array([w * w, d * d, h * h]) / 12
    elif shape == "cylinder":
        r2 = (w / 2) ** 2
        var = np.array([r2 / 4, r2 / 4, h * h / 12])
    else:
        raise ValueError(f"shape must be 'box' or 'cylinder'; got {shape!r}")
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R @ np.diag(var) @ R.T


KITCHEN_OBJECTS: tuple[KitchenObject, ...] = (
    KitchenObject("Nivea shower gel", "box", (6.0, 3.5, 20.0)),
    KitchenObject("Iced Tea box", "box", (9.5, 6.0, 19.5)),
    KitchenObject("Milk carton", "box", (7.0, 7.0, 19.0)),
    KitchenObject("Cereal box", "box", (8.0, 6.0, 25.0)),
    KitchenObject("Tea box", "box", (7.5, 6.5, 12.5)),
    KitchenObject("Pringles can", "cylinder", (7.5, 7.5, 23.0)),
    KitchenObject("Coffee can", "cylinder", (8.5, 8.5, 13.5)),
    KitchenObject("Soda can", "cylinder", (6.6, 6.6, 12.2)),
    KitchenObject("Ketchup bottle", "cylinder", (6.5, 6.5, 19.0)),
    KitchenObject("Water bottle", "cylinder", (6.5, 6.5, 24.0)),
    KitchenObject("Mug", "cylinder", (8.0, 8.0, 9.5)),
    KitchenObject("Plastic cup", "cylinder", (7.0, 7.0, 9.0)),
    KitchenObject("Salt shaker", "cylinder", (4.5, 4.5, 9.0)),
    KitchenObject("Sponge", "box", (9.0, 6.0, 4.0)),
    KitchenObject("Butter box", "box", (9.0, 6.0, 4.5)),
)


def _key(name: str) -> str:
    return name.lower().replace(" ", "").replace("_", "").replace("-", "")


def find_object(name: str) -> KitchenObject:
    """A built-in object by name, ignoring case, spaces and underscores ('nivea_shower_gel')."""
    for obj in KITCHEN_OBJECTS:
        if _key(obj.name) == _key(name):
            return obj
    names = ", ".join(o.name for o in KITCHEN_OBJECTS)
    raise ValueError(f"unknown object {name!r}; the built-in objects are: {names}")
