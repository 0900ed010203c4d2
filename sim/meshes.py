"""Mesh objects of one compiled program: every mesh object's convex hull, simplified to at most
:data:`MESH_VERTICES` vertices and padded to fixed sizes, so that different meshes are per-world
data of one MJX model (its collision data, ``mjx.Model``'s ``mesh_convex``, replaced world by
world) and of the camera's cast (the hull's triangles).

Padding repeats the last vertex, face, face vertex and edge (as MJX pads a face's polygon): the
support, face and edge tests of MJX's convex collisions give the same answers; padded triangles
are degenerate, never hit by a ray.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from .parts import quat_matrix

__all__ = [
    "MESH_VERTICES",
    "MESH_FACES",
    "MESH_FACE_VERTICES",
    "MESH_EDGES",
    "simplified_hull",
    "convex_arrays",
    "hull_triangles",
    "TEMPLATE_MESH",
    "model_mesh",
]

MESH_VERTICES = 32
"""Most vertices of a mesh object's hull (a hull with more is simplified)."""
MESH_FACES = 2 * MESH_VERTICES - 4
"""A hull of V vertices has at most 2V - 4 triangles (MJX merges coplanar ones)."""
MESH_FACE_VERTICES = 20
"""Most vertices of a merged face (MJX's own bound)."""
MESH_EDGES = 3 * MESH_VERTICES - 6


def simplified_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, triangles)`` of the convex hull of ``points (N, 3)`` with at most
    :data:`MESH_VERTICES` vertices: beyond that, the hull of the hull's vertices farthest from
    each other (greedy farthest-point order from the two farthest apart), an inner
    approximation that keeps the extreme points."""
    import trimesh

    hull = trimesh.convex.convex_hull(np.asarray(points, float))
    v = np.asarray(hull.vertices)
    if len(v) > MESH_VERTICES:
        d2 = np.sum((v[:, None] - v[None]) ** 2, -1)
        i, j = np.unravel_index(np.argmax(d2), d2.shape)
        pick = [int(i), int(j)]
        near = np.minimum(d2[i], d2[j])
        while len(pick) < MESH_VERTICES:
            k = int(np.argmax(near))
            pick.append(k)
            near = np.minimum(near, d2[k])
        hull = trimesh.convex.convex_hull(v[pick])
    return np.asarray(hull.vertices, float), np.asarray(hull.faces, np.int64)


def _pad(a: np.ndarray, n: int, axis: int = 0) -> np.ndarray:
    if a.shape[axis] > n:
        raise ValueError(f"a mesh array of {a.shape[axis]} entries exceeds its bound {n}")
    widths = [(0, 0)] * a.ndim
    widths[axis] = (0, n - a.shape[axis])
    return np.pad(a, widths, mode="edge")


@functools.lru_cache(maxsize=256)
def _convex_cached(verts_bytes: bytes, faces_bytes: bytes, frame_bytes: bytes):
    from mujoco.mjx._src import mesh as mjx_mesh

    verts = np.frombuffer(verts_bytes).reshape(-1, 3)
    faces = np.frombuffer(faces_bytes, np.int64).reshape(-1, 3)
    frame = np.frombuffer(frame_bytes)
    xml = f"""<mujoco><asset><mesh name="m" vertex="{" ".join(f"{x:.9g}" for x in verts.ravel())}"
      face="{" ".join(str(int(i)) for i in faces.ravel())}"/></asset>
      <worldbody><geom type="mesh" mesh="m"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    c = mjx_mesh.convex(m, 0)
    # MuJoCo moves a mesh into its own frame (centroid, principal axes) and places the geom
    # there: from that frame into the object's, then into the geom frame of ``frame``
    Rc, pc = quat_matrix(m.geom_quat[0]), m.geom_pos[0]
    Rg, pg = quat_matrix(frame[3:]), frame[:3]
    R, t = Rg.T @ Rc, Rg.T @ (pc - pg)
    vert = np.asarray(c.vert) @ R.T + t
    face = np.asarray(c.face) @ R.T + t
    normal = np.asarray(c.face_normal) @ R.T
    edge, edge_normal = np.asarray(c.edge), np.asarray(c.edge_face_normal) @ R.T
    if face.shape[1] > MESH_FACE_VERTICES:  # a merged face beyond the bound: every k-th vertex
        face = face[:, :: face.shape[1] // MESH_FACE_VERTICES + 1]
    return (
        _pad(vert, MESH_VERTICES).astype(np.float32),
        _pad(_pad(face, MESH_FACE_VERTICES, axis=1), MESH_FACES).astype(np.float32),
        _pad(normal, MESH_FACES).astype(np.float32),
        _pad(edge, MESH_EDGES).astype(np.int32),
        _pad(edge_normal, MESH_EDGES).astype(np.float32),
    )


def convex_arrays(
    verts: np.ndarray, faces: np.ndarray, geom_pos=(0.0, 0.0, 0.0), geom_quat=(1.0, 0.0, 0.0, 0.0)
) -> tuple[np.ndarray, ...]:
    """MJX's convex collision data of the hull ``(verts, faces)`` (the object's frame) in the
    frame of a mesh geom at ``geom_pos``, ``geom_quat`` of the object's body (``mjx.Model``'s
    ``mesh_convex`` entry: vertices, face polygons, face normals, edges, edge face normals),
    each padded to its fixed bound."""
    verts = np.ascontiguousarray(verts, np.float64)
    faces = np.ascontiguousarray(faces, np.int64)
    frame = np.ascontiguousarray(np.r_[geom_pos, geom_quat], np.float64)
    return _convex_cached(verts.tobytes(), faces.tobytes(), frame.tobytes())


def hull_triangles(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(MESH_FACES, 3, 3)``: the hull's triangles, padded with degenerate ones (zeros)."""
    tri = np.asarray(verts, np.float32)[np.asarray(faces)]
    out = np.zeros((MESH_FACES, 3, 3), np.float32)
    out[: len(tri)] = tri
    return out


TEMPLATE_MESH = simplified_hull(
    np.array([[x, y, z] for x in (-0.03, 0.03) for y in (-0.03, 0.03) for z in (-0.05, 0.05)])
)
"""The mesh a shared mesh model is compiled with (a 6 x 6 x 10 cm box); each world replaces its
collision data and triangles with its object's."""


def model_mesh(model: mujoco.MjModel) -> tuple[np.ndarray, ...]:
    """``(vertices, triangles, geom_pos, geom_quat)`` of the model's ``object_mesh``: its
    vertices in the object's frame, and its geom's pose there."""
    g = model.geom("object_mesh").id
    mid = model.geom_dataid[g]
    v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
    R, p = quat_matrix(model.geom_quat[g]), np.asarray(model.geom_pos[g], np.float64)
    return (
        np.asarray(model.mesh_vert[v0 : v0 + nv], np.float64) @ R.T + p,
        np.asarray(model.mesh_face[f0 : f0 + nf], np.int64),
        p,
        np.asarray(model.geom_quat[g], np.float64),
    )
