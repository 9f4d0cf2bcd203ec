"""Peak memory of the corpus build and of the training loader, at two corpus sizes (x1, x4),
each in a fresh process (peak RSS from ``getrusage``), so growth with the corpus shows as a ratio:

  corpus_build_peak_rss_mb     building a corpus of 8 train episodes (goal <= 2048 MB)
  corpus_build_rss_ratio_x4    the same for 32 episodes over 8 (flat: ~1)
  loader_peak_rss_mb           reading every sample of the 8-episode corpus (ViKeyMem history)
  loader_rss_ratio_x4          the same for 32 episodes over 8
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

BUILD = """
import resource, sys
from pathlib import Path
from g2p.data.corpus import build_corpus
from g2p.data.episodes import split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
n, out = int(sys.argv[1]), Path(sys.argv[2])
root = build_dataset(DatasetSpec(train_scenes=2 * n, episodes_per_scene=4, val_seen_episodes=1, unseen_scenes=1,
                                 unseen_episodes_per_scene=1), out / "data", progress=False)
build_corpus(split_path(root, "train"), scenes_dir(root), out / "corpus", progress=False)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""
LOAD = """
import resource, sys
from g2p.model.dataset import CorpusDataset
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import ModelConfig
data = CorpusDataset(sys.argv[1], load_tokenizer(), ModelConfig().input_config())
for i in range(len(data)):
    data[i]
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def _peak(script: str, *args: str) -> float:
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, check=True)
    return float(done.stdout.strip().splitlines()[-1])


def run() -> dict[str, tuple[float, str]]:
    build, load = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 4):
            out = Path(tmp) / f"x{n}"
            build[n] = _peak(BUILD, str(n), str(out))
            load[n] = _peak(LOAD, str(out / "corpus"))
    return {"corpus_build_peak_rss_mb": (build[1], "MB"), "corpus_build_rss_ratio_x4": (build[4] / build[1], "x"),
            "loader_peak_rss_mb": (load[1], "MB"), "loader_rss_ratio_x4": (load[4] / load[1], "x")}
