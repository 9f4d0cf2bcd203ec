"""The tiny model's language model pretrained on the suite's own text before the VLM stage
(section 18's next item (i)): a causal LM on the train corpus' instructions (train scenes only),
each rendered as the ``short_steps`` prompt's instruction line with a random ``t`` (``"Instruction:
... Steps taken: t."``), written as a
whole Goal2Pixel checkpoint (the vision tower and projector at their random init) that
``python -m g2p.train model.path=OUT`` starts from.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/pretrain_text.py OUT [--steps 800]
"""
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from region_aucs import option  # this folder is on the path of a script run from it

from g2p.model.inputs import load_template, render_prompt
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import ModelConfig, load_model

CORPUS = "runs/data/embedded_r2r/cpu/corpus/train/index.parquet"
LINE = load_template("pixel", "short_steps").splitlines()[0]  # "Instruction: <...> Steps taken: <Steps Taken>."


def main() -> None:
    torch.set_num_threads(1)
    args = sys.argv[1:]
    steps = int(option(args, "--steps", 800))
    out = Path(args[0])
    tok, model = load_tokenizer(), load_model(ModelConfig())
    texts = pd.read_parquet(CORPUS, columns=["instruction"]).instruction.unique()
    rng = np.random.default_rng(0)
    # the softmax over the tokens this text uses (the tied table's other rows see no target anyway):
    # the full 151k-row head is ~20x the cost of the 2-layer model on these short sequences
    used = tok([render_prompt(LINE, t, 0, steps=1234567890) for t in texts], add_special_tokens=False)
    vocab = torch.tensor(sorted({i for ids in used["input_ids"] for i in ids}))
    index = torch.full((len(tok),), -100, dtype=torch.long)
    index[vocab] = torch.arange(len(vocab))
    print(f"{len(texts)} train instructions, {len(vocab)} token types; {steps} steps of batch 32", flush=True)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], 1e-3, weight_decay=0.01)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / 30) * (1 - s / steps))  # warm-up, linear decay
    model.train()
    t0 = time.time()
    for step in range(steps):
        batch = [render_prompt(LINE, texts[i], 0, steps=rng.integers(0, 120)) for i in rng.integers(0, len(texts), 32)]
        enc = tok(batch, return_tensors="pt", padding=True, add_special_tokens=False)
        hidden = model.model.language_model(input_ids=enc.input_ids, attention_mask=enc.attention_mask).last_hidden_state
        logits = hidden[:, :-1] @ model.get_output_embeddings().weight[vocab].T
        target = index[enc.input_ids[:, 1:]].masked_fill(enc.attention_mask[:, 1:] == 0, -100)
        loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), target.flatten())
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        if step % 100 == 0 or step == steps - 1:
            print(f"step {step} loss {loss.item():.3f} ({time.time() - t0:.0f} s)", flush=True)
    model.save_pretrained(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
