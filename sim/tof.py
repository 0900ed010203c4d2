"""A simulated time-of-flight camera: ray casting of a MuJoCo scene at the SR4000's resolution.

``capture(model, T_world_camera, key)`` casts one ray per pixel of a 176 x 144 image
(``mujoco.mj_multiRay`` on the CPU, or ``mjx.ray`` vmapped over the pixels on device), then
applies a noise model a ToF user would recognize (:class:`ToFNoise`), and returns an organized
cloud ``(144, 176, 3)`` in the camera's optical frame (x right, y down, z forward, metres) with
NaN where the camera gives nothing, ready for ``gaussgrasp.perceive(cloud, camera_to_world=T)``.

Scenes are built by :func:`tabletop_model` from primitive objects standing on a table (with one
unused material: mjx.ray indexes the material table even for geoms without one). MJX's ray
caster has no cylinder, so a cylinder is a 32-sided prism mesh in both paths (the same geometry
for MuJoCo C and MJX).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = [
    "CameraIntrinsics",
    "SR4000",
    "ToFNoise",
    "TableObject",
    "tabletop_model",
    "look_at",
    "pixel_rays",
    "cast_cpu",
    "cast_mjx",
    "apply_noise",
    "geom_brightness",
    "capture",
]


@dataclasses.dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera: image size and field of view."""

    width: int
    height: int
    hfov_deg: float
    vfov_deg: float


SR4000 = CameraIntrinsics(width=176, height=144, hfov_deg=43.6, vfov_deg=34.6)
"""MESA SwissRanger SR4000 (standard field of view): 176 x 144 pixels, 43.6 x 34.6 degrees."""


@dataclasses.dataclass(frozen=True)
class ToFNoise:
    """The ToF noise model; every effect can be switched off by its parameter.

    - range noise along the ray, standard deviation ``sigma0 + sigma2 * r^2`` metres (grows with
      distance, as the SR4000's does with falling amplitude);
    - invalid pixels at grazing incidence: the angle between the ray and the surface normal
      (found from the neighbouring pixels) above ``grazing_deg``;
    - dark surfaces: a geom whose colour brightness (mean RGB) is below ``dark_brightness`` loses
      each pixel with probability ``1 - brightness / dark_brightness``;
    - mixed pixels at depth edges: a pixel whose 4-neighbour is more than ``edge_jump`` metres
      farther or nearer becomes, with probability ``mixed_probability``, a random blend of the
      two ranges (flying pixels between foreground and background).
    """

    sigma0: float = 0.002
    sigma2: float = 0.003
    grazing_deg: float = 80.0
    dark_brightness: float = 0.15
    edge_jump: float = 0.04
    mixed_probability: float = 0.5

    @staticmethod
    def off() -> ToFNoise:
        return ToFNoise(0.0, 0.0, 90.0, 0.0, math.inf, 0.0)


@dataclasses.dataclass(frozen=True)
class TableObject:
    """A primitive object standing upright on the table."""

    shape: str
    """'box' or 'cylinder'."""
    size: tuple[float, float, float]
    """Width (x), depth (y), height, metres (a cylinder: diameter, diameter, height)."""
    xy: tuple[float, float]
    """Centre on the table, world frame, metres."""
    yaw: float = 0.0
    """Rotation about the vertical, radians."""
    rgba: tuple[float, float, float, float] = (0.8, 0.3, 0.2, 1.0)


def tabletop_model(
    objects: Sequence[TableObject],
    table_height: float = 0.75,
    table_size: tuple[float, float] = (1.2, 0.8),
) -> mujoco.MjModel:
    """An MJCF scene: a floor, a table whose top is at ``table_height``, and the objects on it."""
    hx, hy = table_size[0] / 2, table_size[1] / 2
    assets, bodies = [], []
    for i, o in enumerate(objects):
        w, d, h = o.size
        z = table_height + h / 2
        rgba = " ".join(f"{c:g}" for c in o.rgba)
        quat = f"{math.cos(o.yaw / 2):.9g} 0 0 {math.sin(o.yaw / 2):.9g}"
        if o.shape == "box":
            geom = f'<geom type="box" size="{w / 2:g} {d / 2:g} {h / 2:g}" rgba="{rgba}"/>'
        elif o.shape == "cylinder":
            r = w / 2
            ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            ring = np.c_[r * np.cos(ang), r * np.sin(ang)]
            verts = np.concatenate(
                [np.c_[ring, np.full(32, -h / 2)], np.c_[ring, np.full(32, h / 2)]]
            )
            assets.append(
                f'<mesh name="cyl{i}" vertex="{" ".join(f"{v:.6g}" for v in verts.ravel())}"/>'
            )
            geom = f'<geom type="mesh" mesh="cyl{i}" rgba="{rgba}"/>'
        else:
            raise ValueError(f"object {i}: shape must be 'box' or 'cylinder'; got {o.shape!r}")
        bodies.append(
            f'<body name="obj{i}" pos="{o.xy[0]:g} {o.xy[1]:g} {z:g}" quat="{quat}">{geom}</body>'
        )
    xml = f"""
<mujoco model="tabletop">
  <asset><material name="unused" rgba="1 1 1 1"/>{"".join(assets)}</asset>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.5 0.5 0.5 1"/>
    <geom name="table" type="box" pos="0 0 {table_height - 0.02:g}" size="{hx:g} {hy:g} 0.02"
          rgba="0.6 0.45 0.3 1"/>
    {"".join(bodies)}
  </worldbody>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def look_at(
    eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)
) -> np.ndarray:
    """``T_world_camera`` (4x4) of an optical camera at ``eye`` looking at ``target``
    (camera x right, y down, z forward)."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def pixel_rays(cam: CameraIntrinsics = SR4000) -> np.ndarray:
    """Unit ray directions ``(H, W, 3)`` in the camera frame through the pixel centres."""
    fx = (cam.width / 2) / math.tan(math.radians(cam.hfov_deg) / 2)
    fy = (cam.height / 2) / math.tan(math.radians(cam.vfov_deg) / 2)
    u = (np.arange(cam.width) + 0.5 - cam.width / 2) / fx
    v = (np.arange(cam.height) + 0.5 - cam.height / 2) / fy
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, vv, np.ones_like(uu)], -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def cast_cpu(
    model: mujoco.MjModel,
    T_world_camera: np.ndarray,
    cam: CameraIntrinsics = SR4000,
    data: mujoco.MjData | None = None,
):
    """Ranges ``(H, W)`` (inf for no hit) and geom ids ``(H, W)`` (-1) by ``mujoco.mj_multiRay``."""
    if data is None:
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
    rays_world = pixel_rays(cam) @ T_world_camera[:3, :3].T
    n = cam.width * cam.height
    dist = np.zeros(n)
    geomid = np.zeros(n, np.int32)
    pnt = np.ascontiguousarray(T_world_camera[:3, 3], np.float64)
    vec = np.ascontiguousarray(rays_world.reshape(-1), np.float64)
    mujoco.mj_multiRay(model, data, pnt, vec, None, True, -1, geomid, dist, None, n, 1e6)
    dist = np.where(geomid >= 0, dist, np.inf)
    return dist.reshape(cam.height, cam.width), geomid.reshape(cam.height, cam.width)


def cast_mjx(mjx_model, mjx_data, T_world_camera, cam: CameraIntrinsics = SR4000):
    """The same as :func:`cast_cpu` by ``mjx.ray`` vmapped over the pixels (jit it, or vmap it
    over worlds); ``T_world_camera`` may be a traced array."""
    from mujoco import mjx

    T = jnp.asarray(T_world_camera)
    # MJX relies on implicit dtype and rank promotion; full float32 matmuls (GPUs default to TF32)
    with (
        jax.numpy_dtype_promotion("standard"),
        jax.numpy_rank_promotion("allow"),
        jax.default_matmul_precision("highest"),
    ):
        rays = jnp.asarray(pixel_rays(cam), T.dtype).reshape(-1, 3) @ T[:3, :3].T
        dist, geomid = jax.vmap(lambda v: mjx.ray(mjx_model, mjx_data, T[:3, 3], v))(rays)
    dist = jnp.where(geomid >= 0, dist, jnp.inf)
    return dist.reshape(cam.height, cam.width), geomid.reshape(cam.height, cam.width)


def apply_noise(key, dist, geomid, brightness, noise: ToFNoise, cam: CameraIntrinsics = SR4000):
    """The ToF effects of :class:`ToFNoise` on ranges ``(H, W)`` from a ray cast; returns the
    camera-frame cloud ``(H, W, 3)``, NaN where the camera gives nothing. ``brightness`` (n_geom,)
    is each geom's mean RGB. Pure JAX: jit and vmap it."""
    rays = jnp.asarray(pixel_rays(cam), jnp.float32)
    hit = jnp.isfinite(dist)
    r = jnp.where(hit, dist, 0.0).astype(jnp.float32)
    k_mix, k_w, k_dark, k_range = jax.random.split(key, 4)
    # mixed pixels at depth edges: blend with the most different 4-neighbour
    pad = jnp.pad(jnp.where(hit, r, 1e3), 1, mode="edge")
    H, W = r.shape
    nbrs = jnp.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
    jump = jnp.abs(nbrs - jnp.where(hit, r, 1e3)[None])
    far = jnp.argmax(jump, axis=0)
    other = jnp.take_along_axis(nbrs, far[None], axis=0)[0]
    edge = hit & (jnp.max(jump, axis=0) > noise.edge_jump) & (other < 1e3)
    mix = edge & (jax.random.uniform(k_mix, r.shape) < noise.mixed_probability)
    w = jax.random.uniform(k_w, r.shape)
    r = jnp.where(mix, w * r + (1 - w) * other, r)
    # grazing incidence, from the normal of the noise-free surface
    p = rays * r[..., None]
    dx = jnp.pad(p[:, 2:] - p[:, :-2], ((0, 0), (1, 1), (0, 0)), mode="edge")
    dy = jnp.pad(p[2:] - p[:-2], ((1, 1), (0, 0), (0, 0)), mode="edge")
    nrm = jnp.cross(dx, dy)
    nlen = jnp.linalg.norm(nrm, axis=-1)
    cos_inc = jnp.abs(jnp.sum(nrm * rays, -1)) / jnp.where(nlen > 0, nlen, 1.0)
    grazing = (nlen > 0) & (cos_inc < jnp.cos(jnp.radians(noise.grazing_deg)))
    # dark surfaces (the noise's fields may be traced: one program for every noise setting)
    b = jnp.asarray(brightness, jnp.float32)[jnp.clip(geomid, 0, None)]
    dark_b = noise.dark_brightness
    keep_p = jnp.where(dark_b > 0, jnp.clip(b / jnp.where(dark_b > 0, dark_b, 1.0), 0.0, 1.0), 1.0)
    dark = jax.random.uniform(k_dark, r.shape) > keep_p
    # range noise
    sigma = noise.sigma0 + noise.sigma2 * r * r
    r = r + sigma * jax.random.normal(k_range, r.shape)
    valid = hit & ~grazing & ~dark
    return jnp.where(valid[..., None], rays * r[..., None], jnp.nan)


def geom_brightness(model: mujoco.MjModel) -> np.ndarray:
    """Mean RGB of each geom's colour (its material's if it has one)."""
    rgba = np.array(model.geom_rgba)
    has_mat = model.geom_matid >= 0
    rgba[has_mat] = model.mat_rgba[model.geom_matid[has_mat]]
    return rgba[:, :3].mean(1)


def capture(
    model: mujoco.MjModel,
    T_world_camera: np.ndarray,
    key,
    noise: ToFNoise = ToFNoise(),
    cam: CameraIntrinsics = SR4000,
    backend: str = "cpu",
) -> np.ndarray:
    """One noisy ToF frame of ``model`` seen from ``T_world_camera``: ``(H, W, 3)`` camera frame.

    ``backend`` 'cpu' casts with MuJoCo C (``mj_multiRay``), 'mjx' with ``mjx.ray``."""
    if backend == "cpu":
        dist, geomid = cast_cpu(model, T_world_camera, cam)
    elif backend == "mjx":
        from mujoco import mjx

        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)  # geom poses (mjx.forward needs a model with DoFs)
        m, d = mjx.put_model(model), mjx.put_data(model, data)
        dist, geomid = _cast_mjx_jit(m, d, jnp.asarray(T_world_camera, jnp.float32), cam)
    else:
        raise ValueError(f"backend must be 'cpu' or 'mjx'; got {backend!r}")
    cloud = _apply_noise_jit(
        key, jnp.asarray(dist), jnp.asarray(geomid), geom_brightness(model), noise, cam
    )
    return np.asarray(cloud)


_apply_noise_jit = jax.jit(apply_noise, static_argnames=("noise", "cam"))
_cast_mjx_jit = jax.jit(cast_mjx, static_argnames=("cam",))
