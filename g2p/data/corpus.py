"""The training corpus: oracle rollouts of the train episodes and every per-step target (Sec. 3.2).

Layout of a corpus directory::

    corpus.json               what was built from what (dataset file + hash, configs, fingerprint)
    episodes/{id}.npz         one per episode: frames (zlib-compressed RGB, stored once), poses,
                              actions, and the overlay source data (the trajectory's per-frame
                              pixels ``uv (T, T, 2)`` and visibility ``visible (T, T)``)
    episodes/{id}.parquet     its samples (one row per step)
    index.parquet             all samples, written when every episode is done
    stats.json                the statistics the paper reports (printed by ``build_corpus``)

A sample row holds the step's targets for every paradigm (GT pixel with its region,
waypoint and continuous RGB pixel ``rgb_x, rgb_y``, next action, next four actions, the
action-pixel strings), the uncapped ViKeyMem keyframe count so far (the paper's statistic),
the Euclidean distance to the goal, and ``path_angle``, the egocentric angle of the next
waypoints' mean direction (``PixelTargets.direction``; a research option's target). History
frames are not stored per strategy: an episode's poses and views are what every strategy
reads, so :func:`episode_track` rebuilds
its :class:`~g2p.track.Track` and the configured strategy selects from it, in training as at
evaluation (:class:`g2p.history.HistoryConfig`). The blue dots on history frame k at step t
are ``uv[k, :t + 1][visible[k, :t + 1]]`` (:mod:`g2p.history.overlay`).

Building is parallel over episodes (a process pool) and resumable: an episode's files are
written atomically, the parquet last, so an episode counts as done iff its parquet exists;
a killed build reruns only the missing episodes and never duplicates samples.
"""
from __future__ import annotations

import json
import time
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from g2p.canvas import Canvas, Region
from g2p.data.episodes import Episode, load_split
from g2p.data.rollout import RolloutConfig, oracle_rollout
from g2p.geometry import Camera
from g2p.history.vikeymem import ViKeyMem
from g2p.labels import LabelConfig, PixelTargets, action_targets, pixel_targets
from g2p.paradigms import target_strings
from g2p.provenance import sha256_file
from g2p.store import atomic_write, config_hash, stale_temps
from g2p.sim import SceneSimulators
from g2p.sim.protocol import SimConfig
from g2p.track import Track

FORMAT = 2  # 2: no per-strategy history columns (tracks rebuilt from the stored views)


@dataclass(frozen=True)
class CorpusConfig:
    backend: str = "embedded"
    sim: SimConfig = field(default_factory=SimConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    label: LabelConfig = field(default_factory=LabelConfig)
    canvas: Canvas = field(default_factory=Canvas)
    format: int = FORMAT
    workers: int = 1

    def fingerprint(self) -> str:
        return config_hash({k: v for k, v in asdict(self).items() if k != "workers"})  # workers do not change the result


@dataclass(frozen=True)
class CorpusSummary:
    root: Path
    episodes: int
    samples: int
    built_now: int  # episodes built by this call (the rest were already done)
    samples_per_s: float
    stats: dict


def build_corpus(episodes_file: str | Path, scenes_dir: str | Path, out: str | Path,
                 config: CorpusConfig = CorpusConfig(), progress: bool = True) -> CorpusSummary:
    """Build (or resume) the corpus of every episode in ``episodes_file``."""
    out = Path(out)
    episodes = load_split(episodes_file).episodes
    manifest = {"episodes_file": str(episodes_file), "episodes_sha256": sha256_file(episodes_file),
                "episodes": len(episodes), "config": asdict(config), "fingerprint": config.fingerprint()}
    _claim(out, manifest)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    for stale in stale_temps(out / "episodes"):  # left by a killed writer
        stale.unlink()
    todo = [e for e in episodes if not _done(out, e.episode_id)]
    bar = tqdm(total=len(episodes), initial=len(episodes) - len(todo), desc="corpus", unit="ep", disable=not progress)
    rate = build_each(_build_episode, [(e, scenes_dir, out, config) for e in todo], config.workers, bar)
    index = pd.concat([pd.read_parquet(_parquet(out, e.episode_id)) for e in episodes], ignore_index=True)
    atomic_write(out / "index.parquet", lambda p: index.to_parquet(p, index=False))
    stats = corpus_stats(index, config.label.stop_radius, config.sim.camera.blind_distance)
    atomic_write(out / "stats.json", lambda p: p.write_text(json.dumps(stats, indent=1)))
    return CorpusSummary(out, len(episodes), len(index), len(todo), rate, stats)


def build_each(build, jobs: list[tuple], workers: int, bar) -> float:
    """``build(*job)`` for every job (each writes one episode and returns its sample count), in a
    pool of ``workers`` spawned processes when there are several, ticking ``bar``; the samples
    built per second."""
    t0, built = time.perf_counter(), 0

    def done(n: int) -> None:
        nonlocal built
        built += n
        bar.update()
        bar.set_postfix(samples_per_s=f"{built / (time.perf_counter() - t0):.0f}")

    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            for f in as_completed([pool.submit(build, *job) for job in jobs]):
                done(f.result())
    else:
        for job in jobs:
            done(build(*job))
    bar.close()
    return built / max(time.perf_counter() - t0, 1e-9)


def corpus_stats(index: pd.DataFrame, stop_radius: float, blind_distance: float) -> dict:
    """Keyframes per 100 steps / per episode (ViKeyMem), target shares."""
    steps = index.groupby("episode_id").size()
    keys = index.groupby("episode_id")["vikeymem_keyframes"].max()
    region = index["region"].to_numpy()
    turn = (region == Region.LEFT) | (region == Region.RIGHT)
    d = index["dist_to_goal"].to_numpy()
    return {
        "episodes": int(len(steps)),
        "samples": int(len(index)),
        "steps_per_episode": float(steps.mean()),
        "vikeymem_keyframes_per_episode": float(keys.mean()),
        "vikeymem_keyframes_per_100_steps": float(100 * keys.sum() / steps.sum()),
        "share": {"forward": float(np.mean(region == Region.RGB)), "turn": float(np.mean(turn)),
                  "stop": float(np.mean(region == Region.STOP))},
        "blind_band_turns": int(np.sum(turn & (d >= stop_radius) & (d < blind_distance))),
    }


def format_stats(stats: dict) -> str:
    s = stats["share"]
    return (f"{stats['episodes']} episodes, {stats['samples']} samples ({stats['steps_per_episode']:.1f} steps/episode)\n"
            f"ViKeyMem keyframes: {stats['vikeymem_keyframes_per_100_steps']:.2f} per 100 steps, "
            f"{stats['vikeymem_keyframes_per_episode']:.2f} per episode (paper: 4-5 per 100 steps, 3-4 per R2R episode)\n"
            f"targets: forward {s['forward']:.1%}, turn {s['turn']:.1%}, stop {s['stop']:.1%}; "
            f"turns in the blind band before the goal: {stats['blind_band_turns']}")


# --- one episode ------------------------------------------------------------------------------
_SIMS: dict[tuple, SceneSimulators] = {}  # one live simulator per process, moved from scene to scene


def simulators(backend: str, scenes_dir: str | Path, sim: SimConfig) -> SceneSimulators:
    """This process's live simulator for ``(backend, scenes_dir, sim)``, moved from scene to scene."""
    key = (backend, str(scenes_dir), sim)
    if key not in _SIMS:
        for old in _SIMS.values():
            old.close()
        _SIMS.clear()
        _SIMS[key] = SceneSimulators(backend, scenes_dir, sim)
    return _SIMS[key]


def _build_episode(e: Episode, scenes_dir: str | Path, out: Path, config: CorpusConfig) -> int:
    roll = oracle_rollout(simulators(config.backend, scenes_dir, config.sim).get(e.scene_id), e, config.rollout,
                          observe=True)
    track = Track(config.sim.camera, roll.locations, roll.headings, roll.depth)
    px = pixel_targets(track, config.canvas, e.goal, config.label)
    return write_episode(out, e, e.episode_id, track, roll.rgb, roll.actions, px, action_targets(roll.actions, 4))


def write_episode(out: Path, e: Episode, episode_id: str, track: Track, rgb: np.ndarray, actions: np.ndarray,
                  px: PixelTargets, nxt: np.ndarray) -> int:
    """Write one corpus episode (``episodes/{episode_id}.npz``, then its ``.parquet``): the poses
    of ``track`` with their frames ``rgb``, the executed ``actions``, and per step the pixel
    targets ``px`` and the next four oracle actions ``nxt (T, 4)``. Returns its sample count."""
    strings = target_strings(px.region, px.coord, nxt)
    n = len(track)
    vk = ViKeyMem()
    rows = {
        "episode_id": [episode_id] * n, "scene_id": [e.scene_id] * n, "step": np.arange(n, dtype=np.int32),
        "instruction": [e.instruction.text] * n,
        "region": px.region.astype(np.int8), "u": px.coord[:, 0].astype(np.int16), "v": px.coord[:, 1].astype(np.int16),
        "waypoint": px.waypoint.astype(np.int32), "rgb_x": px.rgb_xy[:, 0].astype(np.float32),
        "rgb_y": px.rgb_xy[:, 1].astype(np.float32), "action": nxt[:, 0].astype(np.int8),
        "actions4": [r.astype(np.int8) for r in nxt],
        **{f"target_{k}": v for k, v in strings.items()},
        "vikeymem_keyframes": np.array([len(vk.keyframes(track, t)) for t in range(n)], dtype=np.int32),
        "dist_to_goal": np.linalg.norm(track.positions - e.goal, axis=1).astype(np.float32),
        "path_angle": px.direction.astype(np.float32),
    }
    frames = [zlib.compress(f.tobytes(), 1) for f in rgb]
    offsets = np.concatenate([[0], np.cumsum([len(f) for f in frames])]).astype(np.int64)
    npz = out / "episodes" / f"{episode_id}.npz"
    atomic_write(npz, lambda p: np.savez(p, frames=np.frombuffer(b"".join(frames), dtype=np.uint8), offsets=offsets,
                                    frame_shape=np.array(rgb.shape[1:]), positions=track.positions,
                                    headings=track.headings, actions=np.asarray(actions),
                                    uv=track.uv.astype(np.float32), visible=track.visible))
    atomic_write(_parquet(out, episode_id), lambda p: pd.DataFrame(rows).to_parquet(p, index=False))
    return n


def corpus_manifest(root: str | Path) -> dict:
    """A corpus's ``corpus.json``: what it was built from and with."""
    manifest = Path(root) / "corpus.json"
    if not manifest.exists():
        raise FileNotFoundError(f"{manifest} is missing: {root} is not a corpus (python -m g2p.data builds one)")
    return json.loads(manifest.read_text())


def corpus_camera(root: str | Path) -> Camera:
    """The camera a corpus was rendered with (its ``corpus.json``)."""
    return Camera(**corpus_manifest(root)["config"]["sim"]["camera"])


def episode_track(arrays, camera: Camera) -> Track:
    """The :class:`~g2p.track.Track` of a corpus episode from its ``npz`` arrays (poses and views)."""
    return Track.from_views(camera, arrays["positions"], arrays["headings"], arrays["uv"], arrays["visible"])


def load_frames(npz: str | Path, steps) -> np.ndarray:
    """RGB frames ``(len(steps), H, W, 3)`` of one corpus episode."""
    with np.load(npz) as z:
        return np.stack([decode_frame(z["frames"], z["offsets"], z["frame_shape"], s) for s in steps])


def decode_frame(frames: np.ndarray, offsets: np.ndarray, frame_shape: np.ndarray, step: int) -> np.ndarray:
    """Frame ``step`` of an episode file's ``frames`` blob (each frame zlib-compressed alone)."""
    raw = zlib.decompress(frames[offsets[step]:offsets[step + 1]].tobytes())
    return np.frombuffer(raw, dtype=np.uint8).reshape(tuple(frame_shape))


# --- files ------------------------------------------------------------------------------------
def _parquet(out: Path, episode_id: str) -> Path:
    return out / "episodes" / f"{episode_id}.parquet"


def _done(out: Path, episode_id: str) -> bool:
    return _parquet(out, episode_id).exists() and (out / "episodes" / f"{episode_id}.npz").exists()


def _claim(out: Path, manifest: dict) -> None:
    """Write ``corpus.json``, or check that an existing corpus was built from the same inputs."""
    path = out / "corpus.json"
    if path.exists():
        old = json.loads(path.read_text())
        for k in ("episodes_sha256", "fingerprint"):
            if old.get(k) != manifest[k]:
                raise ValueError(f"{out} holds a corpus built with a different {k.split('_')[0]} "
                                 f"({old.get(k)} != {manifest[k]}); build into a new directory or delete it")
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(json.dumps(manifest, indent=1, default=str)))
