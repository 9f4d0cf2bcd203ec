"""How much do the image, the instruction (bag of words) and the step index tell about one
step's decision? MLP probes on the cpu corpus (docs/cpu_instrument.md sections 4 and 7).

    OMP_NUM_THREADS=1 python scripts/research/probes.py [--train-vision]

``--train-vision`` trains the vision tower with the image probe (section 4's left column)."""
import sys, re, numpy as np, pandas as pd, torch
torch.set_num_threads(1); torch.manual_seed(0)
from g2p.data.corpus import load_frames
from g2p.model.inputs import preprocess
from g2p.canvas import Canvas
from g2p.model.vlm import load_model, ModelConfig
C = Canvas(); root = "runs/data/embedded_r2r/cpu/corpus"
words = lambda s: re.findall(r"[a-z]+", s.lower())
def load(split, n, seed):
    ix = pd.read_parquet(f"{root}/{split}/index.parquet", columns=["episode_id", "step", "region", "u", "v", "instruction"])
    t = ix.iloc[np.sort(np.random.default_rng(seed).permutation(len(ix))[:n])]
    X, rows = [], []
    for e, g in t.groupby("episode_id", sort=False):
        X += [preprocess(C.pad(f), 112)[0] for f in load_frames(f"{root}/{split}/episodes/{e}.npz", g.step.tolist())]; rows.append(g)
    return torch.tensor(np.stack(X)), pd.concat(rows)
Xtr, Ttr = load("train", 8000, 0); Xva, Tva = load("val_seen", 1024, 0)
vocab = sorted({w for s in Ttr.instruction.unique() for w in words(s)}); wi = {w: i for i, w in enumerate(vocab)}
def bow(T):
    B = np.zeros((len(T), len(vocab)), np.float32)
    for i, s in enumerate(T.instruction):
        for w in words(s):
            if w in wi: B[i, wi[w]] = 1
    return torch.tensor(B)
def aux(T): return torch.cat([bow(T), torch.tensor(np.minimum(T.step.values, 100)[:, None] / 100, dtype=torch.float32)], 1)
Atr, Ava = aux(Ttr), aux(Tva)
R = lambda T: torch.tensor(T.region.values, dtype=torch.long); U = lambda T: torch.tensor(T[["u", "v"]].values, dtype=torch.float32)
Rtr, Utr, Rva, Uva = R(Ttr), U(Ttr), R(Tva), U(Tva)
m = load_model(ModelConfig())
with torch.no_grad():
    base = lambda X: torch.cat([m.get_image_features(pixel_values=X[i:i+256]).pooler_output.reshape(len(X[i:i+256]), -1) for i in range(0, len(X), 256)])
    Ftr, Fva = base(Xtr), base(Xva)  # frozen random vision + random projector
if "--train-vision" in sys.argv:  # the tower, the projector and the head trained together on the images
    torch.manual_seed(0)
    head = torch.nn.Linear(16 * 128, 6)
    opt = torch.optim.AdamW(list(head.parameters()) + list(m.model.vision_tower.parameters())
                            + list(m.model.multi_modal_projector.parameters()), lr=1e-3)
    feats = lambda X: m.get_image_features(pixel_values=X).pooler_output.reshape(len(X), -1)
    for s in range(1601):
        if s % 200 == 0:
            with torch.no_grad():
                o = head(feats(Xva))
            print(f"  trained tower step {s}: region_acc {float((o[:, :4].argmax(-1) == Rva).float().mean()):.3f} "
                  f"coord_err {float((o[Rva == 0, 4:].sigmoid() * 999 - Uva[Rva == 0]).norm(dim=-1).mean()):.1f}", flush=True)
        i = torch.randint(0, len(Xtr), (32,)); o = head(feats(Xtr[i])); fw = Rtr[i] == 0
        loss = torch.nn.functional.cross_entropy(o[:, :4], Rtr[i]) + (o[fw, 4:].sigmoid() * 999 - Utr[i][fw]).abs().mean() / 100
        opt.zero_grad(); loss.backward(); opt.step()
    sys.exit(0)
# constant baseline on these val rows
mode = int(np.bincount(Ttr.region.values).argmax()); med = torch.tensor(np.median(Ttr[Ttr.region == 0][["u", "v"]].values, 0), dtype=torch.float32)
fwv = Rva == 0
print(f"constant: region_acc {float((Rva == mode).float().mean()):.3f} coord_err {float((Uva[fwv] - med).norm(dim=-1).mean()):.1f}")
def probe(name, ftr, fva, steps=3000):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(ftr.shape[1], 256), torch.nn.GELU(), torch.nn.Linear(256, 6))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=0.01)
    for s in range(steps + 1):
        if s % 500 == 0:
            with torch.no_grad():
                o = net(fva); acc = float((o[:, :4].argmax(-1) == Rva).float().mean()); err = float((o[fwv, 4:].sigmoid() * 999 - Uva[fwv]).norm(dim=-1).mean())
            print(f"  {name} step {s}: region_acc {acc:.3f} coord_err {err:.1f}", flush=True)
        i = torch.randint(0, len(ftr), (64,)); o = net(ftr[i]); fw = Rtr[i] == 0
        loss = torch.nn.functional.cross_entropy(o[:, :4], Rtr[i]) + (o[fw, 4:].sigmoid() * 999 - Utr[i][fw]).abs().mean() / 100
        opt.zero_grad(); loss.backward(); opt.step()
probe("image", Ftr, Fva)
probe("instruction+step", Atr, Ava)
probe("image+instruction+step", torch.cat([Ftr, Atr], 1), torch.cat([Fva, Ava], 1))
