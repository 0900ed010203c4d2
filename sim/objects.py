"""The objects the simulated robot grasps: the paper's Table I objects, stand-ins and custom ones.

An :class:`ObjectSpec` is one rigid object of uniform density resting on the table: a box, an
upright cylinder, a compound of convex parts (:class:`sim.parts.Part`, :meth:`ObjectSpec.compound`)
or a mesh file's convex hull (:meth:`ObjectSpec.from_mesh`). Its frame: for a compound the
centroid of its solid (the parts are shifted so), for the others the centre of its bounding box.

Two built-in sets: ``'table1'`` is the paper's 15 objects as Table I prints them
(:mod:`sim.paper_objects`: each one's shape, resting pose, mass and friction, and why), and
``'stand-ins'`` the 15 primitive kitchen objects this project used before it had the paper's table
(``gaussgrasp.objects.KITCHEN_OBJECTS``, masses and friction from :data:`SIM_PROPERTIES`).
Names match ignoring case, spaces and punctuation ('soup box heisse tasse'); a stand-in whose
name is also a paper object's ('Nivea shower gel') is ``'stand-ins/Nivea shower gel'``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
from collections.abc import Sequence
from typing import Literal

import numpy as np

from gaussgrasp.objects import KITCHEN_OBJECTS, solid_covariance
from gaussgrasp.types import check_number

from .meshes import simplified_hull
from .parts import PART_KINDS, MassProperties, Part, extent, mass_properties

__all__ = [
    "ObjectSpec",
    "Part",
    "SIM_PROPERTIES",
    "table_i_objects",
    "stand_in_objects",
    "object_names",
    "resolve_objects",
]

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
    """One graspable object: a rigid solid of uniform density resting on the table.

    ``size_m`` is width x depth x height in metres (a cylinder: diameter x diameter x height; a
    mesh or a compound: its bounding box). ``mesh`` holds a convex hull's vertices (centred on
    the bounding box) and triangles, for ``shape == 'mesh'``; ``parts`` the convex parts of a
    compound, in its frame (origin at the solid's centroid), for ``shape == 'compound'``.
    """

    name: str
    shape: Literal["box", "cylinder", "mesh", "compound"]
    size_m: tuple[float, float, float]
    mass: float
    friction: float = 0.8
    mesh: tuple[np.ndarray, np.ndarray] | None = dataclasses.field(
        default=None, compare=False, repr=False
    )
    parts: tuple[Part, ...] | None = None

    def __post_init__(self):
        if self.shape not in ("box", "cylinder", "mesh", "compound"):
            raise ValueError(
                f"shape must be 'box', 'cylinder', 'mesh' or 'compound'; got {self.shape!r}"
            )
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
        if (self.shape == "compound") != (self.parts is not None):
            raise ValueError(f"{self.name}: parts are given exactly for shape 'compound'")
        if self.parts is not None and (
            not self.parts or not all(isinstance(p, Part) for p in self.parts)
        ):
            raise ValueError(f"{self.name}: a compound needs at least one sim.Part")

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
    def compound(
        parts: Sequence[Part], mass: float, friction: float = 0.8, name: str = "compound"
    ) -> ObjectSpec:
        """An object built of convex :class:`sim.Part` s (in any frame, z up; they may overlap),
        metres and kilograms. Its frame becomes its solid's centroid; it rests on its lowest
        point, so its base should be flat."""
        parts = tuple(parts)
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise ValueError(f"{name}: a compound needs a non-empty sequence of sim.Part")
        centroid = mass_properties(parts).centroid
        parts = tuple(p.moved(-centroid) for p in parts)
        lo, hi = extent(parts)
        size = tuple(float(v) for v in hi - lo)
        return ObjectSpec(name, "compound", size, mass, friction, parts=parts)

    @staticmethod
    def from_mesh(
        path: str, mass: float, friction: float = 0.8, scale: float = 1.0, name: str | None = None
    ) -> ObjectSpec:
        """An object from a mesh file (OBJ, STL, PLY: whatever trimesh reads), z up, in metres
        times ``scale``; reduced to its convex hull (MJX collides convex meshes only) of at most
        ``sim.meshes.MESH_VERTICES`` vertices. Every mesh object shares one compiled model."""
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
        verts, faces = simplified_hull(np.asarray(mesh.vertices, float) * scale)
        if not np.all(np.isfinite(verts)):
            raise ValueError(f"{path!r}: mesh vertices contain NaN or inf")
        lo, hi = verts.min(0), verts.max(0)
        verts = verts - (lo + hi) / 2
        size = tuple(float(v) for v in hi - lo)
        if min(size) < 1e-3:
            raise ValueError(f"{path!r}: the mesh is flat (extent {size} m): no volume to grasp")
        label = name if name is not None else str(path).rsplit("/", 1)[-1]
        return ObjectSpec(label, "mesh", size, mass, friction, mesh=(verts, faces))

    @property
    def height(self) -> float:
        return self.size_m[2]

    @functools.cached_property
    def _mass_properties(self) -> MassProperties:
        return mass_properties(self.body_parts())

    def body_parts(self) -> tuple[Part, ...]:
        """The object's convex parts in its frame (a box or cylinder: one; a mesh: none)."""
        w, d, h = self.size_m
        if self.shape == "box":
            return (Part("box", (w / 2, d / 2, h / 2)),)
        if self.shape == "cylinder":
            return (Part("cylinder", (w / 2, h / 2)),)
        return () if self.parts is None else self.parts

    def slot_counts(self) -> dict[str, int]:
        """How many parts of each kind (:data:`sim.parts.PART_KINDS`) the object has."""
        parts = self.body_parts()
        return {k: sum(p.kind == k for p in parts) for k in PART_KINDS}

    @property
    def rest_height(self) -> float:
        """Height of the object's frame above the table when it rests on its base, metres."""
        if self.shape != "compound":
            return self.size_m[2] / 2
        return float(-extent(self.parts)[0][2])

    @property
    def radius(self) -> float:
        """Radius of the footprint's circumscribed circle about the object's frame, metres."""
        if self.shape != "compound":
            return 0.5 * math.hypot(self.size_m[0], self.size_m[1])
        return max(
            math.hypot(abs(p.pos[0]) + e[0], abs(p.pos[1]) + e[1])
            for p, e in ((p, p.half_extent()) for p in self.parts)
        )

    @functools.cached_property
    def footprint_radius(self) -> float:
        """Radius of the smallest upright cylinder about the object's frame that holds it,
        metres (a compound's from its solid sampled on a 2 mm grid)."""
        w, d, _ = self.size_m
        if self.shape == "cylinder":
            return w / 2
        if self.shape != "compound":
            return 0.5 * math.hypot(w, d)
        return self._mass_properties.footprint_radius

    def covariance(self, yaw: float = 0.0) -> np.ndarray:
        """The solid's covariance (its true Gaussian), resting, turned by ``yaw``."""
        if self.shape != "compound":
            shape = "cylinder" if self.shape == "cylinder" else "box"
            return solid_covariance(shape, self.size_m, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R @ self._mass_properties.covariance @ R.T

    def inertia(self) -> np.ndarray:
        """Principal moments of inertia about the centre, kg m^2 (a mesh: its bounding box's;
        their axes: :meth:`inertia_quat`)."""
        w, d, h = self.size_m
        m = self.mass
        if self.shape == "compound":
            return m * self._mass_properties.unit_inertia
        if self.shape == "cylinder":
            r2 = (w / 2) ** 2
            return np.array([m * (3 * r2 + h * h) / 12, m * (3 * r2 + h * h) / 12, m * r2 / 2])
        return m / 12 * np.array([d * d + h * h, w * w + h * h, w * w + d * d])

    def inertia_quat(self) -> np.ndarray:
        """The principal axes of :meth:`inertia` in the object's frame (w x y z)."""
        if self.shape == "compound":
            return self._mass_properties.inertia_quat
        return np.array([1.0, 0.0, 0.0, 0.0])


def stand_in_objects() -> tuple[ObjectSpec, ...]:
    """The 15 stand-in kitchen objects (primitive boxes and cylinders from
    ``gaussgrasp.objects``, masses and friction from :data:`SIM_PROPERTIES`)."""
    out = []
    for obj in KITCHEN_OBJECTS:
        mass, friction, _ = SIM_PROPERTIES[obj.name]
        size = tuple(s / 100 for s in obj.size_cm)
        out.append(ObjectSpec(obj.name, obj.shape, size, mass, friction))
    return tuple(out)


def table_i_objects() -> tuple[ObjectSpec, ...]:
    """The paper's 15 Table I objects in its order (:mod:`sim.paper_objects`)."""
    from .paper_objects import paper_objects

    return paper_objects()


def _key(name: str) -> str:
    """A name without case, spaces or punctuation."""
    return re.sub(r"[^a-z0-9]", "", name.lower())


_SETS = {"table1": table_i_objects, "tablei": table_i_objects, "all": table_i_objects}
_SETS.update(standins=stand_in_objects, kitchen=stand_in_objects)


def object_names() -> dict[str, list[str]]:
    """The built-in sets and their objects' names: ``{'table1': [...], 'stand-ins': [...]}``."""
    return {
        "table1": [s.name for s in table_i_objects()],
        "stand-ins": [s.name for s in stand_in_objects()],
    }


def _named(name: str) -> list[ObjectSpec]:
    """A set's objects or one object, by name (see the module docstring)."""
    key = _key(name)
    if key in _SETS:
        return list(_SETS[key]())
    prefix, _, rest = name.partition("/")
    if rest and _key(prefix) in ("standins", "kitchen"):
        pool = {_key(s.name): s for s in stand_in_objects()}
        if _key(rest) in pool:
            return [pool[_key(rest)]]
    else:
        pool = {_key(s.name): s for s in stand_in_objects()}
        pool.update({_key(s.name): s for s in table_i_objects()})  # the paper's win
        if key in pool:
            return [pool[key]]
    names = [n for ns in object_names().values() for n in ns]
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    raise ValueError(
        f"unknown object {name!r}{hint} The sets are 'table1' (the paper's objects) and "
        f"'stand-ins'; sim.object_names() lists their objects"
    )


def resolve_objects(objects: str | ObjectSpec | Sequence[str | ObjectSpec]) -> list[ObjectSpec]:
    """Names of built-in objects or sets and/or specs, as specs: ``'table1'`` (or ``'all'``)
    stands for the paper's 15 objects, ``'stand-ins'`` for the 15 stand-ins; any mix works."""
    if isinstance(objects, (str, ObjectSpec)):
        objects = [objects]
    specs: list[ObjectSpec] = []
    for item in objects:
        if isinstance(item, ObjectSpec):
            specs.append(item)
        elif isinstance(item, str):
            specs.extend(_named(item))
        else:
            raise TypeError(
                f"objects must be object names or sim.ObjectSpec; got {type(item).__name__}"
            )
    if not specs:
        raise ValueError("no objects given")
    return specs
