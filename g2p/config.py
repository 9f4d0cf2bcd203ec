"""Structured configs: the schema Hydra validates every composed config against.

Each ablation axis of the paper is a config group under ``conf/`` whose options are YAML
files; the dataclasses here give their fields and types, so a misspelt option
(``model=tny``) or key (``train.lr=...``) fails at composition with Hydra's own message.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from g2p.model.losses import LossConfig
from g2p.model.vlm import ModelConfig


@dataclass
class Choice:
    """A group whose option is just a name (``paradigm``, ``history``)."""

    name: str = "???"


@dataclass
class EmbeddingConfig:
    """``embedding=both|no_directive|no_trajectory`` (Table 3b)."""

    name: str = "both"
    directive: bool = True
    trajectory: bool = True


@dataclass
class TrainSettings:
    """Trainer knobs (the model preset carries the learning rate)."""

    epochs: float = 1.0
    max_steps: int = -1  # > 0 overrides epochs
    batch_size: int = 4
    grad_accum: int = 1
    warmup_ratio: float = 0.03
    weight_decay: float = 0.0
    save_steps: int = 100
    save_total_limit: int = 2
    logging_steps: int = 10
    workers: int = 2
    seed: int = 0
    resume: bool = True
    progress: bool = True
    wandb: str = "offline"  # offline | online | disabled
    wandb_project: str = "g2p"


@dataclass
class Groups:
    """The fields training and evaluation share: the groups that identify a trained model and
    the data it comes from."""

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    embedding: EmbeddingConfig = field(default_factory=EmbeddingConfig)
    paradigm: Choice = field(default_factory=Choice)
    history: Choice = field(default_factory=Choice)
    max_images: int = 8  # history images per sample (App. B), in training and evaluation alike
    dataset: str = "embedded_r2r"
    scale: str = "smoke"
    runs: str = "runs"


@dataclass
class TrainConfig(Groups):
    train: TrainSettings = field(default_factory=TrainSettings)
    corpus: str = "${runs}/data/${dataset}/${scale}/corpus/train"
    out: str = "${runs}/train/${dataset}-${scale}/${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}"


@dataclass
class PolicyConfig:
    """``policy=vlm|oracle_pixel|oracle_action|noisy_oracle|random|forward_only`` (g2p/policies.py)."""

    name: str = "oracle_pixel"
    checkpoint: str | None = None  # vlm: a trained model folder
    constrained: bool = True  # vlm: constrained decoding (else free, validated by the parser)
    pixel_sigma: float = 20.0  # noisy_oracle
    flip_rate: float = 0.1  # noisy_oracle


@dataclass
class HorizonConfig:
    """``horizon=t1|t2|t5|t10|unlimited``: low-level actions per VLM decision (App. C)."""

    name: str = "t5"
    steps: int | None = 5


@dataclass
class EvalConfig(Groups):
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    horizon: HorizonConfig = field(default_factory=HorizonConfig)
    split: str = "val_unseen"
    role: str | None = None  # RxR-CE role file (guide / follower); found by itself when there is one
    sim: str = "embedded"
    data_root: str = "${runs}/data/${dataset}/${scale}"
    max_steps: int = 500
    shard: int = 0
    shards: int = 1
    workers: int = 1
    progress: bool = True
    qualitative: int = 0  # figures of this many episodes: frames with the predicted pixel, top-down map
    out: str = ("${runs}/eval/${dataset}-${scale}-${split}/"
                "${policy.name}-${model.name}-${paradigm.name}-${history.name}-${loss.name}-${embedding.name}-${horizon.name}")


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(name="evaluate_schema", node=EvalConfig)
