"""Target-selection overlap (thesis ch. 6.2.1, algorithm 1) in the two conventions in use.

An *engagement time series* says, per tick, which TAs a herder is engaging (within the
10 m influence radius). The overlap of two herders' series is `1 - DTW / normaliser`:

| convention | series | DTW point distance | normaliser |
|---|---|---|---|
| `thesis` (algorithm 1, the text) | one-hot, `(n, N_TA)`: 1 where engaged | Euclidean between the vectors | `len(a) * len(b)` |
| `code` (the published scripts) | scalar TA id per tick (1..N, 0 = none) | `|id_a - id_b|` | `len(a) + len(b)` |

The thesis' normalisation by the product of lengths makes the overlap of any two real
trials very close to 1 (a DTW sum is at most about `max(len) * sqrt(2)`); the published
code's sum of lengths spreads the scores (its 0.90-0.95 range). The code used `fastdtw`
(an approximation); this module computes the exact DTW. **[decision]** For the scalar id,
a tick where several TAs are within the radius takes the nearest one.
"""

from __future__ import annotations

import numpy as np

from .similarity import dtw

INFLUENCE_RADIUS = 10.0


def engagement_onehot(herder: np.ndarray, targets: np.ndarray, radius: float = INFLUENCE_RADIUS) -> np.ndarray:
    """(n, T) float: 1 where the herder is within `radius` of TA k."""
    d = np.linalg.norm(targets - herder[:, None, :], axis=2)
    return (d < radius).astype(float)


def engagement_ids(herder: np.ndarray, targets: np.ndarray, radius: float = INFLUENCE_RADIUS) -> np.ndarray:
    """(n,) int: 1 + the index of the nearest TA within `radius`, 0 when none."""
    d = np.linalg.norm(targets - herder[:, None, :], axis=2)
    near = d < radius
    ids = np.argmin(np.where(near, d, np.inf), axis=1) + 1
    return np.where(near.any(axis=1), ids, 0)


def overlap_thesis(a_onehot: np.ndarray, b_onehot: np.ndarray) -> float:
    """Algorithm 1: `1 - DTW(one-hot a, one-hot b) / (len(a) * len(b))`."""
    return 1.0 - dtw(a_onehot, b_onehot) / (len(a_onehot) * len(b_onehot))


def overlap_code(a_ids: np.ndarray, b_ids: np.ndarray) -> float:
    """The published code: `1 - DTW(id a, id b) / (len(a) + len(b))`."""
    a = np.asarray(a_ids, dtype=float)[:, None]
    b = np.asarray(b_ids, dtype=float)[:, None]
    return 1.0 - dtw(a, b) / (len(a) + len(b))


def overlap(herder_a, targets_a, herder_b, targets_b, radius: float = INFLUENCE_RADIUS) -> dict:
    """Both conventions for two herders (each with its own trial's TA positions)."""
    return {
        "thesis": overlap_thesis(engagement_onehot(herder_a, targets_a, radius), engagement_onehot(herder_b, targets_b, radius)),
        "code": overlap_code(engagement_ids(herder_a, targets_a, radius), engagement_ids(herder_b, targets_b, radius)),
    }
