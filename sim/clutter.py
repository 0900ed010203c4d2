"""What a trial did to the clutter: each free neighbour's displacement and tilt from the trial's
start to its end, whether it toppled or moved (:func:`disturbance`), on the host. The thresholds
are the issue's: toppled = tilted over 30 degrees or off the table; moved = displaced over 2 cm
(a neighbour that toppled also counts as moved where it travelled that far)."""

from __future__ import annotations

import numpy as np

from .parts import quat_matrix

__all__ = ["TOPPLE_DEG", "MOVED_M", "Disturbance", "disturbance", "tilt_deg"]

TOPPLE_DEG = 30.0
"""A neighbour tilted more than this (degrees) from its start has toppled."""
MOVED_M = 0.02
"""A neighbour displaced more than this (metres, its centre) has moved."""
TABLE_HALF = (0.6, 0.45)
"""The table's half extents in x and y (metres; ``sim.models``' plane): a neighbour whose centre
ends outside them, or below the table top, fell off."""


def tilt_deg(q_start, q_end) -> np.ndarray:
    """Degrees between the up direction a body had at the start and the one it has at the end
    (its world-frame rotation from ``q_start`` to ``q_end``, quaternions ``(..., 4)`` w x y z,
    applied to the vertical): 0 for a pure turn about the vertical."""
    qs, qe = np.asarray(q_start, float), np.asarray(q_end, float)
    out = np.zeros(qs.shape[:-1])
    for i in np.ndindex(out.shape):
        up_body_start = quat_matrix(qs[i]).T[:, 2]  # world z in the body's frame at the start
        up_body_end = quat_matrix(qe[i]).T[:, 2]
        out[i] = np.degrees(np.arccos(np.clip(up_body_start @ up_body_end, -1.0, 1.0)))
    return out


class Disturbance(dict):
    """Per trial and neighbour (``(trial, neighbour)`` arrays): 'used', 'displacement' (m),
    'tilt_deg', 'fell_off', 'toppled', 'moved'."""


def disturbance(start, end, used, table_z: float = 0.75) -> Disturbance:
    """The measures of :class:`Disturbance` from the neighbours' free joints at the trial's
    ``start`` and ``end`` (``(trial, neighbour, 7)``; ``used``: ``(trial, neighbour)``, the
    neighbours that stood in the world). A non-finite end counts as toppled and moved."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    used = np.asarray(used, bool)
    finite = np.all(np.isfinite(end), axis=-1)
    safe = np.where(finite[..., None], end, start)
    disp = np.linalg.norm(safe[..., :3] - start[..., :3], axis=-1)
    tilt = tilt_deg(start[..., 3:], safe[..., 3:])
    off = (
        (np.abs(safe[..., 0]) > TABLE_HALF[0])
        | (np.abs(safe[..., 1]) > TABLE_HALF[1])
        | (safe[..., 2] < table_z)
    )
    toppled = used & (~finite | (tilt > TOPPLE_DEG) | off)
    moved = used & (~finite | (disp > MOVED_M))
    return Disturbance(
        used=used,
        displacement=np.where(used, disp, 0.0),
        tilt_deg=np.where(used, tilt, 0.0),
        fell_off=used & off,
        toppled=toppled,
        moved=moved,
    )
