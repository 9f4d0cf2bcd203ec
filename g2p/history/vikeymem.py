"""ViKeyMem: visibility-aware keyframe memory (paper Sec. 3.2, App. D, Algorithm 1).

Frame 0 is the first keyframe. A later frame ``k`` becomes a keyframe when

1. it is *not covered* by the last keyframe ``L``: its position is neither visible in
   ``L``'s image (project-reproject test) nor at ``L``'s position ("remains at the same
   position": within ``same_position_radius``), nor in ``L``'s near blind zone (ahead,
   inside ``L``'s horizontal FOV, but under the image's bottom edge, i.e. the floor nearer
   than ``camera.blind_distance``; without this rule the few steps right after every
   keyframe, which no camera can see, would each become a keyframe);
2. at least one subsequent waypoint is visible in frame ``k``; and
3. the next two distinct subsequent waypoints lie within the ``fov_deg`` (45 deg) forward
   field of view of frame ``k`` (Algorithm 1's wording; "distinct" = more than
   ``same_position_radius`` apart, so turning in place does not count).

"Subsequent waypoints" of frame ``k`` are the trajectory's positions after ``k``. With
``lookahead="oracle"`` (training, App. D: "along the oracle trajectory") that is every
later position of the track; with ``lookahead="executed"`` (inference) only the positions the
agent has reached by the current step ``t``. The ``max_images`` most recent keyframes are kept.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g2p.history.base import check_budget, check_step, register
from g2p.track import Track

LOOKAHEADS = ("oracle", "executed")


@dataclass(frozen=True)
class KeyframeFacts:
    """Per-track quantities Algorithm 1 reads, computed once per track length."""

    covered: np.ndarray  # (n, n): [L, k] frame k's position covered by frame L
    first_visible: np.ndarray  # (n,): first later waypoint visible from k (n if none)
    second_distinct: np.ndarray  # (n,): the second distinct later waypoint of k (n if none)
    facing: np.ndarray  # (n,): both next distinct waypoints within the forward FOV


@register("vikeymem")
@dataclass(frozen=True)
class ViKeyMem:
    max_images: int = 8
    fov_deg: float = 45.0
    same_position_radius: float = 0.1
    lookahead: str = "oracle"

    def __post_init__(self) -> None:
        check_budget(self.max_images)
        if not 0 < self.fov_deg <= 360:
            raise ValueError(f"vikeymem.fov_deg must be in (0, 360], got {self.fov_deg}")
        if not self.same_position_radius >= 0:
            raise ValueError(f"vikeymem.same_position_radius must be >= 0 metres, got {self.same_position_radius}")
        if self.lookahead not in LOOKAHEADS:
            raise ValueError(f"vikeymem.lookahead must be one of {LOOKAHEADS}, got {self.lookahead!r}")

    def facts(self, track: Track) -> KeyframeFacts:
        return track.memo(("vikeymem", self.fov_deg, self.same_position_radius), lambda: self._facts(track))

    def _facts(self, track: Track) -> KeyframeFacts:
        n = len(track)
        dist = track.distance
        covered = track.visible | track.below_image | (dist <= self.same_position_radius)
        later = np.triu(np.ones((n, n), dtype=bool), k=1)
        first_visible = _first_true(track.visible & later, n)
        next_distinct = _first_true((dist > self.same_position_radius) & later, n)
        j1 = next_distinct
        j2 = np.where(j1 < n, next_distinct[np.minimum(j1, n - 1)], n)
        half = np.radians(self.fov_deg) / 2
        rows = np.arange(n)
        in_fov = np.abs(track.angle) <= half
        facing = (j2 < n) & in_fov[rows, np.minimum(j1, n - 1)] & in_fov[rows, np.minimum(j2, n - 1)]
        return KeyframeFacts(covered, first_visible, j2, facing)

    def keyframes(self, track: Track, t: int) -> np.ndarray:
        """All keyframes among frames ``0 .. t-1``, chronological (Algorithm 1)."""
        t = check_step(track, t)
        if t == 0:
            return np.zeros(0, dtype=np.int64)
        f = self.facts(track)
        limit = len(track) - 1 if self.lookahead == "oracle" else t
        qualifies = f.facing & (f.first_visible <= limit) & (f.second_distinct <= limit)
        keys = [0]
        while True:
            last = keys[-1]
            cand = np.flatnonzero(~f.covered[last, last + 1 : t] & qualifies[last + 1 : t])
            if cand.size == 0:
                return np.asarray(keys, dtype=np.int64)
            keys.append(last + 1 + int(cand[0]))

    def select(self, track: Track, t: int) -> np.ndarray:
        if self.max_images == 0:
            return np.zeros(0, dtype=np.int64)
        return self.keyframes(track, t)[::-1][: self.max_images].copy()


def _first_true(mask: np.ndarray, n: int) -> np.ndarray:
    """Index of the first True per row, ``n`` where a row has none."""
    return np.where(mask.any(axis=1), np.argmax(mask, axis=1), n)
