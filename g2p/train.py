"""Fine-tune the Goal2Pixel VLM on a corpus (Sec. 4.1, App. B). Hydra entry point::

    python -m g2p.train                                   # tiny model, smoke R2R-like corpus
    python -m g2p.train model=internvl3_2b dataset=... scale=paper train.batch_size=1 train.grad_accum=4
    python -m g2p.train loss=no_angular embedding=no_directive history=uniform paradigm=one_action

Built on transformers' ``Trainer``: AdamW (torch's fused kernel: one pass per tensor, 1.2x the steps/s of
the default loop for ``tiny`` on a CPU, where freed memory is also kept for reuse: :func:`keep_freed_memory`),
cosine schedule with 3% linear warm-up, gradient accumulation, bf16 and DeepSpeed ZeRO-3 when the preset
asks and a GPU is there, checkpoints every ``train.save_steps`` with optimizer, scheduler and RNG state.
One optimisation step is :meth:`Goal2PixelTrainer.compute_loss`: answer-position logits (over the
whole vocabulary, or with ``loss.vocab=answer`` over the paradigm's answer tokens) -> :func:`goal2pixel_loss`.

Resuming: rerunning the same command continues from the newest *complete* checkpoint in the
run folder (one whose ``trainer_state.json``, written last, exists), to the same weights an
uninterrupted run reaches; a finished run (``train_record.json`` with the same config hash)
is not redone. The record holds wall-clock, device-hours (the paper's "Train T"), samples,
images and image tokens seen, the loss parts, the config and the final checkpoint path.
Logs go to wandb, offline by default (``wandb sync`` later), and the console progress bar.
"""
from __future__ import annotations

import ctypes
import json
import logging
import os
import re
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from omegaconf import OmegaConf
from transformers import Trainer, TrainerCallback, TrainingArguments
from transformers.trainer_callback import ExportableState

from g2p.config import TrainConfig, model_inputs, register_configs, stage_key
from g2p.heldout import HeldOut
from g2p.model.dataset import CorpusDataset
from g2p.model.decode import answer_columns, answer_vocabulary
from g2p.model.inputs import collate
from g2p.model.losses import goal2pixel_loss, heading_targets, progress_targets
from g2p.model.tokenizer import digit_token_ids, load_tokenizer
from g2p.model.vlm import load_model
from g2p.store import atomic_write, claim_folder

log = logging.getLogger(__name__)
RECORD = "train_record.json"
HELDOUT = "heldout.jsonl"
FINAL = "model"
# the objective's logged parts (goal2pixel_loss); prog, head, words: with loss.progress_weight,
# loss.heading_weight, loss.words_weight
PARTS = ("ce", "num", "ang", "prog", "head", "words")
_CKPT = re.compile(r"^checkpoint-(\d+)$")


class Tally(TrainerCallback, ExportableState):
    """Running totals that survive a resume (saved inside ``trainer_state.json``)."""

    def __init__(self) -> None:
        self.wall_s, self.samples, self.images, self.image_tokens = 0.0, 0, 0, 0
        self._since = time.time()

    def elapsed(self) -> float:
        return self.wall_s + time.time() - self._since

    def state(self) -> dict:
        return {"args": {}, "attributes": {"wall_s": self.elapsed(), "samples": self.samples, "images": self.images,
                                           "image_tokens": self.image_tokens}}


class NoFinalCheckpoint(TrainerCallback):
    """The Trainer saves a resumable checkpoint (weights, optimizer, scheduler) after the last
    step even off the ``save_steps`` grid; a finished run is never resumed (its record is there),
    and :func:`train` saves the weights to ``model/`` anyway, so that save only writes the
    weights twice and three times their size in optimizer state (240 MB for ``tiny``, ~100 GB
    for the 8B preset)."""

    def on_step_end(self, args, state, control, **kwargs):
        if state.global_step >= state.max_steps and not (state.save_steps > 0 and state.global_step % state.save_steps == 0):
            control.should_save = False
        return control


class Goal2PixelTrainer(Trainer):
    def __init__(self, *args, loss_cfg, digit_ids: list[int], tokens_per_image: int, vocab: list[int] | None = None,
                 **kwargs) -> None:
        """``vocab``: the answer tokens the cross-entropy runs over (``loss.vocab=answer``), None: all."""
        super().__init__(*args, **kwargs)
        self.loss_cfg, self.tokens_per_image = loss_cfg, tokens_per_image
        self.vocab = None if vocab is None else torch.tensor(vocab, device=self.args.device)
        self.digit_ids = answer_columns(vocab, digit_ids)  # the digits' columns of the logits
        self._window = self._new_window()

    @property
    def tally(self) -> Tally:  # the Trainer swaps in a restored instance on resume
        return next(c for c in self.callback_handler.callbacks if isinstance(c, Tally))

    def compute_loss(self, model, inputs, return_outputs=False, num_items_in_batch=None):
        progress = heading = words = None
        c = self.loss_cfg
        if c.progress_weight > 0 or c.heading_weight > 0 or c.words_weight > 0:  # readouts of the answer state
            # (research options)
            logits, targets, rows, states = model.answer_logits(inputs, with_states=True, vocab=self.vocab)
            p = inputs["progress"]
            if c.progress_weight > 0:
                progress = model.progress(states), progress_targets(p[:, 0], p[:, 1])
            if c.heading_weight > 0:
                heading = model.heading(states), heading_targets(p[:, 2])
            if c.words_weight > 0:
                words = model.words(states), inputs["words"]
        else:
            logits, targets, rows = model.answer_logits(inputs, vocab=self.vocab)
        parts = goal2pixel_loss(logits, targets, rows, self.digit_ids, c.at(self.state.global_step), progress, heading,
                                words)
        n, images = len(inputs["input_ids"]), len(inputs["pixel_values"])
        t, w = self.tally, self._window
        t.samples, t.images, t.image_tokens = t.samples + n, t.images + images, t.image_tokens + images * self.tokens_per_image
        for k in PARTS:
            w[k] += float(parts[k])
        w["batches"], w["samples"], w["images"] = w["batches"] + 1, w["samples"] + n, w["images"] + images
        return (parts["loss"], parts) if return_outputs else parts["loss"]

    def log(self, logs: dict[str, float], start_time: float | None = None) -> None:
        w = self._window
        if "loss" in logs and w["batches"]:
            off = {"prog": not self.loss_cfg.progress_weight, "head": not self.loss_cfg.heading_weight,
                   "words": not self.loss_cfg.words_weight}
            logs.update({f"loss_{k}": w[k] / w["batches"] for k in PARTS if not off.get(k)})
            logs["samples_per_s"] = w["samples"] / max(time.time() - w["t0"], 1e-9)
            logs["images_per_sample"] = w["images"] / w["samples"]
            if self.loss_cfg.num_weight_start is not None:  # the lambda_num warm-up in force
                logs["num_weight"] = self.loss_cfg.at(self.state.global_step).num_weight
            self._window = self._new_window()
        super().log(logs, start_time)

    def _load_from_checkpoint(self, resume_from_checkpoint: str, model=None) -> None:
        """transformers 5 saves InternVL weights under the original checkpoints' key names, but
        its Trainer reloads the file raw with ``strict=False``, silently skipping the whole
        language model (found by the exact-resume test). Load through ``from_pretrained``,
        which maps the names, and strictly."""
        if self.is_deepspeed_enabled or self.is_fsdp_enabled:
            return super()._load_from_checkpoint(resume_from_checkpoint, model)
        target = model if model is not None else self.model
        saved = type(target).from_pretrained(resume_from_checkpoint, dtype=target.dtype)
        target.load_state_dict(saved.state_dict(), strict=True)

    @staticmethod
    def _new_window() -> dict:
        return {**dict.fromkeys(PARTS, 0.0), "batches": 0, "samples": 0, "images": 0, "t0": time.time()}


class HeldOutCurve(TrainerCallback):
    """The held-out curve (:mod:`g2p.heldout`): a point before the first step and ``points``
    more spread over the run (the last at the last step), appended to ``heldout.jsonl`` (a
    resumed run keeps its earlier points)."""

    def __init__(self, heldout: HeldOut, tok, points: int, path: Path) -> None:
        self.heldout, self.tok, self.points, self.path = heldout, tok, max(points, 1), path

    def on_train_begin(self, args, state, control, model=None, **kwargs):
        if not self.path.exists():
            self._point(state.global_step, model)

    def on_step_end(self, args, state, control, model=None, **kwargs):
        every = max(1, -(-state.max_steps // self.points))
        if state.global_step % every == 0 or state.global_step == state.max_steps:
            self._point(state.global_step, model)

    def _point(self, step: int, model) -> None:
        t0 = time.perf_counter()
        point = {"step": step, **self.heldout.evaluate(model, self.tok), "eval_s": time.perf_counter() - t0}
        def show(key: str, digits: int) -> str:  # a measure is None where the sample has no case of it
            v = point.get(key)
            return "n/a" if v is None else f"{v:.{digits}f}"
        ci = {k: " [{:.2f}, {:.2f}]".format(*point[f"{k}_auc_ci"]) if f"{k}_auc_ci" in point else ""
              for k in ("stop", "turn", "side")}
        log.info("held-out at step %d: region_acc %.3f region_balanced %.3f coord_err %s mean_coord_err %s "
                 "stop_auc %s%s turn_auc %s%s side_auc %s%s", step, point["region_acc"], point["region_balanced"],
                 show("coord_err", 1), show("mean_coord_err", 1), show("stop_auc", 3), ci["stop"], show("turn_auc", 3),
                 ci["turn"], show("side_auc", 3), ci["side"])
        with self.path.open("a") as f:
            f.write(json.dumps(point) + "\n")


def read_curve(out: str | Path) -> list[dict]:
    """The held-out points of a training run, one per step (the latest where a resume repeated one)."""
    path = Path(out) / HELDOUT
    points = {p["step"]: p for p in map(json.loads, path.read_text().splitlines())} if path.exists() else {}
    return [points[k] for k in sorted(points)]


def last_checkpoint(out: Path) -> Path | None:
    """Newest complete checkpoint; incomplete ones (killed mid-save) are removed, and said so."""
    found = sorted((int(m.group(1)), p) for p in out.glob("checkpoint-*") if (m := _CKPT.match(p.name)) and p.is_dir())
    for _, p in reversed(found):
        if (p / "trainer_state.json").exists():
            return p
        log.warning("removing incomplete checkpoint %s (no trainer_state.json: the run was killed while saving)", p)
        shutil.rmtree(p)
    return None


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed memory for the next allocation instead of handing it back to
    the kernel; False where the C library is not glibc (nothing changes).

    Every CPU step allocates and frees tensors of the tied 151k-row table's size (its 77 MB weight
    gradient, the 21 MB logits and their gradient): above glibc's mmap threshold (at most 32 MB), each
    is a fresh mapping, and the kernel zero-fills its pages at first touch, ~44k page faults a step
    (174 MB) for ``tiny`` at batch 4. Served from the heap and not trimmed, the same memory is reused:
    ~0 faults and the same bits; 1.03x the steps/s of two trainings side by side, ~1.01x alone
    (``make bench``: ``malloc_reuse_speedup``). Process-wide, for a process whose peak stays its working
    set (a training): freed memory is not returned."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # glibc only: mallopt's parameters below are its numbers
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_max = -1, -4  # <malloc.h>
    return bool(libc.mallopt(m_mmap_max, 0)) and bool(libc.mallopt(m_trim_threshold, 2**31 - 1))


def train(cfg: TrainConfig) -> dict:
    """Train one configuration to ``cfg.out``; return its record (also ``cfg.out/train_record.json``)."""
    if cfg.dagger.rounds:
        raise ValueError(f"dagger={cfg.dagger.name} (rounds={cfg.dagger.rounds}) is a chain of rollouts, corpora and "
                         f"trainings that a sweep runs as stages: python -m experiments with a row that takes "
                         f"dagger={cfg.dagger.name}. python -m g2p.train trains one model (a round by hand: "
                         f"model.path=PREVIOUS/model corpus=ONPOLICY_CORPUS)")
    out = Path(cfg.out)
    key = stage_key(cfg)
    record_file = out / RECORD
    if record_file.exists() and (done := json.loads(record_file.read_text())).get("config_hash") == key:
        log.info("already trained: %s", record_file)
        if not (out / "provenance.json").exists():
            write_provenance(cfg, done)
        return done
    s = cfg.train
    if not 0 <= s.warmup_ratio < 1:  # transformers reads warmup_steps < 1 as a ratio, >= 1 as a step count
        raise ValueError(f"train.warmup_ratio={s.warmup_ratio} must be a fraction of the steps in [0, 1)")
    if cfg.loss.vocab == "answer" and cfg.model.deepspeed and torch.cuda.is_available():
        raise ValueError(f"loss.vocab=answer reads the head's rows outside its forward pass, where DeepSpeed ZeRO-3 "
                         f"({cfg.model.deepspeed}) holds them partitioned: train model={cfg.model.name} with "
                         f"loss.vocab=full, or with model.deepspeed=null")
    tok = load_tokenizer()
    icfg = model_inputs(cfg)
    strategy = cfg.history.build(cfg.max_images)
    data = CorpusDataset(cfg.corpus, tok, icfg, strategy, words_from=cfg.loss.words_from)
    model = load_model(cfg.model, s.seed)
    gpu = torch.cuda.is_available()
    if not gpu:
        keep_freed_memory()
    model.configure(cfg.model.freeze_vision, cfg.embedding.directive, cfg.embedding.trajectory,
                    cfg.model.freeze_embeddings, sparse_lookup_grad=not gpu)
    out.mkdir(parents=True, exist_ok=True)
    claim_folder(out, "train.json", key, cfg)
    resume = last_checkpoint(out) if s.resume else None
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")  # DataLoader workers fork after tokenising
    if s.wandb != "disabled":
        os.environ.update(WANDB_SILENT="true")
    args = TrainingArguments(
        output_dir=str(out), run_name=out.name, per_device_train_batch_size=s.batch_size,
        gradient_accumulation_steps=s.grad_accum, learning_rate=cfg.model.lr, lr_scheduler_type="cosine",
        warmup_steps=s.warmup_ratio,  # a float in [0, 1): the ratio of the total steps (transformers 5)
        weight_decay=s.weight_decay, optim="adamw_torch_fused", num_train_epochs=s.epochs,
        max_steps=s.max_steps, logging_steps=s.logging_steps, save_steps=s.save_steps, save_total_limit=s.save_total_limit,
        seed=s.seed, data_seed=s.seed, dataloader_num_workers=s.workers, dataloader_pin_memory=gpu,
        bf16=gpu and cfg.model.dtype == "bfloat16", deepspeed=cfg.model.deepspeed if gpu else None,
        report_to=["wandb"] if s.wandb != "disabled" else "none", remove_unused_columns=False,
        restore_callback_states_from_checkpoint=True, disable_tqdm=not s.progress,
    )
    callbacks, baseline = [Tally(), NoFinalCheckpoint()], None
    if s.heldout_samples > 0:
        heldout, baseline = HeldOut.of_training(cfg, tok, icfg, strategy)
        callbacks.append(HeldOutCurve(heldout, tok, s.heldout_points, out / HELDOUT))
    trainer = Goal2PixelTrainer(
        model=model, args=args, train_dataset=data, callbacks=callbacks,
        data_collator=lambda samples: collate(samples, tok.pad_token_id), loss_cfg=cfg.loss,
        digit_ids=digit_token_ids(tok), tokens_per_image=icfg.tokens_per_image,
        vocab=answer_vocabulary(tok, cfg.paradigm.name) if cfg.loss.vocab == "answer" else None,
    )
    if resume is not None:
        log.info("resuming from %s", resume)
    with _wandb_run(s, out):
        result = trainer.train(resume_from_checkpoint=str(resume) if resume is not None else None)
    trainer.save_model(str(out / FINAL))
    tok.save_pretrained(out / FINAL)
    t = trainer.tally
    devices = max(args.world_size, 1)
    history = [h for h in trainer.state.log_history if "loss_ce" in h]
    record = {
        "stage": "train", "status": "complete", "config_hash": key, "config": asdict(cfg),
        "checkpoint": str(out / FINAL), "corpus": _corpus_identity(Path(cfg.corpus)), "resumed_from": str(resume) if resume else None,
        "steps": trainer.state.global_step, "train_loss": result.training_loss,
        "last_log": history[-1] if history else None,
        "wall_s": t.elapsed(), "device": torch.cuda.get_device_name(0) if gpu else "cpu", "devices": devices,
        "device_hours": t.elapsed() * devices / 3600, "samples_seen": t.samples, "images_seen": t.images,
        "image_tokens_seen": t.image_tokens, "images_per_sample": t.images / max(t.samples, 1),
        "loss_curve": [{k: h[k] for k in ("step", "loss", *(f"loss_{p}" for p in PARTS)) if k in h} for h in history],
        "heldout": read_curve(out), "heldout_baseline": baseline,
    }
    atomic_write(record_file, lambda p: p.write_text(json.dumps(record, indent=1, default=str)))
    write_provenance(cfg, record)
    return record


@contextmanager
def _wandb_run(s, out: Path) -> Iterator[None]:
    """This training's own wandb run, in ``out/wandb``, closed when the training ends or fails.
    transformers' callback logs into whatever run is active and opens one (reading wandb's
    process-wide settings) only when none is: left to it, every later training of a process (a
    sweep's warm worker) would log into the first one's run and folder."""
    if s.wandb == "disabled":
        yield
        return
    import wandb

    run = wandb.init(dir=str(out), project=s.wandb_project, mode=s.wandb, name=out.name)
    try:
        yield
    except BaseException:
        run.finish(exit_code=1)
        raise
    run.finish()


def write_provenance(cfg: TrainConfig, record: dict) -> dict:
    """``provenance.json`` of a finished training run: environment, config, corpus, seed, the
    final checkpoint's hash (:mod:`g2p.provenance`)."""
    from g2p import provenance

    return provenance.write(cfg.out, "train", cfg, corpus=record["corpus"], seed=cfg.train.seed,
                            checkpoint=provenance.checkpoint_identity(record["checkpoint"]))


def _corpus_identity(corpus: Path) -> dict:
    manifest = json.loads((corpus / "corpus.json").read_text()) if (corpus / "corpus.json").exists() else {}
    return {"path": str(corpus), "fingerprint": manifest.get("fingerprint"), "episodes_sha256": manifest.get("episodes_sha256")}


register_configs()


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg) -> None:
    record = train(OmegaConf.to_object(cfg))
    print(f"trained {record['steps']} steps in {record['wall_s']:.1f} s ({record['device_hours']:.4f} device-hours); "
          f"checkpoint {record['checkpoint']}")


if __name__ == "__main__":
    main()
