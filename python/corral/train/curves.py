"""Pictures of training runs: `ppo_v1`'s learning curve (success rate, completion time,
return per rollout) and `dagger`'s validation curve (each validated checkpoint)."""

from __future__ import annotations

import csv
from pathlib import Path


def learning_curve(curve_csv: Path, out_svg: Path, title: str) -> Path:
    """Plots `curve.csv` (one row per PPO rollout) to an SVG with three panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(curve_csv.open()))
    steps = [int(r["steps"]) / 1e6 for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), constrained_layout=True)
    for ax, key, label in zip(
        axes,
        ("success_rate", "median_duration_s", "mean_return"),
        ("episodes with every TA contained", "median episode length, s", "mean episode return"),
    ):
        ax.plot(steps, [float(r[key]) for r in rows], lw=1.2, color="#b22222")
        ax.set_xlabel("environment steps (millions)")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.02, 1.02)
    fig.suptitle(title, fontsize=11)
    fig.savefig(out_svg)
    plt.close(fig)
    return out_svg


def validation_curve(curve_csv: Path, out_svg: Path, title: str) -> Path:
    """Plots a v2 run's `curve.csv` (one row per validated candidate: success rate, median
    and mean completion time on the validation starts vs PPO decisions) to an SVG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(curve_csv.open()))
    x = [int(r["ppo_steps"]) / 1e3 for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), constrained_layout=True)
    axes[0].plot(x, [float(r["success_rate"]) for r in rows], "o-", lw=1.2, color="#b22222")
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].set_title("validation trials with every TA contained", fontsize=10)
    axes[1].plot(x, [float(r["median_completion_s"]) for r in rows], "o-", lw=1.2, color="#b22222", label="median")
    axes[1].plot(x, [float(r["mean_completion_s"]) for r in rows], "s--", lw=1.0, color="#555555", label="mean")
    axes[1].set_title("validation completion time, s", fontsize=10)
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("PPO decisions (thousands)")
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    fig.savefig(out_svg)
    plt.close(fig)
    return out_svg
