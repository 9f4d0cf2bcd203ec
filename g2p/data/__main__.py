"""``python -m g2p.data [--scale S] [--datasets ...] [--out DIR] [--workers N]``

Builds the embedded benchmark datasets (R2R-CE / RxR-CE format) and their training corpora
at a scale, resuming whatever is already built, and prints the corpus statistics the paper
reports. Layout: ``{out}/{dataset}/{scale}/`` (scenes, splits) and ``.../corpus/train/``.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from g2p.data.corpus import CorpusConfig, build_corpus, format_stats
from g2p.data.episodes import split_path
from g2p.data.generate import SCALES, SPLITS, build_dataset, scenes_dir, spec_for


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", default="smoke", choices=sorted(SCALES))
    ap.add_argument("--datasets", nargs="+", default=["embedded_r2r", "embedded_rxr"],
                    choices=["embedded_r2r", "embedded_rxr"])
    ap.add_argument("--out", type=Path, default=Path("runs/data"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    for name in args.datasets:
        spec = spec_for(name, args.scale)
        root = build_dataset(spec, args.out / name / args.scale, workers=args.workers)
        role = None if spec.style == "r2r" else "guide"
        print(f"{name} ({args.scale}) at {root}: " + ", ".join(
            f"{s} {_count(root, s)}" for s in SPLITS))
        summary = build_corpus(split_path(root, "train", role), scenes_dir(root), root / "corpus" / "train",
                               CorpusConfig(workers=args.workers))
        print(f"corpus {summary.root}: built {summary.built_now} episodes now "
              f"({summary.samples_per_s:.0f} samples/s)\n" + format_stats(summary.stats))
    return 0


def _count(root: Path, split: str) -> int:
    return json.loads((root / "dataset.json").read_text())["episodes"][split]


if __name__ == "__main__":
    raise SystemExit(main())
