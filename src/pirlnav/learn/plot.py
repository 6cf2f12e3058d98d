"""Training curves of several runs in one picture: success, critic loss, learning rates
(or, for BC runs, loss, accuracy and learning rate).

Reads each run's metrics.jsonl (one line per update), so it works on BC, PPO and finetune
runs alike (panels a run has no metric for stay empty for it).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

RL_PANELS = (
    ("success", "training success (last 100 episodes)", False),
    ("value_loss", "critic loss", True),
    ("lr_actor", "actor learning rate (solid) / critic (dashed)", False),
)
BC_PANELS = (
    ("loss", "BC loss (inflection weighted)", True),
    ("accuracy", "action accuracy on demos", False),
    ("lr", "learning rate", False),
)


def read_metrics(run: Path) -> list[dict]:
    """The metrics lines of a run folder; ValueError names a run without any."""
    path = run / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{run}: no metrics.jsonl (not a run folder?)")
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue  # a half-written last line of a killed run
    if not rows:
        raise ValueError(f"{path}: no metrics yet")
    return rows


def series(rows: list[dict], key: str) -> tuple[list[float], list[float]]:
    """(steps, values) of one metric, skipping lines without it or with NaN."""
    xs, ys = [], []
    for r in rows:
        v = r.get(key)
        if isinstance(v, (int, float)) and not math.isnan(v):
            xs.append(r["step"])
            ys.append(v)
    return xs, ys


def smooth(ys: list[float]) -> list[float]:
    """Moving average over about 1/50 of the points (at least 1), for noisy per-update curves."""
    import numpy as np

    w = max(1, len(ys) // 50)
    if w == 1:
        return ys
    y = np.asarray(ys, np.float64)
    c = np.cumsum(np.insert(y, 0, 0.0))
    out = (c[w:] - c[:-w]) / w  # mean of the w points ending at each index
    return list(np.concatenate([y[: w - 1], out]))


def plot_runs(runs: list[Path], out: Path, labels: list[str] | None = None) -> None:
    """Write a PNG with one line per run: RL panels (success, critic loss, rates), or BC
    panels (loss, accuracy, rate) when no run has RL metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pirlnav.task.show import save_figure_atomic

    if labels is not None and len(labels) != len(runs):
        raise ValueError(f"{len(labels)} labels for {len(runs)} runs")
    data = [read_metrics(r) for r in runs]
    rl = any("value_loss" in row for rows in data for row in rows[:1])
    panels = RL_PANELS if rl else BC_PANELS
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.6))
    for k, (rows, run) in enumerate(zip(data, runs, strict=True)):
        label = labels[k] if labels else run.name
        colour = f"C{k % 10}"
        for ax, (key, title, log) in zip(axes, panels, strict=True):
            xs, ys = series(rows, key)
            if xs:
                ax.plot(
                    xs,
                    ys if key.startswith("lr") else smooth(ys),
                    color=colour,
                    label=label,
                    lw=1.4,
                )
            if key == "lr_actor":
                cx, cy = series(rows, "lr_critic")
                if cx:
                    ax.plot(cx, cy, color=colour, ls="--", lw=1.0)
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("env steps")
            if log:
                ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure_atomic(fig, out)
    plt.close(fig)
