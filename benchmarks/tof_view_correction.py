"""Does the front-view correction of perceive() help? Measured on simulated SR4000 frames.

Random tables of 3 boxes and cylinders (5-9 cm wide, 10-22 cm tall, random yaw) are captured by
the simulated ToF camera (sim/tof.py, noise on) from random viewpoints; perceive() runs with and
without ``view_correction``, and each perceived Gaussian is compared with the true solid's
(mean and covariance of the uniform box or cylinder): horizontal mean error, and the relative
error of the covariance's horizontal 2x2 block.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gaussgrasp as gg  # noqa: E402
from gaussgrasp.objects import solid_covariance  # noqa: E402
from sim.tof import TableObject, capture, look_at, tabletop_model  # noqa: E402


def main(
    trials: int = 40,
    seed: int = 0,
    json_path: Path = Path("benchmarks/results/tof_view_correction.json"),
) -> None:
    """Args:
    trials: random tables (3 objects each).
    seed: random seed.
    json_path: JSON output; the markdown goes beside it.
    """
    rng = np.random.default_rng(seed)
    rows = {False: [], True: []}
    for trial in range(trials):
        objs = []
        for i in range(3):
            shape = str(rng.choice(["box", "cylinder"]))
            w = rng.uniform(0.05, 0.09)
            d = w if shape == "cylinder" else rng.uniform(0.04, 0.09)
            objs.append(
                TableObject(
                    shape,
                    (w, d, rng.uniform(0.1, 0.22)),
                    (-0.2 + 0.2 * i + rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.1)),
                    rng.uniform(0, np.pi),
                )
            )
        T = look_at([rng.uniform(-0.3, 0.3), -0.75, 1.3], [0.0, 0.05, 0.8])
        cloud = capture(tabletop_model(objs), T, jax.random.PRNGKey(seed * 1000 + trial))
        for vc in (False, True):
            res = gg.perceive(cloud, camera_to_world=T, min_points=30, view_correction=vc)
            means, covs = np.asarray(res.objects.mean), np.asarray(res.objects.cov)
            for o in objs:
                k = int(np.argmin(np.linalg.norm(means[:, :2] - o.xy, axis=1)))
                true_cov = solid_covariance(o.shape, o.size, o.yaw)[:2, :2]
                rows[vc].append(
                    dict(
                        shape=o.shape,
                        mean_err=float(np.linalg.norm(means[k, :2] - o.xy)),
                        cov_err=float(
                            np.linalg.norm(covs[k][:2, :2] - true_cov) / np.linalg.norm(true_cov)
                        ),
                    )
                )
    summary = {}
    for vc in (False, True):
        for shape in ("box", "cylinder", "all"):
            sel = [r for r in rows[vc] if shape == "all" or r["shape"] == shape]
            summary[f"{'corrected' if vc else 'plain'}/{shape}"] = dict(
                n=len(sel),
                mean_err_cm=100 * float(np.mean([r["mean_err"] for r in sel])),
                cov_rel_err=float(np.mean([r["cov_err"] for r in sel])),
            )
    out = dict(
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"), trials=trials, seed=seed, summary=summary
    )
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(out, indent=2))
    md = [
        f"# Front-view correction on simulated SR4000 frames ({trials} tables, 3 objects each, seed {seed})",
        "",
        "| objects | perceive | n | horizontal mean error (cm) | covariance error (horizontal, relative) |",
        "|---|---|---:|---:|---:|",
    ]
    for shape in ("box", "cylinder", "all"):
        for vc in ("plain", "corrected"):
            s = summary[f"{vc}/{shape}"]
            md.append(
                f"| {shape} | {vc} | {s['n']} | {s['mean_err_cm']:.2f} | {s['cov_rel_err']:.2f} |"
            )
    text = "\n".join(md) + "\n"
    json_path.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    tyro.cli(main)
