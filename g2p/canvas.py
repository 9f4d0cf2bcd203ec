"""The padded directive canvas (paper Sec. 3.2, Sec. 3.3, App. A prompt).

The current RGB image is padded with gray auxiliary directive regions: a left and a right
pad of width ``side_pad`` (TURN_LEFT / TURN_RIGHT) and a bottom pad of height ``bottom_pad``
(STOP). The model answers with one coordinate ``"XXX, YYY"`` in 000-999 over the whole
canvas (App. A: "X and Y are integers in the range [000, 999]").

Normalisation (InternVL's grounding convention): a continuous canvas position ``x`` in
``[0, Wc)`` maps to ``u = floor(1000 * x / Wc)``, so each integer covers one thousandth of
the canvas and decodes to the centre of that cell, ``x = (u + 0.5) * Wc / 1000``. Rows
likewise with the canvas height. The canvas centre is (500, 500).

Corner rule: the side pads span the canvas' full height, the bottom pad lies only under the
RGB image. A corner pixel is therefore LEFT or RIGHT, never STOP: an ambiguous corner
prediction turns (recoverable) rather than ending the episode.

With the defaults (256x256 RGB, ``side_pad=32``, ``bottom_pad=6``) the prompt's special
coordinates TURN_LEFT=(000, 500), TURN_RIGHT=(999, 500), STOP=(500, 999) fall in their
regions, and the oscillation fallback (500, 970) of App. C falls in the RGB region (the
bottom pad must stay under 3% of the canvas height for that: ``bottom_pad <= 7`` at 256).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cached_property
from enum import IntEnum

import numpy as np

COORD_MAX = 999
PAD_GRAY = 128


class Region(IntEnum):
    """Where a canvas coordinate lands, i.e. what executing it means (Sec. 3.3)."""

    RGB = 0  # forward: back-project to a waypoint
    LEFT = 1  # TURN_LEFT
    RIGHT = 2  # TURN_RIGHT
    STOP = 3  # STOP


TURN_LEFT = (0, 500)
TURN_RIGHT = (999, 500)
STOP = (500, 999)
FORWARD_FALLBACK = (500, 970)
"""App. C: after 20 consecutive left/right oscillating actions, this pixel overrides."""

DIRECTIVE_COORDS = {Region.LEFT: TURN_LEFT, Region.RIGHT: TURN_RIGHT, Region.STOP: STOP}


@dataclass(frozen=True)
class Canvas:
    """Geometry of the padded canvas around an ``rgb_width x rgb_height`` observation."""

    rgb_width: int = 256
    rgb_height: int = 256
    side_pad: int = 32
    bottom_pad: int = 6

    def __post_init__(self) -> None:
        for name in ("rgb_width", "rgb_height", "side_pad", "bottom_pad"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"Canvas.{name} must be a positive integer, got {value!r}")
        for region, coord in DIRECTIVE_COORDS.items():
            if self.region(np.array(coord)) != region:
                raise ValueError(
                    f"Canvas(side_pad={self.side_pad}, bottom_pad={self.bottom_pad}) puts the {region.name} "
                    f"coordinate {coord} outside its region; widen the pad"
                )
        if self.region(np.array(FORWARD_FALLBACK)) != Region.RGB:
            raise ValueError(
                f"Canvas(bottom_pad={self.bottom_pad}) puts the forward fallback {FORWARD_FALLBACK} in the STOP "
                f"pad; bottom_pad must be below 3% of the canvas height"
            )

    @property
    def width(self) -> int:
        return self.rgb_width + 2 * self.side_pad

    @property
    def height(self) -> int:
        return self.rgb_height + self.bottom_pad

    # --- pixel <-> normalized coordinate --------------------------------------------------
    def canvas_to_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Continuous canvas positions ``(..., 2)`` to integer coordinates in 000-999."""
        p = np.asarray(xy, dtype=np.float64)
        return np.clip(np.floor(p / self._size * 1000), 0, COORD_MAX).astype(np.int64)

    def normalized_to_canvas(self, uv: np.ndarray) -> np.ndarray:
        """Integer coordinates ``(..., 2)`` to the continuous canvas position of their cell centre."""
        return (_coords(uv) + 0.5) * self._size / 1000

    @cached_property
    def _size(self) -> np.ndarray:
        return np.array([self.width, self.height], dtype=np.float64)

    def rgb_to_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Continuous RGB-image pixels (geometry's ``(u, v)``) to canvas coordinates 000-999,
        always in the RGB region: a point in the last fraction of the image's edge pixel (a
        waypoint 1.25 m ahead projects to v = 255.98) would otherwise take a cell whose centre
        lies in the pad, and "forward" would decode as STOP; it takes the last RGB cell instead."""
        uv = self.canvas_to_normalized(np.asarray(xy, dtype=np.float64) + np.array([self.side_pad, 0.0]))
        lo, hi = self.rgb_cells
        return np.clip(uv, lo, hi)

    @cached_property
    def rgb_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """The first and last coordinates (X, Y) whose cell centres lie in the RGB image."""
        codes = np.arange(COORD_MAX + 1)
        cx = np.floor((codes + 0.5) * self.width / 1000)
        cy = np.floor((codes + 0.5) * self.height / 1000)
        in_x = codes[(cx >= self.side_pad) & (cx < self.side_pad + self.rgb_width)]
        in_y = codes[cy < self.rgb_height]
        return np.array([in_x[0], in_y[0]]), np.array([in_x[-1], in_y[-1]])

    def normalized_to_rgb(self, uv: np.ndarray) -> np.ndarray:
        """Canvas coordinates to continuous RGB-image pixels (outside the image for pads)."""
        return self.normalized_to_canvas(uv) - np.array([self.side_pad, 0.0])

    # --- regions ----------------------------------------------------------------------------
    def region_of_pixel(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Region of integer canvas pixels, by the module's corner rule (side pads win)."""
        r, c = np.asarray(rows), np.asarray(cols)
        if np.any((r < 0) | (r >= self.height) | (c < 0) | (c >= self.width)):
            raise ValueError(f"canvas pixel outside the {self.width}x{self.height} canvas")
        out = np.full(np.broadcast(r, c).shape, Region.RGB, dtype=np.int8)
        out[np.broadcast_to(r >= self.rgb_height, out.shape)] = Region.STOP
        out[np.broadcast_to(c < self.side_pad, out.shape)] = Region.LEFT
        out[np.broadcast_to(c >= self.side_pad + self.rgb_width, out.shape)] = Region.RIGHT
        return out

    def region(self, uv: np.ndarray) -> np.ndarray:
        """Region of integer coordinates ``(..., 2)``: ``Region`` codes, same leading shape."""
        xy = np.floor(self.normalized_to_canvas(uv)).astype(np.int64)
        return self.region_of_pixel(xy[..., 1], xy[..., 0])

    def region_of(self, coord) -> Region:
        """:meth:`region` of one integer coordinate ``(X, Y)`` in plain arithmetic (the agent
        asks it several times per decision, where numpy's per-call cost is most of the work)."""
        u, v = coord
        if int(u) != u or int(v) != v or not (0 <= u <= COORD_MAX and 0 <= v <= COORD_MAX):
            raise ValueError(f"coordinates must be integers in 000-{COORD_MAX}, got {tuple(coord)!r}")
        x, y = math.floor((int(u) + 0.5) * self.width / 1000), math.floor((int(v) + 0.5) * self.height / 1000)
        if x < self.side_pad:
            return Region.LEFT
        if x >= self.side_pad + self.rgb_width:
            return Region.RIGHT
        return Region.STOP if y >= self.rgb_height else Region.RGB

    def region_map(self) -> np.ndarray:
        """``(height, width)`` int8 map of each canvas pixel's region."""
        rows, cols = np.mgrid[0 : self.height, 0 : self.width]
        return self.region_of_pixel(rows, cols)

    def directive_mask(self) -> np.ndarray:
        """``(height, width)`` bool: canvas pixels in any directive region (Sec. 3.3.1)."""
        return self.region_map() != Region.RGB

    def pad(self, rgb: np.ndarray) -> np.ndarray:
        """Place an ``(H, W, 3)`` uint8 observation on the gray canvas ``(height, width, 3)``."""
        img = np.asarray(rgb)
        expected = (self.rgb_height, self.rgb_width, 3)
        if img.shape != expected or img.dtype != np.uint8:
            raise ValueError(f"rgb must be a uint8 array of shape {expected}, got {img.dtype} {img.shape}")
        out = np.full((self.height, self.width, 3), PAD_GRAY, dtype=np.uint8)
        out[: self.rgb_height, self.side_pad : self.side_pad + self.rgb_width] = img
        return out


def _coords(uv: np.ndarray) -> np.ndarray:
    q = np.asarray(uv)
    if q.ndim == 0 or q.shape[-1] != 2:
        raise ValueError(f"coordinates must have shape (..., 2) as (X, Y), got shape {q.shape}")
    if not np.issubdtype(q.dtype, np.integer):
        if not np.all(np.isfinite(q)) or np.any(q != np.rint(q)):
            raise ValueError("coordinates must be integers in 000-999")
    if np.any((q < 0) | (q > COORD_MAX)):
        raise ValueError(f"coordinates must lie in 000-{COORD_MAX}, got min {q.min()} max {q.max()}")
    return q.astype(np.int64)


def format_coordinate(uv) -> str:
    """``(987, 50)`` -> ``"987, 050"``: the paper's ``XXX, YYY`` target string."""
    u, v = _coords(np.asarray(uv))
    return f"{u:03d}, {v:03d}"


_COORD_RE = re.compile(r"^\s*\(?\s*([0-9]{1,3})\s*,\s*([0-9]{1,3})\s*\)?\s*$")  # ASCII digits only


def parse_coordinate(text: str) -> tuple[int, int]:
    """Parse ``"XXX, YYY"`` (optionally in parentheses, 1-3 ASCII digits 0-9 each) to ``(u, v)``;
    ``"５００, ５００"`` and other scripts' digits are not the format.

    Raises ``ValueError`` naming the text and the expected form for anything else.
    """
    if not isinstance(text, str):
        raise ValueError(f"coordinate must be a string 'XXX, YYY', got {type(text).__name__}")
    m = _COORD_RE.match(text)
    if m is None:
        raise ValueError(f"coordinate {text!r} is not of the form 'XXX, YYY' with integers in 000-999")
    return int(m.group(1)), int(m.group(2))
