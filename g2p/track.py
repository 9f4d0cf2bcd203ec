"""A trajectory seen from itself: every position projected into every frame.

Labels (Sec. 3.2), ViKeyMem (App. D) and the trajectory overlay all ask the same question:
is waypoint ``j`` visible from frame ``k``? ``Track`` answers it once, for all pairs, with
the project-reproject test of :func:`g2p.geometry.visibility`, and grows one step at a time
during an episode (``append``) so that the agent's history costs O(T) per step, not O(T^2).
"""
from __future__ import annotations

import numpy as np

from g2p.geometry import (
    VISIBILITY_THRESHOLD_M,
    Camera,
    check_depth_values,
    reproject,
    validate_depths,
    validate_poses,
    visibility,
    world_to_camera,
)


class Track:
    """Poses and depth frames of one trajectory plus the pairwise ``(frame, waypoint)`` views.

    Matrices are indexed ``[k, j]`` = waypoint ``j`` (the floor position of step ``j``) seen
    from frame ``k``: ``uv`` pixels, ``visible`` (project-reproject), ``angle`` (egocentric,
    left positive) and ``distance`` (Euclidean between the two positions).
    """

    def __init__(
        self,
        camera: Camera,
        positions: np.ndarray,
        headings: np.ndarray,
        depths: np.ndarray,
        threshold: float = VISIBILITY_THRESHOLD_M,
    ) -> None:
        p, h = validate_poses(positions, headings)
        v = visibility(camera, p, h, depths, p, threshold)  # validates the depth maps
        self._fill(camera, threshold, p, h, np.asarray(depths), v.uv, v.visible, _angles(v.cam))

    @classmethod
    def from_views(cls, camera: Camera, positions: np.ndarray, headings: np.ndarray, uv: np.ndarray,
                   visible: np.ndarray, threshold: float = VISIBILITY_THRESHOLD_M) -> "Track":
        """A track rebuilt from its stored views (a corpus episode's ``uv`` and ``visible``):
        everything history selection and the overlay read, without the depth frames (so it
        cannot :meth:`append`)."""
        p, h = validate_poses(positions, headings)
        n = p.shape[0]
        uv, visible = np.asarray(uv, dtype=np.float64), np.asarray(visible, dtype=bool)
        if uv.shape != (n, n, 2) or visible.shape != (n, n):
            raise ValueError(f"a track of {n} poses needs uv ({n}, {n}, 2) and visible ({n}, {n}); got {uv.shape} "
                             f"and {visible.shape}")
        track = cls.__new__(cls)
        track._fill(camera, threshold, p, h, None, uv, visible, _angles(world_to_camera(p, p, h, camera)))
        return track

    def _fill(self, camera: Camera, threshold: float, positions: np.ndarray, headings: np.ndarray,
              depths: np.ndarray | None, uv: np.ndarray, visible: np.ndarray, angle: np.ndarray) -> None:
        """Every field of a track, for both constructors (a rebuilt track once lacked a new one)."""
        self.camera, self.threshold, self.positions, self.headings = camera, threshold, positions, headings
        self._depths = depths  # a buffer with room to grow (its first len(self) frames): append copies no frame
        self.uv, self.visible, self.angle = uv, visible, angle
        self._memo: dict = {}
        self._grown: dict = {}
        self._rooms: dict = {}  # the view matrices' buffers with room to grow (append)

    def _grow(self, name: str, new_col: np.ndarray, new_row: np.ndarray) -> np.ndarray:
        """The ``(n, n, ...)`` view matrix ``name`` with one more column (old frames) and row (the
        new frame), seen through a buffer with room to grow, as the depth frames are: a step
        copies the matrix only when the room doubles, not every time (O(n^2) bytes a step)."""
        m = getattr(self, name)
        n = m.shape[0]
        buf = self._rooms.get(name)
        if buf is None or buf.shape[0] <= n or m.base is not buf:
            buf = np.empty((max(2 * n, 8),) * 2 + m.shape[2:], dtype=m.dtype)
            buf[:n, :n] = m
            self._rooms[name] = buf
        buf[:n, n] = new_col
        buf[n, : n + 1] = new_row
        return buf[: n + 1, : n + 1]

    def __len__(self) -> int:
        return self.positions.shape[0]

    @property
    def depths(self) -> np.ndarray | None:
        """``(T, H, W)`` depth frames (None for a track rebuilt from stored views)."""
        return None if self._depths is None else self._depths[: len(self)]

    def memo(self, key, compute):
        """Derived per-track arrays (e.g. ViKeyMem's), computed once until the next ``append``."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def grown(self, key, make):
        """Derived state that outlives ``append`` and extends itself by the frames added since
        (ViKeyMem's per-frame facts), made once per track."""
        if key not in self._grown:
            self._grown[key] = make()
        return self._grown[key]

    @property
    def distance(self) -> np.ndarray:
        p = self.positions
        return self.memo("distance", lambda: np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1))

    @property
    def below_image(self) -> np.ndarray:
        """``[k, j]``: waypoint ``j`` is ahead of frame ``k`` within its horizontal FOV but
        under the image's bottom edge (the floor nearer than ``camera.blind_distance``)."""
        return below_image(self.uv, self.camera)

    def append(self, position: np.ndarray, heading: float, depth: np.ndarray) -> None:
        """Add one step: its frame's view of every waypoint and every frame's view of it."""
        if self._depths is None:
            raise ValueError("this track was rebuilt from stored views (Track.from_views) and has no depth frames "
                             "to grow from; build it from poses and depths to append")
        p, h = validate_poses(np.asarray(position, dtype=np.float64)[None], np.array([heading], dtype=np.float64))
        d = validate_depths(np.asarray(depth)[None], self.camera, 1)
        check_depth_values(d, "depth")
        positions = np.concatenate([self.positions, p])
        headings = np.concatenate([self.headings, h])
        old = self.depths
        row = reproject(self.camera, p, h, d, positions, self.threshold)  # new frame, all waypoints
        col = reproject(self.camera, self.positions, self.headings, old, p, self.threshold)  # old frames
        self.uv, self.visible, self.angle = (self._grow(name, col_, row_) for name, col_, row_ in (
            ("uv", col.uv[:, 0], row.uv[0]), ("visible", col.visible[:, 0], row.visible[0]),
            ("angle", _angles(col.cam)[:, 0], _angles(row.cam)[0])))
        n = len(self)
        if n == self._depths.shape[0]:  # full: double the room (a frame is 256 KB; T frames copied O(log T) times)
            grown = np.empty((max(2 * n, 8),) + self._depths.shape[1:], dtype=self._depths.dtype)
            grown[:n] = old
            self._depths = grown
        self._depths[n] = d[0]
        self.positions, self.headings = positions, headings
        self._memo.clear()


def below_image(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """:attr:`Track.below_image` of any block of a track's ``uv`` (one frame's row, say)."""
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= 0) & (u < camera.width) & (v >= camera.height)


def _angles(cam: np.ndarray) -> np.ndarray:
    """Egocentric floor-plane angle (left positive) from camera-frame points, as
    :func:`g2p.geometry.egocentric_angles` computes it from world points."""
    return np.arctan2(0.0 - cam[..., 0], cam[..., 2])



