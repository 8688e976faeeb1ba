"""The report's plots (matplotlib, Agg, PNG): score per scenario type per planner, latency per stage, the
shield's level per step. Each returns the path written, or None when the run has nothing to show."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..atomic import atomic_output  # noqa: E402
from . import tables  # noqa: E402

PALETTE = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c", "#ccb974",
           "#64b5cd")
LEVEL_COLOURS = {"none": "#55a868", "retime": "#a1d99b", "pull_back": "#fdd49e", "replace": "#fc8d59",
                 "emergency": "#d7301f"}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def score_per_type(run: tables.Run, mode: str, path: Path) -> Path | None:
    """Horizontal grouped bars: one group per scenario type, one bar per planner."""
    types = sorted({r["type"] for r in run.rows if r["mode"] == mode and "type" in r})
    if not types:
        return None
    n = len(run.planners)
    fig, ax = plt.subplots(figsize=(8, 0.11 * len(types) * max(1, n) + 1.2))
    height = 0.8 / max(1, n)
    for j, p in enumerate(run.planners):
        vals = []
        for t in types:
            s = tables._mean_score([r for r in tables._scored(run, p, mode) if r["type"] == t])  # noqa: SLF001
            vals.append(np.nan if s is None else s)
        y = np.arange(len(types)) + (j - (n - 1) / 2) * height
        ax.barh(y, vals, height=height, color=PALETTE[j % len(PALETTE)], label=p)
    ax.set_yticks(np.arange(len(types)), [t.replace("_", " ") for t in types], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("score (x100)")
    ax.set_title(f"score per scenario type ({dict(tables.MODE_COLUMNS)[mode]})", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(axis="x", alpha=0.3)
    return _save(fig, path)


def latency_per_stage(run: tables.Run, path: Path) -> Path | None:
    """Per stage, one bar per planner and mode: the p50 latency (ms, log scale), the p95 as a whisker."""
    _, data = tables.latency(run)
    if not data:
        return None
    stages = [s for s in tables.STAGES if any(s in d for d in data.values())]
    keys = list(data)
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(stages) * max(1, len(keys)) * 0.5 + 2), 3.6))
    width = 0.8 / len(keys)
    for j, key in enumerate(keys):
        x = np.arange(len(stages)) + (j - (len(keys) - 1) / 2) * width
        p50 = np.array([np.percentile(data[key][s], 50) if s in data[key] else np.nan for s in stages])
        p95 = np.array([np.percentile(data[key][s], 95) if s in data[key] else np.nan for s in stages])
        ax.bar(x, p50, width=width, color=PALETTE[j % len(PALETTE)], label=key.replace("|", " "))
        ax.errorbar(x, p50, yerr=[np.zeros_like(p50), np.nan_to_num(p95 - p50)], fmt="none", ecolor="k", lw=0.7,
                    capsize=2)
    ax.set_xticks(np.arange(len(stages)), stages, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("ms (bar: p50, whisker: p95)")
    ax.set_title("latency per stage", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(axis="y", alpha=0.3, which="both")
    return _save(fig, path)


def fallback_levels(run: tables.Run, path: Path) -> Path | None:
    """Stacked bars: the share of steps per shield level, one bar per planner and mode (those with a shield)."""
    _, data = tables.shield_levels(run)
    if not data:
        return None
    keys = list(data)
    levels = data[keys[0]][0]
    fig, ax = plt.subplots(figsize=(max(5, 1.1 * len(keys) + 2), 3.6))
    bottom = np.zeros(len(keys))
    for k, lv in enumerate(levels):
        share = np.array([data[key][1].get(lv, 0) / max(1, sum(data[key][1].values())) for key in keys]) * 100.0
        ax.bar(range(len(keys)), share, bottom=bottom, label=lv,
               color=LEVEL_COLOURS.get(lv, PALETTE[k % len(PALETTE)]))
        bottom += share
    ax.set_xticks(range(len(keys)), [k.replace("|", "\n") for k in keys], fontsize=7)
    ax.set_ylim(0, 100)
    ax.set_ylabel("% of steps")
    ax.set_title("shield level per step", fontsize=9)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _save(fig, path)
