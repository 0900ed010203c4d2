"""Benchmark the planner: candidate evaluations per second and plan() latency.

Measures, on whatever JAX device is the default (CPU or GPU):

- the dense sweep (every candidate's full Eq. 1-13 cost, then the best one picked) for 0/4/16/64
  obstacles (plus a target: 1/5/17/65 Gaussians, and 8 Gaussians for the GPU target) and about
  1e3 ... 1e6 candidates; compile time reported apart from the warm run time;
- beside it, in the same run, two vectorized NumPy versions (float64): ``numpy_naive`` builds
  every candidate's 10 points and solves each Gaussian's Mahalanobis term; ``numpy_factored``
  uses the same per-(alpha, beta) factorization as the JAX sweep (quadratic in delta), so it is
  the same algorithm without XLA; and the loop-by-loop reference of ``tests/reference.py`` on a
  few hundred candidates;
- ``plan()`` warm latency (sweep of 20k candidates + refinement + the Grasp) for a target with
  0/4/10/16/64 obstacles, and for an inclined one (a lying object tipped 35 degrees, whose alpha
  is swept continuously) with 4/10, and its compile time;
- ``gg.grasp_cost``, the API research code calls, on a user's scene (4 obstacles, the default
  16 slots): a beta x delta grid and as many scattered candidates, warm (validation included),
  beside the per-candidate ``candidate_cost`` it used to vmap (``candidate_cost_vmap``).

Results go to ``--json`` and a markdown table beside it, with the hardware and versions.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import gaussgrasp as gg  # noqa: E402
from benchmarks.common import device_info, hardware_name  # noqa: E402
from gaussgrasp.plan import SearchParams, make_grid, sweep  # noqa: E402
from tests import reference as ref  # noqa: E402

HAND = gg.HandModel.default()


def scene_with(n_obs: int, seed: int = 0) -> tuple[gg.Scene, tuple]:
    rng = np.random.default_rng(seed)
    t = np.array([0.0, 0.0, 0.1])
    t_cov = np.diag([0.03, 0.025, 0.07]) ** 2
    ang = rng.uniform(0, 2 * math.pi, n_obs)
    rad = rng.uniform(0.08, 0.35, n_obs)
    o = np.c_[t[0] + rad * np.cos(ang), t[1] + rad * np.sin(ang), rng.uniform(0.05, 0.12, n_obs)]
    o_cov = (
        np.stack([ref.random_cov(rng, 0.015, 0.06) for _ in range(n_obs)])
        if n_obs
        else np.zeros((0, 3, 3))
    )
    scene = gg.Scene.create(t, t_cov, o, o_cov, 0.0, max_obstacles=max(n_obs, 1))
    return scene, (t, t_cov, o, o_cov)


def timeit(fn, *, min_time: float = 0.5, max_reps: int = 200) -> float:
    """Median seconds of ``fn()`` (which must block), after one warm-up call."""
    fn()
    times = []
    start = time.perf_counter()
    while len(times) < max_reps and (time.perf_counter() - start < min_time or len(times) < 5):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# ---------------------------------------------------------------- NumPy baselines (float64)


def np_axes(grid, params):
    alphas = (
        np.array([0.0, math.pi / 2])
        if grid.n_alpha == 2
        else np.linspace(0, math.pi / 2, grid.n_alpha)
    )
    lo, hi = float(params.beta_min), float(params.beta_max)
    betas = lo + (hi - lo) * np.arange(grid.n_beta) / grid.n_beta
    c = params.cost
    deltas = np.linspace(float(c.delta_min), float(c.delta_max), grid.n_delta)
    return alphas, betas, deltas


def np_rotations(alphas, betas):
    a, b = np.meshgrid(alphas, betas, indexing="ij")
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    x = np.stack([cb, sb, np.zeros_like(cb)], -1)
    y = np.stack([sa * sb, -sa * cb, -ca], -1)
    z = np.stack([-ca * sb, ca * cb, -sa], -1)
    return np.stack([x, y, z], -1)  # (A, B, 3, 3)


def np_gaussians(raw):
    t, t_cov, o, o_cov = raw
    means = np.concatenate([t[None], o.reshape(-1, 3)])
    covs = np.concatenate([t_cov[None], o_cov.reshape(-1, 3, 3)])
    chol = np.linalg.cholesky(covs)
    W = np.linalg.solve(chol, np.broadcast_to(np.eye(3), covs.shape))
    log_norm = 1.5 * math.log(2 * math.pi) + np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)
    return means, W, log_norm


def numpy_naive(raw, grid, params, table_z=0.0, chunk=20_000):
    """Every candidate's 10 world points, then each Gaussian's whitened distance; float64."""
    alphas, betas, deltas = np_axes(grid, params)
    R = np_rotations(alphas, betas).reshape(-1, 1, 3, 3)
    R = np.broadcast_to(R, (R.shape[0], len(deltas), 3, 3)).reshape(-1, 3, 3)
    d_all = np.broadcast_to(deltas, (len(alphas) * len(betas), len(deltas))).reshape(-1)
    means, W, log_norm = np_gaussians(raw)
    pts_h = np.asarray(HAND.points, np.float64)
    c = params.cost
    best = np.inf
    for s in range(0, len(d_all), chunk):
        Rc, dc = R[s : s + chunk], d_all[s : s + chunk]
        palm = raw[0] - dc[:, None] * Rc[:, :, 2]
        p = palm[:, None, :] + np.einsum("nij,pj->npi", Rc, pts_h)  # (n, P, 3)
        dens = np.zeros(len(dc))
        for g in range(len(means)):
            u = np.einsum("ij,npj->npi", W[g], p - means[g])
            dens += np.exp(-0.5 * np.sum(u * u, -1) - log_norm[g]).sum(1)
        cost = dens + float(c.delta_charge) * 10 * dc
        feasible = p[..., 2].min(1) >= table_z + float(c.table_clearance)
        best = min(best, float(np.where(feasible, cost, np.inf).min()))
    return best


def numpy_factored(raw, grid, params, table_z=0.0):
    """The JAX sweep's algorithm (log-density quadratic in delta) in vectorized NumPy."""
    alphas, betas, deltas = np_axes(grid, params)
    R = np_rotations(alphas, betas).reshape(-1, 3, 3)  # (AB, 3, 3)
    means, W, log_norm = np_gaussians(raw)
    pts_h = np.asarray(HAND.points, np.float64)
    q = raw[0] + np.einsum("nij,pj->npi", R, pts_h)  # (AB, P, 3)
    z = R[:, :, 2]
    a = np.einsum("gij,ngpj->ngpi", W, q[:, None] - means[None, :, None])  # (AB, G, P, 3)
    b = np.einsum("gij,nj->ngi", W, z)
    A = (-log_norm)[None, :, None] - 0.5 * np.sum(a * a, -1)
    B = np.einsum("ngpi,ngi->ngp", a, b)
    C = -0.5 * np.sum(b * b, -1)[:, :, None]
    A, B, C = (np.broadcast_to(x, A.shape).reshape(len(R), -1) for x in (A, B, C))
    c = params.cost
    best = np.inf
    rows = max(1, int(4e6 // (len(deltas) * A.shape[1])))  # chunk of (alpha, beta) rows
    d = deltas[None, :, None]
    for s in range(0, len(R), rows):
        sl = slice(s, s + rows)
        dens = np.exp(A[sl, None] + d * (B[sl, None] + d * C[sl, None])).sum(-1)  # (rows, D)
        cost = dens + float(c.delta_charge) * 10 * deltas[None]
        lowest = q[sl, :, 2].min(1)[:, None] - deltas[None] * z[sl, 2][:, None]
        feasible = lowest >= table_z + float(c.table_clearance)
        best = min(best, float(np.where(feasible, cost, np.inf).min()))
    return best


def loop_reference(raw, cands, params):
    t, t_cov, o, o_cov = raw
    pts = np.asarray(HAND.points, np.float64)
    c = params.cost
    best = math.inf
    for a, b, d in cands:
        total, _, _ = ref.cost(
            a,
            b,
            d,
            t,
            t_cov,
            o,
            o_cov,
            0.0,
            pts,
            delta_max=float(c.delta_max),
            delta_charge=float(c.delta_charge),
            table_clearance=float(c.table_clearance),
        )
        best = min(best, total)
    return best


# ---------------------------------------------------------------- main


@dataclasses.dataclass
class Row:
    what: str
    gaussians: int
    candidates: int
    seconds: float
    candidates_per_s: float
    compile_s: float | None = None
    best_cost: float | None = None


def _tilted_cov(length: float, width: float, depth: float, tilt: float) -> np.ndarray:
    """A solid box's covariance, its long axis tipped ``tilt`` from the horizontal about y."""
    c, s_ = math.cos(tilt), math.sin(tilt)
    R = np.array([[c, 0.0, -s_], [0.0, 1.0, 0.0], [s_, 0.0, c]])
    return R @ np.diag(np.array([length, width, depth]) ** 2 / 12.0) @ R.T


def _candidate_cost_vmap(scene, params, alpha, beta, delta):
    """The old ``grasp_cost``: ``candidate_cost`` vmapped over the candidates, in chunks."""
    from gaussgrasp.cost import candidate_cost
    from gaussgrasp.plan import COST_CHUNK

    def total(abd):
        return candidate_cost(*abd, scene, HAND, params).total

    return jax.lax.map(total, (alpha, beta, delta), batch_size=COST_CHUNK)


def grasp_cost_rows(n_beta: int, n_delta: int) -> list[dict]:
    """Candidates per second of ``gg.grasp_cost`` (a grid, scattered) and of the old path."""
    scene, raw = scene_with(4, seed=2)
    scene = gg.Scene.create(*raw, 0.0)  # the default slots, as users get
    rng = np.random.default_rng(0)
    betas = np.linspace(-1.5, 1.5, n_beta)[:, None]
    deltas = np.linspace(0.02, 0.25, n_delta)[None, :]
    n = n_beta * n_delta
    cands = [rng.uniform(0, math.pi / 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(0.02, 0.25, n)]
    old = jax.jit(_candidate_cost_vmap)
    params = gg.CostParams.create()
    cases = {
        "grasp_cost grid": lambda: gg.grasp_cost(scene, 0.0, betas, deltas),
        "grasp_cost scattered": lambda: gg.grasp_cost(scene, *cands),
        "candidate_cost_vmap scattered": lambda: old(
            scene, params, *(jnp.asarray(c, jnp.float32) for c in cands)
        ),
    }
    rows = []
    for what, fn in cases.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        compile_s = time.perf_counter() - t0
        sec = timeit(lambda fn=fn: jax.block_until_ready(fn()), min_time=1.0, max_reps=20)
        rows.append(
            dict(
                what=what, candidates=n, seconds=sec, candidates_per_s=n / sec, compile_s=compile_s
            )
        )
        print(f"{what}: {n / sec:.3g} candidates/s (compile {compile_s:.1f} s)", flush=True)
    return rows


def main(
    json_path: Path = Path("benchmarks/results/plan_cpu.json"),
    candidates: tuple[int, ...] = (1_000, 10_000, 100_000, 1_000_000),
    obstacles: tuple[int, ...] = (0, 4, 7, 16, 64),
    numpy_max_evals: float = 2e8,
    quick: bool = False,
) -> None:
    """Run the planner benchmark and write JSON + markdown.

    Args:
        json_path: where the JSON goes; the markdown table goes beside it (.md).
        candidates: grid sizes to sweep.
        obstacles: obstacle counts (7 obstacles = 8 Gaussians, the GPU target's case).
        numpy_max_evals: skip NumPy runs above this many point-Gaussian evaluations.
        quick: a short run (for smoke tests).
    """
    if quick:
        candidates, obstacles = (1_000, 10_000), (0, 4)
    params = SearchParams.create()
    rows: list[Row] = []

    def sweep_best(scene, grid):
        costs, _ = sweep(scene, HAND, params, grid)
        flat = costs.reshape(-1)
        i = jnp.argmin(flat)
        return flat[i], i

    for n_obs in obstacles:
        scene, raw = scene_with(n_obs)
        G = 1 + n_obs
        for n in candidates:
            grid = make_grid(n, continuous=False)
            N = grid.num_candidates
            fn = jax.jit(sweep_best, static_argnums=1)
            t0 = time.perf_counter()
            out = fn(scene, grid)
            jax.block_until_ready(out)
            compile_s = time.perf_counter() - t0
            sec = timeit(lambda fn=fn, grid=grid, s=scene: jax.block_until_ready(fn(s, grid)))
            rows.append(Row("jax_sweep", G, N, sec, N / sec, compile_s, float(out[0])))
            evals = N * G * 10
            if evals <= numpy_max_evals:
                for name, f in (("numpy_factored", numpy_factored), ("numpy_naive", numpy_naive)):
                    if name == "numpy_naive" and evals > numpy_max_evals / 4:
                        continue
                    t0 = time.perf_counter()
                    best = f(raw, grid, params)
                    sec = time.perf_counter() - t0
                    rows.append(Row(name, G, N, sec, N / sec, None, best))
            print(
                f"{G:3d} gaussians {N:8d} candidates: "
                + ", ".join(
                    f"{r.what} {r.candidates_per_s:.3g}/s"
                    for r in rows
                    if r.gaussians == G and r.candidates == N
                ),
                flush=True,
            )
        # loop reference on a few hundred candidates
        rng = np.random.default_rng(0)
        cands = np.c_[
            rng.choice([0.0, math.pi / 2], 200),
            rng.uniform(-1.5, 1.5, 200),
            rng.uniform(0.02, 0.25, 200),
        ]
        t0 = time.perf_counter()
        loop_reference(raw, cands, params)
        sec = time.perf_counter() - t0
        rows.append(Row("loop_reference", G, len(cands), sec, len(cands) / sec))

    # plan() latency
    plan_rows = []
    cases = [(n, False) for n in ((0, 4, 10, 16, 64) if not quick else (0, 10))]
    cases += [(4, True), (10, True)] if not quick else [(4, True)]
    for n_obs, inclined in cases:
        scene, raw = scene_with(n_obs, seed=1)
        if inclined:  # a 20 x 5 x 5 cm object lying tilted 35 degrees (a pile's): alpha swept
            raw = (raw[0], _tilted_cov(0.20, 0.05, 0.05, math.radians(35)), *raw[2:])
        scene = gg.Scene.create(
            *raw, 0.0
        )  # default padding (16 slots, more if needed), as users get
        t0 = time.perf_counter()
        jax.block_until_ready(gg.plan(scene))
        compile_s = time.perf_counter() - t0
        sec = timeit(lambda scene=scene: jax.block_until_ready(gg.plan(scene)), min_time=1.0)
        g = gg.plan(scene)
        plan_rows.append(
            dict(
                obstacles=n_obs,
                slots=int(scene.obstacle_mask.shape[0]),
                warm_ms=sec * 1e3,
                compile_s=compile_s,
                cost=float(g.cost),
                candidates=make_grid(20_000, inclined).num_candidates,
                target="inclined" if inclined else "upright",
                alpha=float(g.alpha),
            )
        )
        print(
            f"plan() with {n_obs} obstacles ({plan_rows[-1]['target']} target): "
            f"{sec * 1e3:.2f} ms warm, compile {compile_s:.1f} s",
            flush=True,
        )

    api_rows = grasp_cost_rows(*((100, 100) if quick else (1000, 1000)))

    import optax

    result = dict(
        device=device_info(),
        versions=dict(
            python=platform.python_version(),
            jax=jax.__version__,
            numpy=np.__version__,
            optax=optax.__version__,
            gaussgrasp=gg.__version__,
        ),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        sweep=[dataclasses.asdict(r) for r in rows],
        plan=plan_rows,
        grasp_cost=api_rows,
    )
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result, indent=2))
    md = markdown(result)
    json_path.with_suffix(".md").write_text(md)
    print(md)


def markdown(result) -> str:
    dev = result["device"]
    hw = hardware_name(dev)
    lines = [
        f"# bench_plan on {dev['platform']}: {hw}",
        "",
        f"{result['date']}; " + ", ".join(f"{k} {v}" for k, v in result["versions"].items()),
        "",
        "## Sweep: candidates per second (full cost of every candidate, then the best)",
        "",
        "| Gaussians | candidates | JAX /s | compile s | NumPy factored /s | NumPy naive /s | JAX / NumPy factored |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    by = {}
    for r in result["sweep"]:
        by.setdefault((r["gaussians"], r["candidates"]), {})[r["what"]] = r
    for (G, N), d in sorted(by.items()):
        if "jax_sweep" not in d:
            continue
        j, nf, nn = d["jax_sweep"], d.get("numpy_factored"), d.get("numpy_naive")

        def rate(r):
            return f"{r['candidates_per_s']:.3g}" if r else "-"

        ratio = f"{j['candidates_per_s'] / nf['candidates_per_s']:.1f}x" if nf else "-"
        lines.append(
            f"| {G} | {N} | {rate(j)} | {j['compile_s']:.2f} | {rate(nf)} | {rate(nn)} | {ratio} |"
        )
    loops = [r for r in result["sweep"] if r["what"] == "loop_reference"]
    if loops:
        lines += [
            "",
            "Loop-by-loop float64 reference (tests/reference.py): "
            + ", ".join(f"{r['gaussians']} Gaussians {r['candidates_per_s']:.3g}/s" for r in loops),
        ]
    lines += [
        "",
        "## plan() latency (sweep + refinement + Grasp), warm",
        "",
        "| obstacles (slots) | target | candidates | warm ms | compile s |",
        "|---:|---|---:|---:|---:|",
    ]
    for p in result["plan"]:
        lines.append(
            f"| {p['obstacles']} ({p['slots']}) | {p.get('target', 'upright')} | {p['candidates']} "
            f"| {p['warm_ms']:.2f} | {p['compile_s']:.1f} |"
        )
    if result.get("grasp_cost"):
        lines += [
            "",
            "## gg.grasp_cost (4 obstacles, 16 slots), warm, validation included",
            "",
            "| call | candidates | candidates/s | compile s |",
            "|---|---:|---:|---:|",
        ]
        for r in result["grasp_cost"]:
            lines.append(
                f"| {r['what']} | {r['candidates']} | {r['candidates_per_s']:.3g} | {r['compile_s']:.1f} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    tyro.cli(main)
