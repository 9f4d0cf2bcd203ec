"""How long a sweep's stages will take, from measured rates (the plan's ETA).

A stage's cost is its work times a rate:

* data: episodes generated (embedded datasets) and episodes rolled out into the train and
  val_seen corpora;
* train: optimisation steps x samples per step / the model preset's training samples per
  second (:func:`train_rate_key`: a preset trained with ``loss.vocab=answer`` has a rate of its
  own), plus the held-out curve's greedy answers (:mod:`g2p.heldout`);
* eval: episodes x (low-level actions x simulator seconds per action + VLM calls x seconds
  per call), with actions and calls per episode from the policy's kind and the horizon;
* onpolicy: a DAgger rollout's episodes labelled into a corpus.

:class:`Rates` holds defaults measured on the reference laptop (2 cores, one task per core,
``OMP_NUM_THREADS=1``; the numbers and commands are in ``docs/cpu_instrument.md``);
:meth:`Rates.measured` replaces them with what the finished stages in a runs folder took on
this machine (trainings, and the evaluations' actions and calls), so a second sweep estimates
from the first. The estimates are for planning (the
sweep prints them before it starts and an ETA while it runs); nothing depends on them.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from statistics import median

import pyarrow as pa
import pyarrow.parquet as pq

from g2p.records import UNASKED, policy_s_per_call

# oracle actions per embedded train episode (the cpu corpora: 37,746 samples of 480 episodes; 77,819 of 480)
STEPS_PER_EPISODE = {"embedded_r2r": 78.6, "embedded_rxr": 162.1}
_TIMED = ("steps", "calls", "policy_s", "sim_s", "harness_s")  # the record columns the evaluation rates come from


def steps_per_episode(dataset: str) -> float:
    """Oracle actions per episode of ``dataset`` (a published dataset: the R2R-like figure)."""
    return STEPS_PER_EPISODE.get(dataset, STEPS_PER_EPISODE["embedded_r2r"])


@dataclass(frozen=True)
class Rates:
    stage_start_s: float = 40.0  # a stage's job start, imports, model load, provenance (smoke: 71 stages, 1,602 s, 2 slots)
    # the same in a warm worker (g2p/warm.py: no interpreter start, no imports, the tokenizer and scenes read once per
    # worker; fresh-clone smoke sweep 2026-12-17: 75 stages, 1,015 s of task time, 595 s of it the work below)
    warm_stage_start_s: float = 5.6
    # one oracle action of an embedded episode generated, and one corpus sample rolled out, one worker beside a training
    # (2026-12-23, `python -m g2p.data scale=cpu workers=1`: R2R-like 1,280 episodes in 16 s and 880 into the corpora,
    # 69,168 samples, in 81 s; RxR-like 48 s and 176 s for 142,645 samples)
    generate_step_s: float = 0.0002
    corpus_sample_s: float = 0.0012
    onpolicy_episode_s: float = 0.18  # one rollout's poses labelled into a corpus (cpu: 480 in 44 s on 2 cores)
    # tiny: the preset as conf/model/tiny.yaml sets it on the cpu corpus, 150 steps of batch 4 with another training on
    # the other core (2026-12-22: 600 samples in 82.5 s; the research runs of docs/cpu_instrument.md: 7.0-9.4)
    # tiny/answer: the same with loss.vocab=answer (2026-12-24, docs/cpu_instrument.md section 35: 150 steps, two side
    # by side on an otherwise quiet machine: 10.46 and 11.21 samples/s; the full vocabulary 7.54 and 7.40)
    train_samples_per_s: dict[str, float] = field(default_factory=lambda: {"tiny": 7.3, "tiny/answer": 10.8})
    heldout_sample_s: float = 0.05  # one greedy held-out answer (128 in 6.3 s)
    # one low-level action: its RGB-D render, the history track, the harness (the records' sim_s + harness_s: 0.84 ms
    # over the 86,790 actions of a 400-episode cpu val_unseen run of policy=vlm at batch 8, 2026-12-22)
    sim_action_s: float = 0.001
    # other policies: ~0; dagger: vlm's at the calls the oracle leaves it (beta 0.5)
    # vlm: bench_eval's vlm_decisions_per_s 23.1 (tiny, batch 1); the 400-episode run above: 17.5 ms a call at batch 8
    call_s: dict[str, float] = field(default_factory=lambda: {"vlm": 0.043, "dagger": 0.022, "openai": 0.2})
    batched_call_share: float = 0.42  # a call's time in a batch of 8 over alone (bench_eval: 2.39x at batch=8)
    fallback_samples_per_s: float = 1.0  # a preset never measured (cluster models on a laptop: unknown)

    @classmethod
    def measured(cls, runs: str | Path, base: "Rates | None" = None) -> "Rates":
        """``base`` with the rates of the finished stages under ``runs`` on this machine: each model's training
        samples per second (its training records), and from the complete evaluations' records the seconds per
        low-level action and, per policy, per call the model was asked (:func:`g2p.records.policy_s_per_call`;
        a batched run's calls scaled back to one at a time by ``batched_call_share``). These are the machine's
        rates; how many calls an episode makes stays the estimate's guess. A record that cannot be read keeps
        the default."""
        base = base or cls()
        trained, (actions, calls) = _training_rates(runs), _evaluation_rates(runs, base.batched_call_share)
        return replace(base, train_samples_per_s={**base.train_samples_per_s, **_medians(trained)},
                       sim_action_s=median(actions) if actions else base.sim_action_s,
                       call_s={**base.call_s, **_medians(calls)})


def train_rate_key(model: str, vocab: str = "full") -> str:
    """The key of a training rate: the model preset, and ``/answer`` with ``loss.vocab=answer`` (its tied
    head multiplies a dozen rows instead of 151k: another rate)."""
    return model if vocab == "full" else f"{model}/{vocab}"


def _training_rates(runs: str | Path) -> dict[str, list[float]]:
    """Training samples per second of each finished training run under ``runs``, by :func:`train_rate_key`."""
    seen: dict[str, list[float]] = {}
    for record in Path(runs).glob("train/*/*/train_record.json"):
        try:
            r = json.loads(record.read_text())
            key = train_rate_key(r["config"]["model"]["name"], r["config"].get("loss", {}).get("vocab", "full"))
            seen.setdefault(key, []).append(r["samples_seen"] / max(r["wall_s"], 1e-9))
        except (OSError, ValueError, KeyError):
            continue
    return seen


def _evaluation_rates(runs: str | Path, batched_call_share: float) -> tuple[list[float], dict[str, list[float]]]:
    """Seconds per low-level action (simulator and harness) of each complete evaluation under ``runs``, and
    its policy's seconds per call the model was asked, by policy, at one call at a time."""
    actions: list[float] = []
    calls: dict[str, list[float]] = {}
    for out in (s.parent for s in Path(runs).glob("eval/*/*/records.parquet")):
        try:
            cfg = json.loads((out / "eval.json").read_text())["config"]
            f = pq.ParquetFile(out / "records.parquet")  # opened once: its schema, then the columns it has
            t = f.read(columns=sorted(set(f.schema_arrow.names) & {*_TIMED, *UNASKED})).to_pandas()
            policy, steps = cfg["policy"]["name"], float(t["steps"].sum())
        except (OSError, ValueError, KeyError, pa.ArrowException):
            continue
        if steps > 0:
            actions.append(float(t["sim_s"].sum() + t["harness_s"].sum()) / steps)
        if t["calls"].sum() > 0:  # a remembered call asked no model (policy_s_per_call leaves it out)
            share = batched_call_share if cfg.get("batch", 1) > 1 else 1.0
            calls.setdefault(policy, []).append(policy_s_per_call(t) / share)
    return actions, calls


def _medians(seen: dict[str, list[float]]) -> dict[str, float]:
    return {k: median(v) for k, v in seen.items()}


def stage_seconds(kind: str, cfg, rates: Rates) -> float:
    """Estimated seconds of one stage (a :class:`g2p.data.stage.DataJob`, ``TrainConfig``, ``EvalConfig`` or
    :class:`g2p.data.onpolicy.OnpolicyJob`)."""
    work = {"data": _data_s, "train": _train_s, "onpolicy": _onpolicy_s}.get(kind, _eval_s)(cfg, rates)
    return rates.stage_start_s + work


def _data_s(job, rates: Rates) -> float:
    if not job.embedded:
        return math.nan  # a published dataset's size is in its files, read when the stage runs
    z, steps = job.sizes, steps_per_episode(job.dataset)
    train = z.train_scenes * z.episodes_per_scene
    total = train + z.val_seen_episodes + z.unseen_scenes * z.unseen_episodes_per_scene
    return steps * (total * rates.generate_step_s + (train + z.val_seen_episodes) * rates.corpus_sample_s)


def _train_s(cfg, rates: Rates) -> float:
    s = cfg.train
    samples = _corpus_samples(cfg)
    per_step = s.batch_size * s.grad_accum
    steps = s.max_steps if s.max_steps > 0 else math.ceil(s.epochs * samples / per_step)
    rate = rates.train_samples_per_s.get(train_rate_key(cfg.model.name, cfg.loss.vocab), rates.fallback_samples_per_s)
    points = 0 if s.heldout_samples <= 0 else s.heldout_points + 1
    return steps * per_step / rate + points * s.heldout_samples * rates.heldout_sample_s


def _onpolicy_s(job, rates: Rates) -> float:
    return job.episodes * rates.onpolicy_episode_s


def _corpus_samples(cfg) -> float:
    index = Path(cfg.corpus) / "index.parquet"
    if index.exists():
        return pq.read_metadata(index).num_rows
    z = cfg.scale.data
    return z.train_scenes * z.episodes_per_scene * steps_per_episode(cfg.dataset.name)


def split_episodes(cfg) -> float:
    """The episodes an evaluation config runs: its split's size at the scale (embedded data) or as
    published (``dataset.episodes``; NaN where unknown)."""
    z = cfg.scale.data
    if cfg.dataset.embedded:
        return {"val_unseen": z.unseen_scenes * z.unseen_episodes_per_scene,
                "train": z.train_scenes * z.episodes_per_scene}.get(cfg.split, z.val_seen_episodes)
    return cfg.dataset.episodes.get(cfg.split, math.nan)


def _eval_s(cfg, rates: Rates) -> float:
    episodes = split_episodes(cfg)
    actions = min(cfg.max_steps, 2 * steps_per_episode(cfg.dataset.name))  # a learned agent wanders; oracles ~1x
    paradigm, horizon = cfg.paradigm.name, cfg.horizon.steps
    per_call = {"one_action": 1, "four_actions": 4}.get(paradigm, horizon or 20)
    calls = actions / per_call * (2 if paradigm == "action_pixel_seq" else 1)
    call = rates.call_s.get(cfg.policy.name, 0.0) * (rates.batched_call_share if cfg.batch > 1 else 1.0)
    return episodes * (actions * rates.sim_action_s + calls * call)


def plan_seconds(stages: dict, estimates: dict[str, float], parallel: int) -> float:
    """Wall time of a plan's ``stages`` (key -> :class:`g2p.sweep.Stage`) on ``parallel`` task
    slots: the work spread over the slots, or the longest chain of dependent stages if longer."""
    known = {k: v for k, v in estimates.items() if not math.isnan(v)}  # unknown sizes count as 0 here
    chain: dict[str, float] = {}
    for key, s in stages.items():  # in dependency order
        own = known.get(key, 0.0) / max(s.tasks, 1)
        chain[key] = own + max((chain.get(n, 0.0) for n in s.needs), default=0.0)
    work = sum(known.get(k, 0.0) for k in stages)
    return max(work / max(parallel, 1), max(chain.values(), default=0.0))


def format_duration(seconds: float) -> str:
    if math.isnan(seconds):
        return "?"
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
