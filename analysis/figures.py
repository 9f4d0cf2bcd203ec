"""The paper's figures other than the GT-pixel heatmaps (analysis/heatmaps.py):

* training efficiency (App., Fig. "training_efficiency"): R2R SR against training
  device-hours, log x, marker area by model size, our runs next to the published point;
* learning curves (ours, issue 14): per trained row the training loss and the held-out
  (val_seen) coordinate error and region accuracy against step, with the constant-answer
  baseline as a dashed line (:mod:`g2p.heldout`);
* ViKeyMem visualisation (App. D.2, Fig. "VikeyMem_all"): per training episode the
  keyframes ViKeyMem keeps at the episode's last step, chronologically, each with the
  later trajectory points it sees coloured by time, and a BEV map with the same colours.

Each writes ``{stem}.png`` / ``.pdf`` and returns the provenance the report prints.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from g2p.data.corpus import corpus_camera, episode_track, load_frames  # noqa: E402
from g2p.history.vikeymem import ViKeyMem  # noqa: E402
from g2p.qualitative import top_down  # noqa: E402
from g2p.sim import make_simulator  # noqa: E402

MODEL_BILLIONS = {"tiny": 0.02, "internvl3_2b": 2.0, "internvl3_8b": 8.0}


def _save(fig, stem: Path) -> None:
    stem.parent.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        fig.savefig(stem.with_suffix(f".{ext}"), dpi=110)
    plt.close(fig)


def training_efficiency(points: pd.DataFrame, published: pd.DataFrame, stem: Path) -> dict:
    """``points``: our runs (columns label, model, device_hours, success in %); ``published``:
    the paper's points (label, size like "2B", device_hours, success)."""
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for _, p in published.iterrows():
        billions = float(str(p["size"]).rstrip("B")) if str(p["size"]).rstrip("B").replace(".", "").isdigit() else 1.0
        ax.scatter(p.device_hours, p.success, s=40 * billions + 20, c="tab:gray", alpha=0.7)
        ax.annotate(p.label, (p.device_hours, p.success), fontsize=7, xytext=(4, 4), textcoords="offset points")
    for _, p in points.iterrows():
        ax.scatter(p.device_hours, p.success, s=40 * MODEL_BILLIONS.get(p.model, 1.0) + 20, c="tab:red", alpha=0.8)
        ax.annotate(p.label, (p.device_hours, p.success), fontsize=7, xytext=(4, -10), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("training device-hours (log)")
    ax.set_ylabel("R2R val-unseen SR (%)")
    ax.set_title("SR vs training cost (marker area: model size)", fontsize=9)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, stem)
    return {"points": points.to_dict("records"), "published": published.to_dict("records")}


def _against_step(runs: dict[str, dict], titles: tuple[str, ...], figsize, draw):
    """One panel per title against training step: the first the training loss of each run
    (``loss_curve``), the others whatever ``draw(axes, run, colour, label)`` puts there."""
    fig, axes = plt.subplots(1, len(titles), figsize=figsize)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, run) in enumerate(runs.items()):
        c = colours[k % len(colours)]
        loss = run.get("loss_curve") or []
        axes[0].plot([p["step"] for p in loss], [p["loss"] for p in loss], c=c, label=label)
        draw(axes[1:], run, c, label)
    for ax, title in zip(axes, titles):
        ax.set_xlabel("step")
        ax.set_title(title, fontsize=8)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()  # a row's label wrapped: one line can outgrow the figure
    axes[0].legend(handles, [textwrap.fill(label, 40) for label in labels], fontsize=7)
    return fig


def learning_curves(runs: dict[str, dict], stem: Path) -> dict:
    """``runs``: row label -> its training record (``loss_curve``, ``heldout``,
    ``heldout_baseline``). Three panels against step: loss, coordinate error, region accuracy."""
    def draw(axes, rec, c, label):
        held, base = rec.get("heldout") or [], rec.get("heldout_baseline") or {}
        for ax, key in zip(axes, ("coord_err", "region_acc")):
            pts = [(p["step"], p[key]) for p in held if p.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts), c=c, marker=".", label=label)
            if base.get(key) is not None:
                ax.axhline(base[key], c=c, ls="--", lw=0.8)
        for ax, key in ((axes[0], "mean_coord_err"), (axes[1], "region_balanced")):
            # the pixel as the mean of each number's leading digit (what greedy decoding may hide);
            # the region accuracy balanced over the four regions (what a forward-heavy mix hides)
            pts = [(p["step"], p[key]) for p in held if p.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts), c=c, ls=":", marker="x", ms=3)
        if base.get("region_balanced") is not None:
            axes[1].axhline(base["region_balanced"], c=c, ls="-.", lw=0.6)

    fig = _against_step(runs, ("training loss", "val_seen coordinate error (000-999 units; lower is better)",
                               "val_seen region accuracy (higher is better)"), (12, 3.6), draw)
    fig.suptitle(textwrap.fill("dashed: the constant answer (the training corpus' most frequent decision); dotted (x): "
                               "the error of the pixel decoded as each number's leading-digit mean, inside the image, "
                               "and the region accuracy balanced over the four regions (dash-dot: the constant's)",
                               150), fontsize=8)  # wrapped: one line is wider than the figure
    fig.tight_layout()
    _save(fig, stem)
    return {label: {"steps": [p["step"] for p in rec.get("heldout") or []]} for label, rec in runs.items()}


def checkpoint_curves(runs: dict[str, dict], stem: Path) -> dict:
    """``runs``: row label -> ``{"loss_curve": [...], "points": [...]}`` (the training record's
    loss and :func:`g2p.watch.curve`'s checkpoint evaluations). Four panels against step:
    training loss, SR, SPL, parse-failure rate."""
    def draw(axes, run, c, label):
        for ax, key in zip(axes, ("success", "spl", "parse_failure_rate")):
            ax.plot([p["step"] for p in run["points"]], [p[key] for p in run["points"]], c=c, marker="o", label=label)

    fig = _against_step(runs, ("training loss", "SR (checkpoint subset)", "SPL (checkpoint subset)",
                               "parse-failure rate"), (14, 3.4), draw)
    fig.tight_layout()
    _save(fig, stem)
    return {label: [p["step"] for p in run["points"]] for label, run in runs.items()}


def vikeymem_rows(corpus: Path, scenes: str | Path, stem: Path, episodes: int = 3, backend: str = "embedded") -> dict:
    """Rows of keyframes (ViKeyMem's history at each episode's last step) and a BEV map."""
    index = pd.read_parquet(corpus / "index.parquet", columns=["episode_id", "scene_id", "step"])
    last = index.sort_values("step").groupby("episode_id").tail(1).sort_values("episode_id").head(episodes)
    camera, vikeymem = corpus_camera(corpus), ViKeyMem()
    rows = []
    for r in last.itertuples():
        with np.load(corpus / "episodes" / f"{r.episode_id}.npz") as z:
            track = episode_track(z, camera)
        rows.append((r.episode_id, r.scene_id, np.sort(vikeymem.select(track, int(r.step))), int(r.step)))  # oldest first
    width = max(len(k) for _, _, k, _ in rows) + 1
    fig, axes = plt.subplots(len(rows), width, figsize=(2.2 * width, 2.3 * len(rows)), squeeze=False)
    facts = []
    for axrow, (episode_id, scene_id, keys, step) in zip(axes, rows):
        with np.load(corpus / "episodes" / f"{episode_id}.npz") as z:
            positions, uv, visible = z["positions"], z["uv"], z["visible"]
        colours = plt.cm.viridis(np.linspace(0, 1, len(positions)))
        frames = load_frames(corpus / "episodes" / f"{episode_id}.npz", keys) if len(keys) else []
        for ax, k, frame in zip(axrow, keys, frames):
            ax.imshow(frame)
            later = np.arange(k + 1, step + 1)
            seen = later[visible[k, later]]
            ax.scatter(uv[k, seen, 0], uv[k, seen, 1], s=6, c=colours[seen])
            ax.set_title(f"t={k}", fontsize=7)
        for ax in axrow:
            ax.axis("off")
        bev = axrow[-1]
        top_down(bev, make_simulator(backend, scene_id, scenes), positions, None, positions[-1])
        bev.scatter(positions[:, 0], positions[:, 2], s=5, c=colours, zorder=3)
        bev.scatter(positions[keys, 0], positions[keys, 2], s=40, facecolors="none", edgecolors="red", zorder=4)
        bev.set_title(f"{episode_id}: {step + 1} steps, {len(keys)} keyframes", fontsize=7)
        facts.append({"episode_id": episode_id, "steps": step + 1, "keyframes": keys.tolist()})
    fig.tight_layout()
    _save(fig, stem)
    return {"corpus": str(corpus), "episodes": facts}
