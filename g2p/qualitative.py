"""Qualitative episode figures (App. H): decision frames with the predicted pixel as a red dot,
and a top-down map of the executed path against the reference path.

Frames are re-rendered from the record's stored poses (``trajectory``, ``headings``) at the
steps where the policy answered, so evaluation keeps no images; the map is the simulator's
navigable area sampled through the protocol (``is_navigable``), so any backend works.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from g2p.canvas import Canvas  # noqa: E402
from g2p.paradigms import parse_output  # noqa: E402
from g2p.store import atomic_write  # noqa: E402

MAP_CELL_M = 0.1


def episode_figure(record, sim, reference: np.ndarray, goal: np.ndarray, paradigm: str, canvas: Canvas = Canvas(),
                   frames: int = 5):
    """A matplotlib figure for one evaluation record (a row of ``records.parquet``)."""
    path = np.asarray(record["trajectory"], dtype=np.float64).reshape(-1, 3)
    headings = np.asarray(record["headings"], dtype=np.float64)
    parsed = [(s, t, parse_output(paradigm, t).coord) for s, t in json.loads(record["answers"])]
    answers = [a for a in parsed if a[2] is not None]
    picks = [answers[i] for i in np.unique(np.linspace(0, len(answers) - 1, min(frames, len(answers))).astype(int))] \
        if answers else []
    fig, axes = plt.subplots(1, len(picks) + 1, figsize=(3.2 * (len(picks) + 1), 3.2), squeeze=False)
    for ax, (step, text, coord) in zip(axes[0], picks):
        obs = sim.reset(path[step], headings[step])
        ax.imshow(canvas.pad(obs.rgb))
        x, y = canvas.normalized_to_canvas(np.asarray(coord))
        ax.scatter([x], [y], s=40, c="red", edgecolors="white", linewidths=0.8)
        ax.set_title(f"step {step}: {text}", fontsize=8)
        ax.axis("off")
    top_down(axes[0][-1], sim, path, np.asarray(reference, dtype=np.float64), np.asarray(goal, dtype=np.float64))
    axes[0][-1].set_title(f"{record['episode_id']}: SR {record['success']:.0f}, NE {record['ne']:.2f} m", fontsize=8)
    fig.tight_layout()
    return fig


def top_down(ax, sim, path: np.ndarray, reference: np.ndarray | None, goal: np.ndarray) -> None:
    """The navigable area around a path (sampled through `is_navigable`), the reference path
    (when given) and the executed one, start and goal."""
    free, extent = floor_map(sim, np.vstack([path, goal[None]] + ([reference] if reference is not None else [])))
    ax.imshow(free, cmap="Greys_r", origin="lower", extent=extent, alpha=0.6)
    if reference is not None:
        ax.plot(reference[:, 0], reference[:, 2], "--", color="tab:green", lw=1.5, label="reference")
    ax.plot(path[:, 0], path[:, 2], "-", color="tab:blue", lw=1.5, label="executed")
    ax.scatter(path[0, 0], path[0, 2], c="tab:blue", marker="o", s=30, label="start")
    ax.scatter(goal[0], goal[2], c="red", marker="*", s=80, label="goal")
    ax.set_aspect("equal")
    ax.legend(fontsize=6, loc="best")
    ax.set_xticks([]), ax.set_yticks([])


def floor_map(sim, points: np.ndarray, margin_m: float = 1.5) -> tuple[np.ndarray, tuple[float, ...]]:
    """The navigable floor around ``points (N, 3)`` at their first point's height, sampled every
    ``MAP_CELL_M`` through ``is_navigable``: a boolean ``(rows, cols)`` image (rows along z)
    and its ``imshow`` extent ``(x0, x1, z0, z1)``."""
    lo, hi = points[:, [0, 2]].min(0) - margin_m, points[:, [0, 2]].max(0) + margin_m
    xs, zs = np.arange(lo[0], hi[0], MAP_CELL_M), np.arange(lo[1], hi[1], MAP_CELL_M)
    gx, gz = np.meshgrid(xs, zs)
    grid = np.stack([gx.ravel(), np.full(gx.size, points[0, 1]), gz.ravel()], axis=1)
    return np.asarray(sim.is_navigable(grid)).reshape(gx.shape), (lo[0], hi[0], lo[1], hi[1])


def save_figure(fig, out: Path) -> None:
    """Write ``out`` (PNG) and its PDF twin atomically, the PNG last (it marks the figure
    done), and close the figure."""
    atomic_write(out.with_suffix(".pdf"), lambda p: fig.savefig(p))
    atomic_write(out, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)
