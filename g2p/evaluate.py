"""Evaluate a policy on a split (Sec. 4.1, App. C). Hydra entry point::

    python -m g2p.evaluate                                    # oracle_pixel, smoke R2R-like val_unseen
    python -m g2p.evaluate policy=vlm                         # the model trained with the same groups
    python -m g2p.evaluate policy=oracle_action paradigm=one_action horizon=t1
    python -m g2p.evaluate shards=4 shard=2                   # one array task's share
    python -m g2p.evaluate policy=vlm batch=8                 # 8 episodes in lock-step, their calls batched
    python -m g2p.evaluate policy=vlm watch=true              # each checkpoint of the training run (g2p/watch.py)
    python -m g2p.evaluate policy=vlm videos=failures:3       # an MP4 of the first 3 failures (g2p/video.py)

This runs this shard's missing episodes (a process pool for policies that allow it, or
``batch`` episodes in lock-step in one process, each call of a tick answered together) and
writes each episode's record as soon as it ends, so a killed or rerun job skips what is
recorded and never duplicates it. What a record holds, how shards split the ids and how a
whole split is merged and summarised is :mod:`g2p.records`; the policy comes from its config
(:func:`g2p.policies.build_policy`).
"""
from __future__ import annotations

import logging
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from multiprocessing.util import Finalize
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
from omegaconf import OmegaConf
from tqdm import tqdm

from g2p import calibrate, tune
from g2p.agent import AgentConfig, fork, run_episode, run_episodes
from g2p.config import EvalConfig, register_configs, stage_key
from g2p.controls import control_instructions
from g2p.data.episodes import EpisodeSet
from g2p.metrics import SUCCESS_DISTANCE_M
from g2p.policies import build_policy, policy_class
from g2p.records import episode_record, first_episodes, merge, open_split, shard_ids, write_record
from g2p.sim import SceneSimulators, make_simulator
from g2p.store import claim_folder

log = logging.getLogger(__name__)


# --- one episode -> one record ---------------------------------------------------------------
_STATE: dict = {}


def _worker_init(cfg: EvalConfig, episodes: EpisodeSet) -> None:
    sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
    Finalize(sims, sims.close, exitpriority=10)  # a pool worker closes its simulator when it exits
    _STATE.update(cfg=cfg, episodes=episodes, policy=build_policy(cfg), sims=sims)


def _agent(cfg: EvalConfig) -> AgentConfig:
    return AgentConfig(paradigm=cfg.paradigm.name, horizon=cfg.horizon.steps, max_steps=cfg.max_steps,
                       blocked=cfg.blocked, oscillation_window=cfg.oscillation.window,
                       oscillation_switches=cfg.oscillation.switches)


def _run_one(episode_id: str) -> dict:
    cfg, episodes = _STATE["cfg"], _STATE["episodes"]
    e = episodes[episode_id]
    sim = _STATE["sims"].get(e.scene_id)
    return _record(cfg, episodes, e, sim, run_episode(sim, e, _STATE["policy"], _agent(cfg)), _STATE["policy"])


def _record(cfg: EvalConfig, episodes: EpisodeSet, e, sim, result, policy) -> dict:
    """Write an ended episode's record (as soon as it ends: a killed run loses no finished episode)."""
    rec = episode_record(result, e, episodes.reference(e.episode_id), sim, cfg.dtw)
    rec.update(getattr(policy, "episode_stats", dict)())  # what a policy counts per episode (remote requests, tokens)
    write_record(Path(cfg.out) / "records" / f"{e.episode_id}.parquet", rec)
    return rec


def _run_batched(cfg: EvalConfig, episodes: EpisodeSet, ids: list[str]) -> Iterator[dict]:
    """``cfg.batch`` episodes at a time in lock-step (:func:`g2p.agent.run_episodes`), each slot
    with its own simulator and policy instance; a record as each episode ends."""
    first = build_policy(cfg)
    sims = [SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset)) for _ in range(cfg.batch)]
    policies = [first] + [fork(first) for _ in range(cfg.batch - 1)]
    try:
        slots = [(lambda e, s=s: s.get(e.scene_id), p) for s, p in zip(sims, policies)]
        for k, e, sim, result in run_episodes((episodes[i] for i in ids), slots, _agent(cfg)):
            yield _record(cfg, episodes, e, sim, result, policies[k])
    finally:
        for s in sims:
            s.close()


# --- the split ---------------------------------------------------------------------------------
def evaluate(cfg: EvalConfig) -> dict:
    """Evaluate this shard's missing episodes; return the summary (complete or not)."""
    if cfg.batch < 1 or (cfg.batch > 1 and cfg.workers > 1):
        raise ValueError(f"batch={cfg.batch} workers={cfg.workers}: batch runs that many episodes in lock-step in one "
                         f"process (batch >= 1), workers that many processes; choose one of them above 1")
    if cfg.videos != "none":  # a bad value fails before anything runs (g2p.video imports matplotlib: only then)
        from g2p.video import check_spec

        check_spec(cfg.videos)
    key, asked = stage_key(cfg), cfg  # a tuned evaluation's identity: its config before the choice (g2p.tune)
    if cfg.tune.values:
        cfg = _tuned(cfg)
    cfg, calibration = calibrate.applied(cfg)  # policy.params.stop_share: the STOP threshold from held-out states
    if calibration:
        log.info("stop_share %s: stop_threshold %.4f (%d held-out states)", calibration["stop_share"],
                 calibration["stop_threshold"], calibration["samples"])
    policy = policy_class(cfg.policy)
    policy.check(**cfg.policy.params)  # fail before anything is written
    _agent(cfg)  # so does a bad agent setting (blocked, oscillation)
    split_file, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
    episodes = control_instructions(episodes, cfg.instructions)
    episodes, published = first_episodes(episodes, cfg.episodes_subset, cfg.dataset.episodes)
    out = Path(cfg.out)
    records = out / "records"
    records.mkdir(parents=True, exist_ok=True)  # a killed writer's temp file stays until the split is complete (merge)
    claim_folder(out, "eval.json", key, cfg)
    mine = shard_ids([e.episode_id for e in episodes.episodes], cfg.shards, cfg.shard)
    todo = [i for i in mine if not (records / f"{i}.parquet").exists()]
    scene = {e.episode_id: e.scene_id for e in episodes.episodes}
    by_scene = sorted(todo, key=lambda i: (scene[i], i))
    bar = tqdm(total=len(mine), initial=len(mine) - len(todo), desc=f"eval {cfg.policy.name}", unit="ep",
               disable=not cfg.progress)
    pending = set(todo)
    done = [pd.read_parquet(records / f"{i}.parquet", columns=["success", "spl"]) for i in mine if i not in pending]
    success = [float(d["success"].iloc[0]) for d in done]
    spl = [float(d["spl"].iloc[0]) for d in done]

    fresh: dict[str, dict] = {}  # this run's records, as written: the merge need not read them back

    def tick(rec: dict) -> None:
        fresh[rec["episode_id"]] = rec
        success.append(rec["success"]), spl.append(rec["spl"])
        bar.update(1)
        bar.set_postfix(SR=f"{np.mean(success):.3f}", SPL=f"{np.mean(spl):.3f}")

    if cfg.batch > 1 and len(by_scene) > 1:
        for rec in _run_batched(cfg, episodes, by_scene):
            tick(rec)
    elif cfg.workers > 1 and policy.parallel and len(by_scene) > 1:
        # small chunks: the last one leaves the other workers idle (62 episodes, ~7 s, at 8 a worker);
        # a worker keeps its last scenes loaded (g2p.sim.embedded.simulator.SHARED_SCENES), so a
        # scene split over chunks is still loaded about once per worker
        chunk = max(1, len(by_scene) // (cfg.workers * 32))
        with ProcessPoolExecutor(cfg.workers, mp_context=get_context("fork"), initializer=_worker_init,
                                 initargs=(cfg, episodes)) as pool:
            for rec in pool.map(_run_one, by_scene, chunksize=chunk):
                tick(rec)
    elif by_scene:
        _worker_init(cfg, episodes)
        try:
            for i in by_scene:
                tick(_run_one(i))
        finally:
            _STATE["sims"].close()
    bar.close()
    summary = merge(out, episodes, published, cfg.split, fresh)
    if summary["complete"]:
        finish(asked, split_file, episodes)
    return summary


def _tuned(cfg: EvalConfig) -> EvalConfig:
    """The config to run after :mod:`g2p.tune`'s choice, evaluating first the candidates not complete
    yet (this shard's share of each, as this run was asked to do; shards run side by side each do
    theirs, and the one that finds them all complete goes on)."""
    tune.check(cfg)
    short = [c.out for c in tune.candidates(cfg) if not tune.complete(c.out) and not evaluate(c)["complete"]]
    if short:
        raise RuntimeError(f"this shard's share of the tuning candidates is recorded, but {', '.join(short)} "
                           f"still miss(es) episodes of other shards: evaluate them (or this command with the other "
                           f"shard=...), then this one again to choose")
    chosen, record = tune.choose(cfg)
    log.info("tune %s on %s: %s", record["key"], record["split"],
             ", ".join(f"{c['value']} {c['score']:.3f}" for c in record["candidates"]) + f" -> {record['chosen']}")
    return chosen


def finish(cfg: EvalConfig, split_file: Path, episodes: EpisodeSet) -> None:
    """What a complete evaluation writes after its records: provenance (with the tuning record of a
    tuned one, g2p.tune), then the figures and videos it asks for (each kept when it exists)."""
    tuning = None
    if cfg.tune.values:
        cfg, tuning = tune.choose(cfg)
    cfg, calibration = calibrate.applied(cfg)  # read from its cache
    write_provenance(cfg, split_file, episodes, tuning, calibration)
    if cfg.qualitative:
        _qualitative(cfg, episodes, Path(cfg.out))
    if cfg.videos != "none":
        from g2p.video import evaluation_videos

        evaluation_videos(cfg.out, cfg.videos, cfg, episodes)


def write_provenance(cfg: EvalConfig, split_file: Path, episodes: EpisodeSet, tuning: dict | None = None,
                     calibration: dict | None = None) -> dict:
    """``provenance.json`` of a complete evaluation: environment, config, exactly which episodes
    (and the language subset), the simulator settings, the DTW method, the checkpoint and, when a
    setting was tuned, every candidate's score and the choice (:mod:`g2p.provenance`), and when the
    STOP threshold was set from a share, how (:mod:`g2p.calibrate`)."""
    from g2p import provenance

    extra = (policy_class(cfg.policy).identity(**cfg.policy.params) | ({"tuning": tuning} if tuning else {})
             | ({"calibration": calibration} if calibration else {}))
    return provenance.write(cfg.out, "eval", cfg, **provenance.dataset_identity(
        cfg.dataset.name, cfg.dataset.root, split_file, cfg.dataset.role, episodes.ids, episodes.languages), sim={**cfg.sim.settings(cfg.dataset), "success_distance": SUCCESS_DISTANCE_M},
        dtw=cfg.dtw, **extra)


def _qualitative(cfg: EvalConfig, episodes: EpisodeSet, out: Path) -> None:
    """Figures of the first ``cfg.qualitative`` episodes (by id) that do not exist yet."""
    from g2p.qualitative import episode_figure, save_figure

    table = pd.read_parquet(out / "records.parquet")
    for _, row in table.head(cfg.qualitative).iterrows():
        png = out / "qualitative" / f"{row.episode_id}.png"
        if png.exists():
            continue
        e = episodes[row.episode_id]
        sim = make_simulator(cfg.sim.name, e.scene_id, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
        reference = episodes.reference(e.episode_id)
        png.parent.mkdir(parents=True, exist_ok=True)
        save_figure(episode_figure(row, sim, reference, e.goal, cfg.paradigm.name), png)


register_configs()


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg) -> None:
    cfg = OmegaConf.to_object(cfg)
    if cfg.watch:
        from g2p.watch import watch

        watch(cfg, evaluate)
        return
    summary = evaluate(cfg)
    if not summary["complete"]:
        print(f"recorded {summary['episodes']} of {summary['expected']} episodes (this shard is done)")
        return
    print(f"{summary['episodes']} episodes: SR {summary['success']['mean']:.3f} SPL {summary['spl']['mean']:.3f} "
          f"NE {summary['ne']['mean']:.2f} calls {summary['calls']['mean']:.2f}; "
          f"parse failures {summary['parse_failure_rate']:.3%}")


if __name__ == "__main__":
    main()
