"""What every history strategy shares: the protocol, the registry, the config that builds one
(:class:`HistoryConfig`) and the argument checks. :mod:`g2p.history` lists the strategies."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from g2p.registry import Registry
from g2p.track import Track


class HistoryStrategy(Protocol):
    max_images: int

    def select(self, track: Track, t: int) -> np.ndarray:
        """Frame indices before step ``t``, latest first, at most ``max_images``."""
        ...


STRATEGIES = Registry("history strategy")
register = STRATEGIES.register


def build_history(strategy: str, **params) -> HistoryStrategy:
    """A strategy by registered name or dotted class path: ``build_history("fixed_interval", interval=5)``."""
    return STRATEGIES.build(strategy, **params)


@dataclass
class HistoryConfig:
    """``history=none|fixed_1|fixed_5|uniform|multi_frequency|vikeymem|vikeymem_no_overlay``
    (Table 3a): a ``strategy`` (registered name or dotted class path) with its ``params``, and
    the trajectory ``overlay``."""

    name: str = "vikeymem"
    strategy: str = "vikeymem"
    params: dict[str, Any] = field(default_factory=dict)
    overlay: bool = True  # blue trajectory dots on the history frames (Sec. 3.2)

    def build(self, max_images: int) -> HistoryStrategy:
        """The strategy selecting at most ``max_images`` frames (``none`` selects none)."""
        return build_history(self.strategy, **{"max_images": max_images, **dict(self.params)})


def check_step(track: Track, t: int) -> int:
    if int(t) != t or not 0 <= t < len(track):
        raise ValueError(f"t must be a step index in [0, {len(track) - 1}], got {t}")
    return int(t)


def check_budget(max_images: int) -> None:
    if int(max_images) != max_images or max_images < 0:
        raise ValueError(f"max_images must be a non-negative integer, got {max_images}")
