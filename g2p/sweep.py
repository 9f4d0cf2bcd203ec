"""Sweeps: the paper's experiments as stages, launched as submitit jobs (Sec. 4, App. C).

An experiment (``experiments/*.yaml``, :class:`g2p.experiment.Experiment`) is a grid of
rows, each a list of overrides of the full model, on R2R-like and RxR-like data. :func:`plan`
expands it into *stages* and each experiment's manifest (:func:`g2p.experiment.manifest`):

* ``data``  -- one dataset at one scale: episodes, scenes and the train corpus
  (:class:`g2p.data.stage.DataJob`, with the scale's sizes and the sim group's settings);
* ``train`` -- one :class:`~g2p.config.TrainConfig` (needs its corpus);
* ``eval``  -- one :class:`~g2p.config.EvalConfig` (needs its checkpoint), split into
  ``scale.eval_shards`` array tasks whose records merge by episode id; a tuned one
  (``tune.values``, :mod:`g2p.tune`) also needs one eval stage per value on the tuning split;
* ``onpolicy`` -- one DAgger round's corpus (:class:`g2p.data.onpolicy.OnpolicyJob`: a rollout's
  poses labelled by the oracle onto the last corpus). A row with ``dagger=...`` trains a chain:
  train, then per round eval (the rollout on train), onpolicy, train from the last model
  (:func:`_trained`); its evaluations read the last model.

A stage is identified by :func:`~g2p.config.stage_key` (the hash of the fields that affect
its result) and written to a folder named by its groups and that key, so the full model,
which appears in four tables, trains once, and every horizon row evaluates one checkpoint.
:func:`run` launches what is not complete yet, in dependency order, at most ``parallel``
tasks at a time, through a submitit executor made from Hydra's ``hydra/launcher`` config
(``submitit_local`` by default, ``submitit_slurm`` on a cluster): the same command line
for both. Each task takes a lock on its stage, so a task left running by a killed sweep and
its relaunch never write the same files at once; the stages themselves resume (training
from its newest checkpoint, evaluation from its recorded episodes).
"""
from __future__ import annotations

import copy
import fcntl
import json
import logging
import math
import os
import time
import traceback
from itertools import product
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Iterator

import submitit
from tqdm import tqdm

from g2p import tune
from g2p.config import (EMBEDDED, DaggerConfig, EvalConfig, TrainConfig, compose_config, hydra_context, route,
                        stage_key)
from g2p.data.onpolicy import OnpolicyJob
from g2p.data.stage import DataJob, compose_data_job, run_data
from g2p.estimate import format_duration, split_episodes
from g2p.experiment import Experiment, manifest
from g2p.provenance import job_identity
from g2p.store import atomic_write, config_hash, git_commit

log = logging.getLogger(__name__)


KINDS = ("data", "train", "eval", "onpolicy")


@dataclass(frozen=True)
class Stage:
    kind: str  # data | train | eval | onpolicy
    key: str
    out: str
    cfg: Any  # TrainConfig | EvalConfig | DataJob | OnpolicyJob
    needs: tuple[str, ...] = ()  # keys of the stages it reads
    tasks: int = 1  # array tasks (evaluation shards)

    @property
    def label(self) -> str:
        return f"{self.kind} {Path(self.out).parent.name}/{Path(self.out).name}"


@dataclass
class Plan:
    stages: dict[str, Stage]  # by key, in dependency order
    manifests: dict[str, dict]  # experiment -> its manifest (g2p.experiment.manifest)


# --- planning ------------------------------------------------------------------------------------
def _keyed(out: str, key: str) -> str:
    return f"{out}-{key[:8]}"


def plan(experiments: list[Experiment], scale: str, runs: str, common: list[str] = (),
         datasets: tuple[str, ...] = EMBEDDED, seeds: tuple[int, ...] = (0,)) -> Plan:
    """Expand experiments on every dataset into stages (shared ones once) and each
    experiment's row manifest. ``common`` overrides apply to every stage (e.g.
    ``train.batch_size=2`` for a quick try; each goes to the configs that have its key, so
    ``sim.turn_deg=30`` reaches the data and evaluation stages); every row is trained once per seed."""
    if stray := [o for o in common if not route([o], TrainConfig) + route([o], EvalConfig)]:
        raise ValueError(f"override(s) {stray} name no key of the train or evaluate configs; check the spelling "
                         f"(keys: {sorted({f.name for f in fields(TrainConfig)} | {f.name for f in fields(EvalConfig)})})")
    base = [f"scale={scale}", f"runs={runs}", *common]
    with hydra_context():
        return _plan(experiments, base, scale, list(common), datasets, seeds)


def _plan(experiments: list[Experiment], base: list[str], scale: str, common: list[str],
          datasets: tuple[str, ...], seeds: tuple[int, ...]) -> Plan:
    stages: dict[str, Stage] = {}
    manifests: dict[str, dict] = {}
    compose = _composed_once()
    scale_cfg = compose("train", route(base, TrainConfig)).scale
    models = scale_cfg.models
    data_stages = {dataset: _data_stage(dataset, base) for dataset in datasets}  # every experiment shares them
    for exp in experiments:
        rows = []
        for dataset, data in data_stages.items():
            stages.setdefault(data.key, data)
            if not exp.rows:
                rows.append({"dataset": dataset, "row": None, "data": data.key, "data_out": data.out})
                continue
            for model, seed, (row, spec) in product(models if exp.per_model else models[:1], seeds, exp.rows.items()):
                shared = [f"dataset={dataset}", f"model={model}", f"train.seed={seed}", *spec.overrides]
                tcfg = _checked_steps(compose("train", route(base + shared, TrainConfig)))
                subset = [f"languages=[{','.join(exp.languages)}]"] if exp.languages and tcfg.dataset.multilingual else []
                ecfg = compose("evaluate", route(base + shared + list(exp.eval), EvalConfig) + subset)
                trained = "checkpoint" in ecfg.policy.params  # a trained policy reads this row's model
                if trained:  # the row trains its model (once, however many rows evaluate it)
                    last = _trained(stages, tcfg, base, shared, data, compose)
                    tkey, tout = last.key, last.out
                    ecfg.policy.params["checkpoint"] = f"{tout}/model"
                ev = _evaluation(stages, ecfg, (data.key, tkey) if trained else (data.key,))
                ekey, ecfg = ev.key, ev.cfg
                shown = model if trained else str(ecfg.policy.params.get("model", ecfg.policy.name))  # zero-shot: the endpoint's
                rows.append({"dataset": dataset, "row": row, "model": shown, "seed": seed,
                             "train": tkey if trained else None, "train_out": tout if trained else None,
                             "eval": ekey, "eval_out": ecfg.out})
        manifests[exp.name] = manifest(exp, scale, common, list(datasets), list(seeds), rows, scale_cfg.pipeline_check)
    return Plan(_in_dependency_order(stages), manifests)


def _composed_once():
    """``compose_config`` for one plan, each distinct (config, overrides) composed once: the rows of
    several experiments share most of their configs (the smoke sweep asks 109 compositions, 76 of
    them distinct, at ~0.36 s each in Hydra), and every caller gets a copy of its own to change."""
    composed: dict[tuple[str, tuple[str, ...]], Any] = {}

    def compose(name: str, overrides: list[str]):
        key = (name, tuple(overrides))
        if key not in composed:
            composed[key] = compose_config(name, overrides)
        return copy.deepcopy(composed[key])

    return compose


def _checked_steps(tcfg: TrainConfig) -> TrainConfig:
    """At a pipeline-check scale (smoke) every training of a sweep runs at most the scale's
    ``train_max_steps``, whatever a row (``train.max_steps=3000``) or a DAgger round (``dagger.steps``)
    asks: the check then takes minutes, and its numbers are no findings either way."""
    cap = tcfg.scale.train_max_steps
    if not tcfg.scale.pipeline_check or cap <= 0:
        return tcfg
    steps = cap if tcfg.train.max_steps <= 0 else min(tcfg.train.max_steps, cap)
    return replace(tcfg, train=replace(tcfg.train, max_steps=steps),
                   dagger=replace(tcfg.dagger, steps=min(tcfg.dagger.steps, cap)))


def _evaluation(stages: dict[str, Stage], ecfg: EvalConfig, needs: tuple[str, ...]) -> Stage:
    """Add an eval stage (keyed, in the scale's shards) to ``stages`` and return it; a tuned one
    (``tune.values``, :mod:`g2p.tune`) needs a stage per candidate value on the tuning split. A stage
    already planned keeps its place and owes the figures every experiment asks of it."""
    ekey = stage_key(ecfg)
    ecfg = replace(ecfg, out=_keyed(ecfg.out, ekey), shards=ecfg.scale.eval_shards)
    if ecfg.tune.values:
        tune.check(ecfg)
        keyed = [(stage_key(c), replace(c, shards=ecfg.shards)) for c in tune.candidates(ecfg)]
        for ckey, c in keyed:
            stages.setdefault(ckey, Stage("eval", ckey, c.out, c, needs, c.shards))
        needs = needs + tuple(ckey for ckey, _ in keyed)
    if ekey in stages:
        ecfg = replace(ecfg, qualitative=max(ecfg.qualitative, stages[ekey].cfg.qualitative))
    stages[ekey] = Stage("eval", ekey, ecfg.out, ecfg, needs, tasks=ecfg.shards)
    return stages[ekey]


def _in_dependency_order(stages: dict[str, Stage]) -> dict[str, Stage]:
    """The stages by depth (the longest chain of stages they need), then as planned: the data, the
    trainings and the evaluations of their models, and a DAgger chain's rounds after them in turn."""
    depth: dict[str, int] = {}

    def of(key: str) -> int:
        if key not in depth:
            depth[key] = 1 + max((of(n) for n in stages[key].needs), default=-1)
        return depth[key]

    return dict(sorted(stages.items(), key=lambda kv: of(kv[0])))


def _trained(stages: dict[str, Stage], tcfg: TrainConfig, base: list[str], shared: list[str], data: Stage,
             compose) -> Stage:
    """Add the stages that train a row's model to ``stages``; return the last. Without DAgger one
    training; with ``dagger.rounds`` (:class:`~g2p.config.DaggerConfig`) a chain: the same training
    (shared with a row without DAgger), then per round a rollout of the last model on train
    (``policy=dagger`` and the rule ``dagger.rollout``; the row's own evaluation overrides, e.g. an
    instruction control, do not reach it), its poses labelled onto the last corpus, and
    ``dagger.steps`` steps from the last model on that corpus."""
    dagger, cfg = tcfg.dagger, replace(tcfg, dagger=DaggerConfig())

    def add(kind: str, key: str, out: str, stage_cfg, needs: tuple[str, ...], tasks: int = 1) -> Stage:
        return stages.setdefault(key, Stage(kind, key, out, stage_cfg, needs, tasks))

    key = stage_key(cfg)
    cfg = replace(cfg, out=_keyed(tcfg.out, key))
    last = add("train", key, cfg.out, cfg, (data.key,))
    corpus = data
    if not dagger.rounds:
        return last
    own = route(route(shared, TrainConfig), EvalConfig)  # the row's model, not its evaluation's overrides
    rollout = compose("evaluate", route(base + own, EvalConfig) + [
        "policy=dagger", f"policy.params.beta={dagger.beta}", "split=train", *dagger.rollout])
    if rollout.paradigm.name != "pixel":
        raise ValueError(f"dagger={dagger.name} rolls out policy=dagger, a pixel-paradigm policy; the row's "
                         f"paradigm is {rollout.paradigm.name} (use dagger=none there)")
    for r in range(1, dagger.rounds + 1):  # each round's rollout: the same config, the last model
        ecfg = replace(rollout, policy=replace(rollout.policy, params={**rollout.policy.params,
                                                                       "checkpoint": f"{last.out}/model"}))
        roll = _evaluation(stages, replace(ecfg, videos="none", qualitative=0), (data.key, last.key))
        ecfg = roll.cfg
        tag = f"r{r}"
        okey = config_hash({"rollout": roll.key, "base": corpus.key, "tag": tag,
                            **({"per_call": dagger.per_call} if dagger.per_call != 1 else {})})  # 1: the old keys
        job = OnpolicyJob(roll.out, cfg.corpus, f"{Path(tcfg.corpus).parent}/train-{tag}-{okey[:8]}", tag, okey,
                          split_episodes(ecfg), dagger.per_call)
        corpus = add("onpolicy", okey, job.out, job, (data.key, roll.key))
        cfg = replace(cfg, model=replace(cfg.model, path=f"{last.out}/model"), corpus=job.out,
                      train=replace(cfg.train, max_steps=dagger.steps))
        key = stage_key(cfg)
        cfg = replace(cfg, out=_keyed(f"{tcfg.out}-{tag}", key))
        last = add("train", key, cfg.out, cfg, (data.key, corpus.key, last.key))
    return last


def _data_stage(dataset: str, base: list[str]) -> Stage:
    job = compose_data_job(dataset, base)
    return Stage("data", job.key, str(Path(job.corpus).parent.parent), job)


# --- completeness --------------------------------------------------------------------------------
def complete(stage: Stage) -> bool:
    """Whether a stage's results are on disk, whole, for this very configuration."""
    out = Path(stage.out)
    if stage.kind == "data":
        return all((Path(stage.cfg.corpus) / f).exists() for f in ("index.parquet", "stats.json")) and \
            (out / "provenance.json").exists()
    if stage.kind == "onpolicy":  # the index and stats are written once every episode is labelled
        return all((out / f).exists() for f in ("index.parquet", "stats.json", "corpus.json"))
    if stage.kind == "train":
        rec = out / "train_record.json"
        return rec.exists() and json.loads(rec.read_text()).get("config_hash") == stage.key and \
            (out / "provenance.json").exists()
    claim, summary = out / "eval.json", out / "summary.json"
    if not (claim.exists() and summary.exists() and json.loads(claim.read_text())["config_hash"] == stage.key):
        return False
    figures = len(list((out / "qualitative").glob("*.png"))) if stage.cfg.qualitative else 0
    if not (json.loads(summary.read_text()).get("complete", False) and figures >= stage.cfg.qualitative and
            (out / "provenance.json").exists()):
        return False
    if stage.cfg.videos == "none":
        return True
    from g2p.video import chosen_videos

    return not chosen_videos(out, stage.cfg.videos)[1]


# --- one task of a stage (what a submitit job runs) ------------------------------------------------
# what a task imports before it works: a warm worker (g2p/warm.py) imports them once
STAGE_MODULES = ("torch", "transformers", "g2p.data.stage", "g2p.train", "g2p.evaluate", "g2p.video")


@contextmanager
def _lock(path: Path) -> Iterator[None]:
    """An exclusive lock for the task's lifetime (released by the kernel if the process dies)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class StageTask(submitit.helpers.Checkpointable):
    """Run one task of a stage. Checkpointable: on preemption or timeout submitit requeues it
    and it resumes (the stages resume by themselves)."""

    def __call__(self, stage: Stage, task: int, threads: int) -> dict:
        import torch

        from transformers.utils import logging as hf_logging

        torch.set_num_threads(max(threads, 1))
        hf_logging.disable_progress_bar()  # the sweep's bar is the progress shown
        os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
        out = Path(stage.out)
        t0, job = time.time(), {**job_identity(), "commit": git_commit()}
        failed = out / "jobs" / f"{stage.kind}-{task}.failed.json"
        try:
            with _lock(out / f".task-{task}.lock"):
                result = self._run(stage, task)
        except Exception as e:  # recorded for `g2p status`, then raised for submitit and the sweep
            body = {"stage": stage.kind, "key": stage.key, "task": task, **job, "started": t0,
                    "reason": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
            atomic_write(failed, lambda p: p.write_text(json.dumps(body, indent=1)))
            raise
        failed.unlink(missing_ok=True)
        record = {"stage": stage.kind, "key": stage.key, "task": task, "tasks": stage.tasks, **job,
                  "started": t0, "wall_s": time.time() - t0, "result": result}
        atomic_write(out / "jobs" / f"{stage.kind}-{task}.json", lambda p: p.write_text(json.dumps(record, indent=1)))
        return record

    @staticmethod
    def _run(stage: Stage, task: int) -> dict:
        if stage.kind == "data":
            return _run_data(stage.cfg)
        if stage.kind == "onpolicy":
            summary = stage.cfg.run()
            return {"episodes": summary.episodes, "samples": summary.samples, "built_now": summary.built_now}
        if stage.kind == "train":
            from g2p.train import train

            return {"steps": train(stage.cfg)["steps"]}
        from g2p.evaluate import evaluate

        summary = evaluate(replace(stage.cfg, shard=task, progress=False))
        return {"episodes": summary["episodes"], "complete": summary["complete"]}


def running(stage: Stage) -> bool:
    """Whether a task of the stage holds its lock right now (a live job is working on it)."""
    for lock in Path(stage.out).glob(".task-*.lock"):
        with open(lock, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
    return False


def _run_data(job: DataJob) -> dict:
    summary = run_data(job)
    return {"episodes": summary.episodes, "samples": summary.samples}


# --- launching -----------------------------------------------------------------------------------
def make_executor(launcher: dict, folder: str | Path) -> tuple[submitit.Executor, int]:
    """A submitit executor from a ``hydra/launcher`` config (the hydra-submitit-launcher
    plugin's fields) and the parallelism it allows: the cores for ``submitit_local``,
    ``array_parallelism`` for ``submitit_slurm``."""
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

    launcher = dict(launcher)
    target = launcher.pop("_target_", "")
    cluster = "slurm" if target.endswith("SlurmLauncher") else "local" if target.endswith("LocalLauncher") else None
    if cluster is None:
        raise ValueError(f"hydra/launcher {target!r} is not a submitit launcher; choose hydra/launcher=submitit_local "
                         f"or hydra/launcher=submitit_slurm")
    launcher.pop("submitit_folder", None)
    init = {"slurm_max_num_timeout": launcher.pop("max_num_timeout")} if cluster == "slurm" else {}
    executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster, **init)
    base = {f.name for f in fields(BaseQueueConf)}
    executor.update_parameters(**{k if k in base else f"{cluster}_{k}": v for k, v in launcher.items() if v is not None})
    parallel = launcher.get("array_parallelism", 0) if cluster == "slurm" else (os.cpu_count() or 1)
    return executor, max(int(parallel), 1)


@dataclass
class Outcome:
    skipped: list[str] = field(default_factory=list)  # complete before the sweep
    ran: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # key -> reason
    blocked: dict[str, str] = field(default_factory=dict)  # key -> the failed stage it needs
    jobs: int = 0


def run(p: Plan, executor: submitit.Executor | None, parallel: int, threads: int = 1, progress: bool = True,
        poll_s: float = 0.5, estimates: dict[str, float] | None = None) -> Outcome:
    """Launch every incomplete stage once its inputs are complete; ``executor=None`` runs the
    tasks in this process (debugging). A failed stage is reported with its reason and its
    dependents are not launched; everything else still runs. With ``estimates`` (stage key ->
    seconds, :mod:`g2p.estimate`) the progress bar shows the ETA of what is left."""
    out = Outcome()
    todo = {}
    for key, s in p.stages.items():
        if complete(s):
            out.skipped.append(key)
        else:
            todo[key] = s
    total = sum(s.tasks for s in todo.values())
    bar = tqdm(total=total, desc="sweep", unit="task", disable=not progress or not total)
    running: dict[str, list] = {}  # key -> its jobs
    started: dict[str, float] = {}
    shown = None
    while todo or running:
        for key, s in list(todo.items()):
            if failed_input := next((n for n in s.needs if n in out.failed or n in out.blocked), None):
                out.blocked[key] = failed_input
                del todo[key]
                bar.update(s.tasks)
            elif all(n not in todo and n not in running for n in s.needs) and \
                    sum(len(j) for j in running.values()) < parallel:
                del todo[key]
                if executor is None:
                    running[key] = [_Inline(StageTask(), s, t, threads) for t in range(s.tasks)]
                else:
                    executor.update_parameters(name=f"g2p-{s.kind}-{key[:8]}")  # what squeue shows
                    running[key] = executor.map_array(StageTask(), [s] * s.tasks, list(range(s.tasks)),
                                                      [threads] * s.tasks)
                out.jobs += s.tasks
                started[key] = time.time()
        for key, jobs in list(running.items()):
            if not all(j.done() for j in jobs):
                continue
            del running[key]
            bar.update(len(jobs))
            s = p.stages[key]
            errors = [e for j in jobs if (e := _error(j))]
            if not errors and s.kind == "eval" and not complete(s):
                _finish_eval(s)  # every shard ran; make sure the merge did too
            if errors or not complete(s):
                out.failed[key] = errors[0] if errors else "its tasks ended without a complete result"
                bar.write(f"FAILED  {s.label}: {out.failed[key]}")
            else:
                out.ran.append(key)
                bar.write(f"done    {s.label}")
        eta = _eta(todo, running, started, estimates, parallel) if estimates else None
        if (state := (len(running), len(out.failed), eta)) != shown:
            bar.set_postfix(running=state[0], failed=state[1], **({"eta": eta} if eta else {}))
            shown = state
        if running:
            time.sleep(poll_s)
    bar.close()
    return out


def _eta(todo: dict, running: dict, started: dict, estimates: dict[str, float], parallel: int) -> str:
    """The estimated time left: the stages not started and what the running ones have left,
    spread over the task slots (minute resolution, so the bar is not redrawn every poll)."""
    now = time.time()
    left = sum(e for k in todo if not math.isnan(e := estimates.get(k, 0.0)))
    left += sum(max(e - (now - started[k]), 0.0) for k in running if not math.isnan(e := estimates.get(k, 0.0)))
    return format_duration(60 * round(left / max(parallel, 1) / 60))


def _error(job) -> str | None:
    """Why a job failed, in one line: the exception its traceback ended with (submitit wraps
    it with log paths), or SLURM's word for a job that never finished (CANCELLED, TIMEOUT...)."""
    try:
        job.result()
        return None
    except Exception as e:  # noqa: BLE001 - a failed job's reason is reported, not raised
        text = str(e)
        parts = [p for p in text.split("----------------------") if "Traceback" in p]
        lines = [line.strip() for line in (parts[-1] if parts else text).splitlines() if line.strip()]
        reason = (lines[-1] if parts else lines[0]) if lines else type(e).__name__
        log = getattr(job, "paths", None)
        return f"{reason[:300]} (job {job.job_id}{f'; log {log.stderr}' if log else ''})"


def _finish_eval(s: Stage) -> None:
    from g2p.evaluate import finish
    from g2p.records import first_episodes, merge, open_split

    c = s.cfg
    split_file, episodes = open_split(c.dataset.root, c.split, c.dataset.role, c.languages)
    episodes, published = first_episodes(episodes, c.episodes_subset, c.dataset.episodes)
    if merge(Path(s.out), episodes, published, c.split)["complete"]:
        finish(c, split_file, episodes)


class _Inline:
    """A task run in this process, shaped like a submitit job."""

    job_id = None
    paths = None

    def __init__(self, fn, *args) -> None:
        try:
            self._result, self._error = fn(*args), None
        except Exception as e:  # noqa: BLE001
            self._result, self._error = None, e
            log.error("%s", traceback.format_exc())

    def done(self) -> bool:
        return True

    def result(self):
        if self._error is not None:
            raise self._error
        return self._result
