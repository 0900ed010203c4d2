"""Host-side loading of point clouds: ``load_cloud(path)``.

Reads ``.pcd`` (every PCL encoding, through the maintained ``pypcd4`` reader), ``.ply`` (through
``trimesh``) and ``.npy`` / ``.npz`` (key ``points``, or the only array). Organized clouds keep
their ``(H, W, 3)`` shape: a PCD with ``height > 1``, or an array saved with that shape. Invalid
points stay NaN. Coordinates are returned as float32 metres in the file's own frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["load_cloud", "CloudError"]


class CloudError(ValueError):
    """A point cloud that cannot be read or used; the message names the file or the problem."""


MAX_FLOAT32 = float(np.finfo(np.float32).max)


def _check_xyz(arr: np.ndarray, source: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        raise CloudError(f"{source}: expected points of shape (N, 3) or (H, W, 3); got {arr.shape}")
    if np.iscomplexobj(arr):
        raise CloudError(f"{source}: point coordinates must be real numbers; got dtype {arr.dtype}")
    if not np.issubdtype(arr.dtype, np.number):
        raise CloudError(f"{source}: point coordinates must be numbers; got dtype {arr.dtype}")
    if arr.dtype.itemsize > 4 and arr.size:
        finite = np.isfinite(arr)
        big = float(np.max(np.abs(np.where(finite, arr, 0))))
        if big > MAX_FLOAT32:
            raise CloudError(
                f"{source}: coordinates up to {big:.3g} do not fit float32 (at most "
                f"{MAX_FLOAT32:.3g}); is the file in metres?"
            )
    return arr.astype(np.float32, copy=False)


def _load_pcd(path: Path) -> np.ndarray:
    import pypcd4

    pc = pypcd4.PointCloud.from_path(path)
    fields = pc.fields
    if not all(f in fields for f in ("x", "y", "z")):
        raise CloudError(f"{path}: the PCD has no x, y, z fields (fields: {fields})")
    xyz = pc.numpy(("x", "y", "z")).astype(np.float32)
    w, h = int(pc.metadata.width), int(pc.metadata.height)
    claimed = int(pc.metadata.points)
    if claimed != len(xyz):
        raise CloudError(
            f"{path}: the header says {claimed} points but the file holds {len(xyz)} (truncated?)"
        )
    if h > 1 and w * h == len(xyz):
        xyz = xyz.reshape(h, w, 3)
    return xyz


def _load_ply(path: Path) -> np.ndarray:
    import trimesh

    geom = trimesh.load(path, process=False)
    verts = getattr(geom, "vertices", None)
    if verts is None:
        raise CloudError(f"{path}: the PLY holds no vertices")
    return np.asarray(verts, np.float32)


def _load_numpy(path: Path) -> np.ndarray:
    data = np.load(path, allow_pickle=False)
    if isinstance(data, np.lib.npyio.NpzFile):
        with data:
            keys = list(data.keys())
            if "points" in keys:
                return data["points"]
            if len(keys) == 1:
                return data[keys[0]]
            raise CloudError(
                f"{path}: an .npz needs a 'points' array or a single array; has {keys}"
            )
    return data


def load_cloud(path: str | Path) -> np.ndarray:
    """Read a point cloud file into ``(N, 3)`` or organized ``(H, W, 3)`` float32 metres.

    Raises:
        TypeError: ``path`` is not a ``str`` or ``pathlib.Path`` (an array is not a path:
            ``gaussgrasp.perceive`` takes arrays directly).
        FileNotFoundError: the file does not exist.
        CloudError: the file cannot be parsed, has no x/y/z, holds fewer or more points than
            its header says, has an unsupported suffix, or holds values beyond float32.
    """
    if not isinstance(path, (str, Path)) or isinstance(path, bytes):
        raise TypeError(
            f"load_cloud takes a file path (str or pathlib.Path); got {type(path).__name__}"
        )
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no point cloud file at {path}")
    suffix = path.suffix.lower()
    readers = {".pcd": _load_pcd, ".ply": _load_ply, ".npy": _load_numpy, ".npz": _load_numpy}
    if suffix not in readers:
        raise CloudError(f"{path}: unsupported suffix {suffix!r}; use .pcd, .ply, .npy or .npz")
    try:
        arr = readers[suffix](path)
    except CloudError:
        raise
    except Exception as e:  # the readers raise many kinds of errors on corrupt files
        said = (str(e).strip().splitlines() or [""])[0]  # one line (pydantic lists every field)
        raise CloudError(
            f"{path}: could not read it as {suffix}: {type(e).__name__}: {said}"
        ) from e
    return _check_xyz(arr, str(path))
