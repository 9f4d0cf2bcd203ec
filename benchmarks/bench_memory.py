"""Peak memory of the corpus build and of the training loader, at two corpus sizes (x1, x4),
each in a fresh process (its own peak RSS, ``VmHWM``), so growth with the corpus shows as a ratio:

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
import sys
from pathlib import Path
from g2p.data.corpus import build_corpus
from g2p.data.episodes import split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
n, out = int(sys.argv[1]), Path(sys.argv[2])
root = build_dataset(DatasetSpec(train_scenes=2 * n, episodes_per_scene=4, val_seen_episodes=1, unseen_scenes=1,
                                 unseen_episodes_per_scene=1), out / "data", progress=False)
build_corpus(split_path(root, "train"), scenes_dir(root), out / "corpus", progress=False)
"""
LOAD = """
import sys
from g2p.model.dataset import CorpusDataset
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import ModelConfig
data = CorpusDataset(sys.argv[1], load_tokenizer(), ModelConfig().input_config())
for i in range(len(data)):
    data[i]
"""
# Appended to each script: the process's own peak RSS in MB. Not getrusage's ru_maxrss: Linux carries that over
# fork and execve, so a child started by the bench runner (~1 GB with torch loaded) reports the runner's RSS
# (every figure read 1011.46 MB, ratios 1.0). VmHWM belongs to the address space execve made.
PEAK = """
import os, resource, sys
if os.path.exists("/proc/self/status"):
    print(next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:")) / 1024)
else:  # no procfs (macOS, where ru_maxrss is in bytes)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2**20 if sys.platform == "darwin" else 1024))
"""


def _peak(script: str, *args: str) -> float:
    """The peak RSS in MB of a fresh interpreter running ``script`` with ``args``."""
    done = subprocess.run([sys.executable, "-c", script + PEAK, *args], capture_output=True, text=True, check=True)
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
