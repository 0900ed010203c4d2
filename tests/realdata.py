"""Access to the shared real sensor clouds (../shared/data/real/, see its README)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# ../shared beside the checkout (as laid for sessions and CI); else ./shared inside it (a machine
# that receives only the checkout)
_CANDIDATES = (ROOT.parent / "shared" / "data" / "real", ROOT / "shared" / "data" / "real")
REAL = next((p for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0])

needs_real_data = pytest.mark.skipif(
    not REAL.is_dir(), reason=f"real sensor data not found at {REAL}"
)


def mosd_labels(name: str) -> np.ndarray:
    """Per-pixel ground-truth labels (480, 640) of an mOSD scene: 0 invalid, 1-9 table, 10k+ object k."""
    import pypcd4

    pc = pypcd4.PointCloud.from_path(REAL / "mosd" / f"{name}.pcd")
    return pc.numpy(("label",))[:, 0].astype(np.int64).reshape(480, 640)


def mosd_stats() -> dict[str, dict[str, str]]:
    lines = (REAL / "mosd" / "scene_stats.tsv").read_text().splitlines()
    head = lines[0].split("\t")
    out = {}
    for line in lines[1:]:
        row = dict(zip(head, line.split("\t"), strict=True))
        out[Path(row["file"]).stem] = row
    return out


def object_recall(labels_true: np.ndarray, labels_ours: np.ndarray) -> tuple[int, int]:
    """(found, total): true mOSD objects matched by one of ours with IoU >= 0.5 (pixel sets)."""
    objs = sorted({int(v) // 10 for v in labels_true[labels_true >= 20].ravel()})
    found = 0
    for o in objs:
        m = labels_true // 10 == o
        ious = [
            np.sum(m & (labels_ours == k)) / np.sum(m | (labels_ours == k))
            for k in np.unique(labels_ours[m])
            if k > 0
        ]
        found += max(ious, default=0.0) >= 0.5
    return found, len(objs)
