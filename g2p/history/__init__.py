"""History image strategies of Table 3a: which past frames the VLM sees at step t.

Each strategy is a small dataclass registered by name. ``select(track, t)`` returns the
indices of at most ``max_images`` frames before ``t``, latest first (the App. A prompt lists
history images "(latest), ..., (oldest)"). ``overlay`` says whether the past trajectory is
drawn onto them (:mod:`g2p.history.overlay`).

=====================  ============================================  ==================
name                   frames                                        Table 3a row
=====================  ============================================  ==================
``none``               none                                          w/o History Images
``fixed_interval``     t-n, t-2n, ...                                Fixed-Interval (n)
``uniform``            evenly spaced over [0, t-1]                   Uniform History
``multi_frequency``    dense recent frames + sparse older frames     Different Frequency
``vikeymem``           visibility-aware keyframes (App. D, Alg. 1)   ViKeyMem
=====================  ============================================  ==================
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from g2p.track import Track


class HistoryStrategy(Protocol):
    max_images: int
    overlay: bool

    def select(self, track: Track, t: int) -> np.ndarray:
        """Frame indices before step ``t``, latest first, at most ``max_images``."""
        ...


REGISTRY: dict[str, type] = {}


def register(name: str):
    def deco(cls: type) -> type:
        REGISTRY[name] = cls
        return cls

    return deco


def build_history(name: str, **params) -> HistoryStrategy:
    """Instantiate a registered strategy: ``build_history("fixed_interval", interval=5)``."""
    if name not in REGISTRY:
        raise ValueError(f"unknown history strategy {name!r}; choose one of {sorted(REGISTRY)}")
    try:
        return REGISTRY[name](**params)
    except TypeError as e:
        raise ValueError(f"bad parameters for history strategy {name!r}: {e}") from None


def check_step(track: Track, t: int) -> int:
    if int(t) != t or not 0 <= t < len(track):
        raise ValueError(f"t must be a step index in [0, {len(track) - 1}], got {t}")
    return int(t)


def check_budget(max_images: int) -> None:
    if int(max_images) != max_images or max_images < 0:
        raise ValueError(f"max_images must be a non-negative integer, got {max_images}")


# registering the built-in strategies
from g2p.history import baselines as _baselines  # noqa: E402,F401
from g2p.history import vikeymem as _vikeymem  # noqa: E402,F401
