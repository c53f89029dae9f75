"""Trajectory similarity (thesis appendix A): DTW, discrete Fréchet and Hausdorff distances.

DTW is the sum of Euclidean point distances along the optimal alignment path (appendix
A.4; the MATLAB and `similaritymeasures.dtw` convention — not the root of a sum of
squares). Two implementations: the Rust one in the extension (`_corral.dtw`, O(m)
memory, used when the extension is built) and a vectorised numpy one (anti-diagonal
sweep) that needs nothing but numpy; they agree to rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def _as_path(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or len(a) == 0:
        raise ValueError(f"expected a non-empty (n, d) array, got shape {a.shape}")
    return a


def _sweep(c: np.ndarray, combine) -> float:
    """Dynamic programme over the cost matrix `c` along anti-diagonals: cell (i, j)
    = combine(c[i, j], min(left, up, diagonal))."""
    n, m = c.shape
    d = np.full((n + 1, m + 1), np.inf)
    d[0, 0] = 0.0
    for k in range(2, n + m + 1):
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(d[i - 1, j], d[i, j - 1]), d[i - 1, j - 1])
        d[i, j] = combine(c[i - 1, j - 1], best)
    return float(d[n, m])


def dtw_numpy(a, b) -> float:
    """DTW (sum convention) in numpy only."""
    a, b = _as_path(a), _as_path(b)
    return _sweep(cdist(a, b), np.add)


def dtw(a, b) -> float:
    """DTW between paths `a (n, d)` and `b (m, d)`: the sum of Euclidean distances along
    the optimal alignment (appendix A.4). Uses the Rust implementation when available."""
    a, b = _as_path(a), _as_path(b)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"paths of different dimension: {a.shape} vs {b.shape}")
    try:
        from .. import _corral
    except ImportError:  # extension not built: numpy
        return dtw_numpy(a, b)
    return float(_corral.dtw(np.ascontiguousarray(a), np.ascontiguousarray(b)))


def frechet(a, b) -> float:
    """Discrete Fréchet distance (Eiter & Mannila; `similaritymeasures.frechet_dist`)."""
    a, b = _as_path(a), _as_path(b)

    def combine(cost, best):
        return np.maximum(cost, best)

    c = cdist(a, b)
    n, m = c.shape
    d = np.full((n + 1, m + 1), np.inf)
    d[0, 0] = -np.inf  # so that cell (1, 1) takes its own cost
    for k in range(2, n + m + 1):
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(d[i - 1, j], d[i, j - 1]), d[i - 1, j - 1])
        d[i, j] = combine(c[i - 1, j - 1], best)
    return float(d[n, m])


def hausdorff(a, b) -> float:
    """Hausdorff distance H(A, B) = max(h(A, B), h(B, A)) of the two point sets (A.1-A.2)."""
    a, b = _as_path(a), _as_path(b)
    c = cdist(a, b)
    return float(max(c.min(axis=1).max(), c.min(axis=0).max()))


def measures(a, b) -> dict:
    """All three measures of appendix A for two paths."""
    return {"dtw": dtw(a, b), "frechet": frechet(a, b), "hausdorff": hausdorff(a, b)}
