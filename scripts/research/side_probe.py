"""Is the side of a turn predictable from what the model sees? (section 21)

At every turn row (the label TURN_LEFT or TURN_RIGHT) of a corpus, a ridge classifier of the
side from simple features, fitted on the rows of four fifths of the episodes (by a hash of the
id) and scored on the rest, for GT rows and on-policy rows (``{id}~tag``) apart:

* ``frame``: the current RGB frame as a 16 x 12 grid of grey means (where the view is open),
* ``history``: the same grid of the three frames before it on the walked track,
* ``turns``: the signed sum of the heading changes over the last 1, 3, 10 and 30 steps (which way
  the agent has been turning), and the heading change since the start,
* ``all``: the three together.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/side_probe.py CORPUS [--episodes N]
"""
import sys
import zlib

import numpy as np
import pandas as pd

from g2p.canvas import Region
from g2p.data.corpus import decode_frame

root = sys.argv[1]
limit = int(sys.argv[sys.argv.index("--episodes") + 1]) if "--episodes" in sys.argv else None
index = pd.read_parquet(f"{root}/index.parquet", columns=["episode_id", "step", "region"])
turns = index[index.region.isin([int(Region.LEFT), int(Region.RIGHT)])]
episodes = sorted(turns.episode_id.unique())[:limit]


def grid(frame: np.ndarray) -> np.ndarray:
    g = frame.astype(np.float32).mean(-1)
    h, w = g.shape
    return g[: h - h % 12, : w - w % 16].reshape(12, h // 12, 16, w // 16).mean((1, 3)).ravel() / 255.0


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


feats, labels, groups, onpolicy = {"frame": [], "history": [], "turns": []}, [], [], []
for e in episodes:
    z = np.load(f"{root}/episodes/{e}.npz")
    frames, offsets, shape, headings = z["frames"], z["offsets"], z["frame_shape"], z["headings"]
    cache: dict[int, np.ndarray] = {}

    def at(t: int) -> np.ndarray:
        t = max(t, 0)
        if t not in cache:
            cache[t] = grid(decode_frame(frames, offsets, shape, t))
        return cache[t]

    for r in turns[turns.episode_id == e].itertuples():
        t = int(r.step)
        feats["frame"].append(at(t))
        feats["history"].append(np.concatenate([at(t - k) for k in (1, 2, 3)]))
        feats["turns"].append(np.array([wrap(headings[t] - headings[max(t - k, 0)]) for k in (1, 3, 10, 30)]
                                       + [wrap(headings[t] - headings[0])]))
        labels.append(1.0 if r.region == Region.LEFT else -1.0)
        groups.append(zlib.crc32(e.split("~")[0].encode()) % 5 == 0)
        onpolicy.append("~" in e)
feats = {k: np.array(v, dtype=np.float64) for k, v in feats.items()}
feats["all"] = np.concatenate([feats["frame"], feats["history"], feats["turns"]], axis=1)
y, test, onp = np.array(labels), np.array(groups), np.array(onpolicy)


def ridge(x: np.ndarray, fit: np.ndarray, alpha: float = 10.0) -> np.ndarray:
    mu, sd = x[fit].mean(0), x[fit].std(0) + 1e-6
    xs = np.c_[(x - mu) / sd, np.ones(len(x))]
    w = np.linalg.solve(xs[fit].T @ xs[fit] + alpha * np.eye(xs.shape[1]), xs[fit].T @ y[fit])
    return xs @ w


print(f"{root}: {len(y)} turn rows of {len(episodes)} episodes ({onp.sum()} on-policy), left share "
      f"{(y > 0).mean():.3f}; held-out accuracy of the side (a fifth of the episodes)")
for name, x in feats.items():
    score = ridge(x, ~test)
    for part, m in (("GT rows", ~onp), ("on-policy rows", onp)):
        sel = test & m
        if sel.any():
            print(f"  {name:8s} {part:15s} {np.mean(np.sign(score[sel]) == y[sel]):.3f} "
                  f"(left share there {(y[sel] > 0).mean():.3f}, n {sel.sum()})")
