"""Dataset and corpus build rates (one core, one worker).

  dataset_episodes_per_s     embedded R2R-like episodes sampled, walked by the follower and written
  corpus_samples_per_s       training samples built (rollout + frames + labels + every history)
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from g2p.data.corpus import build_corpus
from g2p.data.episodes import split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir


def run() -> dict[str, tuple[float, str]]:
    spec = DatasetSpec(train_scenes=2, episodes_per_scene=6, val_seen_episodes=2, unseen_scenes=1,
                       unseen_episodes_per_scene=2)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        root = build_dataset(spec, Path(tmp) / "data", progress=False)
        episodes = spec.train_scenes * spec.episodes_per_scene + spec.val_seen_episodes + spec.unseen_episodes_per_scene
        eps = episodes / (time.perf_counter() - t0)
        summary = build_corpus(split_path(root, "train"), scenes_dir(root), Path(tmp) / "corpus", progress=False)
    return {
        "dataset_episodes_per_s": (eps, "episodes/s"),
        "corpus_samples_per_s": (summary.samples_per_s, "samples/s"),
    }
