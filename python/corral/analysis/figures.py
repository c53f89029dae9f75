"""Figures (matplotlib, PNG + SVG): bird's-eye trajectories with the mean and its band,
trace maps, overlap bars and policy scores."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import traces

HALF_WIDTH, HALF_DEPTH, CZ_RADIUS = 60.0, 45.0, 4.0
HUMAN, AA, MEAN, TA, START = "#6b6b6b", "#c0392b", "#1f4e79", "#2e8b57", "#e69f00"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _field(ax, title: str = ""):
    plt = _plt()
    ax.add_patch(plt.Rectangle((-HALF_WIDTH, -HALF_DEPTH), 2 * HALF_WIDTH, 2 * HALF_DEPTH, fill=False, lw=1.2, color="black"))
    ax.add_patch(plt.Circle((0, 0), CZ_RADIUS, color="#d62728", alpha=0.35, lw=0))
    ax.set_xlim(-HALF_WIDTH - 2, HALF_WIDTH + 2)
    ax.set_ylim(-HALF_DEPTH - 2, HALF_DEPTH + 2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m; Unity z)")
    if title:
        ax.set_title(title, fontsize=10)


def band_polygon(mean: np.ndarray, halfwidth: float) -> np.ndarray:
    """The band around `mean` as a closed polygon (offset curves along the normals)."""
    d = np.gradient(mean, axis=0)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / norm
    return np.concatenate([mean + halfwidth * n, (mean - halfwidth * n)[::-1]])


def save(fig, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.png", out / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=130)
    fig.savefig(paths[1])
    _plt().close(fig)
    return paths


def trajectories(out: Path, stem: str, title: str, humans: list[np.ndarray], aas: list[np.ndarray], targets0: np.ndarray,
                 means: list[tuple[np.ndarray, float]] = (), aa_label: str = "AA", mean_label: str = "mean") -> list[Path]:
    """Bird's-eye view: human paths (grey), each mean path and its 90 % band (blue), AA
    paths (red), TA starts (green), herder starts (orange)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 5.0), constrained_layout=True)
    _field(ax, title)
    for i, (mean, hw) in enumerate(means):
        ax.add_patch(plt.Polygon(band_polygon(mean, hw), color=MEAN, alpha=0.18, lw=0, label="90 % band" if i == 0 else None))
    for i, p in enumerate(humans):
        ax.plot(p[:, 0], p[:, 1], color=HUMAN, lw=0.8, alpha=0.7, label="human" if i == 0 else None)
    for i, (mean, hw) in enumerate(means):
        ax.plot(mean[:, 0], mean[:, 1], color=MEAN, lw=2.0, label=f"{mean_label} (band ±{hw:.1f} m)" if i == 0 else None)
    for i, p in enumerate(aas):
        ax.plot(p[:, 0], p[:, 1], color=AA, lw=1.4, label=aa_label if i == 0 else None)
    ax.scatter(targets0[:, 0], targets0[:, 1], color=TA, s=30, zorder=5, label="TA start")
    starts = [p[0] for p in humans + aas if len(p)]
    if starts:
        s = np.array(starts)
        ax.scatter(s[:, 0], s[:, 1], color=START, s=30, zorder=5, marker="s", label="herder start")
    ax.legend(loc="best", fontsize=7, framealpha=0.8)
    return save(fig, out, stem)


def trace_maps(out: Path, stem: str, title: str, weighted: np.ndarray, threshold: float, overlay: list[np.ndarray],
               overlay_label: str = "AA") -> list[Path]:
    """Weighted (sqrt counts) and binary trace maps with paths drawn over them."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    extent = (-HALF_WIDTH, HALF_WIDTH, -HALF_DEPTH, HALF_DEPTH)
    im = axes[0].imshow(weighted.T, origin="lower", extent=extent, cmap="viridis")
    fig.colorbar(im, ax=axes[0], shrink=0.8, label="sqrt(samples per 5 m bin)")
    axes[1].imshow(traces.binary_map(weighted, threshold).T, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1)
    for ax, name in zip(axes, ("weighted trace map", f"binary trace map (> {threshold:g})")):
        for i, p in enumerate(overlay):
            ax.plot(p[:, 0], p[:, 1], color=AA, lw=1.2, label=overlay_label if i == 0 else None)
        ax.add_patch(plt.Circle((0, 0), CZ_RADIUS, color="#d62728", alpha=0.5, lw=0))
        ax.set_title(f"{title}: {name}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_aspect("equal")
        if overlay:
            ax.legend(loc="upper left", fontsize=7)
    axes[0].set_ylabel("y (m)")
    return save(fig, out, stem)


def bars(out: Path, stem: str, title: str, labels: list[str], series: dict[str, list[float]], ylabel: str,
         ylim: tuple[float, float] | None = None, horizontal: bool = False) -> list[Path]:
    """Grouped bars: one group per label, one bar per series."""
    plt = _plt()
    n = len(labels)
    k = max(len(series), 1)
    size = (7.5, max(2.5, 0.16 * n * k + 1.2)) if horizontal else (max(5.0, 0.55 * n * k + 2), 3.8)
    fig, ax = plt.subplots(figsize=size, constrained_layout=True)
    pos = np.arange(n)
    w = 0.8 / k
    colors = ["#1f4e79", "#c0392b", "#2e8b57", "#e69f00", "#6b6b6b"]
    for i, (name, vals) in enumerate(series.items()):
        off = pos - 0.4 + w * (i + 0.5)
        if horizontal:
            ax.barh(off, vals, height=w, label=name, color=colors[i % len(colors)])
        else:
            ax.bar(off, vals, width=w, label=name, color=colors[i % len(colors)])
    if horizontal:
        ax.set_yticks(pos, labels, fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(ylabel)
        if ylim:
            ax.set_xlim(*ylim)
    else:
        ax.set_xticks(pos, labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(ylabel)
        if ylim:
            ax.set_ylim(*ylim)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="x" if horizontal else "y")
    if len(series) > 1:
        ax.legend(fontsize=8)
    return save(fig, out, stem)


def sim_vs_mean_grid(out: Path, stem: str, title: str, items: list[dict]) -> list[Path]:
    """One small bird's-eye panel per trial: the mean human path (blue), the simulated path
    (red), the TA's start (green); each titled with its DTW/1000 error. `items`: dicts with
    trial_id, mean, sim, target, error_m."""
    plt = _plt()
    n = len(items)
    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), constrained_layout=True, squeeze=False)
    for ax, it in zip(axes.flat, items):
        _field(ax)
        ax.plot(it["mean"][:, 0], it["mean"][:, 1], color=MEAN, lw=1.6, label="mean human")
        ax.plot(it["sim"][:, 0], it["sim"][:, 1], color=AA, lw=1.2, label="simulation")
        ax.scatter([it["target"][0]], [it["target"][1]], color=TA, s=18, zorder=5)
        ax.scatter([it["mean"][0, 0]], [it["mean"][0, 1]], color=START, s=18, marker="s", zorder=5)
        ax.set_title(f"trial {it['trial_id']}: {it['error_m']:.2f} m", fontsize=9)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(loc="upper left", fontsize=6)
    fig.suptitle(title, fontsize=10)
    return save(fig, out, stem)
