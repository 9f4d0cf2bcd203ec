"""Evaluation harness throughput (2 worker processes on 2 cores).

  oracle_eval_1000_episodes_s   wall time to evaluate 1,000 embedded R2R-like val_unseen episodes
                                with oracle_pixel (t = 5), records and summary included (goal <= 60 s)
  oracle_pixel_sr               its success rate
  harness_overhead_ms           per decision, excluding simulator and policy time (goal <= 1 ms)
  eval_batched_speedup          decisions per second of policy time of the tiny VLM (random weights) with
                                batch=8 episodes in lock-step over batch=1: same episodes and answers, each
                                in a fresh process (no memo carried over), one thread; the median of
                                PAIRS interleaved pairs' ratios (goal >= 3)
  vlm_decisions_per_s           decisions per second of policy time at batch=1 (inputs built, forward,
                                decode; the pairs' median)
  vlm_region_decisions_per_s    the same with policy.params.decode=region (the research evaluations' rule:
                                the three directive answers scored whole, then the pixel decoded)
"""
from __future__ import annotations

import tempfile
import time
from multiprocessing import get_context
from pathlib import Path
from statistics import median

import pandas as pd

from g2p.config import DatasetConfig, EvalConfig, PolicyConfig
from g2p.data.generate import DatasetSpec, build_dataset
from g2p.evaluate import evaluate
from g2p.records import policy_s_per_call

EPISODES = 1000
PAIRS = 3  # batch-1 and batch-8 runs for eval_batched_speedup (one pair's ratio ranged 1.7-3.2 on a busy machine)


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
    with get_context("spawn").Pool(1, maxtasksperchild=1) as pool:  # each in a fresh process: the second
        # would otherwise find the first's frames drawn and preprocessed (the same episodes, the same answers)
        pairs = [(pool.apply(vlm_decisions_per_s, (1,)), pool.apply(vlm_decisions_per_s, (8,)))
                 for _ in range(PAIRS)]  # interleaved, so a slow spell of the machine falls on both halves of a pair
        region = pool.apply(vlm_decisions_per_s, (1, "region"))
    one = median(a for a, _ in pairs)
    return {
        "oracle_eval_1000_episodes_s": (wall, "s"),
        "oracle_pixel_sr": (summary["success"]["mean"], "SR"),
        "harness_overhead_ms": (summary["harness_ms_per_decision"], "ms/decision"),
        "eval_batched_speedup": (median(b / a for a, b in pairs), "x"),
        "vlm_decisions_per_s": (one, "decisions/s"),
        "vlm_region_decisions_per_s": (region, "decisions/s"),
    }


def vlm_decisions_per_s(batch: int, decode: str = "greedy", episodes: int = 48, max_steps: int = 20) -> float:
    """Decisions per second of policy time (the records' ``policy_s``: the model's share, no
    simulator, no start-up) of ``policy=vlm`` (the tiny preset, random weights) on ``episodes``
    embedded episodes cut at ``max_steps`` actions, ``batch`` of them in lock-step (48 episodes:
    six per slot at batch 8, so the last episodes running alone weigh little, as in a shard of
    hundreds), decided by ``decode`` (``greedy`` or ``region``). Only decisions the model was asked
    count: a stuck episode's repeats and an input seen before in the episode, answered without asking
    (``calls_repeated``, ``calls_remembered``; :func:`g2p.records.policy_s_per_call`), take no model time."""
    import torch

    from g2p.model.vlm import ModelConfig, load_model

    torch.set_num_threads(1)
    spec = DatasetSpec(train_scenes=1, episodes_per_scene=1, val_seen_episodes=1, unseen_scenes=2,
                       unseen_episodes_per_scene=episodes // 2)
    with tempfile.TemporaryDirectory() as tmp:
        root = build_dataset(spec, Path(tmp) / "data", progress=False)
        load_model(ModelConfig()).save_pretrained(Path(tmp) / "model")
        params = {"checkpoint": str(Path(tmp) / "model"), "decode": decode}
        cfg = EvalConfig(policy=PolicyConfig(name="vlm", params=params),
                         dataset=DatasetConfig.embedded_at(root), out=str(Path(tmp) / "eval"), progress=False,
                         batch=batch, max_steps=max_steps)
        cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
        summary = evaluate(cfg)
        records = pd.read_parquet(Path(tmp) / "eval" / "records.parquet")
    assert summary["complete"]
    return 1.0 / policy_s_per_call(records)  # the pixel paradigm: a call each
