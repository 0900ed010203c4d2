"""Benchmark perception: time per frame, and object recall on the real mOSD scenes.

Time per frame of ``gaussgrasp.perceive`` (plane, clusters, Gaussians; compile time apart), and
of ``gaussgrasp.perceive_frames`` (the same on the JAX device, frames already there) on a
Kinect frame (640 x 480, the mOSD scene test11) and on an SR4000-sized frame (176 x 144: the same
frame subsampled on the image grid, since no real SR4000 file is at hand), with
``grid_backend`` 'host' and 'jax', and ``split_touching`` on and off (on the device too). Beside it, in the same run
when Open3D is installed (an optional, benchmark-only dependency), Open3D's ``segment_plane``
(RANSAC) followed by ``cluster_dbscan`` on the points above the plane, with comparable settings
(1 cm inliers, 1.5 cm cluster tolerance, min 200 points; DBSCAN min_points 10).

Object recall (a labelled object counts as found when one perceived object has IoU >= 0.5 with
its pixels) over the 12 mOSD scenes, with and without the concave-crease split (on the host and,
through ``perceive_frames``, on the device).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gaussgrasp as gg  # noqa: E402
from benchmarks.common import device_info, hardware_name  # noqa: E402
from tests.realdata import REAL, mosd_labels, object_recall  # noqa: E402

ALL = [
    "learn0",
    "learn13",
    "learn33",
    "test0",
    "test11",
    "test16",
    "test31",
    "test36",
    "test39",
    "test45",
    "test55",
    "test62",
]
MERGED = ["test16", "test31", "test45", "test55", "test62"]


def timeit(fn, reps: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def open3d_frame(points: np.ndarray):
    import open3d as o3d

    flat = points.reshape(-1, 3)
    flat = flat[np.all(np.isfinite(flat), axis=1)].astype(np.float64)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(flat))
    plane, inliers = pcd.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=256)
    n, d = np.asarray(plane[:3]), plane[3]
    if d < 0:
        n, d = -n, -d  # toward the sensor
    h = flat @ n + d
    above = pcd.select_by_index(np.nonzero((h > 0.01) & (h < 0.6))[0])
    labels = np.asarray(above.cluster_dbscan(eps=0.015, min_points=10))
    sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, int)
    return int(np.sum(sizes >= 200))


def main(
    json_path: Path = Path("benchmarks/results/perception_cpu.json"),
    reps: int = 10,
    recall: bool = True,
) -> None:
    """Args:
    json_path: where the JSON goes; a markdown table goes beside it (.md).
    reps: timed repetitions per configuration (the median is reported).
    recall: also measure object recall over the 12 mOSD scenes.
    """
    kinect = gg.load_cloud(REAL / "mosd" / "test11.pcd")
    rows_i = np.linspace(0, 479, 144).round().astype(int)
    cols_i = np.linspace(0, 639, 176).round().astype(int)
    sr4000 = np.ascontiguousarray(kinect[rows_i][:, cols_i])
    frames = {"kinect 640x480": (kinect, 200), "sr4000 176x144": (sr4000, 20)}
    rows = []
    for name, (pts, min_points) in frames.items():
        for backend in ("host", "jax"):
            for split in (False, True):

                def run(pts=pts, backend=backend, split=split, min_points=min_points):
                    return gg.perceive(
                        pts, grid_backend=backend, split_touching=split, min_points=min_points
                    )

                first, warm = timeit(run, reps)
                k = run().num_objects
                rows.append(
                    dict(
                        frame=name,
                        method=f"gaussgrasp ({backend}{', split' if split else ''})",
                        first_s=first,
                        warm_ms=1e3 * warm,
                        objects=k,
                    )
                )
                print(
                    f"{name}: {rows[-1]['method']}: {1e3 * warm:.1f} ms warm ({first:.2f} s first), "
                    f"{k} objects",
                    flush=True,
                )
        for batch, split in ((1, False), (16, False), (1, True), (16, True)):
            stack = jax.device_put(np.stack([pts] * batch))

            def run_dev(stack=stack, min_points=min_points, split=split):
                return jax.block_until_ready(
                    gg.perceive_frames(stack, min_points=min_points, split_touching=split)
                )

            first, warm = timeit(run_dev, reps)
            k = int(run_dev().object_mask[0].sum())
            what = f"device, batch {batch}{', split' if split else ''}, per frame"
            rows.append(
                dict(
                    frame=name,
                    method=f"gaussgrasp perceive_frames ({what})",
                    first_s=first,
                    warm_ms=1e3 * warm / batch,
                    objects=k,
                )
            )
            print(
                f"{name}: {rows[-1]['method']}: {1e3 * warm / batch:.2f} ms per frame", flush=True
            )
        try:
            import open3d  # noqa: F401

            first, warm = timeit(lambda pts=pts: open3d_frame(pts), reps)
            rows.append(
                dict(
                    frame=name,
                    method="open3d segment_plane + cluster_dbscan",
                    first_s=first,
                    warm_ms=1e3 * warm,
                    objects=open3d_frame(pts),
                )
            )
            print(f"{name}: open3d: {1e3 * warm:.1f} ms", flush=True)
        except ImportError:
            print("open3d is not installed: no Open3D baseline in this run", flush=True)

    recall_rows = []
    if recall:
        for scene in ALL:
            pts, truth = gg.load_cloud(REAL / "mosd" / f"{scene}.pcd"), mosd_labels(scene)
            plain = object_recall(truth, gg.perceive(pts).labels)
            split = object_recall(truth, gg.perceive(pts, split_touching=True).labels)
            dev = gg.perceive_frames(pts, split_touching=True).labels
            device = object_recall(truth, np.asarray(dev))
            recall_rows.append(
                dict(
                    scene=scene,
                    objects=int(plain[1]),
                    found_plain=int(plain[0]),
                    found_split=int(split[0]),
                    found_split_device=int(device[0]),
                )
            )

    info = device_info()
    versions = dict(
        python=platform.python_version(),
        jax=jax.__version__,
        numpy=np.__version__,
        gaussgrasp=gg.__version__,
    )
    try:
        import open3d

        versions["open3d"] = open3d.__version__
    except ImportError:
        pass
    result = dict(
        device=info,
        versions=versions,
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        frames=rows,
        recall=recall_rows,
    )
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result, indent=2))
    hw = hardware_name(info)
    md = [
        f"# bench_perception on {info['platform']}: {hw}",
        "",
        f"{result['date']}; " + ", ".join(f"{k} {v}" for k, v in versions.items()),
        "",
        "## Time per frame (median, warm; first call includes compilation)",
        "",
        "| frame | method | warm ms | first s | objects |",
        "|---|---|---:|---:|---:|",
    ]
    md += [
        f"| {r['frame']} | {r['method']} | {r['warm_ms']:.1f} | {r['first_s']:.2f} | {r['objects']} |"
        for r in rows
    ]
    if recall_rows:
        md += [
            "",
            "## Object recall on the mOSD scenes (IoU >= 0.5)",
            "",
            "| scene | objects | Euclidean clusters | with the crease split | split on the device |",
            "|---|---:|---:|---:|---:|",
        ]
        md += [
            f"| {r['scene']} | {r['objects']} | {r['found_plain']} | {r['found_split']} "
            f"| {r['found_split_device']} |"
            for r in recall_rows
        ]
        for label, names in (("merged scenes", MERGED), ("all 12 scenes", ALL)):
            sel = [r for r in recall_rows if r["scene"] in names]
            t = sum(r["objects"] for r in sel)
            a, b, c = (
                sum(r[k] for r in sel) for k in ("found_plain", "found_split", "found_split_device")
            )
            md.append(
                f"| **{label}** | {t} | {a} ({100 * a / t:.0f}%) | {b} ({100 * b / t:.0f}%) "
                f"| {c} ({100 * c / t:.0f}%) |"
            )
    text = "\n".join(md) + "\n"
    json_path.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    tyro.cli(main)
