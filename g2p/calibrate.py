"""The region rule's STOP threshold set per model from held-out states, before any episode
(docs/cpu_instrument.md sections 28, 31 and 39).

A DAgger round moves a model's whole P(STOP) scale: a threshold fixed for a chain (0.05) stops one
round at the goal and never lets the next one stop (section 39: T4t at 0.05 scores 0.072 on
val_seen at turn 0.8, at its calibrated 0.0283 0.140). ``policy.params.stop_share=S`` (with ``decode=region``)
makes an evaluation set ``stop_threshold`` to the value at which the checkpoint answers STOP at a
share ``S`` of the non-STOP states of its training run's held-out sample (the curve's val_seen GT
states, ``stop_share_samples`` of them; no episode is run). The share is a model-free quantity:
take it from a model whose threshold was chosen on val_seen (T3 at 0.05: 0.1087 of 512 states).

* :func:`threshold_at_share` -- the pure rule;
* :func:`stop_probabilities` -- a checkpoint's P(STOP) at its run's held-out states, cached in
  ``{run}/calibration/`` by the checkpoint's hash (so shards and tuning candidates score it once);
* :func:`applied` -- the evaluation config with the threshold set, and the record its provenance
  keeps (what :mod:`g2p.evaluate` calls, after :mod:`g2p.tune`'s choice).
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from g2p.store import atomic_write

SAMPLES = 512  # the held-out states scored when stop_share_samples is not given (stop_calibration.py's)


def threshold_at_share(p_stop: np.ndarray, is_stop: np.ndarray, share: float) -> float:
    """The P(STOP) threshold that the non-STOP states exceed at ``share`` (their ``1 - share``
    quantile): the region rule at it stops at that share of the states where the label is not STOP."""
    _check_share(share)
    other = np.asarray(p_stop, dtype=float)[~np.asarray(is_stop, dtype=bool)]
    if other.size == 0:
        raise ValueError("the held-out sample has no non-STOP state to set a share of")
    return float(np.quantile(other, 1 - share))


def _check_share(share: float) -> None:
    if not 0 < share < 1:
        raise ValueError(f"policy.params.stop_share={share!r} must be a share in (0, 1) of the held-out non-STOP states")


def stop_probabilities(checkpoint: str | Path, samples: int = SAMPLES) -> dict:
    """``checkpoint``'s P(STOP) (the region rule's, :meth:`g2p.policies.VLMPolicy.directive_logprobs`)
    at ``samples`` held-out states of its training run (the folder holding it and ``train.json``),
    with which are STOP-labelled and P(STOP)'s AUC; read from the cache when it was scored before."""
    from g2p.policies import VLMPolicy
    from g2p.provenance import checkpoint_identity

    VLMPolicy.check(checkpoint)  # no model there: the error that says to train it
    checkpoint = Path(checkpoint)
    run = checkpoint.parent
    if not (run / "train.json").exists():
        raise FileNotFoundError(f"policy.params.stop_share needs the checkpoint's training run for its held-out states, "
                                f"and {run} has no train.json: set policy.params.stop_threshold instead")
    sha = checkpoint_identity(checkpoint)["sha256"]
    cache = run / "calibration" / f"{sha[:16]}-n{samples}.json"
    if cache.exists():
        return json.loads(cache.read_text())
    import torch

    from g2p.canvas import Region
    from g2p.heldout import HeldOut, roc_auc
    from g2p.model.tokenizer import load_tokenizer
    from g2p.model.vlm import load_model

    tok = load_tokenizer()
    held, _, trained = HeldOut.of_run(run, tok, samples=samples)
    model = load_model(replace(trained.model, path=str(checkpoint))).eval()  # as the evaluation loads it
    policy = VLMPolicy(model, tok, held.dataset.cfg, held.dataset.strategy)
    with torch.no_grad():
        p = held.directive_probabilities(policy)[:, 2]
    stop = held.table["region"].to_numpy() == Region.STOP
    scored = {"checkpoint": str(checkpoint), "sha256": sha, "samples": int(len(p)), "p_stop": p.tolist(),
              "is_stop": stop.tolist(), "stop_auc": roc_auc(p, stop) if 0 < stop.sum() < len(stop) else None}
    try:
        cache.parent.mkdir(exist_ok=True)
        atomic_write(cache, lambda f: f.write_text(json.dumps(scored)))
    except OSError:  # a read-only training run (a shared model folder): scored again next time
        pass
    return scored


def applied(cfg):
    """``(cfg, record)``: an evaluation config (:class:`g2p.config.EvalConfig`) with
    ``policy.params.stop_share`` turned into its ``stop_threshold`` (the key removed), and what the
    provenance keeps of it (None when no share is set)."""
    if not {"stop_share", "stop_share_samples"} & set(cfg.policy.params):
        return cfg, None
    params = dict(cfg.policy.params)
    share = params.pop("stop_share", None)
    samples = params.pop("stop_share_samples", None) or SAMPLES
    if share is None:
        return replace(cfg, policy=replace(cfg.policy, params=params)), None
    if params.get("decode") != "region" or "checkpoint" not in params:
        raise ValueError(f"policy.params.stop_share={share} sets the region rule's STOP threshold of one checkpoint: it "
                         f"needs policy.params.decode=region and policy.params.checkpoint (policy={cfg.policy.name}, "
                         f"decode={params.get('decode')!r})")
    _check_share(share)  # a bad share fails before the scoring
    scored = stop_probabilities(params["checkpoint"], int(samples))
    p, stop = np.array(scored["p_stop"]), np.array(scored["is_stop"], dtype=bool)
    threshold = threshold_at_share(p, stop, share)
    record = {"stop_share": share, "samples": scored["samples"], "stop_threshold": threshold,
              "stop_auc": scored["stop_auc"], "stop_states_over": float(np.mean(p[stop] >= threshold)) if stop.any() else None}
    params["stop_threshold"] = threshold
    return replace(cfg, policy=replace(cfg.policy, params=params)), record
