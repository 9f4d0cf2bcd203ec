"""The region-first decision rule on a training run's held-out sample (docs/cpu_instrument.md
section 14): for each STOP threshold, the region accuracy and the coordinate error of
``VLMPolicy(decode="region")`` against greedy decoding and the constant answer. The held-out
sample is val_seen's, so thresholds may be chosen here.

    python scripts/research/region_decode.py RUN_FOLDER CHECKPOINT_SUBFOLDER STOP_THRESHOLD ...
"""
import sys
from pathlib import Path

import numpy as np
import torch

from g2p.heldout import HeldOut
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import Goal2PixelVLM


def main() -> None:
    torch.set_num_threads(1)
    run, ckpt, thresholds = Path(sys.argv[1]), sys.argv[2], [float(x) for x in sys.argv[3:]]
    tok = load_tokenizer()
    held, base, _ = HeldOut.of_run(run, tok)
    print(f"constant: region_acc {base['region_acc']:.3f} coord_err {base['coord_err']:.1f}; labels "
          f"{np.bincount(held.table['region'], minlength=4) / len(held.table)} (forward, left, right, stop)", flush=True)
    model = Goal2PixelVLM.from_pretrained(run / ckpt).eval()
    for decode in [{}] + [{"decode": "region", "stop_threshold": t, "digits": d} for t in thresholds for d in ("mean",)]:
        held.decode = decode
        out = held.evaluate(model, tok)
        print(f"{decode or 'greedy'}: region_acc {out['region_acc']:.3f} coord_err {out['coord_err']:.1f} "
              f"answered {out['answered']}", flush=True)


if __name__ == "__main__":
    main()
