"""Rescoring: recompute an evaluation's metrics from its stored trajectories, without
simulating an episode again (e.g. after a metric fix). Each record's executed positions,
``called_stop``, the reference path of the split's ``_gt`` file and the scene's geodesics give
:func:`g2p.metrics.episode_metrics` everything it needs. The per-episode records and the
summary are rewritten atomically, and ``rescored.json`` says when, by which commit, and how
many values changed per metric.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pandas as pd

from g2p.config import DatasetConfig, SimSettings
from g2p.metrics import EpisodeMetrics, episode_metrics
from g2p.records import first_episodes, merge, open_split, record_files
from g2p.sim import make_simulator
from g2p.store import atomic_write, git_commit

METRIC_FIELDS = tuple(f.name for f in fields(EpisodeMetrics))


def rescore(out: str | Path) -> dict:
    """Rescore the complete evaluation in ``out``; return what ``rescored.json`` records."""
    out = Path(out)
    if not (out / "records.parquet").exists() or not (out / "eval.json").exists():
        raise FileNotFoundError(f"{out} holds no complete evaluation (records.parquet and eval.json); finish it first")
    cfg = json.loads((out / "eval.json").read_text())["config"]
    ds, sim_cfg = cfg["dataset"], cfg["sim"]
    _, split = open_split(ds["root"], cfg["split"], ds.get("role"), cfg.get("languages"))
    split, published = first_episodes(split, cfg.get("episodes_subset", 0), ds.get("episodes", {}))
    settings = SimSettings(**sim_cfg).sim_config(DatasetConfig(**ds))
    sims: dict[str, object] = {}
    changed = dict.fromkeys(METRIC_FIELDS, 0)
    for f in record_files(out):
        row = pd.read_parquet(f)
        rec = row.iloc[0]
        e = split[rec.episode_id]
        if e.scene_id not in sims:
            sims = {e.scene_id: make_simulator(sim_cfg["name"], e.scene_id, ds["scenes"], settings)}  # one at a time
        sim = sims[e.scene_id]
        path = np.asarray(rec.trajectory, dtype=np.float64).reshape(-1, 3)
        m = asdict(episode_metrics(path, split.reference(e.episode_id), bool(rec.called_stop),
                                   lambda q: sim.geodesic_distance(q, e.goal), dtw_method=cfg.get("dtw", "exact")))
        diff = [k for k in METRIC_FIELDS if not _same(rec[k], m[k])]
        for k in diff:
            changed[k] += 1
            row.loc[row.index[0], k] = m[k]
        if diff:
            atomic_write(f, lambda p: row.to_parquet(p, index=False))
    summary = merge(out, split, published, cfg["split"])
    record = {"rescored_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "commit": git_commit(),
              "episodes": summary["episodes"], "changed": changed}
    atomic_write(out / "rescored.json", lambda p: p.write_text(json.dumps(record, indent=1)))
    return record


def _same(a, b) -> bool:
    return bool(a == b) or (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b))
