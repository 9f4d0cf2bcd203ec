"""How much of the region decision do the instruction's words and a clock give, without any
image? (section 18) A small MLP on, per sample, the GT step index (the clock an agent has) and
the instruction's clause sequence (split at ". , and then"; each clause typed right / left /
stop / other by its words, the first 12 clauses one-hot), trained on the train corpus' rows,
scored on every val_seen step as ``region_aucs.py --samples 0`` scores a model: STOP and turn
ROC AUC (episode-bootstrap intervals), the left-vs-right accuracy on the turn samples, and where
its first STOP falls along each GT rollout. Three inputs: clock only, words only, both.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/text_clock_probe.py [CORPUS_ROOT]
"""
import re
import sys

import numpy as np
import pandas as pd
import torch
from region_aucs import auc_text, first_stops  # this folder is on the path of a script run from it

from g2p.canvas import Region
from g2p.heldout import label_regions

ROOT = sys.argv[1] if len(sys.argv) > 1 else "runs/data/embedded_r2r/cpu/corpus"
CLAUSES = 12
KINDS = ("right", "left", "stop", "other")


def clause_kinds(text: str) -> list[int]:
    """The instruction's clauses in order, each as an index of ``KINDS``."""
    out = []
    for clause in re.split(r"[.,;]| and | then ", text.lower()):
        words = set(re.findall(r"[a-z]+", clause))
        if not words:
            continue
        out.append(0 if "right" in words else 1 if "left" in words else 2 if words & {"stop", "wait"} else 3)
    return out


def features(t: pd.DataFrame, use: str) -> np.ndarray:
    cols = []
    if use in ("clock", "both"):
        step = t.step.to_numpy(dtype=np.float32)
        cols.append(np.stack([step / 100, (step / 100) ** 2], axis=1))
    if use in ("words", "both"):
        seq = np.zeros((len(t), CLAUSES, len(KINDS)), np.float32)
        kinds = {text: clause_kinds(text) for text in t.instruction.unique()}
        for i, text in enumerate(t.instruction):
            for j, k in enumerate(kinds[text][:CLAUSES]):
                seq[i, j, k] = 1
        counts = seq.sum(1)
        cols += [seq.reshape(len(t), -1), counts / 4]
    return np.concatenate(cols, axis=1)


def fit(x: np.ndarray, y: np.ndarray, epochs: int = 30) -> torch.nn.Module:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 128), torch.nn.ReLU(), torch.nn.Linear(128, 128),
                              torch.nn.ReLU(), torch.nn.Linear(128, 4))
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    for _ in range(epochs):
        for idx in torch.randperm(len(xt)).split(256):
            loss = torch.nn.functional.cross_entropy(net(xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return net.eval()


def main() -> None:
    torch.set_num_threads(1)
    cols = ["episode_id", "step", "instruction", "region", "u", "v", "action", "dist_to_goal"]
    train, val = (pd.read_parquet(f"{ROOT}/{s}/index.parquet", columns=cols) for s in ("train", "val_seen"))
    ytr, yva = (label_regions(t, "pixel").astype(np.int64) for t in (train, val))
    stop, turn = yva == Region.STOP, np.isin(yva, [Region.LEFT, Region.RIGHT])
    episodes = val.episode_id.to_numpy()
    print(f"train {len(train)} rows, val_seen {len(val)} rows of {len(set(episodes))} episodes "
          f"({stop.sum()} STOP, {turn.sum()} turn)")
    for use in ("clock", "words", "both"):
        net = fit(features(train, use), ytr)
        with torch.no_grad():
            p = torch.softmax(net(torch.from_numpy(features(val, use))), -1).numpy()
        line = [f"{use}:", auc_text("stop_auc", p[:, Region.STOP], stop, episodes),
                auc_text("turn_auc", p[:, Region.LEFT] + p[:, Region.RIGHT], turn, episodes)]
        side = np.where(p[turn, Region.LEFT] > p[turn, Region.RIGHT], Region.LEFT, Region.RIGHT)
        line.append(f"left/right accuracy on turns {np.mean(side == yva[turn]):.3f}")
        print(", ".join(line), flush=True)
        first_stops(val.assign(p=p[:, Region.STOP]), thresholds=(0.05, 0.1, 0.2, 0.3, 0.5))


if __name__ == "__main__":
    main()
