"""ISO 230-1 straightness, the seed paper's residual statistics, and volumetric error.

References
----------
ISO 230-1:2012, Test code for machine tools — Part 1, §3.4 (straightness; least-squares and
minimum-zone reference straight lines).
Feng et al. 2015 (seed paper), Table 1: fluctuation (peak-to-valley), mean, mean square deviation.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ls_line",
    "straightness_ls",
    "straightness_minimum_zone",
    "table1_stats",
    "volumetric_error",
]


def _check_profile(p_mm, e_um):
    p = np.asarray(p_mm, dtype=float).ravel()
    e = np.asarray(e_um, dtype=float).ravel()
    if p.size != e.size:
        raise ValueError(f"positions ({p.size}) and errors ({e.size}) differ in length")
    if p.size < 2:
        raise ValueError(f"a straightness profile needs at least 2 points, got {p.size}")
    for label, a in (("position", p), ("error", e)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{label} is not finite at index {int(bad[0])} (value {a[bad[0]]!r})")
    return p, e


def ls_line(p_mm, e_um) -> tuple[float, float]:
    """Least-squares reference line of a profile: ``(a um, b um/mm)`` with line ``a + b p``."""
    p, e = _check_profile(p_mm, e_um)
    pm = p.mean()
    pc = p - pm
    spp = pc @ pc
    b = float(pc @ e / spp) if spp > 0 else 0.0
    return float(e.mean() - b * pm), b


def straightness_ls(p_mm, e_um) -> float:
    """Straightness against the least-squares reference line: P-V of the residual, um."""
    a, b = ls_line(p_mm, e_um)
    p, e = _check_profile(p_mm, e_um)
    r = e - a - b * p
    return float(r.max() - r.min())


def _hull_edge_slopes(p, e):
    """Slopes of the edges of the lower and upper convex hulls of the points (monotone chain)."""
    order = np.lexsort((e, p))
    P, E = p[order], e[order]

    def chain(sign):
        hull = []
        for i in range(P.size):  # O(n) amortised; hull only, not a numerical hot path
            while len(hull) >= 2:
                j, k = hull[-2], hull[-1]
                cross = (P[k] - P[j]) * (E[i] - E[j]) - (E[k] - E[j]) * (P[i] - P[j])
                if sign * cross <= 0:
                    hull.pop()
                else:
                    break
            hull.append(i)
        h = np.array(hull)
        dp = np.diff(P[h])
        ok = dp > 0
        return np.diff(E[h])[ok] / dp[ok]

    return np.concatenate([chain(+1.0), chain(-1.0)])


def straightness_minimum_zone(p_mm, e_um) -> tuple[float, float, float]:
    """Minimum-zone straightness (ISO 230-1): the smallest distance, along the error direction,
    between two parallel lines enclosing the profile.

    The zone width w(b) = max(e - b p) - min(e - b p) is convex and piecewise linear in the
    slope b, with breakpoints only at slopes of convex-hull edges, so the exact minimum is at
    one of those slopes (an O(h n) evaluation, h = number of hull edges).

    Returns
    -------
    (width_um, a_um, b_um_per_mm)
        Zone width and the zone's mid line ``a + b p``.
    """
    p, e = _check_profile(p_mm, e_um)
    slopes = np.unique(_hull_edge_slopes(p, e))
    if slopes.size == 0:  # all points at one position
        return float(e.max() - e.min()), float((e.max() + e.min()) / 2), 0.0
    r = e[None, :] - slopes[:, None] * p[None, :]
    w = r.max(axis=1) - r.min(axis=1)
    i = int(np.argmin(w))
    a = float((r[i].max() + r[i].min()) / 2)
    return float(w[i]), a, float(slopes[i])


def table1_stats(residual_um) -> dict:
    """The seed paper's Table 1 statistics of a residual profile (um).

    Returns ``{'fluctuation_um': max - min, 'mean_um': mean, 'mean_square_deviation_um2':
    mean((r - mean)^2)}``; the paper's "均方差" is reported in um^2, i.e. the variance
    (population form, ddof = 0).
    """
    r = np.asarray(residual_um, dtype=float).ravel()
    if r.size == 0:
        raise ValueError("empty residual")
    m = float(r.mean())
    return {"fluctuation_um": float(r.max() - r.min()), "mean_um": m,
            "mean_square_deviation_um2": float(np.mean((r - m) ** 2))}


#: 1 urad x 1 mm = 1e-3 um (DESIGN conventions).
_URAD_MM_TO_UM = 1e-3


def volumetric_error(true_dxyz_um, pred_dxyz_um, xyz_mm, remove: str = "rigid") -> dict:
    """Error of a predicted volumetric error field after removing what the tests cannot see.

    Parameters
    ----------
    true_dxyz_um, pred_dxyz_um : (n, 3) array_like
        True and predicted (dx, dy, dz) at the points, um.
    xyz_mm : (n, 3) array_like
        The points, mm.
    remove : {'rigid', 'straightness', 'none'}
        ``'rigid'``: best small-angle rigid motion (3 translations + 3 rotations, linear least
        squares), which no measurement relative to the machine can see. ``'straightness'``: the
        9 parameters straightness data cannot see at all (3 translations and the 6 per-component
        slopes, i.e. rotations plus the 3 out-of-squareness shears).

    Returns
    -------
    dict
        ``rms_um`` (RMS of the residual vector length), ``max_um`` (its max), ``rms_axis_um``
        [3] (per-axis RMS), ``max_axis_um`` [3], ``removed`` (fitted parameters: translation_um
        [3], and rotation_urad [3] or slopes_um_per_mm [6]).
    """
    t = np.asarray(true_dxyz_um, dtype=float).reshape(-1, 3)
    pr = np.asarray(pred_dxyz_um, dtype=float).reshape(-1, 3)
    X = np.asarray(xyz_mm, dtype=float).reshape(-1, 3)
    if not (t.shape == pr.shape == X.shape):
        raise ValueError(f"shapes differ: true {t.shape}, pred {pr.shape}, xyz {X.shape}")
    d = t - pr
    n = d.shape[0]
    c = X - X.mean(axis=0)
    removed: dict = {}
    if remove == "none":
        r = d
    elif remove in ("rigid", "straightness"):
        one, zero = np.ones(n), np.zeros(n)
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        if remove == "rigid":
            k = _URAD_MM_TO_UM  # omega (urad) x r (mm): dx = wy z - wz y, dy = wz x - wx z, dz = wx y - wy x
            Ax = np.column_stack([one, zero, zero, zero, k * z, -k * y])
            Ay = np.column_stack([zero, one, zero, -k * z, zero, k * x])
            Az = np.column_stack([zero, zero, one, k * y, -k * x, zero])
        else:
            Ax = np.column_stack([one, zero, zero, y, z, zero, zero, zero, zero])
            Ay = np.column_stack([zero, one, zero, zero, zero, x, z, zero, zero])
            Az = np.column_stack([zero, zero, one, zero, zero, zero, zero, x, y])
        A = np.vstack([Ax, Ay, Az])
        b = np.concatenate([d[:, 0], d[:, 1], d[:, 2]])
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        r = (b - A @ sol).reshape(3, n).T
        removed["translation_um"] = sol[:3].tolist()
        if remove == "rigid":
            removed["rotation_urad"] = sol[3:].tolist()
        else:
            removed["slopes_um_per_mm"] = dict(zip(["YX", "ZX", "XY", "ZY", "XZ", "YZ"], sol[3:].tolist()))
    else:
        raise ValueError(f"remove must be 'rigid', 'straightness' or 'none', got {remove!r}")
    length = np.sqrt(np.sum(r**2, axis=1))
    return {"rms_um": float(np.sqrt(np.mean(length**2))), "max_um": float(length.max()),
            "rms_axis_um": np.sqrt(np.mean(r**2, axis=0)).tolist(),
            "max_axis_um": np.abs(r).max(axis=0).tolist(), "removed": removed}


def run_detrended_target_means(p_mm, e_um, run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A measured profile as a plot or a reference fit wants it: each run's own least-squares
    line removed, then the points averaged per target (forward and reverse together).

    Parameters
    ----------
    p_mm, e_um : (n,) positions and errors of one component's runs.
    run : (n,) run labels.

    Returns
    -------
    centres_mm : (G,) increasing target positions.
    mean_um : (G,) mean detrended error per target.
    count : (G,) points averaged per target.

    Detrending each run alone is what the joint fits avoid (fitting.component); this is for
    displays and baselines, not for the model.
    """
    from .component import cluster_positions

    p = np.asarray(p_mm, dtype=float)
    e = np.asarray(e_um, dtype=float)
    _, r = np.unique(np.asarray(run).astype(str), return_inverse=True)
    r = r.ravel()
    n_runs = int(r.max()) + 1
    w = np.bincount(r, minlength=n_runs).astype(float)
    p_mean = np.bincount(r, p, n_runs) / w
    e_mean = np.bincount(r, e, n_runs) / w
    dp = p - p_mean[r]
    sxx = np.bincount(r, dp * dp, n_runs)
    slope = np.bincount(r, dp * (e - e_mean[r]), n_runs) / np.where(sxx > 0, sxx, 1.0)
    z = e - e_mean[r] - slope[r] * dp
    gid, centres = cluster_positions(p, run=r)
    count = np.bincount(gid)
    return centres, np.bincount(gid, weights=z) / count, count
