"""Trace maps (thesis ch. 3.3.2, 5.1.6, 6.2.1; table 5.2).

The field (120 m x 90 m) is cut into 5 m x 5 m bins (24 x 18). The *weighted trace map*
of a set of trajectories is the square root of the number of their samples in each bin;
the *binary trace map* keeps the bins whose weight exceeds a threshold (10 in the thesis,
i.e. more than 100 samples). A trajectory's *binary trace* is the share of the bins it
passes through that are in the binary map; its *weighted trace* the mean weight of those
bins. Leave-one-out maps drop one participant (or pair) before scoring it, so a human is
never scored against a map that contains itself (ch. 6.2.1's surrogate scores).

Arrays are indexed `[ix, iy]`: x from -60 to 60, y from -45 to 45.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

BIN_M = 5.0
HALF_WIDTH = 60.0
HALF_DEPTH = 45.0
THRESHOLD = 10.0
X_EDGES = np.arange(-HALF_WIDTH, HALF_WIDTH + BIN_M / 2, BIN_M)
Y_EDGES = np.arange(-HALF_DEPTH, HALF_DEPTH + BIN_M / 2, BIN_M)
SHAPE = (len(X_EDGES) - 1, len(Y_EDGES) - 1)  # (24, 18)


def counts(path: np.ndarray) -> np.ndarray:
    """Samples of `path (n, 2)` per bin, (24, 18). Points on the outer walls count in the edge bins."""
    h, _, _ = np.histogram2d(path[:, 0], path[:, 1], bins=(X_EDGES, Y_EDGES))
    return h


def weighted_map(paths: Sequence[np.ndarray]) -> np.ndarray:
    """Square root of the summed sample counts of `paths`."""
    total = np.zeros(SHAPE)
    for p in paths:
        total += counts(p)
    return np.sqrt(total)


def binary_map(weighted: np.ndarray, threshold: float = THRESHOLD) -> np.ndarray:
    return weighted > threshold


def visited(path: np.ndarray) -> np.ndarray:
    return counts(path) > 0


def binary_trace(path: np.ndarray, binary: np.ndarray) -> float:
    """Share of the bins `path` visits that lie in the binary map."""
    v = visited(path)
    return float((v & binary).sum() / v.sum())


def weighted_trace(path: np.ndarray, weighted: np.ndarray) -> float:
    """Mean weight of the bins `path` visits."""
    v = visited(path)
    return float(weighted[v].mean())


def leave_one_out(paths: Sequence[np.ndarray], groups: Sequence | None = None, threshold: float = THRESHOLD) -> list[dict]:
    """Each path scored against the maps of every path outside its group (default: each
    path its own group). Returns one dict per path: binary, weighted."""
    groups = list(range(len(paths))) if groups is None else list(groups)
    per_group = {g: [i for i, x in enumerate(groups) if x == g] for g in dict.fromkeys(groups)}
    all_counts = [counts(p) for p in paths]
    total = np.sum(all_counts, axis=0) if paths else np.zeros(SHAPE)
    out: list[dict] = [{} for _ in paths]
    for g, idx in per_group.items():
        w = np.sqrt(total - np.sum([all_counts[i] for i in idx], axis=0))
        b = binary_map(w, threshold)
        for i in idx:
            out[i] = {"binary": binary_trace(paths[i], b), "weighted": weighted_trace(paths[i], w)}
    return out


def surrogate_scores(path: np.ndarray, paths: Sequence[np.ndarray], groups: Sequence | None = None, threshold: float = THRESHOLD) -> list[dict]:
    """A (simulated) path scored against each leave-one-group-out map of `paths`."""
    groups = list(range(len(paths))) if groups is None else list(groups)
    all_counts = [counts(p) for p in paths]
    total = np.sum(all_counts, axis=0)
    out = []
    for g in dict.fromkeys(groups):
        w = np.sqrt(total - np.sum([c for c, x in zip(all_counts, groups) if x == g], axis=0))
        out.append({"group": g, "binary": binary_trace(path, binary_map(w, threshold)), "weighted": weighted_trace(path, w)})
    return out
