"""Does a trained VLM know how far along the walk it is? (section 17) A ridge probe of the answer
position's last hidden state (the state the first answer token is read from) for the GT step index
and the (Euclidean) distance to the goal: fitted on train-corpus samples, scored on val_seen as R^2,
beside the same probe on the prompt's history keyframe count alone; then the probe's predicted
distance as a STOP clock along every val_seen GT rollout (stop at the first step predicted within
``tau`` metres; the train side is a sample of steps, not whole rollouts, so ``tau`` is listed, not
chosen), scored like ``region_aucs.py --samples 0``. A model trained with ``loss.progress_weight``
(section 19) has its own readout of that state: it is scored the same way, as trained.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/progress_probe.py RUN [CHECKPOINT] [--train N]

(CHECKPOINT: a folder of RUN, ``model`` by default.)
"""
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from region_aucs import first_stop_distance, option  # this folder is on the path of a script run from it

from g2p.heldout import HeldOut
from g2p.model.decode import prefill
from g2p.model.losses import PROGRESS_SCALE
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import Goal2PixelVLM
from g2p.policies import VLMPolicy


def states(policy: VLMPolicy, held: HeldOut) -> np.ndarray:
    """The last prompt position's hidden state of every sample of ``held``."""
    out = []
    with torch.no_grad():
        for s in range(0, len(held.table), 16):
            batch, _ = policy._batch([held.dataset.prompt(i) for i in range(s, min(s + 16, len(held.table)))], 1)
            out.append(prefill(policy.model, batch, policy.prefix)[3].float().numpy())
            print(f"\r{s + 16}/{len(held.table)}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return np.concatenate(out)


def ridge(x: np.ndarray, y: np.ndarray, lam: float = 1.0):
    """A ridge fit on standardised features; returns the predictor."""
    mu, sd = x.mean(0), x.std(0) + 1e-6
    z = np.c_[(x - mu) / sd, np.ones(len(x))]
    w = np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ y)
    return lambda q: np.c_[(q - mu) / sd, np.ones(len(q))] @ w


def r2(pred: np.ndarray, y: np.ndarray) -> float:
    return 1 - ((pred - y) ** 2).sum() / ((y - y.mean()) ** 2).sum()


def main() -> None:
    torch.set_num_threads(1)
    args = sys.argv[1:]
    n_train = int(option(args, "--train", 1536))
    run, ckpt = Path(args[0]), (args[1:] or ["model"])[0]
    tok = load_tokenizer()
    val, _, cfg = HeldOut.of_run(run, tok, samples=10**9, seed=0)
    train, _, _ = HeldOut.of_run(run, tok, samples=n_train, seed=2, corpus=cfg.corpus)
    model = Goal2PixelVLM.from_pretrained(run / ckpt).eval()
    policy = VLMPolicy(model, tok, val.dataset.cfg, val.dataset.strategy)
    cols = ["episode_id", "step", "vikeymem_keyframes", "dist_to_goal"]
    meta = {name: h.table[["episode_id", "step"]].merge(pd.read_parquet(Path(c) / "index.parquet", columns=cols),
                                                         on=["episode_id", "step"], how="left")
            for name, h, c in (("train", train, cfg.corpus), ("val", val, cfg.heldout_corpus))}
    hs = {"train": states(policy, train), "val": states(policy, val)}
    for target in ("step", "dist_to_goal"):
        y_tr, y_va = meta["train"][target].to_numpy(float), meta["val"][target].to_numpy(float)
        for feats, name in ((lambda k: hs[k], "hidden state"),
                            (lambda k: meta[k][["vikeymem_keyframes"]].to_numpy(float), "keyframe count")):
            f = ridge(feats("train"), y_tr, lam=10.0)
            print(f"{target}: {name} R^2 train {r2(f(feats('train')), y_tr):.3f}, val_seen {r2(f(feats('val')), y_va):.3f}",
                  flush=True)
    f = ridge(hs["train"], meta["train"]["dist_to_goal"].to_numpy(float), lam=10.0)
    clocks = {"the probe": f(hs["val"])}
    if model.progress.weight.any():  # a run trained with loss.progress_weight: its own readout, as trained
        with torch.no_grad():
            head = model.progress(torch.from_numpy(hs["val"])).numpy() * np.array(PROGRESS_SCALE)
        v = meta["val"]
        print(f"the progress head (as trained): distance (clipped at 10 m) R^2 val_seen "
              f"{r2(head[:, 0], v.dist_to_goal.clip(upper=PROGRESS_SCALE[0]).to_numpy(float)):.3f}, "
              f"step R^2 val_seen {r2(head[:, 1], v.step.to_numpy(float)):.3f}", flush=True)
        clocks["the progress head"] = head[:, 0]
    for who, pred in clocks.items():
        t = meta["val"].assign(pred=pred).sort_values(["episode_id", "step"])
        for tau in (1.0, 2.0, 3.0, 4.0, 5.0):
            near = (first_stop_distance(t, t.pred.to_numpy() < tau) < 3.0).mean()
            print(f"  stop where {who} says < {tau} m: first STOP within 3 m {near:.3f}", flush=True)


if __name__ == "__main__":
    main()
