"""The cluster presets line up without downloading anything: InternVL3-2B's and -8B's published
architectures (widths, 448 px, 256 tokens per image, pixel shuffle, projector) with their layers
cut to one and random weights go through the training entry point's own path (corpus dataset,
collate, Goal2Pixel loss, transformers' Trainer) for one step on 1 + 8-image samples (2B; the
8B one through the loss only), and through one constrained decode (2B: after a 9-image prompt
at 3,584 wide, a prefill alone is ~20 s on a CPU core, and the decode's code path is the same)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from transformers.initialization import no_init_weights

from g2p.config import register_configs
from g2p.model.dataset import CorpusDataset
from g2p.model.decode import OutputGrammar, greedy
from g2p.model.inputs import collate
from g2p.model.losses import goal2pixel_loss
from g2p.model.tokenizer import IMAGE_TOKEN_ID, VOCAB_SIZE, digit_token_ids, load_tokenizer
from g2p.model.vlm import Goal2PixelVLM, check_architecture, load_model, published_config
from g2p.paradigms import parse_output
from g2p.train import train

ROOT = Path(__file__).resolve().parent.parent


def _random_model(preset: str) -> Goal2PixelVLM:
    """``preset``'s architecture with one layer per tower and small random weights: one drawn
    buffer, rotated per parameter (drawing 1.4 G numbers one by one takes longer than the step)."""
    cfg = published_config(preset, text_layers=1, vision_layers=1, tie_word_embeddings=preset.endswith("2b"))
    with no_init_weights():
        model = Goal2PixelVLM(cfg)
    g = torch.Generator().manual_seed(0)
    buf = (torch.rand(1_000_003, generator=g) - 0.5) * 0.04
    with torch.no_grad():
        for i, (name, p) in enumerate(model.named_parameters()):
            if "norm" in name or name.endswith(("lambda_1", "lambda_2")):
                p.fill_(1.0)
            elif "semantic" in name or name.endswith("bias"):
                p.zero_()
            else:
                flat, off = p.view(-1), (7919 * i) % len(buf)
                rolled = torch.cat([buf[off:], buf[:off]])
                for start in range(0, flat.numel(), len(buf)):
                    n = min(len(buf), flat.numel() - start)
                    flat[start:start + n] = rolled[:n]
    return model


def _full_history_corpus(corpus: Path, out: Path) -> Path:
    """The corpus restricted to samples with 8 history images (fixed_1 after step 8): every
    training sample is then a 1 + 8-image sample."""
    out.mkdir()
    index = pd.read_parquet(corpus / "index.parquet")
    index[index["step"] >= 8].reset_index(drop=True).to_parquet(out / "index.parquet")
    (out / "episodes").symlink_to(corpus / "episodes")
    (out / "corpus.json").symlink_to(corpus / "corpus.json")
    return out


def _preset(preset: str, *overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("train", overrides=[f"model={preset}", "history=fixed_1", *overrides]))


def _nine_image_sample(cfg, tok):
    icfg = cfg.model.input_config(paradigm="pixel", overlay=cfg.history.overlay)  # fixed_1 draws the dots
    assert icfg.tokens_per_image == 256  # (448 / 14 / 2)^2: pixel shuffle 0.5
    data = CorpusDataset(cfg.corpus, tok, icfg, cfg.history.build(cfg.max_images))
    sample = data[0]
    assert sample.pixel_values.shape == (9, 3, 448, 448)  # the current canvas + 8 history images
    flags = sample.image_flags.reshape(-1, 2)
    assert int((sample.input_ids == IMAGE_TOKEN_ID).sum()) == 256 * 9 == len(flags)
    assert flags[:256, 0].any() and not flags[256:, 0].any()  # directive flags: the current canvas only
    return data


def _decode(model, data, tok) -> str:
    batch = collate([data.prompt(0)], tok.pad_token_id, left_pad=True)
    with torch.no_grad():
        out = greedy(model, batch, tok, OutputGrammar(tok, "pixel"), max_new_tokens=8, scores=False)
    assert parse_output("pixel", out.texts[0]).failure is None  # the constrained answer always parses
    return out.texts[0]


@pytest.mark.slow
def test_internvl3_2b_trains_one_step_through_the_entry_point(corpus, tmp_path):
    _random_model("internvl3_2b").to(torch.bfloat16).save_pretrained(tmp_path / "ckpt")  # a bf16 -hf checkpoint
    # CPU: compute in float32 (bf16 matmuls are ~5x slower here); on a GPU the preset trains in bf16
    cfg = _preset("internvl3_2b", f"model.path={tmp_path / 'ckpt'}", "model.deepspeed=null", "model.dtype=float32",
                  f"corpus={_full_history_corpus(corpus.root, tmp_path / 'corpus')}", f"out={tmp_path / 'run'}",
                  "train.max_steps=1", "train.batch_size=1", "train.workers=0", "train.wandb=disabled",
                  "train.progress=false", "train.save_steps=1000", "train.heldout_samples=0")
    assert cfg.model.image_size == 448 and cfg.max_images == 8
    tok = load_tokenizer()
    data = _nine_image_sample(cfg, tok)
    record = train(cfg)  # the entry point's own path: load, configure, dataset, collate, loss, Trainer
    assert record["steps"] == 1 and np.isfinite(record["train_loss"]) and record["images_per_sample"] == 9
    assert record["image_tokens_seen"] == 9 * 256
    model = load_model(replace(cfg.model, path=record["checkpoint"])).eval()
    assert model.dtype == torch.float32 and model.model.multi_modal_projector.linear_2.out_features == 1536
    _decode(model, data, tok)
    with pytest.raises(ValueError, match="not internvl3_8b's: text_config.hidden_size 1536 \\(expected 3584\\)"):
        load_model(replace(cfg.model, name="internvl3_8b", path=record["checkpoint"]))


@pytest.mark.slow
def test_internvl3_8b_lines_up(corpus, tmp_path):
    cfg = _preset("internvl3_8b", f"corpus={_full_history_corpus(corpus.root, tmp_path / 'corpus')}")
    tok = load_tokenizer()
    data = _nine_image_sample(cfg, tok)
    model = _random_model("internvl3_8b")  # float32 on CPU; 1.4 G parameters, most in the two 151k x 3584 tables
    check_architecture("internvl3_8b", model.config)
    model.configure(cfg.model.freeze_vision, True, True)
    batch = collate([data[0]], tok.pad_token_id)
    with torch.no_grad():
        logits, targets, rows = model.answer_logits(batch)
        parts = goal2pixel_loss(logits, targets, rows, digit_token_ids(tok), cfg.loss)
    assert logits.shape == (len(targets), VOCAB_SIZE) and len(targets) == 9  # "XXX, YYY" + <|im_end|>
    assert torch.isfinite(parts["loss"]) and parts["coord_samples"] == 1 and parts["num"] > 0
    assert model.semantic.directive.shape == (3584,)
