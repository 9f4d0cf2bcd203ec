"""Does a checkpoint tell the regions apart where greedy decoding answers one of them for all?
(docs/cpu_instrument.md section 13)

For the training run's held-out sample (val_seen, the curve's 128 rows), each directive code's
exact string (TURN_LEFT "000, 500", TURN_RIGHT "999, 500", STOP "500, 999") scored by the model,
teacher-forced in place of the label's digits: its probability as a whole answer. A forward
pixel is every other string, so the forward region's mass is one minus the three. Printed: the
region accuracy of the region with the most mass (against the constant answer's), and how well
P(STOP) separates the STOP samples from the rest (ROC AUC: 0.5 is chance). Only the pixel
paradigm (its directives are coordinates of the same length as a forward answer).

    python scripts/research/region_scores.py RUN_FOLDER [CHECKPOINT_SUBFOLDER ...]
"""
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from g2p.canvas import DIRECTIVE_COORDS, Region
from g2p.heldout import HeldOut, roc_auc
from g2p.model.inputs import collate
from g2p.model.tokenizer import digit_token_ids, load_tokenizer
from g2p.model.vlm import Goal2PixelVLM

CODES = [Region.LEFT, Region.RIGHT, Region.STOP]


def main() -> None:
    torch.set_num_threads(1)
    run = Path(sys.argv[1])
    tok = load_tokenizer()
    digits = torch.tensor(digit_token_ids(tok))
    held, base, cfg = HeldOut.of_run(run, tok)
    if cfg.paradigm.name != "pixel":
        raise SystemExit(f"{run} trained paradigm {cfg.paradigm.name}; this script scores the pixel paradigm's codes")
    region = held.table["region"].to_numpy()
    batch = collate([held.dataset[i] for i in range(len(held.table))], tok.pad_token_id)
    is_digit = torch.isin(batch["labels"], digits)
    if not bool((is_digit.sum(-1) == 6).all()):
        raise SystemExit("every held-out answer must hold six digit tokens (the pixel paradigm's XXX, YYY)")
    for ckpt in sys.argv[2:] or ["model"]:
        m = Goal2PixelVLM.from_pretrained(run / ckpt).eval()
        logp = []
        for code in CODES:
            u, v = DIRECTIVE_COORDS[code]
            ids = digits[[int(c) for c in f"{u:03d}{v:03d}"]]
            b = {k: t.clone() for k, t in batch.items()}
            for key in ("input_ids", "labels"):
                b[key][is_digit] = ids.repeat(len(region))
            with torch.no_grad():
                logits, targets, rows = m.answer_logits(b)
            lp = -F.cross_entropy(logits.float(), targets, reduction="none")
            logp.append(torch.zeros(len(region)).index_add_(0, rows, lp).numpy())
        p = np.exp(np.stack(logp, 1))  # (samples, 3): P(LEFT), P(RIGHT), P(STOP) as whole answers
        mass = np.concatenate([1 - p.sum(1, keepdims=True), p], 1)  # forward first
        best = np.array([Region.RGB, *CODES])[mass.argmax(1)]
        print(f"{ckpt}: region acc. of the most massive region {np.mean(best == region):.3f} (constant "
              f"{base['region_acc']:.3f}); mean mass forward / left / right / stop "
              f"{' / '.join(f'{x:.3f}' for x in mass.mean(0))}; P(STOP) AUC stop vs rest "
              f"{roc_auc(p[:, 2], region == Region.STOP):.2f}, P(LEFT)+P(RIGHT) AUC turn vs rest "
              f"{roc_auc(p[:, 0] + p[:, 1], np.isin(region, [Region.LEFT, Region.RIGHT])):.2f}", flush=True)


if __name__ == "__main__":
    main()
