"""Training throughput of the tiny model (one core, one thread), every sample 1 current + 8 history images.

  loader_samples_per_s    samples assembled by CorpusDataset in one process (frames decoded, canvas,
                          overlay, squaring + resize, tokenised prompt and flags)
  train_steps_per_s       optimisation steps of the tiny model (batch 4): forward, loss, backward, AdamW
  loader_to_step_ratio    loader_samples_per_s / (train_steps_per_s * batch): how many times faster one
                          loader process feeds samples than the model consumes them (goal >= 5)
  train_samples_per_s     the same steps as training samples per second (the rate g2p/estimate.py plans with)
  frozen_embeddings_speedup  steps/s with the tied token embeddings frozen over trained, same run (the
                          151k x 128 table is half of every step: its dense gradient and AdamW)
  fused_adamw_speedup     steps/s with training's fused AdamW (one pass over each tensor) over torch's
                          default single-tensor loop, same run
  answer_vocab_speedup    steps/s with loss.vocab=answer (L_CE's softmax over the pixel paradigm's 13 answer
                          tokens: the tied head multiplies 13 rows, not 151k) over the paper's full
                          vocabulary, same run (docs/cpu_instrument.md section 35)
  malloc_reuse_speedup    steps/s of two trainings side by side (a sweep's two stages on two cores) with freed
                          memory kept for reuse (g2p.train.keep_freed_memory: no fresh pages for the 151k-row
                          table's gradient at every step) over glibc's default, same run (one training
                          alone: ~1.01x)

The model is the ``tiny`` preset as ``conf/model/tiny.yaml`` sets it, configured as a CPU training
configures it (the lookup's gradient sparse, fused AdamW, freed memory kept); each step rate is
measured in a process of its own, since keeping freed memory is a setting of the whole process.
"""
from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from g2p.data.corpus import build_corpus
from g2p.data.episodes import split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
from g2p.history import build_history
from g2p.model.dataset import CorpusDataset
from g2p.model.decode import answer_columns, answer_vocabulary
from g2p.model.inputs import collate
from g2p.model.losses import LossConfig, goal2pixel_loss
from g2p.model.tokenizer import digit_token_ids, load_tokenizer
from g2p.model.vlm import ModelConfig, load_model
from g2p.train import keep_freed_memory

BATCH = 4
CONF = Path(__file__).resolve().parent.parent / "conf" / "model"


def run() -> dict[str, tuple[float, str]]:
    torch.set_num_threads(1)
    tok, mc = load_tokenizer(), preset()
    spec = DatasetSpec(train_scenes=2, episodes_per_scene=3, val_seen_episodes=1, unseen_scenes=1,
                       unseen_episodes_per_scene=1)
    with tempfile.TemporaryDirectory() as tmp:
        root = build_dataset(spec, Path(tmp) / "data", progress=False)
        corpus = build_corpus(split_path(root, "train"), scenes_dir(root), Path(tmp) / "corpus", progress=False)
        fixed_1 = build_history("fixed_interval", interval=1, max_images=8)
        full = CorpusDataset(corpus.root, tok, mc.input_config(), fixed_1)
        rows = np.flatnonzero(full.table.step.to_numpy() >= 8)  # fixed_1 has 8 history images from step 8
        data = CorpusDataset(corpus.root, tok, mc.input_config(), fixed_1, rows=rows)
        t0 = time.perf_counter()
        samples = [data[i] for i in range(len(data))]
        loader = len(samples) / (time.perf_counter() - t0)
    assert all(s.n_images == 9 for s in samples)
    digits, batches = digit_token_ids(tok), [collate(samples[i:i + BATCH], tok.pad_token_id) for i in range(0, 48, BATCH)]
    with get_context("spawn").Pool(1, maxtasksperchild=1) as pool:  # each rate in a fresh process
        steps, other, unfused, answer = (pool.apply(steps_per_s, a) for a in (
            (mc, batches, digits), (replace(mc, freeze_embeddings=not mc.freeze_embeddings), batches, digits),
            (mc, batches, digits, False), (mc, batches, digits, True, True, answer_vocabulary(tok, "pixel"))))
    with get_context("spawn").Pool(2, maxtasksperchild=1) as pool:  # two at once, fresh processes each time
        kept, fresh_pages = (np.mean(pool.starmap(steps_per_s, [(mc, batches, digits, True, keep)] * 2))
                             for keep in (True, False))
    frozen, trained = (steps, other) if mc.freeze_embeddings else (other, steps)
    return {
        "loader_samples_per_s": (loader, "samples/s"),
        "train_steps_per_s": (steps, "steps/s"),
        "train_samples_per_s": (steps * BATCH, "samples/s"),
        "loader_to_step_ratio": (loader / (steps * BATCH), "x"),
        "frozen_embeddings_speedup": (frozen / trained, "x"),
        "fused_adamw_speedup": (steps / unfused, "x"),
        "answer_vocab_speedup": (answer / steps, "x"),
        "malloc_reuse_speedup": (kept / fresh_pages, "x"),
    }


def preset(name: str = "tiny") -> ModelConfig:
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(ModelConfig), OmegaConf.load(CONF / f"{name}.yaml")))


def steps_per_s(mc: ModelConfig, batches: list, digits: list[int], fused: bool = True, keep_freed: bool = True,
                vocab: list[int] | None = None) -> float:
    """Optimisation steps per second of ``mc`` as a CPU training configures it (after one warm-up
    step), one thread; ``fused``: training's optimizer (g2p/train.py ``optim="adamw_torch_fused"``);
    ``keep_freed``: :func:`g2p.train.keep_freed_memory` first (process-wide: call in a fresh process);
    ``vocab``: ``loss.vocab=answer``'s tokens (None: the full vocabulary)."""
    torch.set_num_threads(1)
    if keep_freed:
        keep_freed_memory()
    model = load_model(mc)
    model.configure(mc.freeze_vision, directive=True, trajectory=True, freeze_embeddings=mc.freeze_embeddings,
                    sparse_lookup_grad=True)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=mc.lr, fused=fused)

    columns, index = answer_columns(vocab, digits), None if vocab is None else torch.tensor(vocab)

    def step(b):
        logits, targets, rows_ = model.answer_logits(b, vocab=index)
        loss = goal2pixel_loss(logits, targets, rows_, columns, LossConfig())["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    step(batches[0])  # warm-up
    t0 = time.perf_counter()
    for b in batches[1:]:
        step(b)
    return (len(batches) - 1) / (time.perf_counter() - t0)
