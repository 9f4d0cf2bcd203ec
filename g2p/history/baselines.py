"""The conventional history strategies Goal2Pixel is compared with (Sec. 2, Table 3a).

None of them looks at the images: they are functions of ``t`` alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p.history.base import check_budget, check_step, register
from g2p.track import Track


@dataclass(frozen=True)
class _Budget:
    max_images: int = 8

    def __post_init__(self) -> None:
        check_budget(self.max_images)


@register("none")
@dataclass(frozen=True)
class NoHistory(_Budget):
    """"w/o History Images": the current observation only (whatever the budget)."""

    def select(self, track: Track, t: int) -> np.ndarray:
        check_step(track, t)
        return np.zeros(0, dtype=np.int64)


@register("fixed_interval")
@dataclass(frozen=True)
class FixedInterval(_Budget):
    """One frame every ``interval`` steps back from t: ``t-n, t-2n, ...`` (Fixed-Interval n)."""

    interval: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if int(self.interval) != self.interval or self.interval < 1:
            raise ValueError(f"fixed_interval.interval must be a positive integer, got {self.interval}")

    def select(self, track: Track, t: int) -> np.ndarray:
        t = check_step(track, t)
        idx = t - self.interval * np.arange(1, self.max_images + 1)
        return idx[idx >= 0].astype(np.int64)


def _uniform(lo: int, hi: int, n: int) -> np.ndarray:
    """Up to ``n`` distinct integers evenly spaced over ``[lo, hi]``, latest first."""
    if hi < lo or n <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.rint(np.linspace(lo, hi, min(n, hi - lo + 1))).astype(np.int64))[::-1]


@register("uniform")
@dataclass(frozen=True)
class Uniform(_Budget):
    """``max_images`` frames evenly spaced over the whole past ``[0, t-1]`` (Uniform History)."""

    def select(self, track: Track, t: int) -> np.ndarray:
        t = check_step(track, t)
        return _uniform(0, t - 1, self.max_images)


@register("multi_frequency")
@dataclass(frozen=True)
class MultiFrequency(_Budget):
    """Dense recent + sparse older frames (Different Frequency, after Nav-R1 / VLN-R1).

    The last ``recent`` frames at stride 1, and the remaining ``max_images - recent`` frames
    evenly spaced over everything before them.
    """

    recent: int = 4

    def __post_init__(self) -> None:
        super().__post_init__()
        if int(self.recent) != self.recent or not 0 <= self.recent <= self.max_images:
            raise ValueError(f"multi_frequency.recent must be an integer in [0, max_images], got {self.recent}")

    def select(self, track: Track, t: int) -> np.ndarray:
        t = check_step(track, t)
        dense = np.arange(t - 1, max(t - 1 - self.recent, -1), -1, dtype=np.int64)
        sparse_end = t - 1 - self.recent
        return np.concatenate([dense, _uniform(0, sparse_end, self.max_images - self.recent)])
