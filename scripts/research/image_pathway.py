"""Can the tiny model tell apart samples that differ only in their images? Overfit 8 samples of
one episode (one instruction; different frames and history) with different answers
(docs/cpu_instrument.md section 9).

    OMP_NUM_THREADS=1 python scripts/research/image_pathway.py runs/data/embedded_r2r/cpu/corpus/train [history]
"""
import sys
import numpy as np, torch
torch.set_num_threads(1); torch.manual_seed(0)
from g2p.model.dataset import CorpusDataset
from g2p.model.inputs import collate
from g2p.model.tokenizer import load_tokenizer, digit_token_ids
from g2p.model.vlm import load_model, ModelConfig
from g2p.model.losses import goal2pixel_loss, LossConfig
from g2p.model.decode import OutputGrammar, greedy
from g2p.history import build_history
tok = load_tokenizer(); mc = ModelConfig()
history = sys.argv[2] if len(sys.argv) > 2 else "none"
full = CorpusDataset(sys.argv[1], tok, mc.input_config(paradigm="pixel"), build_history(history, max_images=8))
first = full.table.episode_id.iloc[0]
rows = np.flatnonzero(full.table.episode_id.to_numpy() == first)[::8][:8]
data = CorpusDataset(sys.argv[1], tok, mc.input_config(paradigm="pixel"), build_history(history, max_images=8), rows=rows)
print("answers:", [data.answers(i)[0] for i in range(len(data))], "one instruction:", data.table.instruction.nunique() == 1)
m = load_model(mc); m.configure(True, True, True)
opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3)
batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
g = OutputGrammar(tok, "pixel")
for s in range(301):
    logits, t, r = m.answer_logits(batch)
    loss = goal2pixel_loss(logits, t, r, digit_token_ids(tok), LossConfig())["loss"]
    opt.zero_grad(); loss.backward(); opt.step()
    if s % 50 == 0:
        m.eval()
        got = greedy(m, collate([data.prompt(i) for i in range(len(data))], tok.pad_token_id, left_pad=True), tok, g).texts
        m.train()
        print(s, f"loss {float(loss):.3f}", "exact", sum(a == data.answers(i)[0] for i, a in enumerate(got)), "/ 8", got[:4], flush=True)
