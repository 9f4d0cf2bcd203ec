"""Camera geometry: pinhole projection, back-projection and the project-reproject
visibility test of Goal2Pixel (paper Sec. 3.2 "Ground-Truth Pixel Construction", Sec. 3.3,
App. C "Simulation Setup").

Conventions (habitat-sim's, so the embedded and habitat backends share them):

* World frame: y up. An agent pose is a floor position ``(x, y, z)`` and a heading ``theta``
  (radians, rotation about +y). ``theta = 0`` faces -z; TURN_LEFT increases ``theta``.
* Camera: pinhole at ``position + (0, sensor_height, 0)``, looking along the heading, no
  pitch. Camera coordinates are OpenCV's: x right, y down, z forward.
* Pixels: continuous ``(u, v)`` with u to the right and v down; the centre of pixel
  ``(row r, column c)`` is ``(c + 0.5, r + 0.5)``. The principal point is the image centre.
* Depth: z-depth in metres (habitat's DEPTH sensor); ``0`` marks a pixel with no return.

Every function is vectorised: trailing axis 3 for points, 2 for pixels, leading axes
broadcast. Poses come as ``positions (T, 3)`` and ``headings (T,)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

VISIBILITY_THRESHOLD_M = 0.6
"""``||w - w_hat|| < 0.6 m``: the project-reproject consistency check of Sec. 3.2."""


@dataclass(frozen=True)
class Camera:
    """Pinhole RGB-D camera of App. C: 90 deg HFOV, 256x256, mounted at ``sensor_height``.

    VLN-CE mounts the RGB-D sensors 1.25 m above the agent's floor position.
    """

    width: int = 256
    height: int = 256
    hfov_deg: float = 90.0
    sensor_height: float = 1.25

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height or min(self.width, self.height) < 2:
            raise ValueError(f"Camera width/height must be integers >= 2, got {self.width}x{self.height}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"Camera hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if not np.isfinite(self.sensor_height):
            raise ValueError(f"Camera sensor_height must be finite, got {self.sensor_height}")

    @property
    def fx(self) -> float:
        """Focal length in pixels: ``(W / 2) / tan(HFOV / 2)`` (128 for the default camera)."""
        return (self.width / 2.0) / np.tan(np.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        """Square pixels: ``fy = fx``; the vertical FOV follows from the aspect ratio."""
        return self.fx

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    @property
    def blind_distance(self) -> float:
        """Floor distance ahead below which the floor leaves the image's bottom edge.

        ``sensor_height * fy / (H - cy)``: 1.25 m for the default camera. Floor points closer
        than this can never pass the visibility test (see ``labels`` and ``vikeymem``).
        """
        return self.sensor_height * self.fy / (self.height - self.cy)


def _points(arr: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3) (x, y, z in metres), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf; positions must be finite metres")
    return a


def _pose_points(points: np.ndarray, poses: int) -> np.ndarray:
    """``points (N, 3)``, shared by every pose, or ``(T, N, 3)``, one set per pose: ``(1 or T, N, 3)``."""
    w = _points(points, "points")
    if w.ndim == 2:
        w = w[None]
    if w.ndim != 3 or w.shape[0] not in (1, poses):
        raise ValueError(f"points must have shape (N, 3) or (T={poses}, N, 3), got {np.shape(points)}")
    return w


def validate_poses(positions: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check ``positions (T, 3)`` and ``headings (T,)``; return them as float64 arrays."""
    p = _points(positions, "positions")
    h = np.asarray(headings, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"positions must have shape (T, 3), got {p.shape}")
    if h.shape != (p.shape[0],):
        raise ValueError(f"headings must have shape (T,) = ({p.shape[0]},) to match positions, got {h.shape}")
    if p.shape[0] == 0:
        raise ValueError("positions is empty: a trajectory needs at least one pose")
    if not np.all(np.isfinite(h)):
        raise ValueError("headings contains NaN or inf; headings are finite radians")
    return p, h


def validate_depths(depths: np.ndarray, camera: Camera, count: int) -> np.ndarray:
    """Check the form of ``depths (T, H, W)``: one float map of metres per pose.

    Values are checked where they are read (:func:`reproject`), so that a trajectory's
    131 MB of depth is not scanned twice; :func:`check_depth_values` scans all of it.
    """
    d = np.asarray(depths)
    expected = (count, camera.height, camera.width)
    if d.shape != expected:
        raise ValueError(f"depths must have shape (T, H, W) = {expected}, got {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"depths must be float metres, got dtype {d.dtype}")
    return d


def check_depth_values(depth: np.ndarray, name: str = "depths") -> None:
    """Depth must be finite, non-negative metres (0 = no return)."""
    d = np.asarray(depth)
    lo, hi = (float(d.min()), float(d.max())) if d.size else (0.0, 0.0)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError(f"{name} contains NaN or inf; mark missing depth with 0 instead")
    if lo < 0:
        raise ValueError(f"{name} contains negative values; depth is z-distance in metres (0 = no return)")


def world_to_camera(points: np.ndarray, positions: np.ndarray, headings: np.ndarray, camera: Camera) -> np.ndarray:
    """World points into the camera frame of each pose.

    ``points (N, 3)`` (shared by every pose) or ``(T, N, 3)``; returns ``(T, N, 3)``.
    Camera axes in world coordinates: right ``(cos t, 0, -sin t)``, down ``(0, -1, 0)``,
    forward ``(-sin t, 0, -cos t)``.
    """
    p, h = validate_poses(positions, headings)
    w = _pose_points(points, p.shape[0])
    rel = w - (p + np.array([0.0, camera.sensor_height, 0.0]))[:, None, :]
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    x = c * rel[..., 0] - s * rel[..., 2]
    y = -rel[..., 1]
    z = -s * rel[..., 0] - c * rel[..., 2]
    return np.stack([x, y, z], axis=-1)


def camera_to_world(cam: np.ndarray, positions: np.ndarray, headings: np.ndarray, camera: Camera) -> np.ndarray:
    """Inverse of :func:`world_to_camera`: ``cam (T, N, 3)`` -> world ``(T, N, 3)``."""
    p, h = validate_poses(positions, headings)
    q = np.asarray(cam, dtype=np.float64)
    if q.ndim != 3 or q.shape[0] != p.shape[0] or q.shape[-1] != 3:
        raise ValueError(f"cam must have shape (T={p.shape[0]}, N, 3), got {q.shape}")
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    wx = c * x - s * z
    wy = -y
    wz = -s * x - c * z
    origin = p + np.array([0.0, camera.sensor_height, 0.0])
    return np.stack([wx, wy, wz], axis=-1) + origin[:, None, :]


def project(cam: np.ndarray, camera: Camera) -> np.ndarray:
    """Camera-frame points to continuous pixels ``(u, v)``; NaN for points not in front (z <= 0)."""
    q = np.asarray(cam, dtype=np.float64)
    z = q[..., 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    u = camera.fx * q[..., 0] / zs + camera.cx
    v = camera.fy * q[..., 1] / zs + camera.cy
    uv = np.stack([u, v], axis=-1)
    uv[~front] = np.nan
    return uv


def back_project(uv: np.ndarray, depth: np.ndarray, camera: Camera) -> np.ndarray:
    """Continuous pixels ``(..., 2)`` with z-depth ``(...)`` to camera-frame points ``(..., 3)``."""
    p = np.asarray(uv, dtype=np.float64)
    d = np.asarray(depth, dtype=np.float64)
    if p.shape[-1] != 2 or p.shape[:-1] != d.shape:
        raise ValueError(f"uv must have shape (..., 2) matching depth (...); got uv {p.shape}, depth {d.shape}")
    x = (p[..., 0] - camera.cx) / camera.fx * d
    y = (p[..., 1] - camera.cy) / camera.fy * d
    return np.stack([x, y, d], axis=-1)


def in_image(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """Whether continuous pixels fall inside the image (NaN pixels do not)."""
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)


def pixel_index(uv: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Integer ``(rows, cols)`` of the pixels containing ``uv``, clipped to the image."""
    uv = np.nan_to_num(np.asarray(uv, dtype=np.float64), nan=0.0)
    cols = np.clip(np.floor(uv[..., 0]).astype(np.int64), 0, camera.width - 1)
    rows = np.clip(np.floor(uv[..., 1]).astype(np.int64), 0, camera.height - 1)
    return rows, cols


@dataclass(frozen=True)
class Visibility:
    """Points seen from a set of poses (Sec. 3.2 project-reproject check), all ``(T, N, ...)``.

    ``cam``: camera-frame coordinates; ``uv``: projected pixels (NaN behind the camera);
    ``in_image``: the pixel lies inside the image; ``visible``: in the image and the depth
    at that pixel back-projects to within ``threshold`` metres of the point.
    """

    cam: np.ndarray
    uv: np.ndarray
    in_image: np.ndarray
    visible: np.ndarray


def visibility(
    camera: Camera,
    positions: np.ndarray,
    headings: np.ndarray,
    depths: np.ndarray,
    points: np.ndarray,
    threshold: float = VISIBILITY_THRESHOLD_M,
) -> Visibility:
    """The project-reproject visibility test of Sec. 3.2, batched over poses and points.

    A world point ``w`` is projected to pixel ``p`` of frame ``k``; ``p`` is back-projected
    with ``depths[k]`` at ``p`` to ``w_hat``; ``w`` is visible iff ``p`` is in the image,
    the depth there is valid (> 0) and ``||w - w_hat||_2 < threshold``.
    """
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0 metres, got {threshold}")
    p, h = validate_poses(positions, headings)
    return reproject(camera, p, h, validate_depths(depths, camera, p.shape[0]), points, threshold)


def reproject(
    camera: Camera, positions: np.ndarray, headings: np.ndarray, depths: np.ndarray, points: np.ndarray, threshold: float
) -> Visibility:
    """:func:`visibility` on depth maps the caller has already validated.

    One compiled pass (:func:`_reproject`) over every (pose, point) pair: the numpy definition
    (:func:`world_to_camera`, :func:`project`, :func:`in_image`, :func:`pixel_index`, the
    depth read, :func:`back_project` and the distance) operation for operation, without the ~15
    temporary arrays it makes (a single pose's test, the oracle's per decision, took ~1 ms).
    The headings' cosines and sines come from numpy, so every value equals the definition's.
    """
    p, h = np.asarray(positions, dtype=np.float64), np.asarray(headings, dtype=np.float64)
    w = _pose_points(points, p.shape[0])
    t, n = p.shape[0], w.shape[1]
    cam, uv = np.empty((t, n, 3)), np.empty((t, n, 2))
    inside, visible = np.empty((t, n), dtype=bool), np.empty((t, n), dtype=bool)
    bad = _reproject(camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height, camera.sensor_height,
                     p, np.cos(h), np.sin(h), depths, np.ascontiguousarray(w), float(threshold), cam, uv, inside, visible)
    if bad:  # the definition's message, from the depth values the test read
        frame = np.arange(t)[:, None]
        rows, cols = pixel_index(uv, camera)
        check_depth_values(depths[frame, rows, cols].astype(np.float64))
    return Visibility(cam=cam, uv=uv, in_image=inside, visible=visible)


@numba.njit(cache=True, nogil=True)
def _reproject(fx, fy, cx, cy, width, height, sensor_height, positions, cos_h, sin_h, depths, points, threshold,
               cam, uv, inside, visible):  # pragma: no cover - compiled; checked against numpy in test_geometry
    """Fill ``cam``, ``uv``, ``inside`` and ``visible`` ``(T, N, ...)``; True when a depth value
    read is NaN, inf or negative (the caller raises :func:`check_depth_values`' error)."""
    bad = False
    shared = points.shape[0] == 1
    for k in range(positions.shape[0]):
        ox, oy, oz = positions[k, 0], positions[k, 1] + sensor_height, positions[k, 2]
        c, s = cos_h[k], sin_h[k]
        for j in range(points.shape[1]):
            q = 0 if shared else k
            rx, ry, rz = points[q, j, 0] - ox, points[q, j, 1] - oy, points[q, j, 2] - oz
            x = c * rx - s * rz
            y = -ry
            z = -s * rx - c * rz
            cam[k, j, 0], cam[k, j, 1], cam[k, j, 2] = x, y, z
            if z > 1e-9:
                u, v = fx * x / z + cx, fy * y / z + cy
            else:
                u, v = np.nan, np.nan
            uv[k, j, 0], uv[k, j, 1] = u, v
            ins = (u >= 0) and (u < width) and (v >= 0) and (v < height)
            inside[k, j] = ins
            col = 0 if np.isnan(u) else min(max(np.floor(u), 0.0), width - 1.0)
            row = 0 if np.isnan(v) else min(max(np.floor(v), 0.0), height - 1.0)
            d = np.float64(depths[k, int(row), int(col)])
            if not np.isfinite(d) or d < 0:
                bad = True
            if ins and d > 0:
                dx = (u - cx) / fx * d - x
                dy = (v - cy) / fy * d - y
                dz = d - z
                visible[k, j] = np.sqrt(dx * dx + dy * dy + dz * dz) < threshold
            else:
                visible[k, j] = False
    return bad


def egocentric_angles(points: np.ndarray, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """Floor-plane angle of each point from each pose's heading, positive to the left.

    ``points (N, 3)`` or ``(T, N, 3)``; returns ``(T, N)`` radians in ``(-pi, pi]``.
    """
    p, h = validate_poses(positions, headings)
    w = _points(points, "points")
    if w.ndim == 2:
        w = w[None]
    rel = w - p[:, None, :]
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    right = c * rel[..., 0] - s * rel[..., 2]
    fwd = -s * rel[..., 0] - c * rel[..., 2]
    return np.arctan2(0.0 - right, fwd)  # 0.0 - x: no -0.0, so straight behind is +pi


# --- rotation (habitat quaternions) ------------------------------------------------------------
def heading_to_quaternion(heading: float) -> list[float]:
    """Habitat ``[x, y, z, w]`` of a rotation by ``heading`` about +y (0 faces -z, left positive)."""
    return [0.0, float(np.sin(heading / 2)), 0.0, float(np.cos(heading / 2))]


def quaternion_to_heading(q) -> float:
    """Heading about +y of a habitat ``[x, y, z, w]`` quaternion (its yaw; pitch/roll ignored).
    ``q`` and ``-q`` are the same rotation and give the same heading."""
    x, y, z, w = (float(v) for v in q)
    # yaw of the rotated forward vector (0, 0, -1)
    fx = -2.0 * (x * z + w * y)
    fz = -(1.0 - 2.0 * (x * x + y * y))
    return float(np.arctan2(-fx, -fz))
