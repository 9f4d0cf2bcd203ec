"""Evaluation harness throughput (2 worker processes on 2 cores).

  oracle_eval_1000_episodes_s   wall time to evaluate 1,000 embedded R2R-like val_unseen episodes
                                with oracle_pixel (t = 5), records and summary included (goal <= 60 s)
  oracle_pixel_sr               its success rate
  harness_overhead_ms           per decision, excluding simulator and policy time (goal <= 1 ms)
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from g2p.config import DatasetConfig, EvalConfig, PolicyConfig
from g2p.data.generate import DatasetSpec, build_dataset
from g2p.evaluate import evaluate

EPISODES = 1000


def run() -> dict[str, tuple[float, str]]:
    spec = DatasetSpec(train_scenes=1, episodes_per_scene=1, val_seen_episodes=1, unseen_scenes=10,
                       unseen_episodes_per_scene=EPISODES // 10)
    with tempfile.TemporaryDirectory() as tmp:
        root = build_dataset(spec, Path(tmp) / "data", progress=False, workers=2)
        cfg = EvalConfig(policy=PolicyConfig(name="oracle_pixel"), dataset=DatasetConfig.embedded_at(root), out=str(Path(tmp) / "eval"),
                         workers=2, progress=False)
        cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
        t0 = time.perf_counter()
        summary = evaluate(cfg)
        wall = time.perf_counter() - t0
    assert summary["complete"] and summary["episodes"] == EPISODES
    return {
        "oracle_eval_1000_episodes_s": (wall, "s"),
        "oracle_pixel_sr": (summary["success"]["mean"], "SR"),
        "harness_overhead_ms": (summary["harness_ms_per_decision"], "ms/decision"),
    }
