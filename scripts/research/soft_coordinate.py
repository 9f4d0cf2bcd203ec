"""Does a checkpoint's digit distribution point at the pixel, or follow the label's own digits?
(docs/cpu_instrument.md sections 12 and 14)

For the training run's held-out sample (val_seen, the curve's 128 rows), the teacher-forced
soft coordinate (Eq. 1-2: the expectation of each digit under the model, the quantity L_num
trains) against the labels of the forward samples, beside the best constant coordinate, and
the same for each number's *leading* digit alone (100 * E[digit] + 50): the only part of the
soft coordinate that no digit of the label conditions. Where the soft coordinate correlates
with the label and the leading digits do not, the lower digits are reading the label's higher
ones (section 14), not the inputs.

    python scripts/research/soft_coordinate.py RUN_FOLDER [CHECKPOINT_SUBFOLDER]
"""
import sys
from pathlib import Path

import numpy as np
import torch

from g2p.canvas import Region
from g2p.heldout import HeldOut
from g2p.model.inputs import collate
from g2p.model.losses import coordinate_digits, soft_coordinate
from g2p.model.tokenizer import digit_token_ids, load_tokenizer
from g2p.model.vlm import Goal2PixelVLM

torch.set_num_threads(1)
run = Path(sys.argv[1])
tok = load_tokenizer()
held, base, _ = HeldOut.of_run(run, tok)
m = Goal2PixelVLM.from_pretrained(run / (sys.argv[2] if len(sys.argv) > 2 else "model")).eval()
with torch.no_grad():
    b = collate([held.dataset[i] for i in range(len(held.table))], tok.pad_token_id)
    logits, targets, rows = m.answer_logits(b)
    z, gt = coordinate_digits(logits, targets, rows, digit_token_ids(tok))
    soft = soft_coordinate(z).numpy()
fw = (held.table["region"] == Region.RGB).to_numpy()
gt, soft = gt.numpy()[fw], soft[fw]
print(f"{fw.sum()} forward samples of {len(fw)}")
print(f"soft coordinate error {np.linalg.norm(soft - gt, axis=1).mean():.1f}; best constant {base['coord_err']:.1f} "
      f"(at {np.round(base['coord'])}); spread of the soft coordinates (std u, v) {soft.std(0).round(1)}")
print(f"correlation of soft and label: u {np.corrcoef(soft[:, 0], gt[:, 0])[0, 1]:.2f}, "
      f"v {np.corrcoef(soft[:, 1], gt[:, 1])[0, 1]:.2f}")
lead = ((z.float().softmax(-1) * torch.arange(10.0)).sum(-1)[:, [0, 3]] * 100 + 50).numpy()[fw]
print(f"leading digits alone: error {np.linalg.norm(lead - gt, axis=1).mean():.1f}, spread {lead.std(0).round(1)}, "
      f"correlation with the label u {np.corrcoef(lead[:, 0], gt[:, 0])[0, 1]:.2f}, "
      f"v {np.corrcoef(lead[:, 1], gt[:, 1])[0, 1]:.2f}")
