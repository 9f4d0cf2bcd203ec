"""Checkpoint curves: evaluate a training run's checkpoints as they appear (issue 17; the
behaviour of habitat-baselines' ``eval`` on a checkpoint folder)::

    python -m g2p.evaluate policy=vlm watch=true            # beside python -m g2p.train, same groups

``watch=true`` takes the training run that ``policy.params.checkpoint`` points into (its
``model`` folder by default) and evaluates, in step order, every complete ``checkpoint-N`` it
has not evaluated yet, on a fixed subset of the split (the first ``watch_episodes`` episode
ids: ``episodes_subset``), then waits ``watch_poll_s`` for the next one. It ends once the
final model (``model/`` with ``train_record.json``) is evaluated, or with an error after
``watch_idle_s`` without a new checkpoint. A checkpoint the trainer rotated away before its
turn (``train.save_total_limit``) is skipped, and said so.

Each point is an ordinary evaluation folder, ``{train run}/watch/{split}-{horizon}-
{instructions}/step-{N:07d}`` (records, summary, provenance with the checkpoint's hash), so a
killed watcher resumes where it was, and the report draws SR, SPL and the parse-failure rate
against the training step next to the loss curve (:func:`curve`).
"""
from __future__ import annotations

import json
import logging
import re
import shutil
import time
from dataclasses import replace
from pathlib import Path

from g2p.config import EvalConfig, PolicyConfig

log = logging.getLogger(__name__)

_CKPT = re.compile(r"^checkpoint-(\d+)$")
_POINT = re.compile(r"^step-(\d+)$")


def checkpoints(train_out: Path) -> list[tuple[int, Path]]:
    """The run's complete checkpoints by step (a checkpoint is complete once the trainer wrote
    its state, after the weights), then the final model at its step once the run has ended."""
    found = sorted((int(m.group(1)), p) for p in train_out.glob("checkpoint-*")
                   if (m := _CKPT.match(p.name)) and (p / "trainer_state.json").exists() and (p / "config.json").exists())
    record = train_out / "train_record.json"
    if record.exists() and (train_out / "model" / "config.json").exists():
        step = int(json.loads(record.read_text())["steps"])
        found = [(s, p) for s, p in found if s != step] + [(step, train_out / "model")]  # the same weights: once
    return found


def watch_folder(cfg: EvalConfig) -> Path:
    """Where the checkpoint curve of ``cfg`` is written: under the training run it watches."""
    return train_run(cfg) / "watch" / f"{cfg.split}-{cfg.horizon.name}-{cfg.instructions}"


def train_run(cfg: EvalConfig) -> Path:
    if cfg.policy.name != "vlm":
        raise ValueError(f"watch=true evaluates a training run's checkpoints: it needs policy=vlm, not "
                         f"policy={cfg.policy.name}")
    return Path(str(cfg.policy.params.get("checkpoint"))).parent


def point_config(cfg: EvalConfig, step: int, checkpoint: Path) -> EvalConfig:
    """The evaluation of one checkpoint: the same groups, the fixed subset, its own folder."""
    policy = PolicyConfig(cfg.policy.name, cfg.policy.target, {**cfg.policy.params, "checkpoint": str(checkpoint)})
    return replace(cfg, policy=policy, episodes_subset=cfg.watch_episodes, watch=False, videos="none",
                   qualitative=0, out=str(watch_folder(cfg) / f"step-{step:07d}"))


def watch(cfg: EvalConfig, evaluate, sleep=time.sleep, clock=time.monotonic) -> list[dict]:
    """Evaluate the run's checkpoints with ``evaluate`` (:func:`g2p.evaluate.evaluate`, which
    calls this for ``watch=true``) until its final model is evaluated; return the curve."""
    if cfg.watch_episodes < 1:
        raise ValueError(f"watch_episodes={cfg.watch_episodes}: evaluate each checkpoint on at least one episode")
    run, folder = train_run(cfg), watch_folder(cfg)
    print(f"watching {run} (every {cfg.watch_poll_s:g} s): each checkpoint on the first {cfg.watch_episodes} "
          f"{cfg.split} episodes -> {folder}", flush=True)
    skipped: set[int] = set()
    idle_since = clock()
    while True:
        done = {p["step"] for p in curve(folder)}
        todo = [(s, p) for s, p in checkpoints(run) if s not in done and s not in skipped]
        final = (run / "train_record.json").exists()
        if not todo and final:
            break
        if not todo:
            if clock() - idle_since > cfg.watch_idle_s:
                raise TimeoutError(f"no new checkpoint in {run} for {cfg.watch_idle_s:g} s and the run has not ended "
                                   f"(no train_record.json): is python -m g2p.train still running? (watch_idle_s)")
            sleep(cfg.watch_poll_s)
            continue
        step, ckpt = todo[0]
        pcfg = point_config(cfg, step, ckpt)
        try:
            summary = evaluate(pcfg)
        except (FileNotFoundError, OSError) as e:
            if ckpt.exists():
                raise
            skipped.add(step)  # rotated away by save_total_limit while it waited or loaded
            shutil.rmtree(pcfg.out, ignore_errors=True)
            print(f"step {step}: {ckpt.name} was removed by the trainer before it was evaluated; skipped ({e})",
                  flush=True)
            continue
        idle_since = clock()
        print(f"step {step}: SR {summary['success']['mean']:.3f}, SPL {summary['spl']['mean']:.3f}, parse failures "
              f"{summary['parse_failure_rate']:.3f} ({ckpt.name})", flush=True)
    points = curve(folder)
    print(f"the final model is evaluated: {len(points)} checkpoint(s) on the curve, {len(skipped)} skipped", flush=True)
    return points


def curve(folder: str | Path) -> list[dict]:
    """The complete points of a watch folder by step: ``{step, success, spl, parse_failure_rate, episodes}``."""
    points = []
    for p in sorted(Path(folder).glob("step-*/summary.json")):
        m, s = _POINT.match(p.parent.name), json.loads(p.read_text())
        if m and s.get("complete"):
            points.append({"step": int(m.group(1)), "success": s["success"]["mean"], "spl": s["spl"]["mean"],
                           "parse_failure_rate": s["parse_failure_rate"], "episodes": s["episodes"]})
    return points
