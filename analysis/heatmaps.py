"""GT-pixel distribution heatmaps (App. F, Fig. "Ground-truth pixel distribution").

Every forward (RGB-region) target of a corpus is counted at its RGB pixel, so the output
space is ``H x W`` (256 x 256) counting units. Three panels: raw counts, and counts clipped
at the 99.5th and 98th percentiles (values above the threshold set to it), as in the paper.
The percentiles are taken over the pixels that have at least one label: on a small corpus
most pixels have none, and a percentile over all pixels would clip everything to 0.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

CLIPS = (None, 99.5, 98.0)


def gt_pixel_counts(rgb_xy: np.ndarray, width: int = 256, height: int = 256) -> np.ndarray:
    """``(height, width)`` counts of continuous RGB pixels ``(N, 2)``; NaN rows (directives) are skipped."""
    xy = np.asarray(rgb_xy, dtype=np.float64).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    c = np.clip(np.floor(xy).astype(np.int64), 0, [width - 1, height - 1])
    counts = np.zeros((height, width), dtype=np.int64)
    np.add.at(counts, (c[:, 1], c[:, 0]), 1)
    return counts


def clipped(counts: np.ndarray, percentile: float | None) -> np.ndarray:
    """Counts with values above the ``percentile``-th percentile of the labelled pixels set to it (None: raw)."""
    if percentile is None or not counts.any():
        return counts.astype(np.float64)
    return np.minimum(counts, np.percentile(counts[counts > 0], percentile)).astype(np.float64)


def write_heatmaps(corpus: Path, out_stem: Path, title: str) -> dict:
    """Figure ``{out_stem}.png`` / ``.pdf`` and provenance ``{out_stem}.json`` from a corpus directory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = pd.read_parquet(corpus / "index.parquet", columns=["rgb_x", "rgb_y"])
    manifest = json.loads((corpus / "corpus.json").read_text())
    counts = gt_pixel_counts(index[["rgb_x", "rgb_y"]].to_numpy())
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, pct in zip(axes, CLIPS):
        im = ax.imshow(clipped(counts, pct), cmap="viridis", interpolation="nearest")
        ax.set_title("raw counts" if pct is None else f"clipped at p{pct:g}")
        ax.set_xticks([0, 128, 255])
        ax.set_yticks([0, 128, 255])
        fig.colorbar(im, ax=ax, fraction=0.046)
    fig.suptitle(f"{title}: {int(counts.sum()):,} forward GT pixels of {len(index):,} samples")
    fig.tight_layout()
    out_stem.parent.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        fig.savefig(out_stem.with_suffix(f".{ext}"), dpi=110)
    plt.close(fig)
    provenance = {"figure": "gt_pixel_heatmaps", "corpus": str(corpus), "fingerprint": manifest["fingerprint"],
                  "episodes_file": manifest["episodes_file"], "episodes_sha256": manifest["episodes_sha256"],
                  "samples": int(len(index)), "forward_samples": int(counts.sum()),
                  "pixels_with_labels": int(np.count_nonzero(counts))}
    out_stem.with_suffix(".json").write_text(json.dumps(provenance, indent=1))
    return provenance
