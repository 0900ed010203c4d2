"""VGN's network (Breyer, Chung, Ott, Siegwart, Nieto: "Volumetric Grasping Network", CoRL 2020)
written in JAX, its released weights loaded into it, and its grasp detection.

The network (``ethz-asl/vgn``, ``src/vgn/networks.py``, ``ConvNet``): a 40^3 TSDF of a 30 cm
workspace in, three 40^3 volumes out, per voxel the grasp quality (sigmoid), the gripper's
orientation (a unit quaternion, x y z w) and the opening width (in voxels). An encoder of three
stride-2 3-D convolutions (16, 32, 64 filters; kernels 5, 3, 3; 40 -> 20 -> 10 -> 5), a decoder of
three convolutions (64, 32, 16; kernels 3, 3, 5) each followed by a nearest-neighbour upsampling
(5 -> 10 -> 20 -> 40), then three 5^3 convolutions for the heads; ReLU after every encoder and
decoder convolution; every convolution zero-padded by half its kernel.

The weights: ``vgn_conv.pth`` (BSD-3-Clause, Copyright ETH Zurich, Autonomous Systems Lab;
``ethz-asl/vgn`` commit b47ab53, ``assets/models/vgn_conv.pth``, 1.26 MB). :func:`load_weights`
reads it with ``torch.load(..., weights_only=True)`` (PyTorch: the ``peer`` extra) or reads the
``.npz`` that :func:`convert` writes from it. Nothing is downloaded, nothing vendored.

The detection (:func:`detect`) follows the VGN code that GIGA (Jiang et al., RSS 2021) ran for the
numbers this project sets beside its own (``src/vgn/detection.py`` of VGN's CoRL release,
``process`` and ``select``): the quality volume smoothed by a Gaussian of one voxel (``nearest``
edges); voxels more than two dilations from observed free space, or inside the surface, zeroed;
predicted widths under 1.33 or over 9.33 voxels zeroed; then a quality threshold of 0.9 and a
non-maximum suppression by a maximum filter of 4 voxels. GIGA's ``best`` and ``force``
options: the grasps sorted by quality, and with ``force`` (when no voxel passes 0.9) the single
best local maximum above 0.5. b47ab53's own ``select_local_maxima`` differs (a filter of 3, no
width test); the CoRL version is the one their published tables used.

Frames: voxel ``(i, j, k)`` is the point ``(i, j, k) * voxel_size`` of the TSDF's frame (its
corner at the origin, x y z along i j k), as VGN's ``from_voxel_coordinates`` places grasps; the
grasp's z axis is the approach, its y axis the fingers' closing direction (the Panda hand's
finger joints slide along y), the opening ``width`` in metres.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

__all__ = [
    "RESOLUTION",
    "SIZE",
    "VOXEL",
    "LAYERS",
    "load_weights",
    "convert",
    "predict",
    "VGNOutput",
    "VGNGrasps",
    "detect",
]

RESOLUTION = 40
"""Voxels along each side of the network's input."""
SIZE = 0.3
"""The workspace's side (metres) that the TSDF spans."""
VOXEL = SIZE / RESOLUTION
"""One voxel's side, 7.5 mm."""

# name, (out, in, kernel), stride: the state dict's convolutions in the order they run
LAYERS: tuple[tuple[str, tuple[int, int, int], int], ...] = (
    ("encoder.conv1", (16, 1, 5), 2),
    ("encoder.conv2", (32, 16, 3), 2),
    ("encoder.conv3", (64, 32, 3), 2),
    ("decoder.conv1", (64, 64, 3), 1),
    ("decoder.conv2", (32, 64, 3), 1),
    ("decoder.conv3", (16, 32, 5), 1),
    ("conv_qual", (1, 16, 5), 1),
    ("conv_rot", (4, 16, 5), 1),
    ("conv_width", (1, 16, 5), 1),
)


def _expected() -> dict[str, tuple[int, ...]]:
    out = {}
    for name, (o, i, k), _ in LAYERS:
        out[f"{name}.weight"] = (o, i, k, k, k)
        out[f"{name}.bias"] = (o,)
    return out


def load_weights(path: str | Path) -> dict[str, np.ndarray]:
    """VGN's weights as float32 arrays by their PyTorch names (``encoder.conv1.weight``, ...),
    from the released ``.pth`` (needs PyTorch: ``pip install -e '.[peer]'``) or from a ``.npz``
    written by :func:`convert`. Checked against the architecture: a missing, extra or misshapen
    array is an error that names it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"VGN weights not found at {str(path)!r}: give the path of vgn_conv.pth (ethz-asl/vgn "
            "commit b47ab53, assets/models/vgn_conv.pth) or of a .npz written by "
            "sim.peers.vgn.convert"
        )
    if path.suffix == ".npz":
        with np.load(path) as f:
            raw = {k: np.asarray(f[k]) for k in f.files}
    else:
        try:
            import torch
        except ImportError as e:
            raise ImportError(
                f"reading {path.name} needs PyTorch (pip install -e '.[peer]'), or convert it "
                "once where PyTorch is installed: python -m sim.peers.vgn in.pth out.npz"
            ) from e
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # a corrupt or foreign file
            raise ValueError(f"{path} is not a PyTorch state dict PyTorch can read: {e}") from e
        if not isinstance(state, dict):
            raise ValueError(f"{path} holds a {type(state).__name__}, not a state dict")
        raw = {k: v.detach().cpu().numpy() for k, v in state.items()}
    expected = _expected()
    missing = sorted(set(expected) - set(raw))
    extra = sorted(set(raw) - set(expected))
    if missing or extra:
        raise ValueError(
            f"{path} is not VGN's ConvNet: missing {missing or 'nothing'}, unexpected "
            f"{extra or 'nothing'}"
        )
    for k, shape in expected.items():
        if tuple(raw[k].shape) != shape:
            raise ValueError(f"{path}: {k} has shape {tuple(raw[k].shape)}, expected {shape}")
        if not np.all(np.isfinite(raw[k])):
            raise ValueError(f"{path}: {k} contains NaN or inf")
    return {k: raw[k].astype(np.float32) for k in expected}


def convert(src: str | Path, dst: str | Path) -> Path:
    """Write the weights of ``src`` (the ``.pth``) to the ``.npz`` ``dst``, which
    :func:`load_weights` reads without PyTorch."""
    weights = load_weights(src)
    dst = Path(dst)
    np.savez(dst, **weights)
    return dst


def _conv(x, w, b, stride: int):
    """A 3-D convolution like ``nn.Conv3d(padding=k // 2)``: ``x (batch, C, D, H, W)``."""
    k = w.shape[-1]
    y = jax.lax.conv_general_dilated(
        x,
        w,
        window_strides=(stride,) * 3,
        padding=[(k // 2, k // 2)] * 3,
        dimension_numbers=("NCDHW", "OIDHW", "NCDHW"),
        precision=jax.lax.Precision.HIGHEST,
    )
    return y + b[None, :, None, None, None]


def _upsample2(x):
    """``F.interpolate(x, 2 * n)`` (nearest): every voxel repeated twice along D, H, W."""
    for ax in (2, 3, 4):
        x = jnp.repeat(x, 2, axis=ax)
    return x


@jax.jit
def _forward(params: dict, tsdf):
    p = params
    x = tsdf[:, None]
    for name in ("encoder.conv1", "encoder.conv2", "encoder.conv3"):
        x = jax.nn.relu(_conv(x, p[f"{name}.weight"], p[f"{name}.bias"], 2))
    for name in ("decoder.conv1", "decoder.conv2", "decoder.conv3"):
        x = _upsample2(jax.nn.relu(_conv(x, p[f"{name}.weight"], p[f"{name}.bias"], 1)))
    qual = jax.nn.sigmoid(_conv(x, p["conv_qual.weight"], p["conv_qual.bias"], 1))[:, 0]
    rot = _conv(x, p["conv_rot.weight"], p["conv_rot.bias"], 1)
    rot = rot / jnp.maximum(jnp.linalg.norm(rot, axis=1, keepdims=True), 1e-12)  # F.normalize
    width = _conv(x, p["conv_width.weight"], p["conv_width.bias"], 1)[:, 0]
    return qual, jnp.moveaxis(rot, 1, -1), width


@dataclasses.dataclass(frozen=True)
class VGNOutput:
    """The network's volumes for a batch of TSDFs: ``qual (batch, 40, 40, 40)`` in [0, 1],
    ``rot (batch, 40, 40, 40, 4)`` unit quaternions (x y z w), ``width (batch, 40, 40, 40)`` in
    voxels."""

    qual: np.ndarray
    rot: np.ndarray
    width: np.ndarray


def predict(weights: dict, tsdf) -> VGNOutput:
    """The network on ``tsdf (40, 40, 40)`` or ``(batch, 40, 40, 40)`` (VGN's grid: 0 unseen,
    ~1 free space, 0.5 the surface, ~0 behind it; :func:`sim.peers.tsdf.fuse` makes one)."""
    t = np.asarray(tsdf, np.float32)
    single = t.ndim == 3
    if single:
        t = t[None]
    if t.ndim != 4 or t.shape[1:] != (RESOLUTION,) * 3:
        raise ValueError(
            f"tsdf must have shape (40, 40, 40) or (batch, 40, 40, 40); got {np.shape(tsdf)}"
        )
    if not np.all(np.isfinite(t)):
        raise ValueError("tsdf contains NaN or inf")
    params = {k: jnp.asarray(v) for k, v in weights.items()}
    qual, rot, width = (np.asarray(a) for a in _forward(params, jnp.asarray(t)))
    if single:
        qual, rot, width = qual[0], rot[0], width[0]
    return VGNOutput(qual, rot, width)


@dataclasses.dataclass(frozen=True)
class VGNGrasps:
    """Detected grasps of one TSDF, best first (or in VGN's shuffled order): ``position (n, 3)``
    in the TSDF's frame (metres), ``quat (n, 4)`` x y z w (z the approach, y the closing),
    ``width (n,)`` metres, ``quality (n,)``, ``index (n, 3)`` the voxels. Empty (``n = 0``) where
    nothing passes the threshold."""

    position: np.ndarray
    quat: np.ndarray
    width: np.ndarray
    quality: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.quality)

    def matrices(self) -> np.ndarray:
        """``(n, 4, 4)`` poses in the TSDF's frame."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        if len(self):
            T[:, :3, :3] = Rotation.from_quat(self.quat).as_matrix()
            T[:, :3, 3] = self.position
        return T


def _processed_quality(tsdf: np.ndarray, out: VGNOutput, sigma, min_width, max_width):
    qual = ndimage.gaussian_filter(out.qual, sigma=sigma, mode="nearest")
    outside = tsdf > 0.5
    inside = (tsdf > 1e-3) & (tsdf < 0.5)
    valid = ndimage.binary_dilation(outside, iterations=2, mask=~inside)
    qual = np.where(valid, qual, 0.0)
    return np.where((out.width < min_width) | (out.width > max_width), 0.0, qual)


def detect(
    tsdf,
    out: VGNOutput,
    *,
    threshold: float = 0.9,
    max_filter_size: int = 4,
    sigma: float = 1.0,
    min_width: float = 1.33,
    max_width: float = 9.33,
    order: str = "best",
    force: bool = False,
    low_threshold: float = 0.5,
    rng: np.random.Generator | None = None,
    voxel_size: float = VOXEL,
) -> VGNGrasps:
    """VGN's grasps from one TSDF and the network's output on it (see the module's text).

    ``order``: ``'best'`` (GIGA's ``--best``: highest quality first) or ``'random'`` (VGN's
    shuffle; ``rng`` draws it). ``force`` (GIGA's ``--force``): where no voxel passes
    ``threshold``, the one best local maximum above ``low_threshold``.
    """
    tsdf = np.asarray(tsdf, np.float32)
    if tsdf.shape != (RESOLUTION,) * 3 or out.qual.shape != tsdf.shape:
        raise ValueError(
            f"detect takes one TSDF (40, 40, 40) and its output; got {tsdf.shape} and "
            f"{out.qual.shape}"
        )
    if order not in ("best", "random"):
        raise ValueError(f"order must be 'best' or 'random'; got {order!r}")
    qual = _processed_quality(tsdf, out, sigma, min_width, max_width)
    best_only = False
    if force and not np.any(qual >= threshold):
        qual = np.where(qual < low_threshold, 0.0, qual)
        best_only = True
    else:
        qual = np.where(qual < threshold, 0.0, qual)
    peak = ndimage.maximum_filter(qual, size=max_filter_size)
    qual = np.where(qual == peak, qual, 0.0)
    idx = np.argwhere(qual > 0)
    q = qual[tuple(idx.T)]
    if order == "best":
        perm = np.argsort(-q, kind="stable")
    else:
        perm = (rng or np.random.default_rng()).permutation(len(q))
    idx, q = idx[perm], q[perm]
    if best_only:
        idx, q = idx[:1], q[:1]
    i, j, k = idx.T if len(idx) else (np.zeros(0, int),) * 3
    return VGNGrasps(
        position=idx.astype(np.float64) * voxel_size,
        quat=out.rot[i, j, k].astype(np.float64),
        width=out.width[i, j, k].astype(np.float64) * voxel_size,
        quality=q.astype(np.float64),
        index=idx,
    )


def main() -> None:
    """``python -m sim.peers.vgn IN.pth OUT.npz``: the weights converted for use without
    PyTorch."""
    import sys

    if len(sys.argv) != 3:
        raise SystemExit("usage: python -m sim.peers.vgn vgn_conv.pth vgn_conv.npz")
    print(f"wrote {convert(sys.argv[1], sys.argv[2])}")


if __name__ == "__main__":
    main()
