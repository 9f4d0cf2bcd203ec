"""The region decision's AUCs of checkpoints on a larger val_seen sample than the curve's 128
rows (whose ~11 STOP and ~26 turn samples leave an AUC uncertain by about +-0.1): STOP and turn
ROC AUC of the directive answers' whole-answer probabilities, as ``g2p.heldout`` computes them,
with a bootstrap interval over episodes (samples of one episode are not independent; ``g2p.heldout.auc_interval``,
whose resampling differs from the one sections 16-17 printed with by the seed stream only).
docs/cpu_instrument.md section 16.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/region_aucs.py RUN [CHECKPOINT ...] [--samples 768]
        [--instructions shuffled|blank]

``--samples 0``: every step of every val_seen episode; then also, for STOP thresholds, where the
model's first STOP falls along each GT rollout (the share of episodes within the success distance,
3 m, of the goal, and the share never over the threshold): an agent that walked the GT path and
stopped at the first step whose P(STOP) passes the threshold succeeds in the first share.

``--instructions shuffled|blank``: every sample's instruction replaced as the evaluation's control
does it (:func:`g2p.controls.control_instructions` on the val_seen episodes: another trajectory's
instruction, or none), the frames and labels unchanged: does the region decision read the words?
(section 18)

Printed also: ``side_auc``, among the turn samples, how P(TURN_LEFT) / (P(TURN_LEFT) + P(TURN_RIGHT))
ranks the left turns over the right ones: the half of the turn decision the instruction's words
state (section 25); and the same per class of turn (``turn_sources.py``: at the start, at a worded
corner, near the goal, other; section 26).
"""
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from g2p.canvas import Region
from g2p.heldout import HeldOut, directive_aucs, label_regions
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import Goal2PixelVLM
from g2p.policies import VLMPolicy

sys.path.insert(0, str(Path(__file__).parent))
from turn_sources import KINDS, turn_kinds  # noqa: E402


def option(args: list[str], name: str, default):
    """``--name VALUE`` taken out of ``args`` (its value, or ``default``)."""
    if name not in args:
        return default
    i = args.index(name)
    value = args[i + 1]
    del args[i:i + 2]
    return value


def control(held: HeldOut, corpus: str, mode: str) -> None:
    """The instructions of ``held``'s samples replaced by the control ``mode``, by episode."""
    from g2p.controls import control_instructions
    from g2p.data.episodes import load_split, split_path

    root, split = Path(corpus).parent.parent, Path(corpus).name
    episodes = control_instructions(load_split(split_path(root, split)), mode)
    text = {str(e.episode_id): e.instruction.text for e in episodes.episodes}
    table = held.dataset.table
    missing = set(table.episode_id) - set(text)
    if missing:
        raise ValueError(f"{len(missing)} corpus episodes are not in {split_path(root, split)} (e.g. {sorted(missing)[0]})")
    replaced = table.episode_id.map(text)
    changed = (replaced != table.instruction).mean()
    table["instruction"] = replaced
    print(f"instructions={mode}: {changed:.3f} of the samples' instructions changed", flush=True)


def held_out_sample(argv: list[str]):
    """The command line ``RUN [CHECKPOINT ...] [--samples N] [--instructions MODE]`` read: ``(run,
    checkpoints, samples, mode, tokenizer, HeldOut, the run's config)``, the sample's instructions replaced
    where a control is asked for (this script's and ``words_probe.py``'s)."""
    torch.set_num_threads(1)
    args = list(argv)
    n = int(option(args, "--samples", 768))
    mode = option(args, "--instructions", "original")
    run, ckpts = Path(args[0]), args[1:] or ["model"]
    tok = load_tokenizer()
    held, _, cfg = HeldOut.of_run(run, tok, samples=n or 10**9, seed=1)  # not the curve's sample
    if mode != "original":
        control(held, cfg.heldout_corpus, mode)
    return run, ckpts, n, mode, tok, held, cfg


def main() -> None:
    run, ckpts, n, _, tok, held, cfg = held_out_sample(sys.argv[1:])
    labels = label_regions(held.table, held.paradigm)
    episodes = held.table["episode_id"].to_numpy()
    stop, turn = labels == Region.STOP, np.isin(labels, [Region.LEFT, Region.RIGHT])
    index = pd.read_parquet(Path(cfg.heldout_corpus) / "index.parquet", columns=["episode_id", "step", "dist_to_goal"])
    kinds = turn_kinds(held.table[["episode_id", "step"]].assign(region=labels).merge(
        index, on=["episode_id", "step"], how="left"), cfg.heldout_corpus)
    print(f"{run}: {len(labels)} val_seen samples of {len(set(episodes))} episodes, {stop.sum()} STOP, {turn.sum()} turn",
          flush=True)
    for ckpt in ckpts:
        model = Goal2PixelVLM.from_pretrained(run / ckpt).eval()
        p = held.directive_probabilities(VLMPolicy(model, tok, held.dataset.cfg, held.dataset.strategy))
        aucs = directive_aucs(p, labels, episodes)  # the curve's measures, on this larger sample
        for name in ("stop_auc", "turn_auc", "side_auc"):
            lo, hi = aucs[f"{name}_ci"]
            print(f"{ckpt} {name} {aucs[name]:.3f} [{lo:.3f}, {hi:.3f}]", flush=True)
        for k in KINDS:  # the side AUC where the turn falls (turn_sources.py): which turns read the words?
            rows = kinds == k
            side = directive_aucs(p[rows], labels[rows], episodes[rows])
            lo, hi = side["side_auc_ci"]
            print(f"{ckpt} side_auc {k} ({rows.sum()}) {side['side_auc']:.3f} [{lo:.3f}, {hi:.3f}]", flush=True)
        if not n:
            dist = pd.read_parquet(Path(cfg.heldout_corpus) / "index.parquet", columns=["episode_id", "step", "dist_to_goal"])
            first_stops(held.table[["episode_id", "step"]].assign(p=p[:, 2]).merge(dist, on=["episode_id", "step"]))


def first_stop_distance(t: pd.DataFrame, fires) -> pd.Series:
    """Per episode of ``t`` (``episode_id``, ``step``, ``dist_to_goal`` along its GT rollout), the
    distance to the goal at the first step where ``fires`` (NaN where it never does): an agent that
    walked the GT path and stopped there succeeds where it is under the success distance."""
    t = t.assign(fires=np.asarray(fires, dtype=bool)).sort_values(["episode_id", "step"])
    return t[t.fires].groupby("episode_id").dist_to_goal.first().reindex(t.episode_id.unique())


def first_stops(t: pd.DataFrame, thresholds=(0.01, 0.02, 0.03, 0.05, 0.08, 0.15, 0.3, 0.5)) -> None:
    """Per STOP threshold, the first-STOP table of ``t`` (``episode_id``, ``step``,
    ``dist_to_goal`` and the decider's P(STOP) ``p``)."""
    for thr in thresholds:
        d = first_stop_distance(t, t.p.to_numpy() > thr)
        print(f"  STOP threshold {thr}: first STOP within 3 m {(d < 3.0).mean():.3f}, never {d.isna().mean():.3f}", flush=True)


if __name__ == "__main__":
    main()
