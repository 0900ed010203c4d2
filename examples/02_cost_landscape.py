"""The cost landscape over beta x delta for both alphas, from grasp_cost's broadcasting.

Evaluates the total cost of a grid of candidates in one call and saves an image per alpha (side
grasp alpha = 0, top grasp alpha = pi/2), marking the grasp that plan() chose.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import tyro

import gaussgrasp as gg
from gaussgrasp.objects import find_object


def main(obj: str = "Iced Tea box", out: Path = Path("gaussgrasp_out/cost_landscape.png")) -> None:
    """Args:
    obj: a built-in kitchen object (gaussgrasp.objects).
    out: where the picture goes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    o = find_object(obj)
    scene = gg.Scene.create([0.5, 0.0, o.height / 2], o.covariance(0.4))
    grasp = gg.plan(scene)
    betas = np.linspace(-math.pi / 2, math.pi / 2, 181)
    deltas = np.linspace(0.02, 0.25, 116)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, alpha, name in zip(
        axes, (0.0, math.pi / 2), ("side (alpha = 0)", "top (alpha = pi/2)"), strict=True
    ):
        cost = np.asarray(gg.grasp_cost(scene, alpha, betas[:, None], deltas[None, :]))
        im = ax.imshow(
            np.log10(np.where(np.isfinite(cost), cost, np.nan)).T,
            origin="lower",
            aspect="auto",
            extent=(
                math.degrees(betas[0]),
                math.degrees(betas[-1]),
                100 * deltas[0],
                100 * deltas[-1],
            ),
        )
        if abs(float(grasp.alpha) - alpha) < 1e-3:
            ax.plot(
                math.degrees(float(grasp.beta)),
                100 * float(grasp.delta),
                "r*",
                ms=14,
                label="plan()",
            )
            ax.legend()
        ax.set(title=f"{o.name}: log10 cost, {name}", xlabel="beta (deg)", ylabel="delta (cm)")
        fig.colorbar(im, ax=ax)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"saved {out.resolve()}")


if __name__ == "__main__":
    tyro.cli(main)
