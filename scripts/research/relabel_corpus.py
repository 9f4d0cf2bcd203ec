"""A copy of the cpu corpus with another STOP label radius (section 16): the same episodes,
rollouts and frames, labelled STOP within ``--stop-radius`` metres of the goal instead of the
paper's 1.0 m (the success rule stays 3 m). A research deviation of the labels, never of the
benchmark: evaluations run on the unchanged val_unseen episodes.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/relabel_corpus.py --stop-radius 2.0 OUT
"""
import json
import sys
from pathlib import Path

from g2p.canvas import Canvas
from g2p.data.corpus import CorpusConfig, build_corpus
from g2p.data.rollout import RolloutConfig
from g2p.geometry import Camera
from g2p.labels import LabelConfig
from g2p.sim.protocol import SimConfig

ROOT = Path("runs/data/embedded_r2r/cpu")
radius, out = float(sys.argv[sys.argv.index("--stop-radius") + 1]), Path(sys.argv[-1])
for split in ("train", "val_seen"):
    saved = json.loads((ROOT / "corpus" / split / "corpus.json").read_text())
    c = saved["config"]
    config = CorpusConfig(backend=c["backend"], sim=SimConfig(**{**c["sim"], "camera": Camera(**c["sim"]["camera"])}),
                          rollout=RolloutConfig(**c["rollout"]), label=LabelConfig(**{**c["label"], "stop_radius": radius}),
                          canvas=Canvas(**c["canvas"]), format=c["format"], workers=1)
    summary = build_corpus(saved["episodes_file"], ROOT / "scenes", out / split, config, progress=False)
    print(split, summary.episodes, "episodes", summary.samples, "samples", json.dumps(summary.stats["share"]), flush=True)
