"""The ``model`` and ``loss`` groups' schemas (``conf/model``, ``conf/loss``): plain dataclasses
without torch or transformers, so composing a sweep's configs (:mod:`g2p.config`) imports
neither; :mod:`g2p.model.vlm` and :mod:`g2p.model.losses` build from them."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from g2p.model.inputs import InputConfig

WORDS_FROM = ("instruction", "ahead")  # loss.words_from: where the side-word readout's words start
VOCABS = ("full", "answer")  # loss.vocab: the tokens L_CE's softmax runs over


@dataclass
class ModelConfig:
    """A model preset (``conf/model``). ``path`` is a local folder or hub id of an InternVL3
    ``-hf`` checkpoint; ``None`` builds the tiny architecture from :func:`tiny_config` with
    random weights. ``lr`` is the preset's learning rate, ``deepspeed`` its ZeRO config."""

    name: str = "tiny"
    path: str | None = None
    image_size: int = 112
    patch_size: int = 14
    freeze_vision: bool = True
    freeze_embeddings: bool = False  # the (tied) token embeddings: 19.4 M of tiny's 20 M parameters
    prompt: str = "v1"  # the prompt templates' version (g2p/model/prompts/{paradigm}.{prompt}.txt; v1: App. A)
    dtype: str = "float32"
    lr: float = 1e-3
    deepspeed: str | None = None
    # the tiny architecture's language model (None: tiny_config's 128 wide, 2 layers); a checkpoint
    # loaded with them set must have those sizes
    text_hidden: int | None = None  # a multiple of 64: heads of 32 dimensions, half as many KV heads
    text_layers: int | None = None

    def __post_init__(self) -> None:
        if self.text_hidden is not None and (self.text_hidden < 64 or self.text_hidden % 64):
            raise ValueError(f"model.text_hidden={self.text_hidden} must be a positive multiple of 64")
        if self.text_layers is not None and self.text_layers < 1:
            raise ValueError(f"model.text_layers={self.text_layers} must be at least 1")

    def input_config(self, **kw) -> "InputConfig":
        from g2p.model.inputs import InputConfig  # torch: only where a stage builds inputs

        return InputConfig(image_size=self.image_size, patch_size=self.patch_size, prompt_version=self.prompt, **kw)


@dataclass
class LossConfig:
    """``loss=full|no_angular|no_numeric`` (Table 3b); weights of App. B.

    ``num_weight_start`` / ``num_weight_steps``: a warm-up on ``lambda_num`` (not the paper's;
    a CPU-scale research option): the weight starts at ``num_weight_start`` and falls linearly
    to ``num_weight`` over the first ``num_weight_steps`` optimizer steps, so a run ends on the
    paper's objective. Measured in docs/cpu_instrument.md section 13: from 3.0 to 0.3 over
    2,000 steps, the coordinate the tiny model had begun to read is lost again at 0.3.

    ``coord_grad``: ``all`` (Eq. 1-2) or ``leading`` (not the paper's; a research option): the
    auxiliary losses' gradient reaches only each number's leading digit, the tens and units
    detached. The digits are teacher-forced, so the lower digits see the label's higher ones;
    under a large ``lambda_num`` they learn to follow them and make up the numeric loss there,
    while the leading digit, the one decoding has to get right, learns little (section 14).

    ``directive_weight`` (not the paper's; a research option): the cross-entropy of a sample
    whose answer is a directive code (TURN_LEFT, TURN_RIGHT, STOP: ``DIRECTIVE_COORDS``) counts
    this many times a forward pixel's in the token mean; 1.0 (the paper's) counts every answer
    token once. The benchmark's episodes turn on the region decision (section 15), while a
    forward pixel's six spread-out digits carry most of the plain mean's gradient (section 16).

    ``progress_weight`` (not the paper's; a research option, 0 is the paper's objective): a progress
    monitor, after Ma et al. (2019): a linear readout of the answer state (the last prompt position,
    where the first answer token is read) regresses the sample's (Euclidean) distance to the goal and
    its step index (:func:`g2p.model.losses.progress_targets`), its squared error added with this
    weight. The benchmark's STOP is mostly progress along the walk, which the tiny model's answer
    state drops as it trains (docs/cpu_instrument.md sections 17-19).

    ``heading_weight`` (not the paper's; a research option, 0 is the paper's objective): a second
    readout of the answer state regresses the sine and cosine of the sample's ``path_angle`` (the
    egocentric direction of the next waypoints, the one the turn label is decided by:
    :func:`g2p.model.losses.heading_targets`), its squared error added with this weight. A model
    trained on on-policy rows knows that it must turn at a wall but not to which side (section 21).

    ``words_weight`` (not the paper's; a research option, 0 is the paper's objective): a third readout
    of the answer state classifies the instruction's first :data:`g2p.model.losses.SIDE_WORDS` side
    words ("left" / "right", or none: :func:`g2p.model.losses.side_word_targets`), its cross-entropy
    added with this weight. No earlier run's region decision changed when another episode's
    instruction was given (sections 18, 23): this forces the answer state to read the words
    (section 25). A field only in the identity of a config that sets it (earlier stage keys hold).

    ``words_from`` (a research option with ``words_weight``): ``instruction`` (the default) reads the
    instruction's first side words; ``ahead`` those from the next one the walk has still to turn by,
    after the turns its positions passed by the sample's step (:func:`g2p.data.instructions.worded_turns`,
    :class:`g2p.model.dataset.CorpusDataset`): the readout then asks where along the instruction the
    sample is, not only what it says (section 26). Keyed only when set.

    ``vocab`` (not the paper's; a research option): ``full`` (the paper's) takes ``L_CE``'s softmax over
    the whole 151,674-token vocabulary; ``answer`` over the tokens of the paradigm's output language only
    (:func:`g2p.model.decode.answer_vocabulary`: for the pixel paradigm the ten digits, ``,``, `` `` and
    ``<|im_end|>``), the tokens constrained decoding chooses among, which renormalises over them as this
    does. The tied head then multiplies a dozen rows instead of 151k, most of a ``tiny`` step's time on a CPU
    (docs/cpu_instrument.md sections 1 and 35); the auxiliary terms are unchanged (they read the ten digit
    logits either way). Keyed only when set."""

    name: str = "full"
    num_weight: float = 0.3
    ang_weight: float = 0.03
    num_weight_start: float | None = None
    num_weight_steps: int = 0
    coord_grad: str = "all"
    directive_weight: float = 1.0
    progress_weight: float = 0.0
    heading_weight: float = 0.0
    words_weight: float = field(default=0.0, metadata={"keyed_unless_default": True})
    words_from: str = field(default="instruction", metadata={"keyed_unless_default": True})
    vocab: str = field(default="full", metadata={"keyed_unless_default": True})

    def __post_init__(self) -> None:
        if self.progress_weight < 0:
            raise ValueError(f"loss.progress_weight={self.progress_weight}: a weight >= 0 (0, the paper's, has no "
                             "progress monitor)")
        if self.heading_weight < 0:
            raise ValueError(f"loss.heading_weight={self.heading_weight}: a weight >= 0 (0, the paper's, has no "
                             "heading readout)")
        if self.words_weight < 0:
            raise ValueError(f"loss.words_weight={self.words_weight}: a weight >= 0 (0, the paper's, has no "
                             "side-word readout)")
        if self.words_from not in WORDS_FROM:
            raise ValueError(f"loss.words_from={self.words_from!r}: choose instruction (its first side words) or "
                             "ahead (those still to turn by)")
        if self.vocab not in VOCABS:
            raise ValueError(f"loss.vocab={self.vocab!r}: choose full (the paper's softmax over the whole vocabulary) "
                             "or answer (over the paradigm's answer tokens only)")
        if not self.directive_weight > 0:
            raise ValueError(f"loss.directive_weight={self.directive_weight}: a positive factor (1.0 is the paper's "
                             "unweighted cross-entropy)")
        if self.coord_grad not in ("all", "leading"):
            raise ValueError(f"loss.coord_grad={self.coord_grad!r}: choose all (Eq. 1-2) or leading")
        if self.num_weight_steps < 0 or (self.num_weight_steps > 0) != (self.num_weight_start is not None):
            raise ValueError(f"loss.num_weight_start={self.num_weight_start} and loss.num_weight_steps="
                             f"{self.num_weight_steps}: set both (a start weight and a positive step count) or neither")

    def at(self, step: int) -> "LossConfig":
        """The weights in force at optimizer step ``step`` (the warm-up applied)."""
        if self.num_weight_start is None:
            return self
        f = min(step / self.num_weight_steps, 1.0)
        return replace(self, num_weight=self.num_weight_start + f * (self.num_weight - self.num_weight_start),
                       num_weight_start=None, num_weight_steps=0)
