"""A copy of a cpu corpus with another STOP label radius (sections 17 and 31): the same episodes,
rollouts and frames, labelled STOP within ``--stop-radius`` metres of the goal instead of the
paper's 1.0 m (the success rule stays 3 m). A research deviation of the labels, never of the
benchmark: evaluations run on the unchanged val_unseen episodes. ``--root``: the cpu dataset
folder (default ``runs/data/embedded_r2r/cpu``; the fixed data: ``runs/fixed/data/embedded_r2r/cpu``);
``--splits`` (default ``train,val_seen``); ``--workers`` (default 1). An on-policy corpus built on
the copy (``g2p onpolicy --base``) labels its poses with the copy's radius too.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/relabel_corpus.py --stop-radius 2.0 OUT
"""
import argparse
import json
from pathlib import Path

from g2p.canvas import Canvas
from g2p.data.corpus import CorpusConfig, build_corpus
from g2p.data.rollout import RolloutConfig
from g2p.geometry import Camera
from g2p.labels import LabelConfig
from g2p.sim.protocol import SimConfig


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--stop-radius", type=float, required=True)
    p.add_argument("--root", type=Path, default=Path("runs/data/embedded_r2r/cpu"))
    p.add_argument("--splits", default="train,val_seen")
    p.add_argument("--workers", type=int, default=1)
    a = p.parse_args()
    for split in a.splits.split(","):
        saved = json.loads((a.root / "corpus" / split / "corpus.json").read_text())
        c = saved["config"]
        config = CorpusConfig(backend=c["backend"], sim=SimConfig(**{**c["sim"], "camera": Camera(**c["sim"]["camera"])}),
                              rollout=RolloutConfig(**c["rollout"]),
                              label=LabelConfig(**{**c["label"], "stop_radius": a.stop_radius}),
                              canvas=Canvas(**c["canvas"]), format=c["format"], workers=a.workers)
        summary = build_corpus(saved["episodes_file"], a.root / "scenes", a.out / split, config, progress=False)
        print(split, summary.episodes, "episodes", summary.samples, "samples", json.dumps(summary.stats["share"]), flush=True)


if __name__ == "__main__":  # --workers spawns processes that import this file
    main()
