"""Where a trained model stands still (sections 19-20): at the last pose of every episode of an
evaluation that ended without a STOP, what the GT oracle (``oracle_pixel``) would have answered
there, the median depth of the view's central ninth (how far the wall ahead is), and, with
``--model``, the evaluated model's probabilities of the turn and STOP answers there (the
region rule's scores, the whole walked trajectory as its history), and the share of its turn
mass on the side the oracle turns to (section 21); ``--checkpoint DIR`` asks another model at the
same poses (the evaluation's settings otherwise; ``--prompt VERSION`` its prompt), and a model trained with ``loss.heading_weight``
has its heading readout's side scored there too.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/stuck_poses.py EVAL_FOLDER [--model] [--checkpoint DIR]
        [--prompt VERSION] [--save FILE.csv]

(``--save``: one row per pose, the episode, the oracle's answer and the model's probabilities,
for a paired comparison of two models at the same poses.)
"""
import collections
import sys

import dataclasses

import numpy as np
import pandas as pd
import torch

from walked import prompt_at, walk  # this folder is on the path of a script run from it

from g2p.agent import View
from g2p.config import stored_eval_config
from g2p.policies import OraclePixel, build_policy
from g2p.records import open_split
from g2p.sim import SceneSimulators

out = sys.argv[1]
cfg = stored_eval_config(out)
_, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
if "--checkpoint" in sys.argv:
    checkpoint = sys.argv[sys.argv.index("--checkpoint") + 1]
    cfg = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, params={**cfg.policy.params,
                                                                                  "checkpoint": checkpoint}))
if "--prompt" in sys.argv:  # the other model's prompt version (section 23: short_steps_actions)
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, prompt=sys.argv[sys.argv.index("--prompt") + 1]))
model = build_policy(cfg) if {"--model", "--checkpoint"} & set(sys.argv[2:]) else None
reads_heading = model is not None and bool(model.model.heading.weight.any())
oracle, regions, depth, probs, sides, heading = OraclePixel("pixel"), collections.Counter(), [], [], [], []
ids = []
try:
    for r in pd.read_parquet(f"{out}/records.parquet").itertuples():
        if r.called_stop:
            continue
        e = episodes[r.episode_id]
        sim = sims.get(e.scene_id)
        oracle.reset(e, sim)
        for _, obs, traj in walk(sim, r, keep_frames=model is not None):  # its last pose the stuck one
            pass
        view = View(e, obs, traj, "pixel")
        region = oracle.canvas.region_of(oracle.coord(view)).name
        ids.append((r.episode_id, region))
        regions[region] += 1
        sides.append({"LEFT": 0, "RIGHT": 1}.get(region, -1))
        h, w = obs.depth.shape
        depth.append(float(np.median(obs.depth[h // 3: 2 * h // 3, w // 3: 2 * w // 3])))
        if model is not None:
            sample = prompt_at(model, e, obs, traj)
            state = model.prefilled([sample])  # one prefill for the directive scores and the readout
            probs.append(np.exp(model.directive_logprobs([sample], state)[0]))
            if reads_heading:
                with torch.no_grad():
                    heading.append(model.model.heading(state[3])[0].numpy())
finally:
    sims.close()
print(f"{out}: {sum(regions.values())} episodes ended without STOP; the oracle's answer at their last pose: "
      f"{dict(regions)}; central depth there (m), 10 / 50 / 90 %: {np.round(np.percentile(depth, [10, 50, 90]), 2)}")
if probs:
    p = np.array(probs)
    turn = p[:, 0] + p[:, 1]
    print(f"the model's probabilities there, 10 / 50 / 90 %: TURN (left + right) "
          f"{np.round(np.percentile(turn, [10, 50, 90]), 3)}, STOP {np.round(np.percentile(p[:, 2], [10, 50, 90]), 3)}; "
          f"a forward pixel the rest")
    side = np.array(sides)
    turned = side >= 0  # the oracle turns there: the model's share of its turn mass on the oracle's side
    right = p[turned, side[turned]] / np.maximum(turn[turned], 1e-12)
    print(f"of the turn mass, the share on the oracle's side (where it turns, {turned.sum()} poses): mean "
          f"{right.mean():.3f}, above half at {(right > 0.5).mean():.3f} of them")
    if "--save" in sys.argv:
        pd.DataFrame({"episode_id": [i for i, _ in ids], "oracle": [g for _, g in ids], "p_left": p[:, 0],
                      "p_right": p[:, 1], "p_stop": p[:, 2]}).to_csv(sys.argv[sys.argv.index("--save") + 1], index=False)
    if heading:
        said = np.where(np.array(heading)[:, 0] >= 0, 0, 1)[turned]  # the readout's sine: >= 0 is left
        print(f"the heading readout's side (its sine's sign) agrees with the oracle's at {(said == side[turned]).mean():.3f} "
              f"of those poses")
