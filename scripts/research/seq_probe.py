"""Is the region decision learnable from the whole trajectory? A recurrent probe (the classic
VLN-CE seq2seq shape: an instruction GRU, a GRU over the frames with attention on the
instruction) trained on every step of the cpu corpus's GT rollouts, scored on val_seen's.
docs/cpu_instrument.md section 15.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/seq_probe.py [--blind] [--frame-only] [--no-prev]
        [--side 16] [--episodes N] [--epochs 40] [--depth]

``--blind``: the instruction replaced by one constant word (what the frames alone tell);
``--frame-only``: no recurrence over time (each step on its own, as section 7's probes);
``--episodes N``: train on the first N train episodes only (a learning curve);
``--no-prev``: the GRU is not told the previous step's GT region (else it is: an agent knows
what it did last, and in a GT rollout that is the previous label).
``--depth``: each frame's depth (``scripts/research/depth_cache.py``, 16 x 16 area means, as
``1 / (1 + metres)``) joins its RGB features (section 16: does geometry carry the decision?).
Frames are the RGB downsampled to ``side`` x ``side`` by area means (colours are what the
embedded world's landmarks and rooms differ by). Prints per-step region accuracy against the
constant answer's (forward), the balanced accuracy over the four regions, and STOP's
precision and recall, every few epochs."""
import re
import sys
import time

import numpy as np
import pandas as pd
import torch
from torch import nn

from g2p.data.corpus import load_frames

torch.set_num_threads(1)
torch.manual_seed(0)
ROOT = "runs/data/embedded_r2r/cpu/corpus"
arg = lambda name, default: int(sys.argv[sys.argv.index(name) + 1]) if name in sys.argv else default
SIDE, EPISODES, EPOCHS = arg("--side", 16), arg("--episodes", 0), arg("--epochs", 40)
BLIND, FRAME_ONLY, NO_PREV = "--blind" in sys.argv, "--frame-only" in sys.argv, "--no-prev" in sys.argv
DEPTH = "--depth" in sys.argv
FEATURES = 3 * SIDE * SIDE + (16 * 16 if DEPTH else 0)
words = lambda s: re.findall(r"[a-z]+", s.lower())


def load(split, limit=0):
    ix = pd.read_parquet(f"{ROOT}/{split}/index.parquet",
                         columns=["episode_id", "step", "region", "instruction", "dist_to_goal"])
    eps = []
    for e, g in ix.groupby("episode_id", sort=True):
        if limit and len(eps) == limit:
            break
        g = g.sort_values("step")
        f = load_frames(f"{ROOT}/{split}/episodes/{e}.npz", g.step.tolist()).astype(np.float32) / 255
        n, h, w, _ = f.shape
        f = f.reshape(n, SIDE, h // SIDE, SIDE, w // SIDE, 3).mean((2, 4)).reshape(n, -1)
        if DEPTH:
            d = np.load(f"runs/research/depth/{split}/{e}.npy").astype(np.float32)[g.step.values].reshape(n, -1)
            f = np.concatenate([f, 1 / (1 + d)], axis=1)
        eps.append((f, g.region.values.astype(np.int64), g.instruction.iloc[0], g.dist_to_goal.values))
    return eps


t0 = time.time()
train, val = load("train", EPISODES), load("val_seen")  # EPISODES: the first train episodes by id (a learning curve)
print(f"loaded {len(train)} / {len(val)} episodes, {sum(len(e[1]) for e in train)} / {sum(len(e[1]) for e in val)} "
      f"steps in {time.time() - t0:.0f} s", flush=True)
vocab = {w: i + 1 for i, w in enumerate(sorted({w for _, _, s, _ in train for w in words(s)}))}
tokens = lambda s: [1] if BLIND else [vocab.get(w, 0) for w in words(s)] or [0]


def batch(eps):
    T, L = max(len(e[1]) for e in eps), max(len(tokens(e[2])) for e in eps)
    X = torch.zeros(len(eps), T, FEATURES)
    Y = torch.full((len(eps), T), -100, dtype=torch.long)
    W = torch.zeros(len(eps), L, dtype=torch.long)
    for i, (f, r, s, _) in enumerate(eps):
        X[i, :len(r)], Y[i, :len(r)] = torch.from_numpy(f), torch.from_numpy(r)
        t = tokens(s)
        W[i, :len(t)] = torch.tensor(t)
    return X, Y, W


class Probe(nn.Module):
    def __init__(self, d=128):
        super().__init__()
        self.emb = nn.Embedding(len(vocab) + 2, 64, padding_idx=0)
        self.words = nn.GRU(64, d // 2, batch_first=True, bidirectional=True)
        self.frame = nn.Sequential(nn.Linear(FEATURES, d), nn.ReLU(), nn.Linear(d, d), nn.ReLU())
        self.cell = nn.GRUCell(d + 4 + d, d)
        self.key = nn.Linear(d, d)
        self.out = nn.Sequential(nn.Linear(3 * d, d), nn.ReLU(), nn.Linear(d, 4))

    def forward(self, X, W, Y):
        ins, _ = self.words(self.emb(W))  # (B, L, d)
        pad = W == 0
        F = self.frame(X)
        B, T, d = F.shape
        h = F.new_zeros(B, d)
        prev = F.new_zeros(B, 4)
        logits = []
        for t in range(T):
            a = (self.key(h)[:, None] * ins).sum(-1).masked_fill(pad, -1e9).softmax(-1)
            ctx = (a[..., None] * ins).sum(1)
            if not FRAME_ONLY:
                h = self.cell(torch.cat([F[:, t], prev, ctx], -1), h)
            logits.append(self.out(torch.cat([F[:, t], h, ctx], -1)))
            y = Y[:, t].clamp(min=0)  # teacher forcing: the previous step's GT region
            prev = nn.functional.one_hot(y, 4).float() * (Y[:, t:t + 1] >= 0) if not (FRAME_ONLY or NO_PREV) else prev
        return torch.stack(logits, 1)


def score(model, eps):
    with torch.no_grad():
        X, Y, W = batch(eps)
        P = model(X, W, Y).argmax(-1)
    m = Y >= 0
    y, p = Y[m], P[m]
    acc = (y == p).float().mean().item()
    bal = np.mean([(p[y == c] == c).float().mean().item() for c in range(4) if (y == c).any()])
    stop_p = ((p == 3) & (y == 3)).sum().item() / max(1, (p == 3).sum().item())
    stop_r = ((p == 3) & (y == 3)).sum().item() / max(1, (y == 3).sum().item())
    return acc, bal, stop_p, stop_r, (y == 0).float().mean().item(), first_stop(P, eps)


def first_stop(P, eps) -> tuple[float, float]:
    """Along each GT rollout, the probe's first STOP: the share of episodes where it falls within
    the success distance (3 m) of the goal, and the share where it never says STOP. An agent that
    walked the GT path and stopped where the probe first says so succeeds in the first share."""
    first = [np.flatnonzero(P[i, :len(e[1])].numpy() == 3) for i, e in enumerate(eps)]
    near = np.mean([len(f) > 0 and e[3][f[0]] < 3.0 for f, e in zip(first, eps)])
    return float(near), float(np.mean([len(f) == 0 for f in first]))


model = Probe()
opt = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=1e-2)
rng = np.random.default_rng(0)
print(f"blind={BLIND} frame_only={FRAME_ONLY} no_prev={NO_PREV} depth={DEPTH} side={SIDE} episodes={len(train)}; region codes 0 forward, 1 left, 2 right, 3 stop", flush=True)
for epoch in range(1, EPOCHS + 1):
    model.train()
    order = rng.permutation(len(train))
    total = 0.0
    for i in range(0, len(order), 16):
        X, Y, W = batch([train[k] for k in order[i:i + 16]])
        loss = nn.functional.cross_entropy(model(X, W, Y).reshape(-1, 4), Y.reshape(-1), ignore_index=-100)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        total += loss.item()
    if epoch % max(1, EPOCHS // 10) == 0 or epoch == 1:
        model.eval()
        tr, va = score(model, train[:60]), score(model, val)
        print(f"epoch {epoch:2d} loss {total / (len(order) / 16):.3f} | train acc {tr[0]:.3f} | val_seen acc {va[0]:.3f} "
              f"(constant {va[4]:.3f}) balanced {va[1]:.3f} STOP precision {va[2]:.2f} recall {va[3]:.2f} "
              f"first STOP within 3 m {va[5][0]:.3f} never {va[5][1]:.3f} "
              f"| {time.time() - t0:.0f} s", flush=True)
