"""Blind clocks as STOP deciders (section 17): stop at the k-th step of the GT rollout, or at the
first step whose ViKeyMem history holds m keyframes (the prompt's history count), whatever the
frames and the words; k and m chosen on the train corpus, scored on val_seen as ``region_aucs.py
--samples 0`` scores a model's first STOP (within 3 m of the goal, the success distance). What share
of the first-STOP table is there without reading anything?

    OMP_NUM_THREADS=1 python scripts/research/step_counter.py [CORPUS_ROOT]
"""
import sys

import numpy as np
import pandas as pd
from region_aucs import first_stop_distance  # this folder is on the path of a script run from it

ROOT = sys.argv[1] if len(sys.argv) > 1 else "runs/data/embedded_r2r/cpu/corpus"


def within(index: pd.DataFrame, k: int, clock: str = "step") -> np.ndarray:
    """Per episode: is the agent within 3 m of the goal at the first GT step whose ``clock`` reaches
    k (False where it never does)?"""
    return (first_stop_distance(index, index[clock] >= k) < 3.0).to_numpy()


train, val = (pd.read_parquet(f"{ROOT}/{s}/index.parquet", columns=["episode_id", "step", "vikeymem_keyframes", "dist_to_goal"])
              for s in ("train", "val_seen"))
for name, t in (("train", train), ("val_seen", val)):
    n = t.groupby("episode_id").step.max() + 1
    print(f"{name}: {len(n)} episodes, steps per GT rollout mean {n.mean():.1f}, median {n.median():.0f}, "
          f"5-95 % {n.quantile(0.05):.0f}-{n.quantile(0.95):.0f}")
rng = np.random.default_rng(0)
for clock, ks in (("step", range(10, 140)), ("vikeymem_keyframes", range(1, 8))):
    shares = {k: within(train, k, clock).mean() for k in ks}
    k = max(shares, key=shares.get)
    ok = within(val, k, clock)
    boot = [rng.choice(ok, len(ok)).mean() for _ in range(2000)]
    print(f"{clock} >= {k} (train share {shares[k]:.3f}): val_seen first STOP within 3 m {ok.mean():.3f} "
          f"[{np.percentile(boot, 2.5):.3f}, {np.percentile(boot, 97.5):.3f}] of {len(ok)} episodes")
    around = range(k - 20, k + 21, 5) if clock == "step" else ks
    print("  val_seen by k:", " ".join(f"{j}: {within(val, j, clock).mean():.3f}" for j in around))
