"""A policy setting chosen on a tuning split, the choice part of the evaluation (never tuned on the
split that is reported: tune on val_seen, report val_unseen).

``tune.key=policy.params.stop_threshold tune.values=[0.08,0.05,0.03]`` (a
:class:`~g2p.config.TuneConfig`) makes an evaluation first evaluate the same policy once per value on
``tune.split`` (default val_seen), each a complete evaluation of its own under
``{out}/tune-{name}={value}``, then run the requested split at the value with the best ``tune.metric``
(the summary's mean; ties go to the value listed first). The region rule's thresholds
(:class:`g2p.policies.VLMPolicy`, docs/cpu_instrument.md sections 15-23) are what it is for: a
research chain chose each model's STOP threshold this way by hand, and a DAgger row's rollouts
(``dagger.rollout``) can now choose theirs as sweep stages.

* :func:`candidates` -- the per-value configs (what a sweep plans as eval stages of their own);
* :func:`choose` -- read their summaries, return the config to run and the choice as a record
  (every value's score and the chosen one: the ``tuning`` of the evaluation's provenance, which the
  table's label reads).

A tuned evaluation's identity (:func:`~g2p.config.stage_key`) is that of its config *before* the
choice (the tuning spec and the policy as given), so a rerun finds its folder; its ``eval.json``
holds the config its episodes ran with (the value applied, ``tune`` cleared), which is what a video
or an on-policy corpus built from it needs.
"""
from __future__ import annotations

import json
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from g2p.config import EvalConfig, TuneConfig


def check(cfg: EvalConfig) -> None:
    """Fail before anything runs when the tuning spec cannot work: a key no config has, no values, or
    tuning on the split that is reported."""
    t = cfg.tune
    if not t.values:
        return
    if not t.key:
        raise ValueError(f"tune.values={list(t.values)} without tune.key: name the setting they are values of, e.g. "
                         f"tune.key=policy.params.stop_threshold")
    if t.split == cfg.split:
        raise ValueError(f"tune.split={t.split} is the split this evaluation reports (split={cfg.split}): tune on "
                         f"another one (val_seen), never on the reported split")
    if len(set(map(str, t.values))) < len(t.values):
        raise ValueError(f"tune.values={list(t.values)} lists a value twice")
    if t.key.split(".", 1)[0] in ("tune", "split", "out", "shard", "shards", "workers", "batch"):
        raise ValueError(f"tune.key={t.key} is not a policy setting: tune what decides episodes (e.g. "
                         f"policy.params.stop_threshold)")
    with_value(cfg, t.values[0])  # the key names a field (raises with the fields it could be)


def with_value(cfg: EvalConfig, value: Any) -> EvalConfig:
    """``cfg`` with ``cfg.tune.key`` set to ``value`` (a dotted path through the dataclasses; under
    ``policy.params``, a dict, any name: the policy's own check validates it)."""
    return _set(cfg, cfg.tune.key.split("."), value, cfg.tune.key)


def _set(obj: Any, path: list[str], value: Any, key: str) -> Any:
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        return {**obj, head: _set(obj[head], rest, value, key) if rest else value}
    if not is_dataclass(obj) or head not in {f.name for f in fields(obj)}:
        names = sorted(f.name for f in fields(obj)) if is_dataclass(obj) else []
        raise ValueError(f"tune.key={key}: {type(obj).__name__} has no field {head!r} (fields: {names})")
    return replace(obj, **{head: _set(getattr(obj, head), rest, value, key) if rest else value})


def candidates(cfg: EvalConfig) -> list[EvalConfig]:
    """One complete evaluation per value of ``cfg.tune.values`` on ``cfg.tune.split`` (with the policy
    params ``cfg.tune.params`` over the evaluation's), each in its own folder under ``cfg.out`` (no
    figures, no videos: they only score)."""
    out = []
    for v in cfg.tune.values:
        c = with_value(cfg, v)
        c = replace(c, policy=replace(c.policy, params={**c.policy.params, **cfg.tune.params}), tune=TuneConfig(),
                    split=cfg.tune.split, qualitative=0, videos="none", watch=False)
        out.append(replace(c, out=str(Path(cfg.out) / f"tune-{cfg.tune.key.rsplit('.', 1)[-1]}={v}")))
    return out


def summary(out: str | Path) -> dict:
    """The summary of the evaluation in ``out`` (empty before its first merge)."""
    path = Path(out) / "summary.json"
    return json.loads(path.read_text()) if path.exists() else {}


def complete(out: str | Path) -> bool:
    """Whether the evaluation in ``out`` has recorded every episode (its summary says so)."""
    return summary(out).get("complete", False)


def choose(cfg: EvalConfig) -> tuple[EvalConfig, dict]:
    """The config to run (the best value applied, ``tune`` cleared) and the tuning record; every
    candidate's summary must be complete."""
    scores = []
    for v, c in zip(cfg.tune.values, candidates(cfg)):
        s = summary(c.out)  # read once: its completeness and its score
        if not s.get("complete"):
            raise RuntimeError(f"tuning candidate {cfg.tune.key}={v} ({c.out}) is not complete: evaluate every "
                               f"shard of it first (a sweep plans it as a stage of its own)")
        if not isinstance(s.get(cfg.tune.metric), dict) or "mean" not in s[cfg.tune.metric]:
            raise ValueError(f"tune.metric={cfg.tune.metric!r} is not in {c.out}/summary.json (metrics: "
                             f"{sorted(k for k, x in s.items() if isinstance(x, dict) and 'mean' in x)})")
        scores.append({"value": v, "score": s[cfg.tune.metric]["mean"], "episodes": s["episodes"], "out": c.out})
    best = max(range(len(scores)), key=lambda i: (scores[i]["score"], -i))  # ties: the value listed first
    record = {"key": cfg.tune.key, "split": cfg.tune.split, "metric": cfg.tune.metric,
              "chosen": scores[best]["value"], "candidates": scores}
    return replace(with_value(cfg, scores[best]["value"]), tune=TuneConfig()), record
