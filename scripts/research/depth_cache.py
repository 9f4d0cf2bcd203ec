"""Depth for every frame of the cpu corpus (train and val_seen), re-rendered by the embedded
simulator at each stored pose and area-averaged to ``side`` x ``side``, for the probes of
docs/cpu_instrument.md section 16. Checks that the re-rendered RGB is the stored frame.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/depth_cache.py [--side 16]

Writes ``runs/research/depth/<split>/<episode_id>.npy`` (float16, metres, ``(steps, side, side)``)."""
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from g2p.data.corpus import load_frames
from g2p.sim import SceneSimulators
from g2p.sim.protocol import Camera, SimConfig

ROOT, SCENES, OUT = "runs/data/embedded_r2r/cpu/corpus", "runs/data/embedded_r2r/cpu/scenes", Path("runs/research/depth")
SIDE = int(sys.argv[sys.argv.index("--side") + 1]) if "--side" in sys.argv else 16

for split in ("train", "val_seen"):
    cfg = json.loads(Path(f"{ROOT}/{split}/corpus.json").read_text())["config"]
    sim_cfg = SimConfig(**{**cfg["sim"], "camera": Camera(**cfg["sim"]["camera"])})
    sims = SceneSimulators(cfg["backend"], SCENES, sim_cfg)
    ix = pd.read_parquet(f"{ROOT}/{split}/index.parquet", columns=["episode_id", "scene_id"]).drop_duplicates()
    (OUT / split).mkdir(parents=True, exist_ok=True)
    t0, checked = time.time(), 0
    for k, (eid, scene) in enumerate(zip(ix.episode_id, ix.scene_id)):
        out = OUT / split / f"{eid}.npy"
        if out.exists():
            continue
        with np.load(f"{ROOT}/{split}/episodes/{eid}.npz") as z:
            positions, headings = z["positions"], z["headings"]
        sim = sims.get(scene)
        depth = []
        for t, (p, h) in enumerate(zip(positions, headings)):
            obs = sim.reset(p, float(h))
            if t == 0 and k % 40 == 0:  # the pose reproduces the stored frame
                assert np.array_equal(obs.rgb, load_frames(f"{ROOT}/{split}/episodes/{eid}.npz", [0])[0]), eid
                checked += 1
            d = obs.depth
            n = d.shape[0] // SIDE
            depth.append(d[: n * SIDE, : n * SIDE].reshape(SIDE, n, SIDE, n).mean((1, 3)))
        np.save(out, np.stack(depth).astype(np.float16))
        if k % 50 == 0:
            print(f"{split} {k}/{len(ix)} episodes, {time.time() - t0:.0f} s", flush=True)
    sims.close()
    print(f"{split}: done, {checked} frames checked against the corpus", flush=True)
