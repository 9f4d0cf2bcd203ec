"""The region-first decision rule on a training run's held-out sample (docs/cpu_instrument.md
section 14): for each STOP threshold, the region accuracy and the coordinate error of
``VLMPolicy(decode="region")`` against greedy decoding and the constant answer. The held-out
sample is val_seen's, so thresholds may be chosen here.

    python scripts/research/region_decode.py RUN_FOLDER CHECKPOINT_SUBFOLDER STOP_THRESHOLD ...
"""
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from omegaconf import OmegaConf

from g2p.canvas import Region
from g2p.config import TrainConfig
from g2p.heldout import HeldOut, constant_baseline
from g2p.model.dataset import CorpusDataset
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import Goal2PixelVLM


def main() -> None:
    torch.set_num_threads(1)
    run, ckpt, thresholds = Path(sys.argv[1]), sys.argv[2], [float(x) for x in sys.argv[3:]]
    saved = json.loads((run / "train.json").read_text())["config"]
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved))
    tok = load_tokenizer()
    icfg = cfg.model.input_config(paradigm=cfg.paradigm.name, overlay=cfg.history.overlay,
                                  directive_embedding=cfg.embedding.directive,
                                  trajectory_embedding=cfg.embedding.trajectory)
    strategy = cfg.history.build(cfg.max_images)
    held = HeldOut.sample(cfg.heldout_corpus, cfg.train.heldout_samples, cfg.train.seed,
                          lambda rows: CorpusDataset(cfg.heldout_corpus, tok, icfg, strategy, rows))
    base = constant_baseline(pd.read_parquet(Path(cfg.corpus) / "index.parquet",
                                             columns=["region", "u", "v", "action"]), held.table, cfg.paradigm.name)
    print(f"constant: region_acc {base['region_acc']:.3f} coord_err {base['coord_err']:.1f}; labels "
          f"{np.bincount(held.table['region'], minlength=4) / len(held.table)} (forward, left, right, stop)", flush=True)
    model = Goal2PixelVLM.from_pretrained(run / ckpt).eval()
    for decode in [{}] + [{"decode": "region", "stop_threshold": t, "digits": d} for t in thresholds for d in ("argmax", "mean")]:
        held.decode, held._policy = decode, None
        out = held.evaluate(model, tok)
        print(f"{decode or 'greedy'}: region_acc {out['region_acc']:.3f} coord_err {out['coord_err']:.1f} "
              f"answered {out['answered']}", flush=True)


if __name__ == "__main__":
    main()
