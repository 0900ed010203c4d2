"""The objects the simulated robot grasps: Table I's kitchen objects and custom ones.

Each Table I object (``gaussgrasp.objects.KITCHEN_OBJECTS``: the paper's Table I was not
available, see that module) gets a plausible upright shape, a mass and a friction coefficient,
listed once in :data:`SIM_PROPERTIES`. A user's own object is an :class:`ObjectSpec` made with
:meth:`ObjectSpec.box`, :meth:`ObjectSpec.cylinder` or :meth:`ObjectSpec.from_mesh` (an OBJ/STL
file reduced to its convex hull with trimesh, which MJX can collide).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from gaussgrasp.objects import KITCHEN_OBJECTS, find_object, solid_covariance
from gaussgrasp.types import check_number

__all__ = ["ObjectSpec", "SIM_PROPERTIES", "table_i_objects", "resolve_objects"]

# name: (mass kg, friction coefficient, what the numbers assume)
SIM_PROPERTIES: dict[str, tuple[float, float, str]] = {
    "Nivea shower gel": (0.28, 0.6, "250 ml plastic bottle, smooth and slippery"),
    "Iced Tea box": (0.55, 0.8, "0.5 l left in a 1 l carton"),
    "Milk carton": (0.55, 0.8, "half-full 1 l carton"),
    "Cereal box": (0.40, 0.9, "cardboard, 375 g of cereal"),
    "Tea box": (0.12, 0.9, "cardboard, tea bags"),
    "Pringles can": (0.20, 0.8, "cardboard tube, 165 g"),
    "Coffee can": (0.55, 0.7, "tin, 500 g of coffee"),
    "Soda can": (0.36, 0.6, "full 330 ml aluminium can"),
    "Ketchup bottle": (0.55, 0.7, "500 ml plastic bottle"),
    "Water bottle": (0.55, 0.6, "500 ml PET bottle"),
    "Mug": (0.30, 0.8, "ceramic, empty"),
    "Plastic cup": (0.05, 0.7, "empty"),
    "Salt shaker": (0.15, 0.7, "glass, half full"),
    "Sponge": (0.02, 1.2, "foam"),
    "Butter box": (0.25, 0.8, "250 g pack"),
}


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One graspable object: an upright solid of uniform density resting on its base.

    ``size_m`` is width x depth x height in metres (a cylinder: diameter x diameter x height; a
    mesh: its hull's bounding box). ``mesh`` holds a convex hull's vertices (centred on the
    bounding box) and triangles, for ``shape == 'mesh'``.
    """

    name: str
    shape: Literal["box", "cylinder", "mesh"]
    size_m: tuple[float, float, float]
    mass: float
    friction: float = 0.8
    mesh: tuple[np.ndarray, np.ndarray] | None = dataclasses.field(
        default=None, compare=False, repr=False
    )

    def __post_init__(self):
        if self.shape not in ("box", "cylinder", "mesh"):
            raise ValueError(f"shape must be 'box', 'cylinder' or 'mesh'; got {self.shape!r}")
        for what in ("mass", "friction"):
            check_number(f"{self.name}: {what}", getattr(self, what))
        try:
            size = np.asarray(self.size_m, float)
        except (TypeError, ValueError) as e:
            raise TypeError(
                f"{self.name}: size_m must be three numbers; got {self.size_m!r}"
            ) from e
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(
                f"{self.name}: size_m must be three positive finite metres; got {self.size_m}"
            )
        if np.any(size > 0.5):
            raise ValueError(
                f"{self.name}: size_m {self.size_m} is over 0.5 m: not a hand-sized object"
            )
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"{self.name}: mass must be positive (kg); got {self.mass}")
        if not (math.isfinite(self.friction) and self.friction > 0):
            raise ValueError(f"{self.name}: friction must be positive; got {self.friction}")
        if self.shape == "cylinder" and not math.isclose(self.size_m[0], self.size_m[1]):
            raise ValueError(f"{self.name}: a cylinder's width and depth are its diameter")
        if (self.shape == "mesh") != (self.mesh is not None):
            raise ValueError(f"{self.name}: mesh vertices are given exactly for shape 'mesh'")

    @staticmethod
    def box(
        width: float,
        depth: float,
        height: float,
        mass: float,
        friction: float = 0.8,
        name: str = "box",
    ) -> ObjectSpec:
        """A box, metres and kilograms."""
        w, d, h = (
            check_number(k, v) for k, v in (("width", width), ("depth", depth), ("height", height))
        )
        return ObjectSpec(name, "box", (w, d, h), mass, friction)

    @staticmethod
    def cylinder(
        diameter: float, height: float, mass: float, friction: float = 0.8, name: str = "cylinder"
    ) -> ObjectSpec:
        """An upright cylinder, metres and kilograms."""
        d = check_number("diameter", diameter)
        return ObjectSpec(name, "cylinder", (d, d, check_number("height", height)), mass, friction)

    @staticmethod
    def from_mesh(
        path: str, mass: float, friction: float = 0.8, scale: float = 1.0, name: str | None = None
    ) -> ObjectSpec:
        """An object from a mesh file (OBJ, STL, PLY: whatever trimesh reads), z up, in metres
        times ``scale``; reduced to its convex hull (MJX collides convex meshes only)."""
        import trimesh

        scale = check_number("scale", scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number; got {scale!r}")
        try:
            raw = trimesh.load(path, force="mesh", process=False)
            mesh = trimesh.load(path, force="mesh")
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ValueError(f"cannot read mesh {path!r}: {e}") from e
        verts = np.asarray(getattr(raw, "vertices", np.zeros((0, 3))), float)
        if not np.all(np.isfinite(verts)):
            bad = int(np.sum(~np.all(np.isfinite(verts), axis=1)))
            raise ValueError(f"{path!r}: {bad} of its {len(verts)} vertices are NaN or inf")
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) < 4:
            raise ValueError(f"{path!r} holds no mesh with at least 4 vertices")
        hull = mesh.convex_hull
        verts = np.asarray(hull.vertices, float) * scale
        if not np.all(np.isfinite(verts)):
            raise ValueError(f"{path!r}: mesh vertices contain NaN or inf")
        lo, hi = verts.min(0), verts.max(0)
        verts = verts - (lo + hi) / 2
        size = tuple(float(v) for v in hi - lo)
        if min(size) < 1e-3:
            raise ValueError(f"{path!r}: the mesh is flat (extent {size} m): no volume to grasp")
        label = name if name is not None else str(path).rsplit("/", 1)[-1]
        return ObjectSpec(
            label, "mesh", size, mass, friction, mesh=(verts, np.asarray(hull.faces, np.int64))
        )

    @property
    def height(self) -> float:
        return self.size_m[2]

    @property
    def radius(self) -> float:
        """Radius of the footprint's circumscribed circle, metres."""
        return 0.5 * math.hypot(self.size_m[0], self.size_m[1])

    def covariance(self, yaw: float = 0.0) -> np.ndarray:
        """The solid's covariance (its true Gaussian), upright, turned by ``yaw``."""
        shape = "cylinder" if self.shape == "cylinder" else "box"
        return solid_covariance(shape, self.size_m, yaw)

    def inertia(self) -> np.ndarray:
        """Principal moments of inertia about the centre, kg m^2 (a mesh: its bounding box's)."""
        w, d, h = self.size_m
        m = self.mass
        if self.shape == "cylinder":
            r2 = (w / 2) ** 2
            return np.array([m * (3 * r2 + h * h) / 12, m * (3 * r2 + h * h) / 12, m * r2 / 2])
        return m / 12 * np.array([d * d + h * h, w * w + h * h, w * w + d * d])


def table_i_objects() -> tuple[ObjectSpec, ...]:
    """The 15 Table I objects as simulation specs (shapes from gaussgrasp.objects, masses and
    friction from :data:`SIM_PROPERTIES`)."""
    out = []
    for obj in KITCHEN_OBJECTS:
        mass, friction, _ = SIM_PROPERTIES[obj.name]
        size = tuple(s / 100 for s in obj.size_cm)
        out.append(ObjectSpec(obj.name, obj.shape, size, mass, friction))
    return tuple(out)


def resolve_objects(objects: str | ObjectSpec | Sequence[str | ObjectSpec]) -> list[ObjectSpec]:
    """Table I names (matched ignoring case, spaces and underscores) or specs, as specs.
    ``'table1'`` (or ``'all'``) stands for all 15 Table I objects."""
    if isinstance(objects, (str, ObjectSpec)):
        objects = [objects]
    specs: list[ObjectSpec] = []
    table = {o.name: o for o in table_i_objects()}
    for item in objects:
        if isinstance(item, ObjectSpec):
            specs.append(item)
        elif isinstance(item, str) and item.lower().replace("_", "") in ("table1", "tablei", "all"):
            specs.extend(table.values())
        elif isinstance(item, str):
            specs.append(table[find_object(item).name])
        else:
            raise TypeError(
                f"objects must be Table I names or sim.ObjectSpec; got {type(item).__name__}"
            )
    if not specs:
        raise ValueError("no objects given")
    return specs
