"""Two mends to MJX's pair collisions (its JAX backend), both checked against MuJoCo C.

1. An upright cylinder on the table (:func:`plane_cylinder`). MJX's ``plane_cylinder`` decides
   "the disk is parallel to the plane" by a length below 1e-12, a double precision threshold:
   in float32 a cylinder standing upright and turned about the vertical leaves a length of
   rounding noise (1e-8 or so) whose direction is arbitrary, and its contacts then sit up to
   half the radius deep (a standing paper towel roll, Ø7 cm, was pushed 17 mm up out of the
   table in two of three yaws). The threshold here is 1e-4 (a tilt of 0.006 degrees); the rest
   is MJX's function as it is.
2. The one geom pair that free clutter needs and MJX's JAX backend lacks: a cylinder against a
   box (:func:`cylinder_box`). A can standing beside a tea box, the Nivea bottle's rounded sides
   against a cookie pack: MJX collides every other pair of this project's part kinds, and without
   this one such neighbours would pass through each other (and ``mjx.put_model`` refuses a model
   where such a pair may collide). The contact comes from MJX's own signed-distance machinery (``collision_sdf``: the cylinder
and the box as signed distance functions, their clearance minimized by gradient descent from
four starting points, as MJX's ``cylinder_cylinder`` does), with the box's exact SDF
(https://iquilezles.org/articles/distfunctions/). MuJoCo C, the reference, collides the pair by
its general convex collider (``mjc_Convex``); ``tests/test_sim_clutter.py`` compares the two.

:func:`register` adds it to MJX's table of pair functions; importing this module (``sim``
does, first thing) calls it."""

from __future__ import annotations

import functools

import jax
from jax import numpy as jnp

from . import _mjx  # noqa: F401  (first: MJX without its Warp notice)

# isort: split
from mujoco.mjx._src import collision_driver, collision_primitive, collision_sdf
from mujoco.mjx._src import math as mjx_math
from mujoco.mjx._src.collision_types import GeomInfo
from mujoco.mjx._src.types import GeomType

__all__ = ["plane_cylinder", "cylinder_box", "register"]

_PARALLEL = 1e-4
"""Below this length of the axis's part off the plane's normal, a cylinder's disk is taken as
parallel to the plane (MJX: 1e-12, below float32's rounding)."""


@collision_primitive.collider(ncon=3)
def plane_cylinder(plane: GeomInfo, cylinder: GeomInfo):
    """Three contacts between a cylinder and a plane: MJX's ``plane_cylinder`` with a float32
    threshold for a disk parallel to the plane (:data:`_PARALLEL`)."""
    n = plane.mat[:, 2]
    axis = cylinder.mat[:, 2]
    prjaxis = jnp.dot(n, axis)
    sign = -mjx_math.sign(prjaxis)
    axis, prjaxis = axis * sign, prjaxis * sign
    dist0 = jnp.dot(cylinder.pos - plane.pos, n)
    vec = axis * prjaxis - n
    len_ = mjx_math.norm(vec)
    vec = jnp.where(
        len_ < _PARALLEL,
        cylinder.mat[:, 0] * cylinder.size[0],
        mjx_math.safe_div(vec, len_) * cylinder.size[0],
    )
    prjvec = jnp.dot(vec, n)
    axis *= cylinder.size[1]
    prjaxis *= cylinder.size[1]
    prjvec1 = -prjvec * 0.5
    vec1 = mjx_math.normalize(jnp.cross(vec, axis)) * cylinder.size[0]
    vec1 *= jnp.sqrt(3.0) * 0.5
    d1 = dist0 + prjaxis + prjvec
    d2 = dist0 + prjaxis + prjvec1
    dist = jnp.array([d1, d2, d2])
    pos = (
        cylinder.pos
        + axis
        + jnp.array(
            [
                vec - n * d1 * 0.5,
                vec1 + vec * -0.5 - n * d2 * 0.5,
                -vec1 + vec * -0.5 - n * d2 * 0.5,
            ]
        )
    )
    cond = jnp.abs(prjaxis) < 1e-3  # lying: one contact from each end
    d3 = dist0 - prjaxis + prjvec
    dist = jnp.where(cond, dist.at[1].set(d3), dist)
    pos = jnp.where(cond, pos.at[1].set(cylinder.pos + vec - axis - n * d3 * 0.5), pos)
    frame = jnp.stack([mjx_math.make_frame(n)] * 3, axis=0)
    return dist, pos, frame


def _box(pos: jax.Array, size: jax.Array) -> jax.Array:
    """The signed distance of ``pos`` (box frame) to a box of half sizes ``size``."""
    q = jnp.abs(pos) - size
    return mjx_math.norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)


@collision_sdf.collider(ncon=4)
def cylinder_box(cy: GeomInfo, bx: GeomInfo):
    """Contacts between a cylinder and a box: four minimizations of their clearance, started
    around the midpoint of their centres across the line between them (MJX's
    ``cylinder_cylinder``'s starts)."""
    basis = mjx_math.make_frame(bx.pos - cy.pos)
    mid = 0.5 * (cy.pos + bx.pos)
    r = jnp.maximum(cy.size[0], jnp.min(bx.size))
    x0 = jnp.array([mid + r * basis[1], mid + r * basis[2], mid - r * basis[1], mid - r * basis[2]])
    optim = functools.partial(collision_sdf._optim, collision_sdf._cylinder, _box, cy, bx)
    return jax.vmap(optim)(x0)


def register() -> None:
    """Put both into MJX's table of pair functions (idempotent)."""
    table = collision_driver._COLLISION_FUNC
    table[(GeomType.PLANE, GeomType.CYLINDER)] = plane_cylinder
    table[(GeomType.CYLINDER, GeomType.BOX)] = cylinder_box


register()
