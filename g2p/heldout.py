"""The held-out learning curve: is the model learning the decision, or the marginal answer?

Training loss alone cannot tell a model that reads the image and the instruction from one
that has learnt the answer distribution (the failure the CPU benchmark showed: loss 11.6 ->
1.1 while every answer was one constant code). So training measures, at the start and
``train.heldout_points`` times over the run, the model's greedy answers on a fixed sample of
the *val_seen* corpus (oracle rollouts of the val_seen episodes, built by the data stage;
never val_unseen, the split results are reported on) against the best constant answer:

* ``region_acc``: the decision's kind (forward pixel / turn left / turn right / stop; for the
  action paradigms the first action, forward = move forward) agrees with the label's;
* ``coord_err``: over samples whose label is a forward pixel, the distance in 000-999 units
  between the answered coordinate and the label (paradigms that answer pixels);
* ``region_balanced``: the mean over the label regions present of the share of each answered
  in its own region (a constant answer scores one over their number: it is the measure that
  moves when a model starts to turn and stop, which ``region_acc`` at a forward-heavy label
  mix hides);
* ``stop_auc``, ``turn_auc`` (the pixel paradigm): how well the model's probability of STOP's
  exact answer (of either turn's, summed) ranks the samples labelled STOP (a turn) above the
  rest, threshold-free (ROC AUC; 0.5 is chance, and the constant answer's); the scores are the
  region rule's (:func:`g2p.model.decode.answer_scores`). The benchmark decides episodes by
  these decisions: a policy's every wrong STOP ends its episode (docs/cpu_instrument.md
  section 15). ``stop_auc_ci`` / ``turn_auc_ci``: their 95 % intervals, resampling the
  sample's episodes (an episode's steps are not independent); at the cpu curve's 128 samples
  (~11 STOP, ~26 turns) they are about +-0.1 wide, so a single point's AUC says little
  (section 16);
* ``side_auc`` (the pixel paradigm), with ``side_auc_ci``: among the samples labelled a turn, how
  well ``P(TURN_LEFT) / (P(TURN_LEFT) + P(TURN_RIGHT))`` ranks the left turns above the right ones:
  the half of the turn decision that an R2R-like instruction states in words (section 25);
* ``parse_fail``: answers that do not parse (0 under constrained decoding);
* ``mean_coord_err``: the same distance for the pixel decoded inside the RGB image with each
  number the mean of its leading digit (:func:`g2p.model.decode.region_first`, no directive
  allowed; the pixel paradigm): the model's coordinate where greedy digit-by-digit decoding
  lands on a directive code, with no digit of the label given. (The teacher-forced soft coordinate that ``L_num``
  trains is no such measure: its lower digits are conditioned on the label's higher ones, and
  at a large ``λ_num`` they learn to follow them, docs/cpu_instrument.md section 14.)

The constant baseline answers the training corpus' most frequent decision, with the
per-axis median of its forward pixels: a model below it in ``coord_err`` (or above it in
``region_acc``) uses its inputs. :func:`constant_baseline` and :meth:`HeldOut.evaluate`
return plain dicts; training appends them to ``heldout.jsonl`` and the training record, and
the report draws them next to the loss (:mod:`analysis`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from g2p.canvas import DIRECTIVE_COORDS, Region
from g2p.labels import Action
from g2p.paradigms import PARADIGMS, SELECT_PIXEL, parse_output
from g2p.policies import VLMPolicy

ACTION_REGION = {Action.MOVE_FORWARD: Region.RGB, Action.TURN_LEFT: Region.LEFT, Action.TURN_RIGHT: Region.RIGHT,
                 Action.STOP: Region.STOP}


def label_regions(table: pd.DataFrame, paradigm: str) -> np.ndarray:
    """Each sample's decision kind as a ``Region`` code: the pixel label's region, or (action
    paradigms) the next oracle action's."""
    if PARADIGMS[paradigm][0] == "action":
        return np.array([ACTION_REGION[Action(int(a))] for a in table["action"]], dtype=np.int8)
    return table["region"].to_numpy().astype(np.int8)


def roc_auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """ROC AUC by ranks (ties averaged): the chance that a positive outscores a negative; NaN
    without both."""
    positive = np.asarray(positive, dtype=bool)
    n1, n0 = int(positive.sum()), int((~positive).sum())
    if not n1 or not n0:
        return float("nan")
    ranks = pd.Series(np.asarray(scores, dtype=float)).rank().to_numpy()
    return float((ranks[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def auc_interval(scores: np.ndarray, positive: np.ndarray, groups: np.ndarray, resamples: int = 500,
                 seed: int = 0) -> list[float]:
    """95 % percentile interval of :func:`roc_auc` resampling whole ``groups`` (episodes) with
    replacement; resamples lacking positives or negatives are skipped; NaNs if all are (as with
    no samples at all: a held-out sample without turns has no side AUC)."""
    scores, positive, groups = np.asarray(scores, dtype=float), np.asarray(positive, dtype=bool), np.asarray(groups)
    if positive.all() or not positive.any():
        return [float("nan")] * 2
    ids, members = np.unique(groups, return_inverse=True)
    rows = [np.flatnonzero(members == k) for k in range(len(ids))]
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(resamples):
        r = np.concatenate([rows[k] for k in rng.integers(0, len(ids), len(ids))])
        if positive[r].any() and not positive[r].all():
            boots.append(roc_auc(scores[r], positive[r]))
    return [float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))] if boots else [float("nan")] * 2


def balanced_accuracy(answered: np.ndarray, labels: np.ndarray) -> float:
    """The mean over the label values present of the share of their samples answered with them."""
    answered, labels = np.asarray(answered), np.asarray(labels)
    return float(np.mean([np.mean(answered[labels == c] == c) for c in np.unique(labels)]))


def directive_aucs(p: np.ndarray, labels: np.ndarray, episodes: np.ndarray) -> dict:
    """``stop_auc``, ``turn_auc`` and ``side_auc`` with their episode-bootstrap intervals, from the
    directive answers' probabilities ``p (N, 3)`` (TURN_LEFT, TURN_RIGHT, STOP), the samples' label
    regions and their episodes."""
    turn, out = np.isin(labels, [Region.LEFT, Region.RIGHT]), {}
    left = p[turn, 0] / np.maximum(p[turn, 0] + p[turn, 1], 1e-30)
    for name, score, positive, among in (("stop", p[:, 2], labels == Region.STOP, episodes),
                                         ("turn", p[:, 0] + p[:, 1], turn, episodes),
                                         ("side", left, labels[turn] == Region.LEFT, episodes[turn])):
        out[f"{name}_auc"] = roc_auc(score, positive)
        out[f"{name}_auc_ci"] = auc_interval(score, positive, among)
    return out


def constant_baseline(train: pd.DataFrame, heldout: pd.DataFrame, paradigm: str) -> dict:
    """The best constant answer, fitted on the training corpus' index, scored on the held-out rows."""
    regions = label_regions(train, paradigm)
    mode = int(np.bincount(regions, minlength=4).argmax())
    forward = train[train["region"] == Region.RGB]
    coord = np.median(forward[["u", "v"]].to_numpy(), axis=0) if len(forward) else np.array([500.0, 500.0])
    guess = coord if mode == Region.RGB else np.array(DIRECTIVE_COORDS[Region(mode)], dtype=float)
    held = label_regions(heldout, paradigm)
    out = {"region": Region(mode).name, "coord": [float(c) for c in coord], "region_acc": float(np.mean(held == mode)),
           "region_balanced": balanced_accuracy(np.full(len(held), mode), held)}
    if paradigm == "pixel":
        out["stop_auc"] = out["turn_auc"] = out["side_auc"] = 0.5
    if PARADIGMS[paradigm][0] == "pixel":
        fw = heldout[heldout["region"] == Region.RGB][["u", "v"]].to_numpy(dtype=float)
        out["coord_err"] = float(np.linalg.norm(fw - guess, axis=1).mean()) if len(fw) else float("nan")
    return out


@dataclass
class HeldOut:
    """A fixed sample of a held-out corpus, asked the way evaluation asks: the samples as
    :class:`g2p.policies.VLMPolicy` sees them, answered by its batched greedy ``decide``.

    ``dataset`` is a :class:`g2p.model.dataset.CorpusDataset` over those rows with the training
    run's input config and history strategy; ``table`` its rows (with the label columns)."""

    dataset: object
    table: pd.DataFrame
    batch_size: int = 16
    decode: dict = field(default_factory=dict)  # VLMPolicy's decision rule (decode, thresholds); greedy if empty
    _policies: dict = field(default_factory=dict, repr=False)  # (model, rule) -> VLMPolicy, its grammars kept

    @classmethod
    def sample(cls, corpus: str | Path, n: int, seed: int, make_dataset) -> "HeldOut":
        """``n`` rows of ``corpus`` drawn with ``seed`` (whole corpus if smaller), in index order."""
        index = Path(corpus) / "index.parquet"
        if not index.exists():
            raise FileNotFoundError(f"{index} is missing: the held-out corpus is not built; the data stage builds it "
                                    f"(python -m g2p.data), or set train.heldout_samples=0 to train without a curve")
        table = pd.read_parquet(index, columns=["episode_id", "step", "region", "u", "v", "action"])
        rows = np.sort(np.random.default_rng(seed).permutation(len(table))[:n])
        return cls(make_dataset(rows), table.iloc[rows].reset_index(drop=True))

    @classmethod
    def of_training(cls, cfg, tok, icfg, strategy) -> tuple["HeldOut", dict]:
        """The sample a training config (:class:`g2p.config.TrainConfig`) draws, and its
        :func:`constant_baseline` from the training corpus."""
        from g2p.model.dataset import CorpusDataset

        held = cls.sample(cfg.heldout_corpus, cfg.train.heldout_samples, cfg.train.seed,
                          lambda rows: CorpusDataset(cfg.heldout_corpus, tok, icfg, strategy, rows,
                                                     words_from=cfg.loss.words_from))
        base = constant_baseline(pd.read_parquet(Path(cfg.corpus) / "index.parquet",
                                                 columns=["region", "u", "v", "action"]), held.table, cfg.paradigm.name)
        return held, base

    @classmethod
    def of_run(cls, run: str | Path, tok, samples: int | None = None, seed: int | None = None,
               corpus: str | None = None) -> tuple["HeldOut", dict, object]:
        """A finished or running training folder's sample and baseline, and its config (from its
        ``train.json``): what research scripts score checkpoints on. ``samples`` rows drawn with
        ``seed`` from ``corpus`` instead of the curve's (each defaults to the run's own)."""
        import json
        from dataclasses import replace

        from omegaconf import OmegaConf

        from g2p.config import TrainConfig, model_inputs

        saved = json.loads((Path(run) / "train.json").read_text())["config"]
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved))
        sample = replace(cfg, heldout_corpus=corpus or cfg.heldout_corpus,
                         train=replace(cfg.train, heldout_samples=cfg.train.heldout_samples if samples is None else samples,
                                       seed=cfg.train.seed if seed is None else seed))
        return (*cls.of_training(sample, tok, model_inputs(sample), sample.history.build(sample.max_images)), cfg)

    @property
    def paradigm(self) -> str:
        return self.dataset.cfg.paradigm

    @torch.no_grad()
    def evaluate(self, model, tok) -> dict:
        was_training = model.training
        model.eval()
        policy = self._policy(model, tok, **self.decode)
        regions, coords, fails = [], [], 0
        for start in range(0, len(self.table), self.batch_size):
            idx = range(start, min(start + self.batch_size, len(self.table)))
            texts = policy.decide([self.dataset.prompt(i) for i in idx], 1)
            second = [i for i, t in zip(idx, texts) if t.strip() == SELECT_PIXEL]
            pixel = dict(zip(second, policy.decide([self.dataset.prompt(i, (SELECT_PIXEL,)) for i in second], 2))) \
                if second else {}
            for i, text in zip(idx, texts):
                d = parse_output(self.paradigm, pixel[i], 2) if i in pixel else parse_output(self.paradigm, text)
                fails += not d.ok
                region, coord = self._decision(d)
                regions.append(region)
                coords.append(coord)
        if was_training:
            model.train()
        labels = label_regions(self.table, self.paradigm)
        out = {"samples": len(self.table), "region_acc": float(np.mean(np.array(regions) == labels)),
               "region_balanced": balanced_accuracy(np.array(regions), labels),
               "parse_fail": fails / max(len(self.table), 1)}
        if PARADIGMS[self.paradigm][0] == "pixel":
            fw = (self.table["region"] == Region.RGB).to_numpy()
            pred = np.array(coords, dtype=float)[fw]
            gt = self.table.loc[fw, ["u", "v"]].to_numpy(dtype=float)
            ok = ~np.isnan(pred[:, 0])
            out["coord_err"] = float(np.linalg.norm(pred[ok] - gt[ok], axis=1).mean()) if ok.any() else float("nan")
            if self.paradigm == "pixel":  # the rule's directives are the pixel paradigm's codes
                out["mean_coord_err"] = self._mean_coord_err(model, tok, fw)
                out.update(self._directive_aucs(policy, labels))
        out["answered"] = {r.name: int(np.sum(np.array(regions) == r)) for r in Region}
        return out

    def _mean_coord_err(self, model, tok, forward: np.ndarray) -> float:
        """Mean distance of the leading-digit-mean pixel inside the image to the label over the
        samples whose label is a forward pixel (NaN when there are none)."""
        if not forward.any():
            return float("nan")
        # no answer reaches probability 1: always a pixel
        return self.pixel_error(self._policy(model, tok, decode="region", stop_threshold=1.0, turn_threshold=1.0,
                                             digits="mean"), forward)

    def pixel_error(self, policy: VLMPolicy, forward: np.ndarray) -> float:
        """Mean distance of ``policy``'s pixel to the label over the samples ``forward`` selects."""
        rows = np.flatnonzero(forward)
        texts = [t for start in range(0, len(rows), self.batch_size)
                 for t in policy.decide([self.dataset.prompt(int(i)) for i in rows[start:start + self.batch_size]], 1)]
        pred = np.array([parse_output("pixel", t).coord for t in texts], dtype=float)
        return float(np.linalg.norm(pred - self.table.loc[forward, ["u", "v"]].to_numpy(dtype=float), axis=1).mean())

    def directive_probabilities(self, policy: VLMPolicy) -> np.ndarray:
        """``(samples, 3)``: P(TURN_LEFT), P(TURN_RIGHT), P(STOP) as whole answers to each sample,
        as ``policy``'s region rule scores them (:meth:`g2p.policies.VLMPolicy.directive_logprobs`)."""
        n = len(self.table)
        with torch.no_grad():
            return np.exp(np.concatenate([policy.directive_logprobs([self.dataset.prompt(i) for i in
                                                                     range(s, min(s + self.batch_size, n))])
                                          for s in range(0, n, self.batch_size)]))

    def _directive_aucs(self, policy: VLMPolicy, labels: np.ndarray) -> dict:
        """``stop_auc``, ``turn_auc`` and ``side_auc`` from the directive answers' probabilities, with
        intervals."""
        return directive_aucs(self.directive_probabilities(policy), labels, self.table["episode_id"].to_numpy())

    def _policy(self, model, tok, **rule) -> VLMPolicy:
        """The policy answering with ``rule`` for ``model``, built once per model and rule, its
        cached states dropped: the model has been trained since the last point."""
        key = tuple(sorted(rule.items()))
        if key not in self._policies or self._policies[key].model is not model:
            self._policies[key] = VLMPolicy(model, tok, self.dataset.cfg, self.dataset.strategy, **rule)
        self._policies[key].weights_changed()
        return self._policies[key]

    def _decision(self, d) -> tuple[int, tuple[float, float]]:
        """A parsed answer as (region code, coordinate; NaN where it names none)."""
        if d.coord is not None:
            return int(self.dataset.cfg.canvas.region_of(d.coord)), (float(d.coord[0]), float(d.coord[1]))
        if d.actions:
            region = ACTION_REGION[d.actions[0]]
            return int(region), tuple(float(c) for c in DIRECTIVE_COORDS.get(region, (np.nan, np.nan)))
        return -1, (np.nan, np.nan)
