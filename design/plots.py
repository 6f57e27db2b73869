"""Convergence curve and the 3^4 fitness heatmap (seed 000 Fig. 3) from a search record."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def convergence(entries: list[dict], out: Path, label: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    searched = [e for e in entries if e.get("role", "search") == "search"]
    best = np.maximum.accumulate([e["fitness"] for e in searched])
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(np.arange(1, len(best) + 1), best, marker="o", label=label)
    default = [e["fitness"] for e in entries if e.get("role") == "default"]
    if default:
        ax.axhline(default[0], color="gray", ls="--", label="default design")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best fitness")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100, metadata={"Software": None})  # the same record, the same bytes
    plt.close(fig)
    return out


def heatmap(entries: list[dict], levels: int, out: Path) -> Path:
    """Rows: (front thigh, front shank) levels; columns: (hind thigh, hind shank)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = sorted({round(v, 6) for e in entries for v in e["xi"]})
    grid = np.full((levels * levels, levels * levels), np.nan)
    axis = {v: i for i, v in enumerate(sorted({round(e["xi"][0], 6) for e in entries if e.get("role") == "search"}))}
    if len(axis) != levels:
        axis = {v: i for i, v in enumerate(values[:levels])}
    for e in entries:
        if e.get("role", "search") != "search":
            continue
        idx = [axis.get(round(v, 6)) for v in e["xi"]]
        if None in idx:
            continue
        grid[idx[0] * levels + idx[1], idx[2] * levels + idx[3]] = e["fitness"]
    ticks = [f"{a:.1f},{b:.1f}" for a in axis for b in axis]
    fig, ax = plt.subplots(figsize=(7, 6))
    im = ax.imshow(grid, cmap="viridis")
    ax.set_xticks(range(len(ticks)), ticks, rotation=90)
    ax.set_yticks(range(len(ticks)), ticks)
    ax.set_xlabel("hind thigh, hind shank")
    ax.set_ylabel("front thigh, front shank")
    fig.colorbar(im, label="fitness")
    fig.tight_layout()
    fig.savefig(out, dpi=100, metadata={"Software": None})  # the same record, the same bytes
    plt.close(fig)
    return out
