"""Where should the model stop along its own walks? (section 21) At every ``--every``-th pose of
every trajectory of a val_seen evaluation, the evaluated model's probability of STOP's exact
answer and, for a model trained with ``loss.progress_weight``, its progress readout's distance to
the goal (the walked trajectory so far as its history), against the pose's geodesic distance to
the goal: how well each ranks the poses within the success radius (3 m) above the rest (ROC AUC),
and the SR an oracle-free rule "stop at the first pose whose score passes tau" would reach on those
walks (each walk cut there; tau listed, not chosen here).

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/own_stop.py EVAL_FOLDER [--every K]
"""
import sys

import numpy as np
import pandas as pd
import torch
from walked import prompt_at, walk  # this folder is on the path of a script run from it

from g2p.config import stored_eval_config
from g2p.heldout import roc_auc
from g2p.model.losses import PROGRESS_SCALE
from g2p.policies import build_policy
from g2p.records import open_split
from g2p.sim import SceneSimulators

SUCCESS_M = 3.0
out = sys.argv[1]
every = int(sys.argv[sys.argv.index("--every") + 1]) if "--every" in sys.argv else 5
cfg = stored_eval_config(out)
_, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
model = build_policy(cfg)
rows = []
try:
    records = pd.read_parquet(f"{out}/records.parquet")
    for n, r in enumerate(records.itertuples()):
        e, path = episodes[r.episode_id], np.asarray(r.trajectory, dtype=np.float64).reshape(-1, 3)
        sim = sims.get(e.scene_id)
        for t, obs, traj in walk(sim, r):
            if t % every:
                continue
            sample = prompt_at(model, e, obs, traj)
            state = model.prefilled([sample])  # one prefill for the STOP score and the readout
            p_stop = float(np.exp(model.directive_logprobs([sample], state)[0][2]))
            with torch.no_grad():
                readout = model.model.progress(state[3])[0]
            rows.append({"episode_id": r.episode_id, "t": t, "p_stop": p_stop,
                         "readout_m": float(readout[0]) * PROGRESS_SCALE[0],
                         "geodesic_m": float(sim.geodesic_distance(path[t][None], e.goal)[0])})
        print(f"\r{n + 1}/{len(records)} episodes, {len(rows)} poses", end="", file=sys.stderr, flush=True)
finally:
    sims.close()
print(file=sys.stderr)
d = pd.DataFrame(rows)
d.to_csv(f"{out}/own_stop.csv", index=False)
near = d.geodesic_m.to_numpy() < SUCCESS_M
print(f"{out}: {len(d)} poses of {d.episode_id.nunique()} walks (every {every}th), {near.mean():.3f} within "
      f"{SUCCESS_M} m of the goal; walks that come within it: {d.groupby('episode_id').geodesic_m.min().lt(SUCCESS_M).mean():.3f}")
print(f"  ROC AUC for 'within {SUCCESS_M} m': P(STOP) {roc_auc(d.p_stop.to_numpy(), near):.3f}, "
      f"the progress readout (nearer first) {roc_auc(-d.readout_m.to_numpy(), near):.3f}")


def cut_sr(score: np.ndarray, tau: float) -> float:
    """SR of stopping each walk at its first pose with ``score >= tau`` (a walk that never passes: no STOP)."""
    wins = []
    for _, g in d.assign(score=score).groupby("episode_id"):
        hit = g[g.score >= tau]
        wins.append(bool(len(hit)) and hit.geodesic_m.iloc[0] < SUCCESS_M)
    return float(np.mean(wins))


for tau in (0.02, 0.05, 0.08, 0.12, 0.2):
    print(f"  stop at the first P(STOP) >= {tau}: SR {cut_sr(d.p_stop.to_numpy(), tau):.3f}")
for tau in (0.5, 1.0, 1.5, 2.0, 3.0):
    print(f"  stop at the first readout < {tau} m: SR {cut_sr(-d.readout_m.to_numpy(), -tau):.3f}")
