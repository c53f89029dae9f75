"""Simulated vs mean human trajectories, and fitting DPMP parameters to them with scipy's
SLSQP driving the Rust simulator (thesis ch. 4.1.4, appendix A.6).

A simulation runs one AA (SCA; one TA, so the policy only matters for timing) on an
`iniExperimentA` row (the shipped file, `refdata.py`) through `_corral.simulate_herder`.
Its path is trimmed like a human's (at the last tick within 10 m of the TA;
`trim="drop-20%"` is the thesis' own choice for simulations: drop the last 20 % of
samples) and resampled to 1,000 points.

Start conventions (`start`):
- `condition`: the row's start position and heading (what a participant saw);
- `mean-trajectory`: the mean human trajectory's first point, heading from it to the first
  point at least 1 m away (`corral simulate --start mean-trajectory`, the same rule);
- `tangent-50-200`: the row's start position, the heading of the mean trajectory from its
  50th to its 200th point (the thesis' footnote to ch. 4.1.4: "approximately when the
  human HA starts moving").

Fitting (ch. 4.1.4): the objective is the raw DTW sum between the simulated and the mean
human path; SLSQP with finite-difference step 0.01 from several uniformly drawn starts;
the median over starts per trial, then over trials; in three stages as the thesis ran
them: (c1, c2) in (0.1, 0.9); then (k_g, k_o) from (35, 50) x (150, 220) within
(25, 60) x (150, 250); then (c5, c6) in (0.1, 1). The thesis' `k_o` of eq. 4.2 is the
gain of the target-as-repeller term (`k_t` here, `k_targ` in the Unity files); its c5, c6
are the CZ repeller's (eq. 4.6: `c5_cz, c6_cz` where the simulator has a separate CZ
term, else the shared obstacle `c5, c6`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from .refdata import CONDITIONS_A
from .similarity import dtw
from .trajectories import N_POINTS, path_length, resample, trim_at_last_influence

THESIS = {"c1": 0.1, "c2": 0.4, "k_g": 43.4, "k_o": 176.4, "c5": 0.64, "c6": 0.15}

STAGES = [
    {"names": ["c1", "c2"], "starts": [(0.1, 0.9), (0.1, 0.9)], "bounds": [(0.1, 0.9), (0.1, 0.9)]},
    {"names": ["k_g", "k_o"], "starts": [(35.0, 50.0), (150.0, 220.0)], "bounds": [(25.0, 60.0), (150.0, 250.0)]},
    {"names": ["c5", "c6"], "starts": [(0.1, 1.0), (0.1, 1.0)], "bounds": [(0.1, 1.0), (0.1, 1.0)]},
]


def _ext():
    from .. import _corral

    return _corral


_FIELDS: set[str] | None = None


def dpmp_overrides(params: dict) -> dict:
    """Thesis parameter names -> the simulator's `DpmpParams` fields."""
    global _FIELDS
    if _FIELDS is None:
        _FIELDS = set(_ext().simulate_herder(CONDITIONS_A, 6, time_limit_s=0.02)["dpmp"])
    cz = "c5_cz" in _FIELDS
    names = {"c1": "c1", "c2": "c2", "k_g": "k_g", "k_o": "k_t", "c5": "c5_cz" if cz else "c5", "c6": "c6_cz" if cz else "c6"}
    return {names.get(k, k): float(v) for k, v in params.items()}


def tangent_heading_deg(mean: np.ndarray, i0: int = 50, i1: int = 200) -> float:
    """Unity yaw (degrees from +y, clockwise) of `mean[i1] - mean[i0]`."""
    d = mean[i1] - mean[i0]
    return math.degrees(math.atan2(d[0], d[1]))


def trajectory_start(mean: np.ndarray, tangent_m: float = 1.0) -> tuple[tuple[float, float], float]:
    """The first point and the heading (degrees) to the first point `tangent_m` away."""
    d = np.linalg.norm(mean - mean[0], axis=1)
    ahead = mean[int(np.argmax(d >= tangent_m))]
    v = ahead - mean[0]
    return (float(mean[0, 0]), float(mean[0, 1])), math.degrees(math.atan2(v[0], v[1]))


START_CONVENTIONS = ("mean-trajectory", "tangent-50-200", "condition")


def simulate(trial_id: int, params: dict | None = None, start: str = "mean-trajectory", mean: np.ndarray | None = None,
             conditions: str | Path = CONDITIONS_A, time_limit_s: float = 120.0, trim: str = "last-influence") -> dict:
    """One simulated trial: `path` (trimmed), `raw` (the binding's result)."""
    kw = {}
    if start not in START_CONVENTIONS:
        raise ValueError(f"start must be one of {START_CONVENTIONS}, not {start!r}")
    if start != "condition" and mean is None:
        raise ValueError(f"start={start!r} needs the mean trajectory")
    if start == "mean-trajectory":
        kw["start"], kw["heading_deg"] = trajectory_start(mean)
    elif start == "tangent-50-200":
        kw["heading_deg"] = tangent_heading_deg(mean)
    raw = _ext().simulate_herder(str(conditions), int(trial_id), dpmp=dpmp_overrides(params or {}), time_limit_s=time_limit_s, **kw)
    h = raw["herder"]
    if trim == "last-influence":
        path = trim_at_last_influence(h, raw["targets"])
    elif trim == "drop-20%":
        path = h[: max(2, int(round(0.8 * len(h))))]
    else:
        raise ValueError(f"trim must be last-influence or drop-20%, not {trim!r}")
    return {"path": path, "raw": raw}


def sim_error(trial_id: int, mean: np.ndarray, params: dict | None = None, **kw) -> dict:
    """DTW/1000 error of the simulation against the mean human path, and its path length."""
    s = simulate(trial_id, params, mean=mean, **kw)
    r = resample(s["path"])
    return {
        "trial_id": trial_id,
        "error_m": dtw(r, mean) / N_POINTS,
        "path_length_m": path_length(s["path"]),
        "outcome": s["raw"]["outcome"],
        "duration_s": s["raw"]["duration_s"],
        "path": s["path"],
        "target": s["raw"]["targets"][0, 0],
    }


def objective(x, names, fixed, trial_id, mean, start="mean-trajectory", **kw) -> float:
    params = dict(fixed)
    params.update(zip(names, x))
    s = simulate(trial_id, params, start=start, mean=mean, **kw)
    return dtw(resample(s["path"]), mean)


def fit_trial(trial_id: int, mean: np.ndarray, names, bounds, starts: np.ndarray, fixed: dict, maxiter: int = 30,
              start: str = "mean-trajectory") -> list[dict]:
    """SLSQP from each row of `starts`; one dict per start (x, fun, nfev, nit, success)."""
    out = []
    for x0 in starts:
        r = minimize(objective, np.asarray(x0, float), args=(names, fixed, trial_id, mean, start), method="SLSQP",
                     bounds=bounds, options={"eps": 0.01, "maxiter": maxiter, "ftol": 1e-6})
        out.append({"x": [float(v) for v in r.x], "fun": float(r.fun), "nfev": int(r.nfev), "nit": int(r.nit),
                    "success": bool(r.success)})
    return out


def fit(means: dict[int, np.ndarray], n_starts: int = 10, seed: int = 0, stages=STAGES, maxiter: int = 30,
        start: str = "mean-trajectory", fixed: dict | None = None, log=None) -> dict:
    """The staged fit over every trial of `means` (trial id -> mean path). Returns per
    stage: per trial the per-start results and the median over starts; the median, mean,
    SD over trials; and the parameters after each stage."""
    if not means:
        raise ValueError("no mean trajectories to fit")
    rng = np.random.default_rng(seed)
    fixed = dict(THESIS if fixed is None else fixed)
    report = {"stages": [], "start": start, "n_starts": n_starts, "seed": seed}
    t0 = time.perf_counter()
    for st in stages:
        names, bounds = st["names"], st["bounds"]
        per_trial = {}
        for tid, mean in sorted(means.items()):
            starts = np.column_stack([rng.uniform(lo, hi, n_starts) for lo, hi in st["starts"]])
            runs = fit_trial(tid, mean, names, bounds, starts, fixed, maxiter, start)
            xs = np.array([r["x"] for r in runs])
            per_trial[tid] = {"runs": runs, "median": np.median(xs, axis=0).tolist(),
                              "iqr": (np.percentile(xs, 75, axis=0) - np.percentile(xs, 25, axis=0)).tolist()}
            if log:
                log(f"stage {names} trial {tid}: median {per_trial[tid]['median']} iqr {per_trial[tid]['iqr']}")
        med = np.array([v["median"] for v in per_trial.values()])
        summary = {n: {"median": float(np.median(med[:, i])), "mean": float(med[:, i].mean()), "sd": float(med[:, i].std(ddof=1)) if len(med) > 1 else 0.0}
                   for i, n in enumerate(names)}
        fixed.update({n: summary[n]["median"] for n in names})
        report["stages"].append({"names": names, "per_trial": per_trial, "summary": summary})
    report["params"] = fixed
    report["seconds"] = time.perf_counter() - t0
    return report
