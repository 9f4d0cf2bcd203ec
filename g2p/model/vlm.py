"""The Goal2Pixel VLM: InternVL3 with visual semantic embeddings (Sec. 3.3.1, App. B).

:class:`Goal2PixelVLM` *is* a ``transformers.InternVLForConditionalGeneration`` (so real
InternVL3 ``-hf`` checkpoints load into it, and ``save_pretrained`` / ``from_pretrained``
round-trip it) with two extra learnable vectors in the language model's width: the
*directive* embedding, added to the visual tokens of the current image that overlap a
directive region, and the *trajectory* embedding, added to history-image tokens that contain
trajectory dots (:mod:`g2p.model.inputs` computes which). Both start at zero, so a freshly
loaded checkpoint behaves exactly like InternVL3. They act wherever visual tokens are
embedded, i.e. in training and in generation alike (:meth:`Goal2PixelVLM.embed`).

Presets (``conf/model/*.yaml``):

============  ===============================================================  ==========
``tiny``      built offline by :func:`tiny_config`: 2-layer ViT (hidden 64, patch  CPU tests,
              14, 112 px -> 16 tokens per image), 2-layer Qwen2 (hidden 128, GQA    laptop runs
              4/2 heads; ``model.text_hidden`` / ``model.text_layers`` widen or deepen it);
              0.68 M parameters besides the 19.4 M of (tied) token
              embeddings; the real 151,674-token vocabulary
``internvl3_2b``  ``OpenGVLab/InternVL3-2B-hf`` (or a local copy): 448 px, 256       cluster
              tokens per image, vision encoder frozen, LLM + projector trained, bf16
``internvl3_8b``  ``OpenGVLab/InternVL3-8B-hf``, likewise                          cluster
============  ===============================================================  ==========
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from transformers import InternVLConfig, InternVLForConditionalGeneration
from transformers import initialization as init

from g2p.model.configs import ModelConfig
from g2p.model.inputs import DIRECTIVE, IGNORE, TRAJECTORY
from g2p.model.losses import SIDE_WORDS
from g2p.model.tokenizer import IMAGE_TOKEN_ID, VOCAB_SIZE


# The published InternVL3 architectures (model cards: InternViT-300M-448px-V2.5 + Qwen2.5-1.5B /
# -7B; 448 px, patch 14, pixel shuffle 0.5 -> 256 tokens per image, LayerNorm-MLP projector).
# transformers' InternVLVisionConfig defaults are InternViT-300M-448px-V2.5.
PUBLISHED = {
    "internvl3_2b": dict(hidden_size=1536, intermediate_size=8960, num_hidden_layers=28, num_attention_heads=12,
                         num_key_value_heads=2),
    "internvl3_8b": dict(hidden_size=3584, intermediate_size=18944, num_hidden_layers=28, num_attention_heads=28,
                         num_key_value_heads=4),
}
VISION = dict(hidden_size=1024, intermediate_size=4096, num_hidden_layers=24, num_attention_heads=16)


def published_config(name: str, text_layers: int | None = None, vision_layers: int | None = None,
                     tie_word_embeddings: bool = False) -> InternVLConfig:
    """The architecture of a cluster preset, optionally with fewer layers (random weights, for
    checking on CPU that the presets line up without downloading anything)."""
    text = {**PUBLISHED[name], "model_type": "qwen2", "vocab_size": VOCAB_SIZE, "max_position_embeddings": 32768,
            "rope_parameters": {"rope_theta": 1_000_000.0, "rope_type": "default"},
            "tie_word_embeddings": tie_word_embeddings}
    if text_layers is not None:
        text["num_hidden_layers"] = text_layers
    vision = {**VISION, "image_size": 448, "patch_size": 14}
    if vision_layers is not None:
        vision["num_hidden_layers"] = vision_layers
    return InternVLConfig(vision_config=vision, text_config=text, image_token_id=IMAGE_TOKEN_ID, image_seq_length=256,
                          downsample_ratio=0.5, tie_word_embeddings=tie_word_embeddings)


def check_architecture(name: str, config: InternVLConfig) -> None:
    """A checkpoint given to a cluster preset must have that preset's widths (an 8B checkpoint
    under ``model=internvl3_2b`` would train and be reported as the 2B)."""
    if name not in PUBLISHED:
        return
    want = {**{f"text_config.{k}": v for k, v in PUBLISHED[name].items() if k != "num_hidden_layers"},
            **{f"vision_config.{k}": v for k, v in VISION.items() if k != "num_hidden_layers"}}
    have = {k: getattr(getattr(config, k.split(".")[0]), k.split(".")[1]) for k in want}
    if diff := {k: (have[k], v) for k, v in want.items() if have[k] != v}:
        raise ValueError(f"model={name}: the checkpoint's architecture is not {name}'s: "
                         + ", ".join(f"{k} {a} (expected {b})" for k, (a, b) in diff.items()))


def tiny_config(image_size: int = 112, patch_size: int = 14, text_hidden: int | None = None,
                text_layers: int | None = None) -> InternVLConfig:
    """The InternVL3 architecture at toy width (see the module table); ``text_hidden`` /
    ``text_layers`` widen or deepen its language model (heads of 32 dimensions, GQA 2:1, MLP 4x)."""
    vision = dict(hidden_size=64, num_hidden_layers=2, num_attention_heads=2, intermediate_size=256,
                  image_size=image_size, patch_size=patch_size)
    hidden = text_hidden or 128
    text = dict(model_type="qwen2", vocab_size=VOCAB_SIZE, hidden_size=hidden, num_hidden_layers=text_layers or 2,
                num_attention_heads=hidden // 32, num_key_value_heads=hidden // 64, intermediate_size=4 * hidden,
                max_position_embeddings=8192, tie_word_embeddings=True)
    tokens = (image_size // patch_size // 2) ** 2
    return InternVLConfig(vision_config=vision, text_config=text, image_token_id=IMAGE_TOKEN_ID,
                          image_seq_length=tokens, tie_word_embeddings=True)


class SemanticEmbeddings(nn.Module):
    """The learnable directive and trajectory embeddings of Sec. 3.3.1."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.directive = nn.Parameter(torch.zeros(hidden))
        self.trajectory = nn.Parameter(torch.zeros(hidden))

    def forward(self, flags: torch.Tensor) -> torch.Tensor:
        """``flags (N, 2)`` bool -> the ``(N, hidden)`` offsets to add to those visual tokens."""
        f = flags.to(self.directive.dtype)
        return f[:, DIRECTIVE:DIRECTIVE + 1] * self.directive + f[:, TRAJECTORY:TRAJECTORY + 1] * self.trajectory


class Goal2PixelVLM(InternVLForConditionalGeneration):
    # the research readouts start at zero wherever a checkpoint lacks them (one saved before they existed,
    # or a pretrained InternVL3): not worth a load report's warning
    READOUTS = ("progress", "heading", "words")
    _keys_to_ignore_on_load_missing = [rf"^({'|'.join(READOUTS)})\."]

    def __init__(self, config: InternVLConfig) -> None:
        super().__init__(config)
        self.semantic = SemanticEmbeddings(config.text_config.hidden_size)
        # the progress monitor's, the heading and the side-word readouts (loss.progress_weight,
        # loss.heading_weight, loss.words_weight: research options; zero and unused otherwise)
        with torch.random.fork_rng(devices=[]):  # their construction draws nothing from the seeded generator
            self.progress = nn.Linear(config.text_config.hidden_size, 2)
            self.heading = nn.Linear(config.text_config.hidden_size, 2)
            self.words = nn.Linear(config.text_config.hidden_size, 3 * SIDE_WORDS)  # loss.words_weight
        self.post_init()

    def _init_weights(self, module: nn.Module) -> None:
        super()._init_weights(module)
        if isinstance(module, SemanticEmbeddings):  # also for checkpoints that lack them
            init.zeros_(module.directive)
            init.zeros_(module.trajectory)
        if any(module is getattr(self, name, None) for name in self.READOUTS):
            # zeros: no random draw, so the other weights are unchanged (also for checkpoints that lack them)
            init.zeros_(module.weight)
            init.zeros_(module.bias)

    def configure(self, freeze_vision: bool, directive: bool, trajectory: bool, freeze_embeddings: bool = False,
                  sparse_lookup_grad: bool = False) -> None:
        """Which parameters train: the vision tower unless frozen (App. B freezes it), the token
        embeddings (tied to the output head) unless frozen, and each semantic embedding only when
        its ablation switch is on.

        ``sparse_lookup_grad``: the input lookup's gradient as a sparse tensor (the rows of the
        few hundred tokens a batch holds) instead of a dense zero-filled copy of the 151k-row
        table that autograd then adds to the tied output head's dense gradient. The summed
        gradient is the same dense tensor (the optimizer sees no difference); on one CPU core
        a ``tiny`` step is 11-20 % faster. Off on GPUs (ZeRO and DDP take dense gradients only), and
        where the table is not tied to the head (an untied table's gradient would stay sparse,
        which gradient clipping and fused AdamW refuse)."""
        self.model.vision_tower.requires_grad_(not freeze_vision)
        self.get_input_embeddings().requires_grad_(not freeze_embeddings)
        tied = self.get_output_embeddings() is not None and \
            self.get_output_embeddings().weight is self.get_input_embeddings().weight
        self.get_input_embeddings().sparse = sparse_lookup_grad and tied and not freeze_embeddings
        self.semantic.directive.requires_grad_(directive)
        self.semantic.trajectory.requires_grad_(trajectory)

    def embed(self, input_ids: torch.Tensor, pixel_values: torch.Tensor, image_flags: torch.Tensor,
              image_features: torch.Tensor | None = None) -> torch.Tensor:
        """Token embeddings with every ``<IMG_CONTEXT>`` replaced by its visual token plus its
        semantic embeddings. Images (and ``image_flags`` rows) are in the order their tokens
        appear in the row-major flattened batch (:func:`g2p.model.inputs.collate`).
        ``image_features``: the images' :meth:`visual_features`, already computed (the
        evaluation's cache of repeated history frames); else they are computed here."""
        embeds = self.get_input_embeddings()(input_ids)
        feats = self.visual_features(pixel_values) if image_features is None else image_features
        feats = feats.reshape(-1, feats.shape[-1]) + self.semantic(image_flags)
        slots = input_ids == self.config.image_token_id
        if int(slots.sum()) != len(feats):
            raise ValueError(f"{int(slots.sum())} image-token slots for {len(feats)} visual tokens; the prompt and the "
                             f"model's image size disagree")
        return embeds.masked_scatter(slots.unsqueeze(-1), feats.to(embeds.dtype))

    def visual_features(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """``(N, tokens_per_image, hidden)``: the vision tower and projector on ``N`` images,
        before the semantic embeddings (which depend on the prompt's layout, not the image)."""
        return self.get_image_features(pixel_values=pixel_values.to(self.dtype)).pooler_output

    def answer_logits(self, batch: dict[str, torch.Tensor], with_states: bool = False,
                      vocab: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
        """Next-token logits at every supervised position only (the vocabulary is 151k wide,
        so full-sequence logits are never formed): ``(logits (M, V), targets (M,), row (M,))``;
        with ``with_states`` also each row's answer state ``(B, hidden)``, the last hidden state at
        its first supervised position (where the first answer token is read). ``vocab`` (sorted
        token ids, ``loss.vocab=answer``): the head's rows of those tokens only, ``logits (M,
        len(vocab))``, and each target as its index in ``vocab``; a target outside it is refused."""
        hidden = self.model.language_model(inputs_embeds=self.embed(batch["input_ids"], batch["pixel_values"],
                                                                    batch["image_flags"]),
                                           attention_mask=batch["attention_mask"]).last_hidden_state
        labels = batch["labels"][:, 1:]
        where = labels != IGNORE
        rows = torch.arange(len(labels), device=labels.device)[:, None].expand_as(labels)[where]
        read, targets = hidden[:, :-1][where], labels[where]
        if vocab is None:
            out = self.lm_head(read), targets, rows
        else:
            index = torch.searchsorted(vocab, targets).clamp(max=len(vocab) - 1)
            if not torch.equal(vocab[index], targets):
                bad = sorted(set(targets[vocab[index] != targets].tolist()))
                raise ValueError(f"answer tokens {bad} are outside loss.vocab=answer's vocabulary {vocab.tolist()}: "
                                 "the corpus's answers are not the paradigm's language (train on this paradigm's "
                                 "corpus, or loss.vocab=full)")
            out = read @ self.lm_head.weight[vocab].T, index, rows
        if not with_states:
            return out
        return (*out, hidden[torch.arange(len(labels), device=labels.device), where.int().argmax(1)])


def load_model(cfg: ModelConfig, seed: int = 0) -> Goal2PixelVLM:
    """Build (tiny) or load (checkpoint) the model of a preset; a checkpoint written by
    ``save_pretrained`` of a Goal2Pixel run loads the same way."""
    dtype = getattr(torch, cfg.dtype)
    if cfg.path is None:
        torch.manual_seed(seed)
        model = Goal2PixelVLM(tiny_config(cfg.image_size, cfg.patch_size, cfg.text_hidden, cfg.text_layers)).to(dtype)
        if cfg.freeze_embeddings:  # frozen random rows must separate the tokens at the tied output head by themselves
            nn.init.normal_(model.get_input_embeddings().weight, std=model.config.text_config.hidden_size ** -0.5)
        return model
    src = Path(cfg.path)
    if src.is_absolute() and not (src / "config.json").exists():
        raise FileNotFoundError(f"model.path={cfg.path} has no config.json; point it at an InternVL3 -hf checkpoint "
                                f"folder (or a hub id such as OpenGVLab/InternVL3-2B-hf where the hub is reachable)")
    config = InternVLConfig.from_pretrained(cfg.path)
    check_architecture(cfg.name, config)  # before reading gigabytes of weights
    for key, want, have in (("text_hidden", cfg.text_hidden, config.text_config.hidden_size),
                            ("text_layers", cfg.text_layers, config.text_config.num_hidden_layers)):
        if want is not None and want != have:
            raise ValueError(f"checkpoint {cfg.path} has a language model of {key.split('_')[1]} {have} but the config "
                             f"says model.{key}={want}; point at the checkpoint trained with it or drop the override")
    model = Goal2PixelVLM.from_pretrained(cfg.path, config=config, dtype=dtype)
    if model.config.vision_config.image_size[0] != cfg.image_size:
        raise ValueError(f"checkpoint {cfg.path} uses {model.config.vision_config.image_size[0]} px images but the "
                         f"preset says model.image_size={cfg.image_size}")
    return model
