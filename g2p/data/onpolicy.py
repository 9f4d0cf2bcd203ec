"""On-policy corpus rows: the poses a learned policy visited, labelled by the oracle (a research
deviation of the paper's data, after DAgger, Ross et al. 2011, as VLN-CE's baselines train).

Sec. 3.2's corpus holds the GT rollouts only, so a model trained on it never sees the states its
own mistakes lead to (docs/cpu_instrument.md section 19: the cpu model walks up to walls it was
never shown and stands there). This module aggregates a second data set onto it::

    python -m g2p.evaluate split=train policy=dagger policy.params.beta=0.5 ...   # roll out
    python -m g2p onpolicy EVAL_FOLDER --base runs/data/.../corpus/train --out DIR

The evaluation folder must be of the **train** split (the states are those of train episodes
only). Every pose of each recorded trajectory (the start, then the pose after every low-level
action) becomes a sample: its frame rendered again at that pose, its pixel target
:func:`g2p.oracle.oracle_pixel_target` (``oracle_pixel``'s answer there: the shortest path to the
goal, not the reference path the GT rollouts follow), its next four actions the follower's, and its
history the visited trajectory itself, as the agent sees its own. The output is a corpus like
:mod:`g2p.data.corpus`'s (training reads it unchanged): the base corpus's episodes (linked, not
copied) plus one ``{episode_id}~{tag}`` episode per record (``tag``: ``onpolicy``, or one per
round), and an index of both. Building is resumable per episode; ``corpus.json`` names the base
corpus and the records it came from.

A call that executes nothing (a forward pixel at a wall: ``no_motion``) leaves the pose as it was,
so the trajectory holds a wall once however many calls the learner spent there, while DAgger's
aggregate holds one sample per call (the learner asked the same view each time). ``per_call=N``
(``--per-call``) writes each pose's row once per call made there, at most ``N`` times (a pose
walked through without a call: once): at ``N = 1`` (the default) one row per pose, as before.
At beta 0.5 a wall is left within about two calls (0.7 % more rows on section 27's F2 rollout); a
rollout at a lower beta stays longer, and its walls weigh as often as the learner meets them (at beta
0.2 with N = 8: 3.6 % more rows; the round trained on them did not walk better, docs/cpu_instrument.md
section 28).
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, fields, is_dataclass
from pathlib import Path
from typing import get_type_hints

import numpy as np
import pandas as pd
from tqdm import tqdm

from g2p.data.corpus import (CorpusConfig, CorpusSummary, _claim, _done, _parquet, build_each, corpus_manifest,
                             corpus_stats, simulators, write_episode)
from g2p.data.episodes import Episode
from g2p.labels import Action, PixelTargets
from g2p.oracle import follower_actions, oracle_pixel_target
from g2p.provenance import sha256_file
from g2p.store import atomic_write, config_hash, stale_temps
from g2p.track import Track

TAG = "onpolicy"  # an on-policy episode is {episode_id}~{tag}: one tag per DAgger round


@dataclass(frozen=True)
class OnpolicyJob:
    """One DAgger round's corpus as a sweep stage (:mod:`g2p.sweep`, ``dagger=...``): the poses of
    the rollout evaluation ``rollout`` labelled onto the corpus ``base`` into ``out``. ``key`` is the
    stage's identity, made by the sweep from the rollout's and the base's keys and the tag."""

    rollout: str
    base: str
    out: str
    tag: str
    key: str
    episodes: float = float("nan")  # the rollout's, for the plan's estimate (g2p.estimate)
    per_call: int = 1  # a pose's row once per call made there, at most this many times

    def run(self, workers: int = 1) -> CorpusSummary:
        return build_onpolicy_corpus(self.rollout, self.base, self.out, workers=workers, progress=False, tag=self.tag,
                                     per_call=self.per_call)


def _dataclass(cls, data: dict):
    """``cls`` from its :func:`dataclasses.asdict` form (nested dataclasses rebuilt)."""
    hints = get_type_hints(cls)
    return cls(**{f.name: _dataclass(hints[f.name], data[f.name]) if is_dataclass(hints[f.name]) else data[f.name]
                  for f in fields(cls) if f.name in data})


def call_counts(answers: list, poses: int) -> np.ndarray:
    """The calls made at each of a trajectory's ``poses`` poses: a record's ``answers`` are
    ``(step, text)`` pairs, asked at pose ``step`` (the pose after ``step`` actions)."""
    steps = np.asarray([s for s, _ in answers], dtype=np.int64)
    if steps.size and not (0 <= steps.min() and steps.max() < poses):
        raise ValueError(f"an answer at step {int(steps.max())} of a trajectory of {poses} poses: the record is corrupt")
    return np.bincount(steps, minlength=poses)


def build_onpolicy_corpus(folder: str | Path, base: str | Path, out: str | Path, workers: int = 1,
                          progress: bool = True, tag: str = TAG, per_call: int = 1) -> CorpusSummary:
    """Aggregate the poses of evaluation ``folder`` (split ``train``), labelled by the oracle,
    onto the corpus ``base`` (itself perhaps an aggregate of an earlier round, with another
    ``tag``), into the corpus ``out`` (built or resumed); each pose's row in the index once per
    call made there, at most ``per_call`` times (at least once)."""
    from g2p.config import stored_eval_config

    if not isinstance(per_call, int) or isinstance(per_call, bool) or per_call < 1:
        raise ValueError(f"per_call={per_call!r}: the most rows a pose gets, one per call made there; give an integer "
                         f">= 1 (1: one row per pose)")
    folder, base, out = Path(folder), Path(base), Path(out)
    cfg = stored_eval_config(folder)
    if cfg.split != "train":
        raise ValueError(f"{folder} evaluated split={cfg.split!r}: on-policy rows come from train episodes only "
                         f"(evaluate with split=train); training on {cfg.split} would report a tuned number")
    records = folder / "records.parquet"
    if not records.exists():
        raise FileNotFoundError(f"{records} is missing: finish the evaluation of {folder} first")
    base_manifest = corpus_manifest(base)
    config = _dataclass(CorpusConfig, base_manifest["config"])
    sim = cfg.sim.sim_config(cfg.dataset)
    if cfg.sim.name != config.backend or sim != config.sim:
        raise ValueError(f"{folder} ran simulator {cfg.sim.name} {sim}, but {base} was rendered with "
                         f"{config.backend} {config.sim}: the on-policy frames would not match the corpus's")
    from g2p.records import open_split

    split_file, split = open_split(cfg.dataset.root, "train", cfg.dataset.role, cfg.languages)
    table = pd.read_parquet(records, columns=["episode_id", "trajectory", "headings", "actions", "answers"])
    suffix = f"~{tag}"
    base_index = pd.read_parquet(base / "index.parquet")
    if base_index["episode_id"].str.endswith(suffix).any():
        raise ValueError(f"{base} already holds on-policy episodes tagged {tag!r} (an earlier round): give this round "
                         f"another tag (--tag)")
    manifest = {"base": str(base), "tag": tag,
                "base_fingerprint": base_manifest["fingerprint"],
                "records": str(records), "records_sha256": sha256_file(records), "episodes_file": str(split_file),
                "episodes_sha256": sha256_file(split_file), "episodes": len(table), "per_call": per_call,
                "config": asdict(config)}
    keyed = ("base_fingerprint", "records_sha256", "tag") + ("per_call",) * (per_call != 1)  # 1: a corpus's old key
    manifest["fingerprint"] = config_hash({**{k: manifest[k] for k in keyed}, "config": config.fingerprint()})
    _claim(out, manifest)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    for stale in stale_temps(out / "episodes"):
        stale.unlink()
    for episode_id in base_index["episode_id"].unique():  # the base's episodes, linked
        link = out / "episodes" / f"{episode_id}.npz"
        if not link.exists():
            os.symlink((base / "episodes" / f"{episode_id}.npz").resolve(), link)
    by_id = {e.episode_id: e for e in split.episodes}
    todo = [(by_id[r.episode_id], np.asarray(r.trajectory).reshape(-1, 3), np.asarray(r.headings),
             np.asarray(r.actions, dtype=np.int64))
            for r in table.itertuples() if not _done(out, r.episode_id + suffix)]
    bar = tqdm(total=len(table), initial=len(table) - len(todo), desc="on-policy corpus", unit="ep",
               disable=not progress)
    rate = build_each(_label_episode, [(*t, cfg.dataset.scenes, out, config, suffix) for t in todo], workers, bar)
    mine = [_per_call(pd.read_parquet(_parquet(out, r.episode_id + suffix)), r.answers, per_call)
            for r in table.itertuples()]
    index = pd.concat([base_index, *mine], ignore_index=True)
    atomic_write(out / "index.parquet", lambda p: index.to_parquet(p, index=False))
    stats = {**corpus_stats(index, config.label.stop_radius, config.sim.camera.blind_distance),
             "onpolicy": corpus_stats(pd.concat(mine, ignore_index=True), config.label.stop_radius,
                                      config.sim.camera.blind_distance)}
    atomic_write(out / "stats.json", lambda p: p.write_text(json.dumps(stats, indent=1)))
    return CorpusSummary(out, index["episode_id"].nunique(), len(index), len(todo), rate, stats)


def _per_call(rows: pd.DataFrame, answers: str, per_call: int) -> pd.DataFrame:
    """An on-policy episode's rows (one per pose, by ``step``), each repeated once per call made at
    its pose (``answers``: the record's, as JSON), between 1 and ``per_call`` times."""
    if per_call == 1:
        return rows
    times = np.clip(call_counts(json.loads(answers), len(rows))[rows["step"].to_numpy()], 1, per_call)
    return rows.loc[rows.index.repeat(times)].reset_index(drop=True)


def _label_episode(e: Episode, positions: np.ndarray, headings: np.ndarray, actions: np.ndarray, scenes_dir: str,
                   out: Path, config: CorpusConfig, suffix: str) -> int:
    """One recorded trajectory (``positions (T, 3)``, ``headings (T,)``, the ``T - 1`` executed
    ``actions``) as a corpus episode: each pose rendered and labelled by the oracle."""
    sim = simulators(config.backend, scenes_dir, config.sim).get(e.scene_id)
    rgb, depth, targets, nxt = [], [], [], []
    for p, h in zip(positions, headings):
        obs = sim.reset(p, float(h))
        rgb.append(obs.rgb)
        depth.append(obs.depth)
        targets.append(oracle_pixel_target(sim, obs, e.goal, config.canvas, config.label))
        nxt.append([int(a) for a in follower_actions(sim, e.goal, 4)])
    px = PixelTargets(*(np.concatenate([getattr(t, k) for t in targets]) for k in PixelTargets.__dataclass_fields__))
    track = Track(config.sim.camera, positions, headings, np.stack(depth))
    return write_episode(out, e, e.episode_id + suffix, track, np.stack(rgb), np.append(actions, Action.STOP), px,
                         np.asarray(nxt, dtype=np.int64))
