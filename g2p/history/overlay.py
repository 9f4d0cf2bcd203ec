"""Trajectory overlay: the agent's path drawn as blue dots on history frames (Sec. 3.2, App. D).

On keyframe ``k`` of a sample at step ``t`` the overlay marks every position ``0 .. t`` of
the trajectory that is visible in frame ``k`` (project-reproject test), so that sparse
keyframes show how the agent moved between them. The returned mask of touched pixels is what
the trajectory semantic embedding (Sec. 3.3.1) attaches to.
"""
from __future__ import annotations

import numpy as np

from g2p.track import Track

DOT_COLOR = (0, 0, 255)  # blue, RGB
DOT_RADIUS = 2


def dot_mask(rgb: np.ndarray, color=DOT_COLOR) -> np.ndarray:
    """``(H, W)`` True where ``rgb`` has the dot colour: the touched-pixel mask read back from a
    drawn frame (what :mod:`g2p.serve` gets: the image, not the dots)."""
    return (rgb[..., 0] == color[0]) & (rgb[..., 1] == color[1]) & (rgb[..., 2] == color[2])


def trajectory_dots(track: Track, frame: int, until: int) -> np.ndarray:
    """``(N, 2)`` continuous pixels in ``frame`` of the positions ``0 .. until`` visible there."""
    n = len(track)
    if not (0 <= frame < n and 0 <= until < n):
        raise ValueError(f"frame and until must be step indices in [0, {n - 1}], got frame={frame} until={until}")
    seen = track.visible[frame, : until + 1]
    return track.uv[frame, : until + 1][seen]


def draw_dots(rgb: np.ndarray, dots: np.ndarray, radius: int = DOT_RADIUS, color=DOT_COLOR):
    """Draw filled discs at continuous pixels ``dots (N, 2)``; return ``(image, mask)``.

    The image is a copy; ``mask (H, W)`` is True on every pixel a disc touched.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be a uint8 array of shape (H, W, 3), got {img.dtype} {img.shape}")
    d = np.asarray(dots, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(d)):
        raise ValueError("dots contains NaN or inf; pass only visible, projected positions")
    if int(radius) != radius or radius < 0:
        raise ValueError(f"radius must be a non-negative integer of pixels, got {radius}")
    h, w = img.shape[:2]
    oy, ox = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    disc = (ox**2 + oy**2) <= radius**2
    ox, oy = ox[disc], oy[disc]
    centres = np.floor(d).astype(np.int64)
    cols = (centres[:, 0:1] + ox[None]).ravel()
    rows = (centres[:, 1:2] + oy[None]).ravel()
    keep = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    mask = np.zeros((h, w), dtype=bool)
    mask[rows[keep], cols[keep]] = True
    out = img.copy()
    out[mask] = color
    return out, mask


def overlay_trajectory(track: Track, rgb: np.ndarray, frame: int, until: int, radius: int = DOT_RADIUS):
    """History frame ``frame`` with the trajectory up to step ``until`` drawn on it: ``(image, mask)``."""
    return draw_dots(rgb, trajectory_dots(track, frame, until), radius)
