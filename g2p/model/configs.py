"""The ``model`` and ``loss`` groups' schemas (``conf/model``, ``conf/loss``): plain dataclasses
without torch or transformers, so composing a sweep's configs (:mod:`g2p.config`) imports
neither; :mod:`g2p.model.vlm` and :mod:`g2p.model.losses` build from them."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from g2p.model.inputs import InputConfig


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

    def input_config(self, **kw) -> "InputConfig":
        from g2p.model.inputs import InputConfig  # torch: only where a stage builds inputs

        return InputConfig(image_size=self.image_size, patch_size=self.patch_size, prompt_version=self.prompt, **kw)


@dataclass
class LossConfig:
    """``loss=full|no_angular|no_numeric`` (Table 3b); weights of App. B."""

    name: str = "full"
    num_weight: float = 0.3
    ang_weight: float = 0.03
