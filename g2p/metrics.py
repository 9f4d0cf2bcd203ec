"""VLN-CE episode metrics (paper Sec. 4.1, App. C "Evaluation Metrics").

Definitions follow VLN-CE (Krantz et al. 2020) and its habitat measures:

* NE: geodesic distance from the final position to the goal.
* SR: the agent called STOP and NE < ``success_distance`` (3.0 m).
* OS: some position along the path had geodesic distance < ``success_distance``.
* SPL: ``SR * l / max(p, l)``, ``l`` the start's geodesic distance, ``p`` the Euclidean
  length of the executed path.
* nDTW: ``exp(-DTW(P, R) / (|R| * success_distance))`` with exact DTW under Euclidean
  distance between the executed positions ``P`` (consecutive duplicates dropped, as
  VLN-CE's measure appends a location only when the agent moved) and the reference
  locations ``R`` (the ``locations`` of ``{split}_gt.json.gz``). SDTW = SR * nDTW.
  ``dtw="exact"`` (default, as InternNav) is exact DTW; ``dtw="fastdtw"`` is VLN-CE's default
  (its ``FDTW`` setting: the ``fastdtw`` package, radius 1), an approximation whose distance
  is never below the exact one, so its nDTW is never above: rows scored differently are not
  comparable, and every record says which it used.

Geodesic distances come in as a function, so metrics depend on no simulator. A non-finite
geodesic distance (goal unreachable from the start or from the final position) is kept as
``inf`` in NE, gives SR = OS-at-that-point = 0 and SPL = 0, and sets ``reachable=False``;
how tables treat such episodes is the records' business (they count them).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Callable

import numba
import numpy as np

SUCCESS_DISTANCE_M = 3.0  # VLN-CE: success within 3 m of the goal (its episodes' goal radius too)
DTW_METHODS = ("exact", "fastdtw")

GeodesicToGoal = Callable[[np.ndarray], np.ndarray]
"""Maps points ``(N, 3)`` to their geodesic distances to the episode goal ``(N,)``."""


@dataclass(frozen=True)
class Metric:
    """How a per-episode number is shown: its table label, which way is better, its unit and
    digits (``percent``: stored as a fraction, shown x100)."""

    name: str
    label: str
    better: str = "max"  # max | min
    unit: str = ""
    digits: int = 1
    percent: bool = False
    summarised: bool = True  # evaluation's summary.json gives its mean and 95% interval


def metric(label: str, better: str = "max", unit: str = "", digits: int = 1, percent: bool = False,
           summarised: bool = True):
    """A metric field of :class:`EpisodeMetrics` (its :class:`Metric` in the field's metadata)."""
    return field(metadata={"metric": dict(label=label, better=better, unit=unit, digits=digits, percent=percent,
                                          summarised=summarised)})


@dataclass(frozen=True)
class EpisodeMetrics:
    """The VLN-CE metrics of one episode. A new metric is a field here (with its :func:`metric`
    metadata) and its value in :func:`episode_metrics`: records, summaries and tables read
    :data:`METRICS`."""

    ne: float = metric("NE", "min", "m", 2)
    success: float = metric("SR", percent=True)
    oracle_success: float = metric("OS", percent=True)
    spl: float = metric("SPL", percent=True)
    ndtw: float = metric("nDTW", percent=True)
    sdtw: float = metric("SDTW", percent=True)
    path_length: float = metric("PL", "min", "m", 2)
    reachable: bool = True  # not a metric: whether the goal was reachable (NE excludes unreachable goals)


# numbers an episode record holds besides its EpisodeMetrics (g2p.records.episode_record), and
# the per-row timing tables show
RECORD_METRICS = (
    Metric("steps", "Steps", "min", digits=1),
    Metric("calls", "Calls", "min", digits=2),
    Metric("calls_forward", "# Calls", "min", digits=2),
    Metric("policy_s", "Inf. T", "min", "s per VLM call", 3, summarised=False),
    Metric("device_hours", "Train T", "min", "device-hours", 2, summarised=False),
    Metric("remote_tokens", "Tokens", "min", "per episode (endpoint-reported)", 0, summarised=False),
)
METRICS: dict[str, Metric] = {
    **{f.name: Metric(f.name, **f.metadata["metric"]) for f in fields(EpisodeMetrics) if "metric" in f.metadata},
    **{m.name: m for m in RECORD_METRICS},
}


def path_length(path: np.ndarray) -> float:
    """Euclidean length of a polyline ``(T, 3)``."""
    p = _path(path, "path")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@numba.njit(cache=True)
def _dtw(cost: np.ndarray) -> float:
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            best = min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
            acc[i, j] = cost[i - 1, j - 1] + best
    return acc[n, m]


def dtw(a: np.ndarray, b: np.ndarray) -> float:
    """Exact dynamic time warping distance between point sequences under Euclidean cost."""
    pa, pb = _path(a, "a"), _path(b, "b")
    cost = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1)
    return float(_dtw(np.ascontiguousarray(cost)))


def fast_dtw(a: np.ndarray, b: np.ndarray) -> float:
    """VLN-CE's approximate DTW: ``fastdtw.fastdtw(a, b, dist=euclidean)`` (radius 1)."""
    from fastdtw import fastdtw

    pa, pb = _path(a, "a"), _path(b, "b")
    return float(fastdtw(pa, pb, dist=lambda u, v: float(np.linalg.norm(u - v)))[0])


def ndtw(path: np.ndarray, reference: np.ndarray, success_distance: float = SUCCESS_DISTANCE_M,
         method: str = "exact") -> float:
    """Normalised DTW of the executed ``path`` against the ``reference`` locations."""
    if method not in DTW_METHODS:
        raise ValueError(f"unknown DTW method {method!r}; choose one of {list(DTW_METHODS)}")
    p, r = _path(path, "path"), _path(reference, "reference")
    distance = (dtw if method == "exact" else fast_dtw)(_dedup(p), r)
    return float(np.exp(-distance / (r.shape[0] * success_distance)))


def episode_metrics(
    path: np.ndarray,
    reference: np.ndarray,
    called_stop: bool,
    geodesic_to_goal: GeodesicToGoal,
    success_distance: float = SUCCESS_DISTANCE_M,
    dtw_method: str = "exact",
) -> EpisodeMetrics:
    """All VLN-CE metrics of one episode from its executed positions ``path (T, 3)``."""
    p, r = _path(path, "path"), _path(reference, "reference")
    if not success_distance > 0:
        raise ValueError(f"success_distance must be > 0 metres, got {success_distance}")
    d = np.asarray(geodesic_to_goal(p), dtype=np.float64)
    if d.shape != (p.shape[0],):
        raise ValueError(f"geodesic_to_goal must return one distance per point, shape ({p.shape[0]},); got {d.shape}")
    if np.any(np.isnan(d)) or np.any(d < 0):
        raise ValueError("geodesic_to_goal returned NaN or negative distances; use inf for unreachable points")
    reachable = bool(np.isfinite(d[0]) and np.isfinite(d[-1]))
    ne = float(d[-1])
    success = float(bool(called_stop) and ne < success_distance)
    oracle = float(np.any(d < success_distance))
    length = path_length(p)
    start = float(d[0])
    if not np.isfinite(start):
        spl = 0.0
    elif max(length, start) == 0.0:
        spl = success
    else:
        spl = success * start / max(length, start)
    nd = ndtw(p, r, success_distance, dtw_method)
    return EpisodeMetrics(
        ne=ne,
        success=success,
        oracle_success=oracle,
        spl=float(spl),
        ndtw=nd,
        sdtw=success * nd,
        path_length=length,
        reachable=reachable,
    )


def _path(arr: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty (T, 3) array of positions, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf positions")
    return a


def _dedup(p: np.ndarray) -> np.ndarray:
    keep = np.ones(p.shape[0], dtype=bool)
    keep[1:] = np.any(p[1:] != p[:-1], axis=1)
    return p[keep]


# --- statistics over episodes (tables, summaries) -------------------------------------------------
def bootstrap_ci(x: np.ndarray, resamples: int = 1000, seed: int = 0) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the mean of ``x`` (finite values)."""
    rng = np.random.default_rng(seed)
    boots = rng.choice(x, size=(resamples, len(x))).mean(axis=1)
    return float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def bootstrap_ci_grouped(groups: list[np.ndarray], resamples: int = 1000, seed: int = 0) -> tuple[float, float]:
    """95% interval of the pooled mean over groups (seeds): resample the groups, then the
    values within each chosen group (two-level bootstrap, across seeds and episodes)."""
    rng = np.random.default_rng(seed)
    groups = [np.asarray(g, np.float64) for g in groups if len(g)]
    boots = np.empty(resamples)
    for r in range(resamples):
        picked = [groups[i] for i in rng.integers(0, len(groups), len(groups))]
        boots[r] = np.concatenate([g[rng.integers(0, len(g), len(g))] for g in picked]).mean()
    return float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def paired_p_value(a: np.ndarray, b: np.ndarray, resamples: int = 2000, seed: int = 0) -> float:
    """Two-sided paired sign-flip permutation test of mean(a - b) = 0 (a, b: the same episodes).
    Signs are drawn as int8 and summed by one float32 product; sums within 1e-3 of the
    observed one count as at least as extreme (float32 rounding on thousands of episodes)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    if not len(d) or not np.any(d):
        return 1.0
    signs = np.random.default_rng(seed).integers(0, 2, size=(resamples, len(d)), dtype=np.int8) * 2 - 1
    sums = np.abs(signs.astype(np.float32) @ d.astype(np.float32))
    extreme = sums >= abs(d.sum()) - 1e-3
    return float((extreme.sum() + 1) / (resamples + 1))
