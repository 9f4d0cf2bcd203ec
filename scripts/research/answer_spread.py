"""How much a checkpoint's first answer digit depends on its input (docs/cpu_instrument.md section 5).

    python scripts/research/answer_spread.py runs/train/.../checkpoint-400
"""
import sys, numpy as np, torch
torch.set_num_threads(1)
from g2p.model.vlm import Goal2PixelVLM
from g2p.model.tokenizer import load_tokenizer, digit_token_ids
from g2p.model.dataset import CorpusDataset
from g2p.model.vlm import ModelConfig
from g2p.model.inputs import collate
from g2p.history import build_history
tok = load_tokenizer(); m = Goal2PixelVLM.from_pretrained(sys.argv[1]).eval()
icfg = ModelConfig().input_config(paradigm="pixel")
ds = CorpusDataset("runs/data/embedded_r2r/cpu/corpus/val_seen", tok, icfg, build_history("vikeymem", max_images=8), rows=np.arange(0, 4000, 250))
dig = digit_token_ids(tok)
with torch.no_grad():
    b = collate([ds[i] for i in range(len(ds))], tok.pad_token_id)
    logits, targets, rows = m.answer_logits(b)
    z = logits[:, dig].softmax(-1)
    first = z.view(len(ds), -1, 10)[:, 0]  # first answer position: X hundreds digit
    print("X-hundreds distribution per sample (rows), target digit:")
    for i in range(len(ds)):
        print(" ".join(f"{p:.2f}" for p in first[i].tolist()), "target", ds.answers(i)[0])
    print("mean total-variation distance between samples:", float((first[:, None] - first[None]).abs().sum(-1).mean() / 2))
