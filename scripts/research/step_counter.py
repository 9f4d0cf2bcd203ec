"""A blind step counter as a STOP decider (section 17): stop at the k-th step of the GT rollout,
whatever the frames and the words; k chosen on the train corpus, scored on val_seen as
``region_aucs.py --samples 0`` scores a model's first STOP (within 3 m of the goal, the success
distance). What share of the first-STOP table is there without reading anything?

    OMP_NUM_THREADS=1 python scripts/research/step_counter.py [CORPUS_ROOT]
"""
import sys

import numpy as np
import pandas as pd

ROOT = sys.argv[1] if len(sys.argv) > 1 else "runs/data/embedded_r2r/cpu/corpus"


def within(index: pd.DataFrame, k: int) -> np.ndarray:
    """Per episode: is the agent within 3 m of the goal at GT step k (False where the path is shorter)?"""
    at = index[index.step == k].set_index("episode_id").dist_to_goal
    return (at.reindex(index.episode_id.unique()) < 3.0).to_numpy()


train, val = (pd.read_parquet(f"{ROOT}/{s}/index.parquet", columns=["episode_id", "step", "dist_to_goal"])
              for s in ("train", "val_seen"))
for name, t in (("train", train), ("val_seen", val)):
    n = t.groupby("episode_id").step.max() + 1
    print(f"{name}: {len(n)} episodes, steps per GT rollout mean {n.mean():.1f}, median {n.median():.0f}, "
          f"5-95 % {n.quantile(0.05):.0f}-{n.quantile(0.95):.0f}")
shares = {k: within(train, k).mean() for k in range(10, 140)}
k = max(shares, key=shares.get)
ok = within(val, k)
rng = np.random.default_rng(0)
boot = [rng.choice(ok, len(ok)).mean() for _ in range(2000)]
print(f"k = {k} (train share {shares[k]:.3f}): val_seen first STOP within 3 m {ok.mean():.3f} "
      f"[{np.percentile(boot, 2.5):.3f}, {np.percentile(boot, 97.5):.3f}] of {len(ok)} episodes")
print("val_seen by k:", " ".join(f"{j}: {within(val, j).mean():.3f}" for j in range(k - 20, k + 21, 5)))
