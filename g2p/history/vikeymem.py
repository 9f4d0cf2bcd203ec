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
from g2p.track import Track, below_image

LOOKAHEADS = ("oracle", "executed")


@dataclass(frozen=True)
class KeyframeFacts:
    """Per-track quantities Algorithm 1 reads, computed once per track length: per frame, O(n)
    arrays; coverage a row at a time (:meth:`covered`), never as an (n, n) matrix."""

    views: tuple  # the track's (positions, visible, uv, camera), not the track: it keeps these facts
    same_position_radius: float
    first_visible: np.ndarray  # (n,): first later waypoint visible from k (n if none)
    second_distinct: np.ndarray  # (n,): the second distinct later waypoint of k (n if none)
    facing: np.ndarray  # (n,): both next distinct waypoints within the forward FOV

    def covered(self, last: int, k):
        """Frame(s) ``k`` (an index or a slice) covered by frame ``last``: visible in its image,
        under its bottom edge, or within ``same_position_radius`` of its position."""
        positions, visible, uv, camera = self.views
        dist = np.linalg.norm(positions[last][None, :] - positions[k], axis=-1)  # as Track.distance's [last, k]
        return visible[last, k] | below_image(uv[last, k], camera) | (dist <= self.same_position_radius)


class _Later:
    """For each frame ``k`` of a growing track, the first later waypoint visible from ``k`` and the
    first later waypoint more than ``radius`` from it (-1: none yet). An agent's track grows a
    step at a time: extending these by the new frames is O(n) a step, where recomputing them
    from the (n, n) matrices at every decision was O(n^2) (most of a 500-step episode's time)."""

    def __init__(self, radius: float) -> None:
        self.radius, self.n = radius, 0
        self.visible = self.distinct = np.zeros(0, dtype=np.int64)

    def extend(self, track: Track) -> "_Later":
        n0, n = self.n, len(track)
        if n == n0:
            return self
        cols, p = np.arange(n0, n), track.positions
        for name, hit in (("visible", lambda rows: track.visible[rows, n0:n]),
                          ("distinct", lambda rows: np.linalg.norm(p[rows][:, None, :] - p[None, n0:n, :], axis=-1)
                           > self.radius)):
            first = np.concatenate([getattr(self, name), np.full(n - n0, -1, dtype=np.int64)])
            rows = np.flatnonzero(first < 0)  # the rows without one yet look among the new frames only
            later = hit(rows) & (cols[None, :] > rows[:, None])
            found = later.any(axis=1)
            first[rows[found]] = cols[np.argmax(later[found], axis=1)]
            setattr(self, name, first)
        self.n = n
        return self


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
        n, r = len(track), self.same_position_radius
        later = track.grown(("vikeymem", r), lambda: _Later(r)).extend(track)
        first_visible, j1 = (np.where(a < 0, n, a) for a in (later.visible, later.distinct))
        j2 = np.where(j1 < n, j1[np.minimum(j1, n - 1)], n)
        half = np.radians(self.fov_deg) / 2
        rows = np.arange(n)
        in_fov = lambda j: np.abs(track.angle[rows, np.minimum(j, n - 1)]) <= half
        facing = (j2 < n) & in_fov(j1) & in_fov(j2)
        # no reference back to the track: a cycle would keep a finished episode's track (its depth frames) alive
        # until the cyclic collector's rare full pass (a warm evaluation worker reached 12.8 GB)
        return KeyframeFacts((track.positions, track.visible, track.uv, track.camera), r, first_visible, j2, facing)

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
            cand = np.flatnonzero(~f.covered(last, slice(last + 1, t)) & qualifies[last + 1 : t])
            if cand.size == 0:
                return np.asarray(keys, dtype=np.int64)
            keys.append(last + 1 + int(cand[0]))

    def select(self, track: Track, t: int) -> np.ndarray:
        if self.max_images == 0:
            return np.zeros(0, dtype=np.int64)
        return self.keyframes(track, t)[::-1][: self.max_images].copy()

