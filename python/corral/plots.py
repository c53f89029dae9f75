"""Pictures of training: the learning curve (success rate, completion time, return)."""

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
