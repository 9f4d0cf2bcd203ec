"""Where a training step of the tiny model goes (docs/cpu_instrument.md section 1).

    OMP_NUM_THREADS=1 python scripts/research/step_cost.py runs/data/embedded_r2r/cpu/corpus/train
"""
import sys, time, torch, numpy as np
torch.set_num_threads(1)
from g2p.model.dataset import CorpusDataset
from g2p.model.inputs import collate
from g2p.model.tokenizer import load_tokenizer, digit_token_ids
from g2p.model.vlm import load_model, ModelConfig
from g2p.model.losses import goal2pixel_loss, LossConfig
from g2p.history import build_history
tok = load_tokenizer()
corpus = sys.argv[1]
def run(name, freeze_vision=True, freeze_embed=False, image_size=112, max_images=8, steps=12, bs=4):
    mc = ModelConfig(image_size=image_size, freeze_vision=freeze_vision)
    icfg = mc.input_config(paradigm="pixel")
    ds = CorpusDataset(corpus, tok, icfg, build_history("vikeymem", max_images=max_images) if max_images else None)
    m = load_model(mc); m.configure(freeze_vision, True, True)
    if freeze_embed: m.get_input_embeddings().weight.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3)
    rng = np.random.default_rng(0); dig = digit_token_ids(tok)
    tl = tf = tb = to = 0
    for s in range(steps):
        t0 = time.perf_counter()
        b = collate([ds[int(i)] for i in rng.integers(0, len(ds), bs)], tok.pad_token_id)
        t1 = time.perf_counter()
        logits, tg, rows = m.answer_logits(b); loss = goal2pixel_loss(logits, tg, rows, dig, LossConfig())["loss"]
        t2 = time.perf_counter(); loss.backward(); t3 = time.perf_counter(); opt.step(); opt.zero_grad(); t4 = time.perf_counter()
        if s >= 2: tl += t1-t0; tf += t2-t1; tb += t3-t2; to += t4-t3
    n = steps-2
    print(f"{name}: load {tl/n*1000:.0f} ms fwd {tf/n*1000:.0f} bwd {tb/n*1000:.0f} opt {to/n*1000:.0f} ms; total {(tl+tf+tb+to)/n*1000:.0f} ms/step; seq {b['input_ids'].shape}", flush=True)
run("preset")
run("freeze_embed", freeze_embed=True)
run("vision_trained", freeze_vision=False)
run("vision_trained+freeze_embed", freeze_vision=False, freeze_embed=True)
