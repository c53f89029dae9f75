"""Trajectory preprocessing and measures of thesis ch. 3.2 and 4 (table 4.1).

- `trim_at_last_influence`: a herder's path up to the last tick it influenced (was within
  the 10 m influence radius of) the last TA it herded — the end of navigation (ch. 3.2.2).
- `resample`: time-normalised to 1,000 points (linear interpolation along time).
- `mean_trajectory`: the per-index mean of resampled paths (ch. 3.2.3).
- `band_halfwidth`: 1.645 x the SD of the distances of the individual paths from the mean
  path — the 90 % band. **[decision]** The distance of a point is its perpendicular
  distance to the mean path (nearest point of the polyline), pooled over every point of
  every path of the condition (`distance="index"`: to the mean's point of the same index).
- `coverage`: share of a path's length whose segments lie within the band.
- `error`: DTW(path, mean) / 1,000 (table 4.1's "error from mean", metres).
"""

from __future__ import annotations

import numpy as np

from .similarity import dtw

N_POINTS = 1000
INFLUENCE_RADIUS = 10.0
BAND_Z = 1.645


def last_influence_index(herder: np.ndarray, targets: np.ndarray, radius: float = INFLUENCE_RADIUS) -> int:
    """Index of the last tick at which `herder (n, 2)` was within `radius` of any TA of
    `targets (n, T, 2)` (so: of the last TA it herded). The last index when never."""
    d = np.linalg.norm(targets - herder[:, None, :], axis=2)
    near = np.nonzero((d < radius).any(axis=1))[0]
    return int(near[-1]) if len(near) else len(herder) - 1


def trim_at_last_influence(herder: np.ndarray, targets: np.ndarray, radius: float = INFLUENCE_RADIUS) -> np.ndarray:
    return herder[: last_influence_index(herder, targets, radius) + 1]


def resample(path: np.ndarray, n: int = N_POINTS, time: np.ndarray | None = None) -> np.ndarray:
    """`path (m, 2)` at `n` points evenly spaced in time (in sample index when no `time`)."""
    path = np.asarray(path, dtype=float)
    if len(path) == 1:
        return np.repeat(path, n, axis=0)
    t = np.arange(len(path), dtype=float) if time is None else np.asarray(time, dtype=float)
    u = np.linspace(t[0], t[-1], n)
    return np.stack([np.interp(u, t, path[:, k]) for k in range(path.shape[1])], axis=1)


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def mean_trajectory(paths: list[np.ndarray]) -> np.ndarray:
    """Per-index mean of paths resampled to the same length."""
    return np.mean(np.stack(paths), axis=0)


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline `path` (perpendicular where the foot falls
    on a segment, else to the nearer end). Rust when the extension has it, else numpy."""
    try:
        from .. import _corral

        fast = _corral.distance_to_path
    except (ImportError, AttributeError):
        return distance_to_path_numpy(points, path)
    return fast(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(path, dtype=float))


def distance_to_path_numpy(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """`distance_to_path` in numpy only (O(n m) memory)."""
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    a, b = path[:-1], path[1:]
    ab = b - a
    l2 = (ab**2).sum(axis=1)
    l2[l2 == 0] = 1e-12
    ap = points[:, None, :] - a[None, :, :]
    s = np.clip((ap * ab[None]).sum(axis=2) / l2[None], 0.0, 1.0)
    foot = a[None] + s[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - foot, axis=2).min(axis=1)


def band_halfwidth(paths: list[np.ndarray], mean: np.ndarray, distance: str = "perpendicular") -> float:
    """Half-width of the 90 % band: 1.645 x SD of the pooled distances to the mean."""
    if distance == "perpendicular":
        d = np.concatenate([distance_to_path(p, mean) for p in paths])
    elif distance == "index":
        d = np.concatenate([np.linalg.norm(p - mean, axis=1) for p in paths])
    else:
        raise ValueError(f"distance must be perpendicular or index, not {distance!r}")
    return float(BAND_Z * d.std())


def coverage(path: np.ndarray, mean: np.ndarray, halfwidth: float) -> float:
    """Share of the length of `path` whose segment midpoints lie within `halfwidth` of the mean path."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    if seg.sum() == 0:
        return float(distance_to_path(path[:1], mean)[0] <= halfwidth)
    mid = (path[:-1] + path[1:]) / 2
    inside = distance_to_path(mid, mean) <= halfwidth
    return float(seg[inside].sum() / seg.sum())


def error(path: np.ndarray, mean: np.ndarray) -> float:
    """DTW(path, mean) / 1,000 (both resampled to 1,000 points), metres."""
    return dtw(resample(path), resample(mean)) / N_POINTS


def human_path(trial, h: int = 0, radius: float = INFLUENCE_RADIUS):
    """Herder `h` of a trial trimmed at its last influence: (path, times)."""
    end = last_influence_index(trial.herder(h), trial.targets, radius)
    return trial.herder(h)[: end + 1], trial.time[: end + 1]


def condition_summary(paths: list[np.ndarray], times: list[np.ndarray] | None = None, sim: np.ndarray | None = None) -> dict:
    """Table 4.1's row for one condition: human path length (mean, SD), navigation time,
    the 90th-percentile human's coverage and error, and the simulation's (when given).
    `paths` are trimmed human paths (any length), `times` their times."""
    res = [resample(p, time=None if times is None else times[i]) for i, p in enumerate(paths)]
    mean = mean_trajectory(res)
    hw = band_halfwidth(res, mean)
    errs = np.array([dtw(r, mean) / N_POINTS for r in res])
    # The 90th-percentile human: the one whose error is the 90th percentile of the ranked errors.
    comp = int(np.argsort(errs)[min(len(errs) - 1, int(np.ceil(0.9 * len(errs))) - 1)])
    lengths = np.array([path_length(p) for p in paths])
    out = {
        "n": len(paths),
        "path_length_mean": float(lengths.mean()),
        "path_length_sd": float(lengths.std(ddof=1)) if len(lengths) > 1 else 0.0,
        "band_halfwidth_m": hw,
        "comp_human_coverage": coverage(res[comp], mean, hw),
        "comp_human_error_m": float(errs[comp]),
        "human_error_mean_m": float(errs.mean()),
    }
    if times is not None:
        nav = np.array([t[-1] - t[0] for t in times])
        out["navigation_time_mean_s"] = float(nav.mean())
        out["navigation_time_sd_s"] = float(nav.std(ddof=1)) if len(nav) > 1 else 0.0
    if sim is not None:
        s = resample(sim)
        out["sim_path_length"] = path_length(sim)
        out["sim_coverage"] = coverage(s, mean, hw)
        out["sim_error_m"] = dtw(s, mean) / N_POINTS
    out["mean"] = mean
    return out
