"""The VLM adapter: tokenizer, prompt, inputs and semantic-token flags, losses, decoding, training."""
from __future__ import annotations

import copy
import itertools
from dataclasses import replace
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from safetensors.torch import load_file, save_file
from transformers import InternVLForConditionalGeneration

from g2p.canvas import Canvas, Region
from g2p.history import build_history
from g2p.model.dataset import CorpusDataset
from g2p.model.decode import (DigitWindow, OutputGrammar, PromptPrefix, answer_scores, answer_vocabulary, greedy,
                              prefill, region_first, region_first_mean)
from g2p.model.inputs import (DIRECTIVE, IGNORE, TRAJECTORY, InputConfig, collate, encode, load_template, preprocess,
                              prompt_prefix, render_prompt, token_flags)
from g2p.model.losses import (LossConfig, angular_loss, coordinate_digits, directive_rows, goal2pixel_loss,
                              heading_targets, numeric_loss, progress_targets, side_word_loss, side_word_targets,
                              SIDE_WORDS, soft_coordinate)
from g2p.model.tokenizer import IMAGE_TOKEN_ID, VOCAB_SIZE, digit_token_ids, load_tokenizer
from g2p.model.vlm import Goal2PixelVLM, ModelConfig, load_model, tiny_config
from g2p.heldout import HeldOut, auc_interval, balanced_accuracy, constant_baseline, directive_aucs, roc_auc
from g2p.paradigms import PARADIGMS, parse_output

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tok():
    return load_tokenizer()


@pytest.fixture(scope="module")
def tiny_input():
    return ModelConfig().input_config()


def _rgb(seed=0, shape=(256, 256, 3)):
    return np.random.default_rng(seed).integers(0, 255, shape, dtype=np.uint8)


# --- tokenizer and prompt ---------------------------------------------------------------------
def test_tokenizer_matches_qwen2_and_internvl3_ids(tok):
    assert len(tok) == VOCAB_SIZE == 151674
    assert load_tokenizer() is tok  # read once per process
    assert tok("Hello world")["input_ids"] == [9707, 1879]  # Qwen2's ids
    assert digit_token_ids(tok) == list(range(15, 25))
    assert tok("987, 050")["input_ids"] == [24, 23, 22, 11, 220, 15, 20, 15]  # single digits, ',', ' '
    assert tok.convert_tokens_to_ids(["<|im_start|>", "<|im_end|>", "<img>", "</img>", "<IMG_CONTEXT>"]) == \
        [151644, 151645, 151665, 151666, IMAGE_TOKEN_ID]
    assert tok.eos_token_id == 151645


def test_a_prompt_tokenised_piece_by_piece_between_its_images_is_the_whole_prompt_tokenised(tok):
    from g2p.model.inputs import _chat_tokens, _expand_images

    prompts = [(p, v) for p in PARADIGMS for v in ("v1", "short")] + [("pixel", "short_steps"),
                                                                      ("pixel", "short_steps_actions")]
    for (paradigm, version), words, n in itertools.product(
            prompts, ["walk  past the sofa,\n then stop. ", "Go up 2 stairs; wait by the caf\u00e9's door"], (0, 1, 3)):
        user = render_prompt(load_template(paradigm, version), words, n, steps=17, headings=np.array([0.0, 0.3, 0.3]))
        text = f"<|im_start|>user\n{_expand_images(user)}<|im_end|>\n<|im_start|>assistant\n"
        assert text.count("<img></img>") == n + 1
        assert _chat_tokens(tok, text) == tuple(tok(text, add_special_tokens=False)["input_ids"]), (paradigm, version, n)


def test_pixel_prompt_is_appendix_a_verbatim():
    t = load_template("pixel")
    for sentence in (
        "You are an indoor navigation agent following a language instruction.",
        "Use the following exact coordinates for special actions: TURN_LEFT = (000, 500), TURN_RIGHT = (999, 500), "
        "and STOP = (500, 999).",
        "If the agent is within 1.5 meters of the destination, output the STOP coordinate on the bottom auxiliary "
        "directive regions.",
        "Output: A pixel coordinate pair in the format XXX, YYY.",
    ):
        assert sentence in t


def test_prompt_history_slots():
    t = load_template("pixel")
    none = render_prompt(t, " go left ", 0)
    assert none.count("<image>") == 1 and "History images" not in none and "Instruction: go left\n" in none
    one = render_prompt(t, "x", 1)
    assert one.count("<image>") == 2 and "<image> (latest)." in one and "Previous 1 egocentric" in one
    four = render_prompt(t, "x", 4)
    assert "<image> (latest), <image>, <image>, <image> (oldest)." in four
    for p in PARADIGMS:
        assert render_prompt(load_template(p), "x", 3).count("<image>") == 4


def test_the_short_prompt_keeps_every_input_and_drops_the_prose(tok):
    """model.prompt=short: the instruction, every image slot and the output format, ~1/3 of the tokens."""
    for p in PARADIGMS:
        short = render_prompt(load_template(p, "short"), "walk past the sofa", 3)
        assert short.count("<image>") == 4 and "walk past the sofa" in short
        assert short.splitlines()[-1] == load_template(p).splitlines()[-1]  # the same output line as App. A's
    assert load_template("action_pixel_seq", "short", round=2)
    ids = {v: len(encode(tok, ModelConfig(prompt=v).input_config(), "go", _rgb(), [_rgb(1)],
                         [np.array([[50.0, 60.0]])], generate=True).input_ids) for v in ("v1", "short")}
    assert ids["short"] < ids["v1"] - 200


def test_the_last_actions_are_read_off_the_headings_alike_in_training_and_in_the_agent(tok, corpus, r2r):
    """model.prompt=short_steps_actions: the last five moves as words after the step count, from the
    corpus episode's headings in training and the trajectory's in the agent."""
    from g2p.agent import Trajectory
    from g2p.data.episodes import load_split, split_path
    from g2p.data.generate import scenes_dir
    from g2p.labels import Action
    from g2p.model.inputs import last_actions, trajectory_chat
    from g2p.sim import make_simulator

    d = np.radians(15)
    h = np.cumsum([0.3, d, d, 0, 0, -d, 0])  # the start, left, left, forward, forward, right, forward
    assert last_actions(h[:1]) == "none" and last_actions(h[:3]) == "left, left"
    assert last_actions(h) == "left, forward, forward, right, forward"  # the last five, oldest first
    assert last_actions(np.array([np.pi - 0.1, -np.pi + 0.16])) == "left"  # across the wrap
    t = load_template("pixel", "short_steps_actions")
    assert render_prompt(t, "go", 2, steps=6, headings=h).startswith(
        "Instruction: go Steps taken: 6. Last actions: left, forward, forward, right, forward.\n")
    with pytest.raises(ValueError, match="no headings were given"):
        render_prompt(t, "go", 2, steps=6)
    cfg = ModelConfig(prompt="short_steps_actions").input_config()
    data = CorpusDataset(corpus.root, tok, cfg, rows=np.arange(30))
    ep = data._episode(data.table.episode_id[20])
    step = int(data.table.step[20])
    said = f"Last actions: {last_actions(ep['headings'][:step + 1])}."
    assert said in tok.decode(data[20].input_ids) and said in tok.decode(data.prompt(20).input_ids)
    e = load_split(split_path(r2r, "train")).episodes[0]
    sim = make_simulator("embedded", e.scene_id, scenes_dir(r2r))
    obs = sim.reset(e.start_position, e.start_heading)
    trajectory = Trajectory(sim.config.camera, obs, keep_frames=True)
    for a in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_LEFT, Action.TURN_RIGHT):
        obs = sim.step(a)
        trajectory.add(obs)
    assert "Steps taken: 4. Last actions: forward, left, left, right." in trajectory_chat(
        cfg, build_history("vikeymem"), e.instruction.text, obs.rgb, trajectory).users[0]


def test_the_steps_prompt_states_the_actions_taken_in_training_and_in_the_agent(tok, corpus, r2r):
    """model.prompt=short_steps: "Steps taken: t." after the instruction, t the corpus row's step in
    training and the trajectory's actions so far in the agent (the same count along a GT rollout)."""
    from g2p.agent import Trajectory
    from g2p.data.episodes import load_split, split_path
    from g2p.data.generate import scenes_dir
    from g2p.labels import Action
    from g2p.model.inputs import trajectory_chat
    from g2p.sim import make_simulator

    t = load_template("pixel", "short_steps")
    assert render_prompt(t, " go ", 2, steps=7).startswith("Instruction: go Steps taken: 7.\n")
    with pytest.raises(ValueError, match="states the steps taken"):
        render_prompt(t, "go", 2)
    plain = load_template("pixel", "short")
    assert render_prompt(plain, "go", 2, steps=7) == render_prompt(plain, "go", 2)  # no slot: no count
    cfg = ModelConfig(prompt="short_steps").input_config()
    data = CorpusDataset(corpus.root, tok, cfg, rows=np.array([0, 15]))
    for i in range(2):
        step = int(data.table.step[i])
        assert f"Steps taken: {step}." in tok.decode(data[i].input_ids)
        assert f"Steps taken: {step}." in tok.decode(data.prompt(i).input_ids)
    e = load_split(split_path(r2r, "train")).episodes[0]
    sim = make_simulator("embedded", e.scene_id, scenes_dir(r2r))
    obs = sim.reset(e.start_position, e.start_heading)
    trajectory = Trajectory(sim.config.camera, obs, keep_frames=True)
    assert "Steps taken: 0." in trajectory_chat(cfg, build_history("vikeymem"), e.instruction.text, obs.rgb,
                                                trajectory).users[0]
    for a in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_LEFT):
        obs = sim.step(a)
        trajectory.add(obs)
    assert "Steps taken: 3." in trajectory_chat(cfg, build_history("vikeymem"), e.instruction.text, obs.rgb,
                                                trajectory).users[0]


def test_frozen_embeddings_take_no_gradient_and_start_at_unit_norm(tok):
    m = load_model(ModelConfig(freeze_embeddings=True))
    m.configure(freeze_vision=True, directive=True, trajectory=True, freeze_embeddings=True)
    rows = m.get_input_embeddings().weight
    assert not rows.requires_grad and abs(float(rows.norm(dim=1).mean()) - 1.0) < 0.02  # std hidden**-0.5
    assert abs(float(load_model(ModelConfig()).get_input_embeddings().weight.norm(dim=1).mean()) - 0.02 * 128 ** 0.5) < 0.01
    b = collate([encode(tok, InputConfig(image_size=112), "go", _rgb(), [], [], answers=("321, 654",))], tok.pad_token_id)
    logits, targets, rows_ = m.answer_logits(b)
    goal2pixel_loss(logits, targets, rows_, digit_token_ids(tok), LossConfig())["loss"].backward()
    assert m.get_input_embeddings().weight.grad is None and m.semantic.directive.grad is not None


_FAULTS = """
import resource, sys, torch
from g2p.train import keep_freed_memory

def faults_per_step():  # a CPU step's allocation: a tensor of the tied table's gradient's size, written, freed
    for _ in range(3):  # the heap grows to hold it (and Python's small objects settle) in the first ones
        torch.empty(151674, 128).fill_(1.0)
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        torch.empty(151674, 128).fill_(1.0)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 5

before = faults_per_step()
kept = keep_freed_memory()
print(kept, before, faults_per_step())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_training_keeps_freed_memory_so_the_tables_gradient_reuses_its_pages():
    """Each 77 MB tensor freshly mapped faults in its ~19k pages (what a CPU step paid ~44k times);
    after keep_freed_memory() the freed block is reused: almost no faults (in a process of its own:
    the setting is process-wide)."""
    out = subprocess.run([sys.executable, "-c", _FAULTS], capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout.split()
    kept, before, after = out[0] == "True", float(out[1]), float(out[2])
    assert kept
    assert before > 15_000  # 151674 * 128 * 4 bytes / 4096 = 18,958 pages each time
    assert after < 500


def test_sparse_lookup_gradient_sums_to_the_dense_one(tok):
    """The tied table's gradient is the output head's (dense) plus the input lookup's: taken
    sparse, the sum is the same dense tensor, every other parameter's gradient is unchanged, and
    the fused AdamW step the Trainer takes gives the same weights."""
    cfg = InputConfig(image_size=112)
    samples = [encode(tok, cfg, words, _rgb(k), [_rgb(k + 1)], [np.array([[50.0, 60.0]])], answers=(answer,))
               for k, (words, answer) in enumerate((("go to the sofa", "321, 654"), ("turn left twice", "TURN_LEFT")))]
    b = collate(samples, tok.pad_token_id)
    grads, weights = [], []
    for sparse in (False, True):
        m = load_model(ModelConfig())
        m.configure(freeze_vision=True, directive=True, trajectory=True, sparse_lookup_grad=sparse)
        assert m.get_input_embeddings().sparse is sparse
        logits, targets, rows = m.answer_logits(b)
        goal2pixel_loss(logits, targets, rows, digit_token_ids(tok), LossConfig())["loss"].backward()
        g = {n: p.grad for n, p in m.named_parameters() if p.grad is not None}
        assert all(t.layout == torch.strided for t in g.values())  # the optimizer gets dense tensors
        grads.append(g)
        torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3, fused=True).step()
        weights.append(m.get_input_embeddings().weight.detach().clone())
    dense, sparse = grads
    assert dense.keys() == sparse.keys() and "model.language_model.embed_tokens.weight" in dense
    used = torch.unique(b["input_ids"])
    table = dense["model.language_model.embed_tokens.weight"]
    assert float(table[used].abs().sum()) > 0 and float(table.abs().sum()) > float(table[used].abs().sum())  # head rows too
    for n in dense:
        torch.testing.assert_close(sparse[n], dense[n], rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(weights[1], weights[0], rtol=1e-5, atol=1e-7)
    m.configure(freeze_vision=True, directive=True, trajectory=True, freeze_embeddings=True, sparse_lookup_grad=True)
    assert not m.get_input_embeddings().sparse  # nothing to take sparse when the table is frozen
    untied = Goal2PixelVLM(tiny_config())
    untied.lm_head.weight = torch.nn.Parameter(untied.lm_head.weight.detach().clone())
    untied.configure(freeze_vision=True, directive=True, trajectory=True, sparse_lookup_grad=True)
    assert not untied.get_input_embeddings().sparse  # its gradient would stay sparse: dense instead


# --- images and semantic-token flags ----------------------------------------------------------
def test_preprocess_squares_the_image_and_normalises_each_channel():
    img = np.zeros((2, 4, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 255, 128, 0
    x, placement = preprocess(img, 4)  # the square's side: no resize
    assert placement == (4, 0, 1) and x.shape == (3, 4, 4) and x.dtype == np.float32
    fill = [-0.485 / 0.229, -0.456 / 0.224, -0.406 / 0.225]  # the black squaring fill, normalised
    inside = [(1 - 0.485) / 0.229, (128 / 255 - 0.456) / 0.224, -0.406 / 0.225]
    for c in range(3):
        np.testing.assert_allclose(x[c, [0, 3]], fill[c], rtol=1e-6)
        np.testing.assert_allclose(x[c, 1:3], inside[c], rtol=1e-6)


def test_directive_tokens_of_the_padded_canvas():
    canvas = Canvas()  # 320 x 262: pads x < 32, x >= 288, rows >= 256; squared with 29 rows above
    _, placement = preprocess(canvas.pad(_rgb()), 112)
    assert placement == (320, 0, 29)
    got = np.flatnonzero(token_flags(canvas.directive_mask(), placement, 4))
    assert got.tolist() == [0, 3, 4, 7, 8, 11, 12, 13, 14, 15]  # columns 0 and 3, and row 3 (stop rows 285-290)
    grid = token_flags(canvas.directive_mask(), placement, 16).reshape(16, 16)
    expected = np.zeros((16, 16), bool)
    # 20-px cells: x < 32 -> cols 0-1, x >= 288 -> cols 14-15, on rows 1-14 (rows 0 and 15 hold only the
    # black squaring fill: square rows 0-19 and 300-319 lie outside the canvas' rows 29-290)
    expected[1:15, [0, 1, 14, 15]] = True
    expected[14, :] = True  # canvas rows 256-261 -> square rows 285-290 -> token row 14
    assert np.array_equal(grid, expected)


def test_trajectory_tokens_of_known_dots(tok, tiny_input):
    dots = np.array([[10.0, 20.0], [127.0, 63.0]])  # radius 2: cells (0,0) and rows 0-1 x cols 1-2 of 64 px
    e = encode(tok, tiny_input, "go", _rgb(1), [_rgb(2)], [dots], answers=("500, 500",))
    assert e.pixel_values.shape == (2, 3, 112, 112) and e.image_flags.shape == (2, 16, 2)
    assert np.flatnonzero(e.image_flags[1, :, TRAJECTORY]).tolist() == [0, 1, 2, 5, 6]
    assert not e.image_flags[1, :, DIRECTIVE].any() and not e.image_flags[0, :, TRAJECTORY].any()
    off = encode(tok, InputConfig(image_size=112, trajectory_embedding=False, directive_embedding=False), "go", _rgb(1),
                 [_rgb(2)], [dots], answers=("500, 500",))
    assert not off.image_flags.any()
    assert np.array_equal(off.pixel_values, e.pixel_values)  # switches change flags, never pixels


def test_flag_order_matches_internvl_token_order():
    """Visual token k of transformers' pixel shuffle covers patches (2i..2i+1, 2j..2j+1), k = 4i + j."""
    m = Goal2PixelVLM(tiny_config())
    patches = torch.arange(64.0).reshape(1, 8, 8, 1)  # row-major patch ids of a 112-px image
    tokens = m.model.pixel_shuffle(patches).reshape(16, 4)
    for k in range(16):
        i, j = divmod(k, 4)
        assert sorted(tokens[k].tolist()) == sorted(float(r * 8 + c) for r in (2 * i, 2 * i + 1) for c in (2 * j, 2 * j + 1))


def test_encoding_layout_and_labels(tok, tiny_input):
    e = encode(tok, tiny_input, "walk ahead", _rgb(), [_rgb(1), _rgb(2)], [np.zeros((0, 2))] * 2, answers=("987, 050",))
    assert (e.input_ids == IMAGE_TOKEN_ID).sum() == 3 * 16
    assert tok.decode(e.labels[e.labels != IGNORE]) == "987, 050<|im_end|>"
    assert tok.decode(e.input_ids).endswith("<|im_start|>assistant\n987, 050<|im_end|>")
    seq = InputConfig(image_size=112, paradigm="action_pixel_seq")
    two = encode(tok, seq, "x", _rgb(), [], [], answers=("Select_Pixel", "123,456"))
    assert tok.decode(two.labels[two.labels != IGNORE]) == "Select_Pixel<|im_end|>123,456<|im_end|>"
    assert "Output the 2D pixel coordinate" in tok.decode(two.input_ids)
    with pytest.raises(ValueError, match="2 answers for 1 user turns"):
        encode(tok, seq, "x", _rgb(), [], [], answers=("Left", "123,456"))
    # history frames are kept by content (they repeat), the current canvas is not (it never does)
    from g2p.model.inputs import _PREPROCESSED, preprocessed

    before = len(_PREPROCESSED.items)
    again = encode(tok, tiny_input, "walk ahead", _rgb(3), [_rgb(4)], [np.zeros((0, 2))], answers=("987, 050",))
    assert len(_PREPROCESSED.items) == before + 1  # the history frame alone
    np.testing.assert_array_equal(again.pixel_values[1], preprocessed(_rgb(4), 112)[0])


def test_a_chat_with_frame_keys_encodes_exactly_as_one_without(tok, tiny_input, monkeypatch):
    """An agent's chats name their history frames by content key: the same images, masks and
    encoding as a chat of bare arrays, and a frame drawn with the same dots before is neither
    drawn nor digested again."""
    import g2p.model.inputs as inputs
    from g2p.memo import array_key

    frames = [_rgb(5), _rgb(6)]
    dots = [np.array([[10.0, 20.0], [40.5, 200.0]]), np.array([[128.0, 128.0]])]
    keys = [array_key(f) for f in frames]
    plain = inputs.chat(tiny_input, "go to the sofa", _rgb(7), frames, dots, generate=True)
    keyed = inputs.chat(tiny_input, "go to the sofa", _rgb(7), frames, dots, generate=True, frame_keys=keys)
    assert plain.keys is None and keyed.keys[0] is None and len(set(keyed.keys[1:])) == 2
    for a, b in zip(plain.images + plain.trajectory[1:], keyed.images + keyed.trajectory[1:]):
        np.testing.assert_array_equal(a, b)
    e_plain, e_keyed = (inputs.encode_chat(tok, tiny_input, c, generate=True) for c in (plain, keyed))
    for field in ("input_ids", "labels", "pixel_values", "image_flags"):
        np.testing.assert_array_equal(getattr(e_plain, field), getattr(e_keyed, field))
    assert e_plain.image_keys is None and e_keyed.image_keys == tuple(keyed.keys)  # what the policy keeps features by
    assert e_keyed.image_flags[1:, :, TRAJECTORY].any()
    # asked again (the next decision shows the same frames with the same dots): nothing is drawn or digested
    drawn, hashed = [], []
    monkeypatch.setattr(inputs, "draw_dots", lambda *a: drawn.append(1) or None)
    monkeypatch.setattr(inputs, "token_flags", lambda *a: drawn.append(1) or None)
    real_digest = inputs.digest
    monkeypatch.setattr(inputs, "digest", lambda *parts: hashed.append(
        sum(p.nbytes for p in parts if isinstance(p, np.ndarray))) or real_digest(*parts))
    again = inputs.encode_chat(tok, tiny_input, inputs.chat(tiny_input, "go to the sofa", _rgb(8), frames, dots,
                                                            generate=True, frame_keys=keys), generate=True)
    assert not drawn and max(hashed) < 100  # only the dots and keys are digested, no image
    np.testing.assert_array_equal(again.pixel_values[1:], e_keyed.pixel_values[1:])
    np.testing.assert_array_equal(again.image_flags[1:], e_keyed.image_flags[1:])
    with pytest.raises(ValueError, match="one dot array \\(and frame key\\) per history frame"):
        inputs.chat(tiny_input, "go", _rgb(7), frames, dots, frame_keys=keys[:1])


def test_kept_visual_features_decide_as_recomputed_ones_and_skip_the_tower(tok, tiny_input):
    """A policy keeps a keyed history frame's visual features: the next decisions that show the
    same frames with the same dots put only their new canvases through the vision tower, and
    embed and decide as a policy that computes every image afresh."""
    import g2p.model.inputs as inputs
    from g2p.memo import array_key
    from g2p.policies import VLMPolicy

    m = load_model(ModelConfig(), seed=2).eval()
    frames, dots = [_rgb(5), _rgb(6)], [np.array([[10.0, 20.0]]), np.array([[128.0, 128.0], [30.0, 90.0]])]
    keys = [array_key(f) for f in frames]

    def sample(current: int, instruction: str = "go to the sofa"):
        c = inputs.chat(tiny_input, instruction, _rgb(current), frames, dots, generate=True, frame_keys=keys)
        return inputs.encode_chat(tok, tiny_input, c, generate=True)

    kept, fresh = (VLMPolicy(m, tok, tiny_input, build_history("none")) for _ in range(2))
    towered, real = [], m.visual_features
    m.visual_features = lambda px: towered.append(len(px)) or real(px)
    kept.decide([sample(7)], 1)
    assert towered == [3] and len(kept.features.items) == 2  # the canvas is never kept
    batch = [sample(8), sample(9, "turn left and stop at the door")]
    pixels = collate(batch, tok.pad_token_id, left_pad=True)["pixel_values"]
    feats = kept.visual_features(batch, pixels)
    assert towered == [3, 2] and kept.features.hits == 4  # the two new canvases only
    torch.testing.assert_close(feats, real(pixels), rtol=1e-5, atol=1e-6)
    del m.visual_features
    fresh.features.max_bytes = 0  # keeps nothing: every image through the tower
    assert kept.decide(batch, 1) == fresh.decide(batch, 1)


# --- semantic embeddings ----------------------------------------------------------------------
def test_semantic_embeddings_touch_exactly_the_flagged_tokens(tok, tiny_input):
    m = load_model(ModelConfig())
    with torch.no_grad():
        m.semantic.directive.copy_(torch.randn(128))
        m.semantic.trajectory.copy_(torch.randn(128))
    dots = [np.array([[10.0, 20.0]])]
    b = collate([encode(tok, tiny_input, "go", _rgb(), [_rgb(1)], dots, answers=("500, 500",))], tok.pad_token_id)
    with torch.no_grad():
        on = m.embed(b["input_ids"], b["pixel_values"], b["image_flags"])
        off = m.embed(b["input_ids"], b["pixel_values"], torch.zeros_like(b["image_flags"]))
    diff = (on - off)[0]
    slots = torch.nonzero(b["input_ids"][0] == IMAGE_TOKEN_ID).squeeze(1)
    flags = b["image_flags"]
    changed = torch.nonzero(diff.abs().sum(-1) > 0).squeeze(1)
    assert torch.equal(changed, slots[flags.any(-1)])
    torch.testing.assert_close(diff[slots[flags[:, DIRECTIVE]]], m.semantic.directive.expand(10, -1).detach())
    torch.testing.assert_close(diff[slots[flags[:, TRAJECTORY]]], m.semantic.trajectory.expand(1, -1).detach())


@pytest.mark.parametrize("directive,trajectory", [(True, True), (False, True), (True, False)])
def test_gradients_reach_an_embedding_only_when_enabled(tok, directive, trajectory):
    cfg = InputConfig(image_size=112, directive_embedding=directive, trajectory_embedding=trajectory)
    m = load_model(ModelConfig())
    m.configure(freeze_vision=True, directive=directive, trajectory=trajectory)
    b = collate([encode(tok, cfg, "go", _rgb(), [_rgb(1)], [np.array([[50.0, 60.0]])], answers=("321, 654",))],
                tok.pad_token_id)
    logits, targets, rows = m.answer_logits(b)
    goal2pixel_loss(logits, targets, rows, digit_token_ids(tok), LossConfig())["loss"].backward()
    for on, p in ((directive, m.semantic.directive), (trajectory, m.semantic.trajectory)):
        assert (p.grad is not None and p.grad.abs().sum() > 0) if on else p.grad is None
    assert all(p.grad is None for p in m.model.vision_tower.parameters())  # frozen (App. B)


def test_semantic_embeddings_act_in_generation(tok, tiny_input):
    m = load_model(ModelConfig())
    b = collate([encode(tok, tiny_input, "go", _rgb(), [], [], generate=True)], tok.pad_token_id, left_pad=True)
    before = greedy(m, b, tok, OutputGrammar(tok, "pixel"))
    with torch.no_grad():
        m.semantic.directive.copy_(torch.randn(128) * 5)
    after = greedy(m, b, tok, OutputGrammar(tok, "pixel"))
    assert before.logprobs[0][0] != after.logprobs[0][0]


# --- losses -----------------------------------------------------------------------------------
def _one_hot(digits):
    z = torch.full((1, 6, 10), -1e4)
    z[0, torch.arange(6), torch.tensor(digits)] = 1e4
    return z


def test_soft_coordinate_of_one_hot_and_uniform_logits():
    torch.testing.assert_close(soft_coordinate(_one_hot([9, 8, 7, 0, 5, 0])), torch.tensor([[987.0, 50.0]]))
    torch.testing.assert_close(soft_coordinate(torch.zeros(1, 6, 10)), torch.tensor([[499.5, 499.5]]))
    z = torch.zeros(1, 6, 10)
    z[0, 0, [1, 3]] = 1e4  # half 1, half 3 in the hundreds digit -> 200 + 4.5 * 11
    torch.testing.assert_close(soft_coordinate(z), torch.tensor([[249.5, 499.5]]))


def test_numeric_and_angular_losses_by_hand():
    target = torch.tensor([[987.0, 50.0]])
    assert float(numeric_loss(target, target)) == 0 and float(angular_loss(target, target)) == 0
    pred, gt = torch.tensor([[499.5, 499.5]]), torch.tensor([[0.0, 999.0]])
    # |0.5 - 0| + |0.5 - 1| = 1; theta^ = atan2(0.5, 0) = pi/2, theta = atan2(0, -0.5) = pi -> 1 - cos(-pi/2) = 1
    torch.testing.assert_close(numeric_loss(pred, gt), torch.tensor([1.0]))
    torch.testing.assert_close(angular_loss(pred, gt), torch.tensor([1.0]))
    left, right = torch.tensor([[0.0, 500.0]]), torch.tensor([[999.0, 500.0]])
    assert float(angular_loss(left, right)) > 1.0 > float(angular_loss(torch.tensor([[600.0, 500.0]]), right))


def test_objective_combines_parts_over_coordinate_answers_only(tok):
    digits = digit_token_ids(tok)
    pixel = tok("987, 050<|im_end|>")["input_ids"]
    action = tok("Forward<|im_end|>")["input_ids"]
    targets = torch.tensor(pixel + action)
    rows = torch.tensor([0] * len(pixel) + [1] * len(action))
    logits = torch.zeros(len(targets), VOCAB_SIZE)
    logits[torch.arange(len(targets)), targets] = 5.0
    z, gt = coordinate_digits(logits, targets, rows, digits)
    assert z.shape == (1, 6, 10) and gt.tolist() == [[987.0, 50.0]]
    parts = goal2pixel_loss(logits, targets, rows, digits, LossConfig(num_weight=0.3, ang_weight=0.03))
    pred = soft_coordinate(z)
    expected = (torch.nn.functional.cross_entropy(logits, targets) + 0.3 * numeric_loss(pred, gt)
                + 0.03 * angular_loss(pred, gt)).squeeze()
    torch.testing.assert_close(parts["loss"], expected)
    assert float(parts["coord_samples"]) == 1
    off = goal2pixel_loss(logits, targets, rows, digits, LossConfig(num_weight=0.0, ang_weight=0.0))
    torch.testing.assert_close(off["loss"], parts["ce"])



def test_leading_coord_grad_keeps_the_loss_and_sends_its_gradient_to_the_leading_digits_only(tok):
    digits = digit_token_ids(tok)
    targets = torch.tensor(tok("987, 050<|im_end|>")["input_ids"])
    rows = torch.zeros(len(targets), dtype=torch.long)
    base = torch.randn(len(targets), VOCAB_SIZE, generator=torch.Generator().manual_seed(0))
    grads = {}
    for mode, weight in (("ce", 0.0), ("all", 10.0), ("leading", 10.0)):
        logits = base.clone().requires_grad_()
        cfg = LossConfig(num_weight=weight, ang_weight=weight / 10, coord_grad="all" if mode == "ce" else mode)
        parts = goal2pixel_loss(logits, targets, rows, digits, cfg)
        parts["loss"].backward()
        grads[mode] = (float(parts["num"]), logits.grad[:, digits])
    for mode in ("all", "leading"):  # the auxiliary terms' share of the gradient
        grads[mode] = (grads[mode][0], (grads[mode][1] - grads["ce"][1]).abs().sum(-1))
    assert grads["all"][0] == grads["leading"][0]  # the same loss value, Eq. 1-2
    at = [k for k, t in enumerate(targets.tolist()) if t in digits]  # positions predicting each of the six digits
    assert bool((grads["all"][1][at] > 0).all())
    assert [bool(g > 0) for g in grads["leading"][1][at]] == [True, False, False, True, False, False]
    with pytest.raises(ValueError, match="coord_grad='tens'"):
        LossConfig(coord_grad="tens")


def test_directive_weight_weighs_the_tokens_of_directive_answers_in_the_cross_entropy(tok):
    digits = digit_token_ids(tok)
    answers = ["000, 500", "987, 050", "500, 999", "500, 998"]  # TURN_LEFT, a pixel, STOP, a pixel beside it
    ids = [tok(a + "<|im_end|>")["input_ids"] for a in answers]
    targets = torch.tensor(sum(ids, []))
    rows = torch.tensor(sum(([i] * len(x) for i, x in enumerate(ids)), []))
    logits = torch.randn(len(targets), VOCAB_SIZE, generator=torch.Generator().manual_seed(1))
    z, gt, coord_rows = coordinate_digits(logits, targets, rows, digits, with_rows=True)
    assert directive_rows(gt, coord_rows).tolist() == [0, 2]
    per_token = torch.nn.functional.cross_entropy(logits, targets, reduction="none")
    directive = torch.isin(rows, torch.tensor([0, 2]))
    n_dir, n_pix = int(directive.sum()), int((~directive).sum())
    expected = (3 * per_token[directive].sum() + per_token[~directive].sum()) / (3 * n_dir + n_pix)
    cfg = LossConfig(num_weight=0.0, ang_weight=0.0)
    torch.testing.assert_close(goal2pixel_loss(logits, targets, rows, digits, replace(cfg, directive_weight=3.0))["ce"],
                               expected)
    torch.testing.assert_close(goal2pixel_loss(logits, targets, rows, digits, cfg)["ce"], per_token.mean())
    with pytest.raises(ValueError, match="directive_weight=0"):
        LossConfig(directive_weight=0)


def test_numeric_weight_warm_up_falls_linearly_to_the_papers_weight():
    warm = LossConfig(num_weight=0.3, num_weight_start=3.0, num_weight_steps=100)
    assert [round(warm.at(s).num_weight, 6) for s in (0, 50, 100, 5000)] == [3.0, 1.65, 0.3, 0.3]
    assert warm.at(50).ang_weight == 0.03 and LossConfig().at(7) == LossConfig()
    for start, steps in ((3.0, 0), (None, 100), (3.0, -1)):
        with pytest.raises(ValueError, match="num_weight_start"):
            LossConfig(num_weight_start=start, num_weight_steps=steps)

# --- decoding ---------------------------------------------------------------------------------
@pytest.mark.parametrize("paradigm,round", [(p, 1) for p in PARADIGMS] + [("action_pixel_seq", 2)])
def test_constrained_decoding_always_parses(tok, paradigm, round):
    m = load_model(ModelConfig(), seed=round)
    cfg = InputConfig(image_size=112, paradigm=paradigm)
    answers = ("Select_Pixel",) if round == 2 else ()
    b = collate([encode(tok, cfg, f"go {i}", _rgb(i), [_rgb(i + 9)] * i, [np.zeros((0, 2))] * i, answers=answers,
                        generate=True) for i in range(3)], tok.pad_token_id, left_pad=True)
    gen = greedy(m, b, tok, OutputGrammar(tok, paradigm, round))
    assert all(parse_output(paradigm, t, round).ok for t in gen.texts), gen.texts
    fast = greedy(m, b, tok, OutputGrammar(tok, paradigm, round), scores=False)  # only the allowed tokens scored
    assert fast.tokens == gen.tokens and fast.logprobs == [[]] * 3 and all(len(x) for x in gen.logprobs)
    free = greedy(m, b, tok, None, max_new_tokens=6)  # an untrained model's free text: parsed, never raised
    assert all(parse_output(paradigm, t, round).failure in (None, "empty", "malformed") for t in free.texts)


def test_a_prompts_lead_is_kept_by_its_instruction_and_ends_before_a_stated_step(tok):
    """The text between the shared prefix and a prompt's first image or digit (the instruction
    and the template around it) is computed once per instruction and kept; with a template that
    states the step count after the instruction, every decision of the episode finds it kept."""
    m = load_model(ModelConfig(), seed=2).eval()
    cfg = ModelConfig(prompt="short_steps").input_config()
    prefix = PromptPrefix(m, prompt_prefix(tok, cfg), volatile=tuple(digit_token_ids(tok)))
    shared = [(k.clone(), v.clone()) for k, v in prefix.states]
    digits = set(digit_token_ids(tok)) | {IMAGE_TOKEN_ID}

    def batch(steps, words):
        rows = [encode(tok, cfg, w, _rgb(i), [_rgb(i + 5)], [np.zeros((0, 2))], generate=True, steps=t)
                for i, (w, t) in enumerate(zip(words, steps))]
        return rows, collate(rows, tok.pad_token_id, left_pad=True)

    def lead_length(row):  # up to the stated step count (the instruction has no digit)
        return next(i for i, t in enumerate(row.input_ids) if i >= len(prefix) and t in digits)

    def check(b):
        full, kept = prefill(m, b), prefill(m, b, prefix)
        torch.testing.assert_close(kept[3], full[3], atol=1e-5, rtol=1e-4)
        assert torch.equal(kept[1][:, -1], full[1][:, -1]) and torch.equal(kept[0].sum(-1), full[0].sum(-1))
        return kept

    walk = "walk past the sofa and stop at the door"
    rows, b = batch([0], [walk])
    assert check(b)[1].shape[1] == len(rows[0].input_ids) - lead_length(rows[0])  # what follows the lead ran
    (states,) = prefix.leads.items.values()
    assert states[0][0].shape[2] == lead_length(rows[0]) > len(prefix)
    for (k, v), (k0, v0) in zip(prefix.states, shared):  # the shared prefix's states were read, not written
        assert torch.equal(k, k0) and torch.equal(v, v0)
    rows, b = batch([1, 12], [walk, walk])  # the same episode later: the lead found kept
    check(b)
    assert len(prefix.leads.items) == 1 and (prefix.leads.hits, prefix.leads.misses) == (1, 1)  # one look-up per lead
    rows, b = batch([3, 3], ["turn left at the lamp", "go up the stairs and wait"])  # two more instructions
    check(b)
    assert len(prefix.leads.items) == 3
    plain = PromptPrefix(m, prompt_prefix(tok, cfg))  # without the digits the lead runs to the image
    assert plain.lead_end(torch.from_numpy(rows[0].input_ids)) == int(np.argmax(rows[0].input_ids == IMAGE_TOKEN_ID))


def test_a_template_with_the_images_first_caches_no_image_in_its_prefix(tok):
    """pixel.late_steps shows the images before the instruction: the shared prefix stops before the
    current image (a frame's tokens differ from decision to decision), and the prompt holds the same
    parts as short_steps', in another order."""
    late, early = InputConfig(image_size=112, prompt_version="late_steps"), InputConfig(image_size=112,
                                                                                      prompt_version="short_steps")
    ids = prompt_prefix(tok, late)
    img = tok.convert_tokens_to_ids("<img>")
    assert img not in ids and tok.decode(ids).endswith("Current: ")
    rgb = _rgb(0)
    a, b = (encode(tok, c, "turn left and stop", rgb, [_rgb(1)], [np.zeros((0, 2))], generate=True, steps=7).input_ids
            for c in (late, early))
    assert a.tolist().index(img) == len(ids)
    text = tok.decode(a)
    assert text.index("Current:") < text.index("History (1):") < text.index("Instruction: turn left and stop")
    assert text.index("Steps taken: 7.") < text.index("Output:")
    assert abs(len(a) - len(b)) <= 2  # the same words and images, reordered


def test_the_cached_prompt_prefix_and_forced_tokens_change_no_answer_and_save_passes(tok, tiny_input):
    from g2p.model.inputs import preprocessed
    from g2p.policies import VLMPolicy

    m = load_model(ModelConfig(), seed=1).eval()
    ids = prompt_prefix(tok, tiny_input)
    text = tok.decode(ids)  # the chat header and App. A's text up to the instruction
    assert text.startswith("<|im_start|>user\nYou are an indoor navigation agent") and text.endswith("Instruction:")
    samples = [encode(tok, tiny_input, f"go {w} now", _rgb(i), [_rgb(i + 9)] * (i % 3), [np.zeros((0, 2))] * (i % 3),
                      generate=True) for i, w in enumerate(["left", "right past the sofa and stop", "up"])]
    b = collate(samples, tok.pad_token_id, left_pad=True)  # three lengths: the rows start at three columns
    prefix = PromptPrefix(m, ids)
    mask, pos, _, hidden = prefill(m, b)
    pmask, ppos, _, phidden = prefill(m, b, prefix)
    first_image = [int(np.argmax(s.input_ids == IMAGE_TOKEN_ID)) for s in samples]  # where each row's lead ends
    begin = mask.argmax(-1)
    assert ppos.shape[1] == mask.shape[1] - min(int(b_) + f for b_, f in zip(begin, first_image))  # only the images on ran
    assert torch.equal(pmask.sum(-1), mask.sum(-1))  # and attended to the same tokens
    assert torch.equal(ppos[:, -1], pos[:, -1]) and torch.allclose(phidden, hidden, atol=1e-5)
    other = collate([encode(tok, InputConfig(image_size=112, paradigm="one_action"), "go", _rgb(0), [], [],
                            generate=True)], tok.pad_token_id, left_pad=True)
    assert prefix.starts(other["input_ids"], other["attention_mask"]) is None  # another prompt: the full prefill
    calls = []
    lm = m.model.language_model
    lm.register_forward_hook(lambda *_: calls.append(1))
    reference = greedy(m, b, tok, OutputGrammar(tok, "pixel"))  # every token scored, one pass per token
    assert len(calls) == 9  # the prefill and "XXX, YYY" token by token (the <|im_end|> is chosen, not fed)
    calls.clear()
    fast = greedy(m, b, tok, OutputGrammar(tok, "pixel"), scores=False, prefix=prefix)
    assert fast.tokens == reference.tokens and len(calls) == 6  # ", " rides with the third digit, <|im_end|> is forced
    policy = VLMPolicy(m, tok, tiny_input, build_history("none"))
    answers = policy.decide(samples, 1)
    first = policy.prefix
    assert answers == reference.texts and policy.decide(samples, 1) == answers and policy.prefix is first
    params = [p for p in m.parameters() if p.requires_grad]
    for p in params:
        p.grad = torch.full_like(p, 0.5)
    torch.optim.AdamW(params, lr=0.5, fused=True).step()  # trained in place, no version counter bumped
    changed = greedy(m, b, tok, OutputGrammar(tok, "pixel"))
    assert changed.texts != reference.texts
    policy.weights_changed()  # what the held-out curve says before each point
    assert policy.decide(samples, 1) == changed.texts and policy.prefix is not first  # the states of the new weights
    assert torch.allclose(policy.prefix.states[0][0], PromptPrefix(m, ids).states[0][0])
    assert not policy.features.items  # the visual features of the old weights went with them
    x = preprocessed(samples[0].pixel_values[0].transpose(1, 2, 0).astype(np.uint8), 112)
    assert preprocessed(samples[0].pixel_values[0].transpose(1, 2, 0).astype(np.uint8), 112)[0] is x[0]  # by content


def test_digit_window_keeps_only_the_digits_a_number_in_bounds_can_start_with():
    w = DigitWindow(lo=(100, 0), hi=(899, 976), digit_ids=tuple(range(100, 110)))
    digits, comma = list(range(100, 110)), 7
    assert w.filter(digits, []) == list(range(101, 109))  # X's hundreds: 1-8
    assert w.filter(digits, [8]) == digits and w.filter(digits, [1, 0]) == digits
    assert w.filter([comma], [8, 9, 9]) == [comma]  # not a digit node: untouched
    assert w.filter(digits, [8, 9, 9]) == digits  # Y's hundreds: 900 <= 976
    assert w.filter(digits, [8, 9, 9, 9]) == list(range(100, 108))  # 90x-97x
    assert w.filter(digits, [8, 9, 9, 9, 7]) == list(range(100, 107))  # 970-976
    assert w.filter(digits, [8, 9, 9, 9, 7, 6]) == digits  # every number written: nothing left to bound


def _decode_batch(tok, cfg):
    samples = [encode(tok, cfg, f"go {w} now", _rgb(i), [_rgb(i + 9)] * (i % 3), [np.zeros((0, 2))] * (i % 3),
                      generate=True) for i, w in enumerate(["left", "right past the sofa and stop", "up"])]
    return collate(samples, tok.pad_token_id, left_pad=True)


def test_answer_scores_are_each_whole_answers_probability_under_the_grammar(tok, tiny_input):
    m = load_model(ModelConfig(), seed=3).eval()
    b = _decode_batch(tok, tiny_input)
    grammar, digits = OutputGrammar(tok, "pixel"), digit_token_ids(tok)
    codes = ["000, 500", "999, 500", "500, 999"]
    got = answer_scores(m, prefill(m, b, PromptPrefix(m, prompt_prefix(tok, tiny_input))), tok, grammar, codes)
    for c, code in enumerate(codes):  # the reference: the prompt and the whole answer in one plain forward pass
        ids = torch.tensor(tok(code, add_special_tokens=False)["input_ids"])
        full = torch.cat([b["input_ids"], ids.repeat(3, 1)], 1)
        mask = torch.cat([b["attention_mask"], torch.ones(3, len(ids), dtype=b["attention_mask"].dtype)], 1)
        with torch.no_grad():
            out = m.model.language_model(inputs_embeds=m.embed(full, b["pixel_values"], b["image_flags"]),
                                         attention_mask=mask, position_ids=(mask.cumsum(-1) - 1).clamp(min=0))
            logits = m.lm_head(out.last_hidden_state[:, -len(ids) - 1:-1]).float()
        want = torch.zeros(3)
        for t, token in enumerate(ids.tolist()):
            if token in digits:  # "," and " " are forced: certain under the grammar
                want += logits[:, t, digits].log_softmax(-1)[:, digits.index(token)]
        assert torch.allclose(got[:, c], want, atol=1e-4), (code, got[:, c], want)
    assert bool((got < 0).all())


def test_region_first_answers_a_directive_above_its_threshold_and_else_a_pixel_in_the_image(tok, tiny_input):
    m = load_model(ModelConfig(), seed=3).eval()
    b = _decode_batch(tok, tiny_input)
    grammar, digits = OutputGrammar(tok, "pixel"), tuple(digit_token_ids(tok))
    codes = ["000, 500", "999, 500", "500, 999"]
    logp = answer_scores(m, prefill(m, b), tok, grammar, codes)
    everywhere, image = DigitWindow((0, 0), (999, 999), digits), DigitWindow((100, 0), (899, 976), digits)
    low = region_first(m, b, tok, grammar, codes, [1e-12] * 3, image)  # every directive above its threshold
    assert low.texts == [codes[c] for c in logp.argmax(-1).tolist()]
    assert region_first(m, b, tok, grammar, codes, [1.0] * 3, everywhere).texts == \
        greedy(m, b, tok, grammar, scores=False).texts  # none above: greedy itself
    inside = region_first(m, b, tok, grammar, codes, [1.0] * 3, image)
    coords = [parse_output("pixel", t).coord for t in inside.texts]
    assert all(tiny_input.canvas.region_of(c) == Region.RGB for c in coords), coords
    stop_only = [1.0, 1.0, float(logp[:, 2].exp().min()) * 0.5]  # below every row's P(STOP), turns unreachable
    assert region_first(m, b, tok, grammar, codes, stop_only, image).texts == [codes[2]] * 3
    # pooled turns: a turn where P(left) + P(right) reaches the threshold, towards the likelier side;
    # row 0's threshold lies between its likelier side's probability and the sum
    pl, pr = logp[:, 0].exp(), logp[:, 1].exp()
    t = float((pl[0] + pr[0] + torch.maximum(pl[0], pr[0])) / 2)
    pooled = region_first(m, b, tok, grammar, codes, [t, t, 1.0], image, pooled=(0, 1)).texts
    assert pooled == [codes[int(pr[r] > pl[r])] if float(pl[r] + pr[r]) >= t else inside.texts[r]
                      for r in range(len(pl))]
    assert region_first(m, b, tok, grammar, codes, [t, t, 1.0], image).texts[0] == inside.texts[0]  # each alone: no turn
    mean = region_first(m, b, tok, grammar, codes, [1.0] * 3, image, mean_digits=True)
    hidden = prefill(m, b)[3]  # X: the mean of its hundreds digit over the 1-8 the image allows, as a number
    p = (hidden @ m.lm_head.weight[list(digits[1:9])].T).float().softmax(-1)
    want_x = (p @ (torch.arange(1, 9) * 100.0 + 50)).int().clamp(100, 899).tolist()
    assert [parse_output("pixel", t).coord[0] for t in mean.texts] == want_x
    assert all(tiny_input.canvas.region_of(parse_output("pixel", t).coord) == Region.RGB for t in mean.texts)
    flat = copy.deepcopy(m)  # every digit scored alike: the mean of X's hundreds over 4-6 is 550, Y's over 0-9 500
    with torch.no_grad():
        flat.lm_head.weight[list(digits)] = 0.0
    narrow = DigitWindow((400, 0), (699, 999), digits)
    assert region_first(flat, b, tok, grammar, codes, [1.0] * 3, narrow, mean_digits=True).texts == ["550, 500"] * 3


def test_models_deciding_together_take_their_mean_directive_probability_and_their_mean_pixel(tok, tiny_input):
    a, b2 = load_model(ModelConfig(), seed=3).eval(), load_model(ModelConfig(), seed=4).eval()
    b = _decode_batch(tok, tiny_input)
    grammar, digits = OutputGrammar(tok, "pixel"), tuple(digit_token_ids(tok))
    codes, image = ["000, 500", "999, 500", "500, 999"], DigitWindow((100, 0), (899, 976), digits)
    for rule in ([1.0] * 3, [1e-12] * 3):  # one member, or one model twice: region_first's answers
        assert region_first_mean([(a, b, None)], tok, grammar, codes, rule, image).texts == \
            region_first_mean([(a, b, None), (a, b, None)], tok, grammar, codes, rule, image).texts == \
            region_first(a, b, tok, grammar, codes, rule, image).texts
    both = [(a, b, None), (b2, b, None)]
    pixels = [[parse_output("pixel", t).coord for t in region_first(m, b, tok, grammar, codes, [1.0] * 3, image).texts]
              for m in (a, b2)]
    assert pixels[0] != pixels[1]  # two models, two pixels: the mean is neither
    want = [f"{round((u1 + u2) / 2):03d}, {round((v1 + v2) / 2):03d}" for (u1, v1), (u2, v2) in zip(*pixels)]
    inside = region_first_mean(both, tok, grammar, codes, [1.0] * 3, image).texts
    assert inside == want
    stop = [answer_scores(m, prefill(m, b), tok, grammar, codes)[:, 2].exp() for m in (a, b2)]
    mean = (stop[0] + stop[1]) / 2
    t = float(mean[0]) * 0.999  # row 0's mean P(STOP) just reaches it; the other rows by their own means
    got = region_first_mean(both, tok, grammar, codes, [1.0, 1.0, t], image).texts
    assert got == [codes[2] if float(mean[r]) >= t else inside[r] for r in range(3)] and got[0] == codes[2]
    lo, hi = sorted(float(p[0]) for p in stop)
    assert lo < hi
    for t, stops in (((lo + float(mean[0])) / 2, True), ((hi + float(mean[0])) / 2, False)):  # a mean: not a min, not a max
        assert (region_first_mean(both, tok, grammar, codes, [1.0, 1.0, t], image).texts[0] == codes[2]) is stops
    from g2p.policies import VLMEnsemble, VLMPolicy

    samples = [encode(tok, tiny_input, "go left", _rgb(i), [], [], generate=True) for i in range(2)]
    members = [VLMPolicy(m, tok, tiny_input, build_history("none"), decode="region") for m in (a, b2)]
    ensemble = VLMEnsemble(a, tok, tiny_input, build_history("none"), decode="region", members=tuple(members))
    want = np.log(np.mean([np.exp(m.directive_logprobs(samples)) for m in members], 0))
    np.testing.assert_allclose(ensemble.directive_logprobs(samples), want, rtol=1e-5)  # the region rule's scores


def test_the_region_rule_is_checked_where_it_is_configured(tok, tiny_input):
    from g2p.policies import VLMPolicy

    m = load_model(ModelConfig(), seed=3).eval()
    with pytest.raises(ValueError, match="decode='beam'"):
        VLMPolicy(m, tok, tiny_input, build_history("none"), decode="beam")
    with pytest.raises(ValueError, match="pixel paradigm"):
        VLMPolicy(m, tok, InputConfig(image_size=112, paradigm="one_action"), build_history("none"), decode="region")
    with pytest.raises(ValueError, match="stop_threshold=0"):
        VLMPolicy(m, tok, tiny_input, build_history("none"), decode="region", stop_threshold=0)
    with pytest.raises(ValueError, match="digits='mean'"):
        VLMPolicy(m, tok, tiny_input, build_history("none"), digits="mean")
    with pytest.raises(ValueError, match="turns='pooled'"):
        VLMPolicy(m, tok, tiny_input, build_history("none"), turns="pooled")  # greedy has no turn threshold
    samples = [encode(tok, tiny_input, "go", _rgb(0), [], [], generate=True)]
    policy = VLMPolicy(m, tok, tiny_input, build_history("none"), decode="region", stop_threshold=1e-12)
    assert policy.decide(samples, 1) == ["500, 999"]  # P(STOP) above any threshold this low, turns at 0.5 are not


def test_grammar_allows_only_the_next_legal_tokens(tok):
    g = OutputGrammar(tok, "four_actions")
    node = g.advance(0, tok.convert_tokens_to_ids("Forward"))
    assert g.allowed(node) == [tok.convert_tokens_to_ids(",")]
    p = OutputGrammar(tok, "pixel")
    assert sorted(p.allowed(0)) == digit_token_ids(tok) and p.depth == 9


# --- whole-model behaviour --------------------------------------------------------------------
def test_tiny_model_overfits_and_generates_the_exact_strings(tok, corpus):
    torch.manual_seed(0)
    m = load_model(ModelConfig())
    m.configure(freeze_vision=True, directive=True, trajectory=True)
    data = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), rows=np.array([0, 7, 15, 30]))
    wanted = [data.answers(i)[0] for i in range(len(data))]
    assert len(set(wanted)) > 1
    batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=3e-3)
    for _ in range(60):
        logits, targets, rows = m.answer_logits(batch)
        loss = goal2pixel_loss(logits, targets, rows, digit_token_ids(tok), LossConfig())["loss"]
        opt.zero_grad(), loss.backward(), opt.step()
    prompts = collate([data.prompt(i) for i in range(len(data))], tok.pad_token_id, left_pad=True)
    assert greedy(m, prompts, tok, OutputGrammar(tok, "pixel")).texts == wanted
    assert greedy(m, prompts, tok, None, max_new_tokens=12).texts == wanted  # unconstrained too


def test_the_answer_vocabulary_loss_is_the_full_heads_softmax_over_the_answer_tokens(tok, corpus):
    """loss.vocab=answer: the logits are the full head's columns of the paradigm's answer tokens, each
    target its index there, L_CE the softmax renormalised over those columns, L_num and L_ang the same;
    trained that way the model still answers its exact strings."""
    from g2p.config import TrainConfig, identity
    assert [tok.convert_ids_to_tokens(t) for t in answer_vocabulary(tok, "pixel")] == \
        [",", *"0123456789", "\u0120", "<|im_end|>"]  # "XXX, YYY<|im_end|>": \u0120 is the space
    assert set(tok.convert_ids_to_tokens(answer_vocabulary(tok, "action_pixel_seq"))) >= {"Select", "_P", "ixel"}
    torch.manual_seed(0)
    m = load_model(ModelConfig())
    data = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), rows=np.array([0, 7, 15, 30]))
    batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
    vocab, digits = answer_vocabulary(tok, "pixel"), digit_token_ids(tok)
    with torch.no_grad():
        full, targets, rows = m.answer_logits(batch)
        small, index, rows2 = m.answer_logits(batch, vocab=torch.tensor(vocab))
    torch.testing.assert_close(small, full[:, vocab])
    assert torch.equal(torch.tensor(vocab)[index], targets) and torch.equal(rows, rows2)
    cfg = LossConfig(num_weight=3.0)
    a = goal2pixel_loss(full, targets, rows, digits, cfg)
    b = goal2pixel_loss(small, index, rows, [vocab.index(t) for t in digits], cfg)
    torch.testing.assert_close(b["ce"], torch.nn.functional.cross_entropy(full[:, vocab], index))
    assert float(b["ce"]) < float(a["ce"])  # no mass left on the other 151k tokens to pay for
    torch.testing.assert_close(b["num"], a["num"]), torch.testing.assert_close(b["ang"], a["ang"])
    with pytest.raises(ValueError, match="outside loss.vocab=answer's vocabulary"):
        m.answer_logits(batch, vocab=torch.tensor(answer_vocabulary(tok, "one_action")))
    with pytest.raises(ValueError, match="loss.vocab='digits'"):
        LossConfig(vocab="digits")
    plain_cfg, set_cfg = TrainConfig(), TrainConfig()
    set_cfg.loss.vocab = "answer"
    assert "vocab" not in identity(plain_cfg)["loss"] and identity(set_cfg)["loss"]["vocab"] == "answer"
    m.configure(freeze_vision=True, directive=True, trajectory=True)
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=3e-3)
    for _ in range(100):  # as the overfitting test above (exact there from 60 steps; here 60 and 100, not 80)
        logits, index, rows = m.answer_logits(batch, vocab=torch.tensor(vocab))
        loss = goal2pixel_loss(logits, index, rows, [vocab.index(t) for t in digits], LossConfig())["loss"]
        opt.zero_grad(), loss.backward(), opt.step()
    prompts = collate([data.prompt(i) for i in range(len(data))], tok.pad_token_id, left_pad=True)
    assert greedy(m, prompts, tok, OutputGrammar(tok, "pixel")).texts == [data.answers(i)[0] for i in range(len(data))]


def test_the_answer_vocabulary_is_refused_under_zero3_before_anything_loads(monkeypatch, tmp_path):
    """ZeRO-3 partitions the head's rows outside its forward pass, where loss.vocab=answer reads them."""
    from g2p.config import compose_config
    from g2p.train import train

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    cfg = compose_config("train", ["model=internvl3_2b", "loss.vocab=answer", f"runs={tmp_path}"])
    with pytest.raises(ValueError, match="ZeRO-3"):
        train(cfg)
    assert not any(tmp_path.iterdir())  # refused before a folder was claimed


def test_progress_monitor_reads_the_answer_state_and_regresses_distance_and_step(tok, corpus):
    torch.testing.assert_close(progress_targets(torch.tensor([5.0, 25.0]), torch.tensor([30.0, 0.0])),
                               torch.tensor([[0.5, 0.3], [1.0, 0.0]]))  # 10 m clip, steps / 100
    torch.manual_seed(0)
    m = load_model(ModelConfig())
    assert not m.progress.weight.any() and not m.progress.bias.any()  # zeros: no readout until trained
    data = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), rows=np.array([0, 7, 15]))
    index = data.table
    batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
    torch.testing.assert_close(batch["progress"], torch.tensor(index[["dist_to_goal", "step", "path_angle"]].to_numpy(),
                                                               dtype=torch.float32))
    assert "progress" not in collate([data.prompt(0)], tok.pad_token_id)  # an inference prompt has no targets
    with torch.no_grad():
        logits, targets, rows, states = m.answer_logits(batch, with_states=True)
        prompts = collate([data.prompt(i) for i in range(len(data))], tok.pad_token_id, left_pad=True)
        last = prefill(m, prompts)[3]
    torch.testing.assert_close(states, last, atol=1e-4, rtol=1e-4)  # the state decoding reads its first token from
    assert torch.equal(logits, m.answer_logits(batch)[0])
    digits, cfg = digit_token_ids(tok), LossConfig(progress_weight=2.0)
    pred = torch.tensor([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    target = progress_targets(batch["progress"][:, 0], batch["progress"][:, 1])
    parts = goal2pixel_loss(logits, targets, rows, digits, cfg, (pred, target))
    plain = goal2pixel_loss(logits, targets, rows, digits, LossConfig())
    torch.testing.assert_close(parts["prog"], ((pred - target) ** 2).mean())
    torch.testing.assert_close(parts["loss"], plain["loss"] + 2.0 * parts["prog"])
    assert float(plain["prog"]) == 0.0
    logits, targets, rows, states = m.answer_logits(batch, with_states=True)
    goal2pixel_loss(logits, targets, rows, digits, cfg, (m.progress(states), target))["loss"].backward()
    assert m.progress.weight.grad.abs().sum() > 0  # the readout learns from the zero start
    with pytest.raises(ValueError, match="needs the answer state"):
        goal2pixel_loss(logits, targets, rows, digits, cfg)
    with pytest.raises(ValueError, match="progress_weight=-1"):
        LossConfig(progress_weight=-1)


def test_heading_readout_regresses_the_paths_direction(tok, corpus, tmp_path):
    torch.testing.assert_close(heading_targets(torch.tensor([np.pi / 2, 0.0, -np.pi / 2])),
                               torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]), atol=1e-6, rtol=0)
    torch.manual_seed(0)
    m = load_model(ModelConfig())
    assert not m.heading.weight.any() and not m.heading.bias.any()
    data = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), rows=np.array([0, 7, 15]))
    index = pd.read_parquet(corpus.root / "index.parquet")
    region, angle = index.region.to_numpy(), index.path_angle.to_numpy()
    turn = (region == Region.LEFT) | (region == Region.RIGHT)
    assert turn.sum() > 10 and np.array_equal(region[turn] == Region.LEFT, angle[turn] >= 0)  # a turn's side: its sign
    assert np.all(np.abs(angle) <= np.pi) and np.abs(angle[region == Region.RGB]).mean() < np.abs(angle[turn]).mean()
    batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
    digits, cfg = digit_token_ids(tok), LossConfig(heading_weight=0.5)
    logits, targets, rows, states = m.answer_logits(batch, with_states=True)
    target = heading_targets(batch["progress"][:, 2])
    parts = goal2pixel_loss(logits, targets, rows, digits, cfg, heading=(m.heading(states), target))
    plain = goal2pixel_loss(logits, targets, rows, digits, LossConfig())
    torch.testing.assert_close(parts["head"], (target ** 2).mean())  # the zero readout's error
    torch.testing.assert_close(parts["loss"], plain["loss"] + 0.5 * parts["head"])
    assert float(parts["prog"]) == 0.0 and float(plain["head"]) == 0.0
    parts["loss"].backward()
    assert m.heading.weight.grad.abs().sum() > 0 and m.progress.weight.grad is None
    with pytest.raises(ValueError, match="heading_weight=0.5 needs"):
        goal2pixel_loss(logits, targets, rows, digits, cfg)
    with pytest.raises(ValueError, match="heading_weight=-1"):
        LossConfig(heading_weight=-1)
    # a checkpoint saved before the head existed loads with it at zero, every other weight as saved
    with torch.no_grad():
        m.heading.weight.fill_(1.0), m.progress.weight.fill_(2.0)
    m.save_pretrained(tmp_path / "ckpt")
    assert torch.equal(Goal2PixelVLM.from_pretrained(tmp_path / "ckpt").heading.weight, m.heading.weight)
    weights = load_file(tmp_path / "ckpt" / "model.safetensors")
    kept = {k: v for k, v in weights.items() if "heading" not in k}
    assert len(kept) == len(weights) - 2
    save_file(kept, tmp_path / "ckpt" / "model.safetensors", metadata={"format": "pt"})
    again, info = Goal2PixelVLM.from_pretrained(tmp_path / "ckpt", output_loading_info=True)
    assert not again.heading.weight.any() and not again.heading.bias.any()
    assert not info["missing_keys"]  # a research readout's absence is no load warning
    assert torch.equal(again.progress.weight, m.progress.weight)
    # a corpus built before the column: readable, and the heading target refuses it by name
    old = tmp_path / "old"
    shutil.copytree(corpus.root, old, symlinks=True)
    index.drop(columns="path_angle").to_parquet(old / "index.parquet", index=False)
    stale = CorpusDataset(old, tok, ModelConfig().input_config(), rows=np.array([0]))
    assert np.isnan(stale[0].progress[2])
    with pytest.raises(ValueError, match="has no path_angle|built before the column"):
        heading_targets(collate([stale[0]], tok.pad_token_id)["progress"][:, 2])


def test_side_word_readout_classifies_the_instructions_sides(tok, corpus):
    """loss.words_weight: the targets are the first four whole words left / right in order; the zero
    readout's loss is ln 3 per word; the field is in a config's identity only when set."""
    from g2p.config import TrainConfig, identity

    assert side_word_targets("Turn LEFT, then go right. Make a left turn and turn right, go left.") == (1, 2, 1, 2)
    assert side_word_targets("Walk forward, turn around and stop by the leftover bright chair.") == (0, 0, 0, 0)
    assert side_word_targets("Go right; stop.") == (2, 0, 0, 0)
    torch.manual_seed(0)
    m = load_model(ModelConfig())
    assert m.words.weight.shape == (3 * SIDE_WORDS, m.config.text_config.hidden_size) and not m.words.weight.any()
    index = pd.read_parquet(corpus.root / "index.parquet", columns=["instruction"])
    sided = np.flatnonzero(index.instruction.str.contains(r"\b(?:left|right)\b", case=False))
    data = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), rows=np.array([0, sided[0], sided[-1]]))
    batch = collate([data[i] for i in range(len(data))], tok.pad_token_id)
    expected = [side_word_targets(t) for t in data.table.instruction]
    assert batch["words"].tolist() == [list(e) for e in expected] and any(any(e) for e in expected)
    digits, cfg = digit_token_ids(tok), LossConfig(words_weight=2.0)
    logits, targets, rows, states = m.answer_logits(batch, with_states=True)
    parts = goal2pixel_loss(logits, targets, rows, digits, cfg, words=(m.words(states), batch["words"]))
    plain = goal2pixel_loss(logits, targets, rows, digits, LossConfig())
    torch.testing.assert_close(parts["words"], torch.tensor(np.log(3.0), dtype=torch.float32))  # uniform logits
    torch.testing.assert_close(parts["loss"], plain["loss"] + 2.0 * parts["words"])
    parts["loss"].backward()
    assert m.words.weight.grad.abs().sum() > 0 and m.heading.weight.grad is None
    # a confident right answer costs ~0, a confident wrong one a lot
    sure = torch.full((1, SIDE_WORDS, 3), -20.0)
    sure[0, torch.arange(SIDE_WORDS), torch.tensor([1, 2, 0, 0])] = 20.0
    assert float(side_word_loss(sure.view(1, -1), torch.tensor([[1, 2, 0, 0]]))) < 1e-6
    assert float(side_word_loss(sure.view(1, -1), torch.tensor([[2, 1, 0, 0]]))) > 10
    with pytest.raises(ValueError, match="words_weight=2.0 needs"):
        goal2pixel_loss(logits, targets, rows, digits, cfg)
    with pytest.raises(ValueError, match="words_weight=-1"):
        LossConfig(words_weight=-1)
    plain_cfg, set_cfg = TrainConfig(), TrainConfig()
    set_cfg.loss.words_weight = 1.0
    assert "words_weight" not in identity(plain_cfg)["loss"] and identity(set_cfg)["loss"]["words_weight"] == 1.0
    assert "heading_weight" in identity(plain_cfg)["loss"]  # the other fields are keyed as before


def test_side_words_ahead_follow_the_walks_turns(tok, corpus):
    """loss.words_from=ahead: a sample's side words start after the worded turns its walk has passed
    (a suffix of the instruction's, moving on along the walk), on a hand-made path too; keyed when set."""
    from g2p.config import TrainConfig, identity
    from g2p.data.instructions import worded_turns

    assert side_word_targets("turn left, go right, turn left", made=1) == (2, 1, 0, 0)
    assert side_word_targets("turn left", made=3) == (0, 0, 0, 0)
    # north 6 m (heading 0 walks -z), a left turn (to -x), 6 m, a right turn (back to -z), 6 m
    leg = lambda a, b: np.linspace(a, b, 25)[1:]
    path = np.vstack([[[0, 0, 0]], leg([0, 0, 0], [0, 0, -6]), leg([0, 0, -6], [-6, 0, -6]), leg([-6, 0, -6], [-6, 0, -12])])
    at, sides = worded_turns(path)
    assert sides.tolist() == [1, 2] and np.allclose(at, [5.0, 11.0], atol=0.6), at  # seen ~1 m before each corner
    back = np.vstack([[[0, 0, 0]], leg([0, 0, 0], [0, 0, -6]), leg([0, 0, -6], [-1, 0, -6]), leg([-1, 0, -6], [-1, 0, 0])])
    assert worded_turns(back)[1].tolist() == []  # a U-turn is "turn around": no side word
    first = CorpusDataset(corpus.root, tok, ModelConfig().input_config())
    ahead = CorpusDataset(corpus.root, tok, ModelConfig().input_config(), words_from="ahead")
    moved = False
    for eid, rows in first.table.groupby("episode_id").groups.items():
        text = first.table.instruction[rows[0]]
        n = len(re.findall(r"\b(?:left|right)\b", text, flags=re.I))
        made = []
        for i in sorted(rows, key=lambda i: first.table.step[i]):
            assert first.side_words(int(i)) == side_word_targets(text)
            made.append(next(k for k in range(n + 1) if side_word_targets(text, k) == ahead.side_words(int(i))))
        assert made == sorted(made) and made[0] == 0  # the instruction's words from the k-th: never back
        moved |= made[-1] > 0
    assert moved  # some walk passes a worded turn
    assert ahead[0].words == ahead.side_words(0)
    with pytest.raises(ValueError, match="words_from='later'"):
        LossConfig(words_from="later")
    plain_cfg, set_cfg = TrainConfig(), TrainConfig()
    set_cfg.loss.words_from = "ahead"
    assert "words_from" not in identity(plain_cfg)["loss"] and identity(set_cfg)["loss"]["words_from"] == "ahead"


def test_dataset_sample_matches_the_corpus(tok, corpus):
    for strategy, overlay in (("vikeymem", True), ("vikeymem", False), ("uniform", True)):
        cfg = ModelConfig().input_config(overlay=overlay)
        data = CorpusDataset(corpus.root, tok, cfg, build_history(strategy, max_images=3))
        dots = [sum(map(len, data.dots(j))) for j in range(len(data))]
        i = int(np.argmax(dots))  # the row with the most trajectory dots on its history frames
        assert dots[i] > 0
        e = data[i]
        assert e.n_images == 1 + len(data.history(i)) and 0 < len(data.history(i)) <= 3
        assert tok.decode(e.labels[e.labels != IGNORE]) == data.table["target_pixel"][i] + "<|im_end|>"
        assert e.image_flags[1:, :, TRAJECTORY].any() == overlay


def test_the_tiny_language_model_widens_and_deepens_and_a_checkpoint_must_match(tok, tiny_input, tmp_path):
    m = load_model(ModelConfig(text_hidden=192, text_layers=3))
    t = m.config.text_config
    assert (t.hidden_size, t.num_hidden_layers, t.num_attention_heads, t.num_key_value_heads, t.intermediate_size) == \
        (192, 3, 6, 3, 768)
    b = collate([encode(tok, tiny_input, "go", _rgb(0), [], [], generate=True)], tok.pad_token_id, left_pad=True)
    assert parse_output("pixel", greedy(m, b, tok, OutputGrammar(tok, "pixel")).texts[0]).ok
    m.save_pretrained(tmp_path)
    again = load_model(ModelConfig(path=str(tmp_path), text_hidden=192, text_layers=3))
    assert again.config.text_config.hidden_size == 192
    with pytest.raises(ValueError, match="hidden 192 but the config says model.text_hidden=128"):
        load_model(ModelConfig(path=str(tmp_path), text_hidden=128))
    with pytest.raises(ValueError, match="multiple of 64"):
        ModelConfig(text_hidden=100)


def test_save_load_round_trip_and_plain_internvl_checkpoints(tok, tiny_input, tmp_path):
    m = load_model(ModelConfig())
    with torch.no_grad():
        m.semantic.directive.copy_(torch.randn(128))
    b = collate([encode(tok, tiny_input, "go", _rgb(), [_rgb(1)], [np.array([[9.0, 9.0]])], answers=("111, 222",))],
                tok.pad_token_id)
    m.save_pretrained(tmp_path / "g2p")
    again = load_model(ModelConfig(path=str(tmp_path / "g2p")))
    with torch.no_grad():
        assert torch.equal(m.answer_logits(b)[0], again.answer_logits(b)[0])
    plain = InternVLForConditionalGeneration(tiny_config())  # an InternVL3-format checkpoint without our vectors
    plain.save_pretrained(tmp_path / "internvl")
    loaded = load_model(ModelConfig(path=str(tmp_path / "internvl")))
    assert not loaded.semantic.directive.any() and not loaded.semantic.trajectory.any()
    with torch.no_grad():
        ref = plain(input_ids=b["input_ids"], pixel_values=b["pixel_values"], attention_mask=b["attention_mask"]).logits
        ours, _, _ = loaded.answer_logits(b)
    where = b["labels"][0, 1:] != IGNORE
    torch.testing.assert_close(ours, ref[0, :-1][where])
    with pytest.raises(FileNotFoundError, match="no config.json"):
        load_model(ModelConfig(path=str(tmp_path / "missing")))


# --- held-out curve ---------------------------------------------------------------------------
REGION_NAMES = {r.name for r in Region}


def test_constant_baseline_answers_the_training_mode_with_the_median_forward_pixel():
    import pandas as pd

    train = pd.DataFrame({"region": [0, 0, 0, 1, 3], "u": [400, 500, 900, 0, 500], "v": [600, 700, 800, 500, 999],
                          "action": [1, 1, 1, 2, 0]})
    held = pd.DataFrame({"region": [0, 0, 2, 3], "u": [500, 800, 999, 500], "v": [700, 300, 500, 999],
                         "action": [1, 1, 3, 0]})
    b = constant_baseline(train, held, "pixel")
    assert b["region"] == "RGB" and b["coord"] == [500.0, 700.0] and b["region_acc"] == 0.5
    assert b["coord_err"] == pytest.approx((0 + 500) / 2)  # |(500,700)-(500,700)| = 0, |(500,700)-(800,300)| = 500
    a = constant_baseline(train, held, "one_action")  # decisions from the next action: Forward x3 of 5
    assert a["region"] == "RGB" and a["region_acc"] == 0.5 and "coord_err" not in a
    # three label regions present (RGB, RIGHT, STOP): the constant recalls one of them fully
    assert b["region_balanced"] == pytest.approx(1 / 3) and b["stop_auc"] == b["turn_auc"] == b["side_auc"] == 0.5
    assert "stop_auc" not in a


def test_roc_auc_and_balanced_accuracy_by_hand():
    # positives 0.9, 0.4; negatives 0.8, 0.1, 0.4: pairs won 0.9>0.8, 0.9>0.1, 0.9>0.4, 0.4>0.1, 0.4=0.4 (half)
    assert roc_auc(np.array([0.9, 0.8, 0.4, 0.1, 0.4]), np.array([1, 0, 1, 0, 0])) == pytest.approx(4.5 / 6)
    assert roc_auc(np.array([3.0, 2.0]), np.array([True, False])) == 1.0
    assert np.isnan(roc_auc(np.array([1.0, 2.0]), np.array([False, False])))
    assert roc_auc(np.full(4, 0.2), np.array([1, 0, 0, 1])) == 0.5  # a constant score: chance
    # resampling whole episodes: a separates (AUC 1), b inverts (0), both pooled 0.75 (3 of 4 pairs)
    scores, pos, eps = np.array([0.9, 0.1, 0.2, 0.8]), np.array([1, 0, 1, 0]), np.array(["a", "a", "b", "b"])
    assert roc_auc(scores, pos) == 0.75 and auc_interval(scores, pos, eps) == [0.0, 1.0]
    assert auc_interval(scores[:2], pos[:2], eps[:2]) == [1.0, 1.0]
    # an episode of positives alone: resamples of it alone are skipped, the rest separate perfectly
    assert auc_interval(np.array([0.9, 0.7, 0.1]), np.array([1, 1, 0]), np.array(["a", "b", "b"])) == [1.0, 1.0]
    assert np.isnan(auc_interval(np.array([0.3]), np.array([1]), np.array(["a"]))).all()
    assert np.isnan(auc_interval(np.array([]), np.array([], dtype=bool), np.array([], dtype=str))).all()  # no turns
    # directive AUCs: STOP ranks its two stops above the rest (1.0); a sample without turns has no side AUC
    p = np.array([[0.1, 0.1, 0.8], [0.2, 0.1, 0.6], [0.3, 0.3, 0.1], [0.1, 0.1, 0.2]])
    labels = np.array([Region.STOP, Region.STOP, Region.RGB, Region.RGB])
    aucs = directive_aucs(p, labels, np.array(["a", "a", "b", "b"]))
    assert aucs["stop_auc"] == 1.0 and np.isnan(aucs["side_auc"]) and np.isnan(aucs["side_auc_ci"]).all()
    # labels 0,0,0,1,3: class 0 recall 2/3, class 1 recall 1, class 3 recall 0
    assert balanced_accuracy(np.array([0, 0, 1, 1, 1]), np.array([0, 0, 0, 1, 3])) == pytest.approx((2 / 3 + 1 + 0) / 3)


def test_heldout_scores_the_greedy_answers_against_the_labels(corpus, tok):
    """An untrained model answers something for every sample; the scores follow from its answers."""
    icfg = InputConfig(paradigm="pixel")
    h = HeldOut.sample(corpus.root, 6, 0, lambda rows: CorpusDataset(corpus.root, tok, icfg, rows=rows))
    assert len(h.table) == 6 and list(h.table.index) == list(range(6))
    out = h.evaluate(load_model(ModelConfig()), tok)
    assert out["samples"] == 6 and out["parse_fail"] == 0 and sum(out["answered"].values()) == 6
    texts = [greedy(load_model(ModelConfig()), collate([h.dataset.prompt(i)], tok.pad_token_id, left_pad=True), tok,
                    OutputGrammar(tok, "pixel")).texts[0] for i in range(6)]
    coords = np.array([parse_output("pixel", t).coord for t in texts], dtype=float)
    regions = icfg.canvas.region(coords.astype(int))
    assert out["region_acc"] == pytest.approx(np.mean(regions == h.table["region"].to_numpy()))
    fw = (h.table["region"] == Region.RGB).to_numpy()
    want = np.linalg.norm(coords[fw] - h.table.loc[fw, ["u", "v"]].to_numpy(), axis=1).mean()
    assert out["coord_err"] == pytest.approx(want)
    # the mean pixel, one sample at a time: each number the mean of its leading digit inside the image
    m, digits, err = load_model(ModelConfig()).eval(), digit_token_ids(tok), []
    (lo_x, lo_y), (hi_x, hi_y) = icfg.canvas.rgb_cells
    for i in np.flatnonzero(fw):
        b = collate([h.dataset.prompt(int(i))], tok.pad_token_id, left_pad=True)
        with torch.no_grad():
            z = m.lm_head(prefill(m, b)[3])[0, digits]
            x = int(z[lo_x // 100:hi_x // 100 + 1].softmax(-1) @ (torch.arange(lo_x // 100, hi_x // 100 + 1) * 100.0 + 50))
            x = min(max(x, lo_x), hi_x)
            ids = torch.tensor(tok(f"{x:03d}, ", add_special_tokens=False)["input_ids"])
            whole = {k: v for k, v in b.items()}
            whole["input_ids"] = torch.cat([b["input_ids"], ids[None]], 1)
            whole["attention_mask"] = torch.cat([b["attention_mask"], torch.ones(1, len(ids), dtype=torch.long)], 1)
            zy = m.lm_head(prefill(m, whole)[3])[0, digits]
            y = int(zy[lo_y // 100:hi_y // 100 + 1].softmax(-1) @ (torch.arange(lo_y // 100, hi_y // 100 + 1) * 100.0 + 50))
            y = min(max(y, lo_y), hi_y)
        err.append(np.linalg.norm(np.array([x, y]) - h.table.loc[i, ["u", "v"]].to_numpy(dtype=float)))
    assert len(err) == fw.sum() > 0 and out["mean_coord_err"] == pytest.approx(np.mean(err), rel=1e-6)
    labels = h.table["region"].to_numpy()
    assert out["region_balanced"] == pytest.approx(balanced_accuracy(regions, labels))
    # the directive answers' probabilities, one sample at a time (no batch padding), as the region rule scores them
    codes = ["000, 500", "999, 500", "500, 999"]
    p = np.exp(np.stack([answer_scores(m, prefill(m, collate([h.dataset.prompt(i)], tok.pad_token_id, left_pad=True)),
                                       tok, OutputGrammar(tok, "pixel"), codes)[0].numpy() for i in range(6)]))
    assert out["stop_auc"] == pytest.approx(roc_auc(p[:, 2], labels == Region.STOP), nan_ok=True)
    assert out["turn_auc"] == pytest.approx(roc_auc(p[:, 0] + p[:, 1], np.isin(labels, [1, 2])), nan_ok=True)
    turn = np.isin(labels, [1, 2])  # the side: left over right among the turn samples
    assert out["side_auc"] == pytest.approx(roc_auc(p[turn, 0] / (p[turn, 0] + p[turn, 1]), labels[turn] == 1),
                                            nan_ok=True)
    for name in ("stop", "turn", "side"):  # the interval resamples the sample's episodes
        lo, hi = out[f"{name}_auc_ci"]
        assert (np.isnan(lo) and np.isnan(hi)) or 0.0 <= lo <= hi <= 1.0


# --- training entry point ---------------------------------------------------------------------
def test_config_typos_fail_at_composition():
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        from g2p.config import register_configs
        register_configs()
        cfg = compose("train", overrides=["model=internvl3_2b", "loss=no_angular", "embedding=no_directive"])
        assert cfg.model.image_size == 448 and cfg.loss.ang_weight == 0 and not cfg.embedding.directive
        assert OmegaConf.to_object(cfg).model.lr == 2e-5
        with pytest.raises(ConfigCompositionException, match="model/tny"):
            compose("train", overrides=["model=tny"])
        with pytest.raises(ConfigCompositionException, match="lr"):
            compose("train", overrides=["train.lr=3"])


def test_warmup_is_a_ratio_of_the_steps(tmp_path):
    """train.warmup_ratio goes to transformers as a ratio (< 1), never as a step count."""
    from transformers import TrainingArguments

    from g2p.config import TrainConfig
    from g2p.train import train

    args = TrainingArguments(output_dir=str(tmp_path), warmup_steps=TrainConfig().train.warmup_ratio, report_to="none")
    assert args.get_warmup_steps(1000) == 30  # 3 % of 1,000 steps (App. B)
    cfg = TrainConfig(out=str(tmp_path / "t"))
    cfg.train.warmup_ratio = 1.0  # would be read as one warm-up step
    with pytest.raises(ValueError, match=r"train.warmup_ratio=1.0 must be a fraction"):
        train(cfg)


def _train_cmd(corpus, out, **over):
    args = {"corpus": str(corpus.root), "heldout_corpus": str(corpus.root), "train.heldout_samples": 4,
            "train.heldout_points": 8,
            "out": str(out), "train.max_steps": 8, "train.save_steps": 2,
            "train.batch_size": 2, "train.wandb": "disabled", "train.workers": 0, "train.progress": "false", **over}
    return [sys.executable, "-m", "g2p.train", *(f"{k}={v}" for k, v in args.items())]


def test_killed_training_resumes_to_the_same_weights(corpus, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run(_train_cmd(corpus, tmp_path / "a", **{"train.wandb": "offline"}), check=True, env=env,
                   capture_output=True)
    rec = json.loads((tmp_path / "a" / "train_record.json").read_text())
    assert rec["steps"] == 8 and rec["samples_seen"] == 16 and rec["resumed_from"] is None
    assert rec["image_tokens_seen"] == 16 * rec["images_seen"] and rec["device_hours"] > 0
    assert rec["last_log"] is None or {"loss_ce", "loss_num", "loss_ang"} <= set(rec["last_log"])
    assert list((tmp_path / "a" / "wandb").glob("offline-run-*"))  # offline wandb run, to sync later
    assert [p["step"] for p in rec["heldout"]] == list(range(9))  # a point before step 1, then every step of 8
    assert {p["samples"] for p in rec["heldout"]} == {4} and rec["heldout_baseline"]["region"] in REGION_NAMES

    proc = subprocess.Popen(_train_cmd(corpus, tmp_path / "b"), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    first = tmp_path / "b" / "checkpoint-2" / "trainer_state.json"
    deadline = time.time() + 120
    while not first.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "b" / "train_record.json").exists(), "the run finished before it could be killed"
    done = subprocess.run(_train_cmd(corpus, tmp_path / "b"), env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    resumed = json.loads((tmp_path / "b" / "train_record.json").read_text())
    assert resumed["resumed_from"] is not None and resumed["samples_seen"] == 16
    a, b = (load_file(tmp_path / r / "model" / "model.safetensors") for r in ("a", "b"))
    curve = [(p["step"], p["region_acc"], p["coord_err"]) for p in rec["heldout"]]
    assert [(p["step"], p["region_acc"], p["coord_err"]) for p in resumed["heldout"]] == curve  # one point per step
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    again = subprocess.run(_train_cmd(corpus, tmp_path / "b"), env=env, capture_output=True, text=True)
    assert "trained 8 steps" in again.stdout  # the finished record is returned, nothing retrained
    assert json.loads((tmp_path / "b" / "train_record.json").read_text())["wall_s"] == resumed["wall_s"]
    other = subprocess.run(_train_cmd(corpus, tmp_path / "b", **{"train.max_steps": 9}), env=env, capture_output=True,
                           text=True)
    assert other.returncode != 0 and "another configuration" in other.stderr  # never resumes another config's run


def test_training_with_both_readouts_logs_and_trains_them(corpus, tmp_path):
    """loss.progress_weight, loss.heading_weight and loss.words_weight through the Trainer: each part
    logged, each head moved off its zero start; without them no part is logged and every head stays zero."""
    from g2p.config import TrainConfig
    from g2p.model.vlm import Goal2PixelVLM
    from g2p.train import train

    for name, weights in (("on", (1.0, 1.0, 1.0)), ("off", (0.0, 0.0, 0.0))):
        cfg = TrainConfig(corpus=str(corpus.root), heldout_corpus=str(corpus.root), out=str(tmp_path / name))
        cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
        cfg.loss.progress_weight, cfg.loss.heading_weight, cfg.loss.words_weight = weights
        s = cfg.train
        s.max_steps, s.batch_size, s.workers, s.wandb, s.progress, s.heldout_samples, s.logging_steps = \
            3, 2, 0, "disabled", False, 0, 1
        train(cfg)
        curve = json.loads((tmp_path / name / "train_record.json").read_text())["loss_curve"]
        m = Goal2PixelVLM.from_pretrained(tmp_path / name / "model")
        logged = {"loss_prog", "loss_head", "loss_words"} & set(curve[-1])
        if name == "on":
            assert logged == {"loss_prog", "loss_head", "loss_words"} and curve[0]["loss_head"] > 0
            assert abs(curve[0]["loss_words"] - np.log(3.0)) < 0.05  # the zero readout's first batch
            assert m.progress.weight.any() and m.heading.weight.any() and m.words.weight.any()
        else:
            assert not logged and not m.progress.weight.any() and not m.heading.weight.any()
            assert not m.words.weight.any()


def test_a_training_with_the_answer_vocabulary_takes_its_cross_entropy_over_13_tokens(corpus, tmp_path):
    """loss.vocab=answer through the Trainer: the first batch's L_CE is about ln 13 (a random head over the
    pixel paradigm's 13 answer tokens), the paper's about ln 151,674; the record says which."""
    from g2p.config import TrainConfig
    from g2p.train import train

    first = {}
    for vocab in ("full", "answer"):
        cfg = TrainConfig(corpus=str(corpus.root), out=str(tmp_path / vocab))
        cfg.paradigm.name, cfg.history.name, cfg.loss.vocab = "pixel", "vikeymem", vocab
        s = cfg.train
        s.max_steps, s.batch_size, s.workers, s.wandb, s.progress, s.heldout_samples, s.logging_steps = \
            1, 2, 0, "disabled", False, 0, 1
        record = train(cfg)
        assert record["config"]["loss"]["vocab"] == vocab
        first[vocab] = record["loss_curve"][0]["loss_ce"]
    assert abs(first["answer"] - np.log(13)) < 1.0 and abs(first["full"] - np.log(151_674)) < 2.0


def test_each_training_of_one_process_has_its_own_wandb_run(corpus, tmp_path):
    """A sweep's warm worker trains one row after another in one process: each run gets its own
    offline wandb run in its own folder (transformers' callback never closes the run it opens)."""
    from g2p.config import TrainConfig
    from g2p.train import train

    for name in ("a", "b"):
        cfg = TrainConfig(corpus=str(corpus.root), heldout_corpus=str(corpus.root), out=str(tmp_path / name))
        cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
        s = cfg.train
        s.max_steps, s.batch_size, s.workers, s.wandb, s.progress, s.heldout_samples = 1, 2, 0, "offline", False, 0
        train(cfg)
    for name in ("a", "b"):
        runs = list((tmp_path / name / "wandb").glob("offline-run-*"))
        assert len(runs) == 1, (name, runs)
        assert list(runs[0].glob("*.wandb"))  # the run's own log file, closed
