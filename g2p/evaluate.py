"""Evaluate a policy on a split (Sec. 4.1, App. C). Hydra entry point::

    python -m g2p.evaluate                                    # oracle_pixel, smoke R2R-like val_unseen
    python -m g2p.evaluate policy=vlm                         # the model trained with the same groups
    python -m g2p.evaluate policy=oracle_action paradigm=one_action horizon=t1
    python -m g2p.evaluate shards=4 shard=2                   # one array task's share

Each episode's record (metrics, calls by kind, parse failures, fallbacks, policy / simulator /
wall time, the executed trajectory and the answers) is written atomically to
``{out}/records/{episode_id}.parquet`` as soon as the episode ends, so a killed or rerun job
skips what is recorded and never duplicates it; shards are a pure function of the sorted
episode ids (:func:`shard_ids`), so any shard layout merges into one record set. When every
episode of the split is recorded, ``records.parquet`` (all of them) and ``summary.json``
(means with 95% bootstrap confidence intervals, counts, completeness) are written.
"""
from __future__ import annotations

import json
import logging
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from multiprocessing import get_context
from multiprocessing.util import Finalize
from pathlib import Path

import hydra
import numpy as np
import pandas as pd
from omegaconf import OmegaConf
from tqdm import tqdm

from g2p.agent import AgentConfig, EpisodeResult, run_episode
from g2p.config import EvalConfig, register_configs, stage_key
from g2p.data.episodes import Episode, EpisodeSet, find_split, gt_path_of, load_split
from g2p.metrics import SUCCESS_DISTANCE_M, bootstrap_ci, episode_metrics
from g2p.policies import VLMPolicy, make_policy
from g2p.results import atomic_write, claim_folder, stale_temps
from g2p.sim import SceneSimulators, make_simulator

log = logging.getLogger(__name__)
METRICS = ("success", "spl", "ne", "oracle_success", "ndtw", "sdtw", "path_length", "steps", "calls", "calls_forward")
CALL_KINDS = ("forward", "directive", "action", "select", "failed")


def shard_ids(ids: list[str], shards: int, shard: int) -> list[str]:
    """Episode ids of one shard: every ``shards``-th of the sorted ids, from ``shard``."""
    if not (shards >= 1 and 0 <= shard < shards):
        raise ValueError(f"need shards >= 1 and 0 <= shard < shards, got shard={shard} shards={shards}")
    return sorted(ids)[shard::shards]


def build_policy(cfg: EvalConfig):
    p = cfg.policy
    if p.name != "vlm":
        params = {"pixel_sigma": p.pixel_sigma, "flip_rate": p.flip_rate} if p.name == "noisy_oracle" else {}
        return make_policy(p.name, cfg.paradigm.name, **params)
    from g2p.model.dataset import history_option
    from g2p.model.tokenizer import load_tokenizer
    from g2p.model.vlm import load_model

    ckpt = _checkpoint(cfg)
    model = load_model(replace(cfg.model, path=str(ckpt))).eval()
    import torch

    if torch.cuda.is_available():
        model = model.cuda()
    _, overlay = history_option(cfg.history.name)
    icfg = cfg.model.input_config(paradigm=cfg.paradigm.name, overlay=overlay,
                                  directive_embedding=cfg.embedding.directive,
                                  trajectory_embedding=cfg.embedding.trajectory)
    return VLMPolicy(model, load_tokenizer(), icfg, cfg.history.name, cfg.max_images, p.constrained)


def _checkpoint(cfg: EvalConfig) -> Path:
    ckpt = Path(str(cfg.policy.checkpoint))
    if not (ckpt / "config.json").exists():
        raise FileNotFoundError(f"policy.checkpoint={ckpt} holds no model; train it first (python -m g2p.train with "
                                f"the same model/paradigm/history/loss/embedding) or point policy.checkpoint at one")
    return ckpt


# --- the split and how many episodes make it whole -----------------------------------------------
def open_split(root: str | Path, split: str, role: str | None = None,
               languages: list[str] | None = None) -> tuple[Path, EpisodeSet]:
    """The split's episode file and its episodes (in ``languages`` only, when given). An
    evaluation scores nDTW against the ``_gt`` file, so a split without one is refused."""
    split_file = find_split(Path(root), split, role)
    episodes = load_split(split_file, languages=None if languages is None else tuple(languages))
    if episodes.gt_source is None:
        raise FileNotFoundError(f"{split_file}: no _gt file next to it ({gt_path_of(split_file).name}); "
                                f"nDTW is scored against its locations, so evaluation needs it")
    return split_file, episodes


def required_episodes(published: dict[str, int], split: str, episodes: EpisodeSet) -> tuple[int, str | None]:
    """How many episodes a whole row has, and why the file falls short of the benchmark (None
    when it does not). ``published`` is ``dataset.episodes``: the split's count, and optionally
    a language subset's own (``"val_unseen/en-US"``); without one, the subset of a whole file
    is its own count."""
    full, n = published.get(split), len(episodes)
    short = (f"the split file holds {episodes.file_episodes} episodes, the benchmark {full}"
             if full and episodes.file_episodes < full else None)
    if episodes.languages is None:
        return max(n, full or 0), short
    subset = published.get(f"{split}/{','.join(sorted(episodes.languages))}")
    if subset and n < subset:
        return subset, f"the {','.join(episodes.languages)} subset holds {n} episodes, the benchmark {subset}"
    return max(n, subset or 0), short


# --- one episode -> one record -----------------------------------------------------------------
def episode_record(res: EpisodeResult, e: Episode, reference: np.ndarray, sim, dtw: str = "exact") -> dict:
    """The stored record of one episode (metrics recomputable from its ``trajectory``)."""
    m = episode_metrics(res.positions, reference, res.called_stop, lambda q: sim.geodesic_distance(q, e.goal),
                        dtw_method=dtw)
    calls = {f"calls_{k}": int(res.calls.get(k, 0)) for k in CALL_KINDS}
    return {
        "episode_id": e.episode_id, "scene_id": e.scene_id, **asdict(m), "called_stop": res.called_stop,
        "steps": res.steps, "decisions": res.decisions, "calls": int(sum(res.calls.values())), **calls,
        "parse_failures": int(sum(res.failures.values())), "failures": json.dumps(dict(res.failures)),
        "fallbacks": json.dumps(dict(res.fallbacks)), "policy_s": res.policy_s, "sim_s": res.sim_s,
        "wall_s": res.wall_s, "harness_s": max(res.wall_s - res.policy_s - res.sim_s, 0.0),
        "trajectory": res.positions.astype(np.float64).ravel().tolist(), "headings": list(res.headings),
        "actions": list(res.actions), "answers": json.dumps(res.answers), "dtw": dtw,
    }


_STATE: dict = {}


def _worker_init(cfg: EvalConfig, episodes: EpisodeSet) -> None:
    sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
    Finalize(sims, sims.close, exitpriority=10)  # a pool worker closes its simulator when it exits
    _STATE.update(cfg=cfg, episodes=episodes, policy=build_policy(cfg), sims=sims)


def _run_one(episode_id: str) -> dict:
    cfg, episodes = _STATE["cfg"], _STATE["episodes"]
    e = episodes[episode_id]
    sim = _STATE["sims"].get(e.scene_id)
    agent = AgentConfig(paradigm=cfg.paradigm.name, horizon=cfg.horizon.steps, max_steps=cfg.max_steps)
    rec = episode_record(run_episode(sim, e, _STATE["policy"], agent), e, episodes.reference(episode_id), sim,
                         cfg.dtw)
    path = Path(cfg.out) / "records" / f"{episode_id}.parquet"
    atomic_write(path, lambda p: pd.DataFrame([rec]).to_parquet(p, index=False))
    return rec


# --- the split ---------------------------------------------------------------------------------
def evaluate(cfg: EvalConfig) -> dict:
    """Evaluate this shard's missing episodes; return the summary (complete or not)."""
    if cfg.policy.name == "vlm":
        _checkpoint(cfg)  # fail before anything is written
    split_file, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
    out = Path(cfg.out)
    records = out / "records"
    records.mkdir(parents=True, exist_ok=True)
    for stale in stale_temps(records):
        stale.unlink()
    key = stage_key(cfg)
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

    def tick(rec: dict) -> None:
        success.append(rec["success"]), spl.append(rec["spl"])
        bar.update(1)
        bar.set_postfix(SR=f"{np.mean(success):.3f}", SPL=f"{np.mean(spl):.3f}")

    if cfg.workers > 1 and cfg.policy.name != "vlm" and len(by_scene) > 1:
        chunk = max(1, len(by_scene) // (cfg.workers * 8))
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
    summary = merge(out, episodes, cfg.dataset.episodes, cfg.split)
    if summary["complete"]:
        write_provenance(cfg, split_file, episodes)
        if cfg.qualitative:
            _qualitative(cfg, episodes, out)
    return summary


def write_provenance(cfg: EvalConfig, split_file: Path, episodes: EpisodeSet) -> dict:
    """``provenance.json`` of a complete evaluation: environment, config, exactly which episodes
    (and the language subset), the simulator settings, the DTW method and the checkpoint
    (:mod:`g2p.provenance`)."""
    from g2p import provenance

    extra = {"checkpoint": provenance.checkpoint_identity(cfg.policy.checkpoint)} if cfg.policy.name == "vlm" else {}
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


def merge(out: Path, episodes: EpisodeSet, published: dict[str, int], split: str) -> dict:
    """Merge the per-episode records; write ``records.parquet`` and ``summary.json`` when complete:
    every episode of the split recorded, and the split itself whole (``published``:
    ``dataset.episodes``, the benchmark's counts, e.g. 1,839 R2R-CE val_unseen episodes; a
    subset file is not whole; :func:`required_episodes`)."""
    expected = episodes.ids
    required, short = required_episodes(published, split, episodes)
    files = sorted((out / "records").glob("*.parquet"))
    have = {f.stem for f in files}
    missing, extra = sorted(set(expected) - have), sorted(have - set(expected))
    if extra:
        raise ValueError(f"{out}/records holds {len(extra)} episodes not in the split (e.g. {extra[:3]}); it was "
                         f"written for another dataset: use a new out folder")
    total = max(len(expected), required)
    summary = {"episodes": len(have), "expected": total,
               "complete": not missing and len(have) >= total and short is None, "missing": missing[:20]}
    if len(expected) < total and short is None:
        short = f"the split file holds {len(expected)} episodes, the benchmark {total}"
    if short:
        summary["reason"] = short
    if not summary["complete"]:
        log.info("%d of %d episodes recorded%s", len(have), total, f" ({short})" if short
                 else "; rerun (any shard layout) to finish")
        atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
        return summary
    table = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True).sort_values("episode_id")
    atomic_write(out / "records.parquet", lambda p: table.to_parquet(p, index=False))
    summary.update(summarise(table))
    atomic_write(out / "summary.json", lambda p: p.write_text(json.dumps(summary, indent=1)))
    return summary


def summarise(table: pd.DataFrame, resamples: int = 1000, seed: int = 0) -> dict:
    """Means and 95% bootstrap intervals of the episode metrics; NE over reachable episodes
    only (an unreachable goal has NE = inf: counted in ``unreachable`` instead)."""
    out = {}
    for k in METRICS:
        x = table[k].to_numpy(dtype=np.float64)
        x = x[np.isfinite(x)]
        out[k] = ({"mean": float(x.mean()), "ci95": list(bootstrap_ci(x, resamples, seed)), "n": int(len(x))} if len(x)
                  else {"mean": None, "ci95": None, "n": 0})
    out["unreachable"] = int((~table["reachable"]).sum())
    out["parse_failure_rate"] = float(table["parse_failures"].sum() / max(table["calls"].sum(), 1))
    fallbacks: dict[str, int] = {}
    for f in table["fallbacks"]:
        for name, n in json.loads(f).items():
            fallbacks[name] = fallbacks.get(name, 0) + n
    out["fallbacks"] = fallbacks
    out["policy_s_per_call"] = float(table["policy_s"].sum() / max(table["calls"].sum(), 1))
    out["policy_s_per_episode"] = float(table["policy_s"].mean())
    out["harness_ms_per_decision"] = float(1000 * table["harness_s"].sum() / max(table["decisions"].sum(), 1))
    out["success_distance_m"] = SUCCESS_DISTANCE_M
    out["dtw"] = sorted(set(table["dtw"])) if "dtw" in table else ["exact"]
    return out


register_configs()


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
def main(cfg) -> None:
    summary = evaluate(OmegaConf.to_object(cfg))
    if not summary["complete"]:
        print(f"recorded {summary['episodes']} of {summary['expected']} episodes (this shard is done)")
        return
    print(f"{summary['episodes']} episodes: SR {summary['success']['mean']:.3f} SPL {summary['spl']['mean']:.3f} "
          f"NE {summary['ne']['mean']:.2f} calls {summary['calls']['mean']:.2f}; "
          f"parse failures {summary['parse_failure_rate']:.3%}")


if __name__ == "__main__":
    main()
