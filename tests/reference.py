"""An independent, loop-by-loop float64 NumPy transcription of the paper's Eq. 1-13 with the
choices documented in gaussgrasp.cost and gaussgrasp.hand. Deliberately slow and obvious: explicit
inverses and determinants, elementary rotations composed, Python loops over points and objects."""

from __future__ import annotations

import math

import numpy as np


def rot_x(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_z(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


# Hand frame at alpha = beta = 0: closing axis world +x, spread axis world -z, approach world +y.
_R0 = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=np.float64)


def rotation(alpha, beta):
    """R_world_hand: the alpha = beta = 0 frame, the approach tipped down by alpha about the
    closing axis, then everything turned by beta about the vertical."""
    return rot_z(beta) @ rot_x(-alpha) @ _R0


def hand_points(alpha, beta, delta, mu, pts):
    R = rotation(alpha, beta)
    palm = np.asarray(mu, np.float64) - delta * R[:, 2]
    return [palm + R @ np.asarray(h, np.float64) for h in pts]


def density(p, mean, cov):
    d = np.asarray(p, np.float64) - np.asarray(mean, np.float64)
    cov = np.asarray(cov, np.float64)
    m2 = d @ np.linalg.inv(cov) @ d
    return math.exp(-0.5 * m2) / math.sqrt((2 * math.pi) ** 3 * np.linalg.det(cov))


def relevant(target_mean, obs_means, obs_covs, pts, delta_max, reach_sigmas, approach=0.0):
    radius = max(math.sqrt(sum(float(c) ** 2 for c in h)) for h in pts) + approach
    out = []
    for m, c in zip(obs_means, obs_covs, strict=True):
        dist = math.sqrt(sum((float(m[k]) - float(target_mean[k])) ** 2 for k in range(3)))
        extent = reach_sigmas * math.sqrt(float(c[0][0]) + float(c[1][1]) + float(c[2][2]))
        out.append(dist - extent <= delta_max + radius)
    return out


def cost(
    alpha,
    beta,
    delta,
    target_mean,
    target_cov,
    obs_means,
    obs_covs,
    table_z,
    pts,
    *,
    delta_max,
    delta_charge,
    table_clearance,
    obstacle_weight=1.0,
    reach_sigmas=3.0,
    charge_density=0.0,
    approach_distance=0.0,
    approach_weight=1.0,
):
    """Returns (total, collision, feasible) for one candidate. With ``charge_density > 0`` the
    charge's slope grows by the target's peak density over it, where that exceeds 1. With
    ``approach_distance > 0`` the hand placed that far back (and half that far) along its
    approach, i.e. at a larger delta, adds ``approach_weight`` times the mean of the two obstacle
    density sums."""
    points = hand_points(alpha, beta, delta, target_mean, pts)
    rel = relevant(
        target_mean, obs_means, obs_covs, pts, delta_max, reach_sigmas, approach_distance
    )
    collision = 0.0
    for p in points:
        collision += density(p, target_mean, target_cov)
        for m, c, r in zip(obs_means, obs_covs, rel, strict=True):
            if r:
                collision += obstacle_weight * density(p, m, c)
    along = 0.0
    for frac in (0.5, 1.0) if approach_distance > 0 else ():
        for p in hand_points(alpha, beta, delta + frac * approach_distance, target_mean, pts):
            for m, c, r in zip(obs_means, obs_covs, rel, strict=True):
                if r:
                    along += obstacle_weight * density(p, m, c)
    feasible = all(p[2] >= table_z + table_clearance for p in points)
    slope = delta_charge
    if charge_density > 0:
        peak = 1.0 / math.sqrt((2 * math.pi) ** 3 * np.linalg.det(np.asarray(target_cov, float)))
        slope = delta_charge * max(1.0, peak / charge_density)
    approach = approach_weight * along / 2.0
    total = collision + approach + slope * len(points) * delta if feasible else math.inf
    return total, collision, feasible


def random_cov(rng, lo=0.01, hi=0.08):
    """A random SPD covariance: random rotation, standard deviations in [lo, hi] metres."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    std = rng.uniform(lo, hi, size=3)
    return q @ np.diag(std**2) @ q.T
