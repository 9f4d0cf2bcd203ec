"""Where a trained model stands still (section 19): at the last pose of every episode of an
evaluation that ended without a STOP, what the GT oracle (``oracle_pixel``) would have answered
there, and the median depth of the view's central ninth (how far the wall ahead is).

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/stuck_poses.py EVAL_FOLDER
"""
import collections
import sys

import numpy as np
import pandas as pd

from g2p.agent import Trajectory, View
from g2p.config import stored_eval_config
from g2p.policies import OraclePixel
from g2p.records import open_split
from g2p.sim import SceneSimulators

out = sys.argv[1]
cfg = stored_eval_config(out)
_, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
oracle, regions, depth = OraclePixel("pixel"), collections.Counter(), []
try:
    for r in pd.read_parquet(f"{out}/records.parquet").itertuples():
        if r.called_stop:
            continue
        e, path = episodes[r.episode_id], np.asarray(r.trajectory, dtype=np.float64).reshape(-1, 3)
        sim = sims.get(e.scene_id)
        oracle.reset(e, sim)
        obs = sim.reset(path[-1], float(r.headings[-1]))
        regions[oracle.canvas.region_of(oracle.coord(View(e, obs, Trajectory(sim.config.camera, obs, False),
                                                           "pixel"))).name] += 1
        h, w = obs.depth.shape
        depth.append(float(np.median(obs.depth[h // 3: 2 * h // 3, w // 3: 2 * w // 3])))
finally:
    sims.close()
print(f"{out}: {sum(regions.values())} episodes ended without STOP; the oracle's answer at their last pose: "
      f"{dict(regions)}; central depth there (m), 10 / 50 / 90 %: {np.round(np.percentile(depth, [10, 50, 90]), 2)}")
