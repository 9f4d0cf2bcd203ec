"""Episode videos: why an episode failed, one frame per decision (issue 17; App. H's figures, moving).

Each frame of ``{eval}/videos/{episode_id}.mp4`` shows, at one decision of the record:

* the RGB observation;
* the padded canvas the model saw, with the predicted pixel (red), the oracle pixel (green,
  :class:`g2p.policies.OraclePixel` asked at the same pose) and the chosen directive;
* the history strip: the frames the row's history strategy selects there, latest first, with
  their trajectory dots as the model saw them, each captioned with its step (ViKeyMem's
  keyframes outlined in orange);
* a top-down map: the navigable floor, the reference path, the success radius around the
  goal, the path walked so far and, on the last frame, where the agent stopped.

Nothing is stored during evaluation: the frames are re-rendered from the record's poses
(``trajectory``, ``headings``) and its answers (``answers``: the step of each call and the
text), so a video can be made from any finished run (``python -m g2p video RUN EPISODE``) as
well as by the evaluation itself (``videos=N|failures|failures:N|all``; a sweep takes
``scale.videos``). ``{episode_id}.png``, the
first frame, is the report's thumbnail.
"""
from __future__ import annotations

import json
import textwrap
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image, ImageDraw, ImageFont

from g2p.agent import Trajectory, View
from g2p.history.overlay import trajectory_dots
from g2p.metrics import SUCCESS_DISTANCE_M
from g2p.model.inputs import InputConfig, chat
from g2p.paradigms import ACTION_WORDS, SELECT_PIXEL, parse_output
from g2p.policies import OraclePixel
from g2p.qualitative import floor_map
from g2p.store import atomic_write

FPS = 2  # decisions per second of video
WIDTH, HEIGHT = 1280, 368  # pixels, both multiples of ffmpeg's 16-pixel macro blocks
BODY_TOP, THUMB, MAP = 40, 96, 300  # panel titles' row, history thumbnails, the map's square
KEYFRAME_STRATEGIES = ("vikeymem",)


def check_spec(spec) -> str:
    """``videos=`` normalised: ``none``, ``N`` (the first N episodes by id), ``failures`` (every
    unsuccessful one), ``failures:N`` (the first N of those) or ``all``; a clear error otherwise."""
    spec = str(spec).strip().lower()
    if spec in ("none", "all", "failures") or spec.isdigit() or (spec.startswith("failures:") and spec[9:].isdigit()):
        return "none" if spec in ("0", "failures:0") else spec
    raise ValueError(f"videos={spec!r}: choose none, a number of episodes N, failures, failures:N or all")


def choose(table: pd.DataFrame, spec) -> list[str]:
    """The episode ids ``videos=spec`` asks of an evaluation's records (:func:`check_spec`)."""
    spec, ids = check_spec(spec), sorted(table.episode_id)
    if spec == "none":
        return []
    if spec.startswith("failures"):
        failed = sorted(table.episode_id[table.success < 0.5])
        return failed[: int(spec[9:])] if ":" in spec else failed
    return ids if spec == "all" else ids[: int(spec)]


def decisions(record) -> list[tuple[int, list[str]]]:
    """The record's policy calls grouped by decision: ``(step, [answer of each round])``."""
    out: list[tuple[int, list[str]]] = []
    for step, text in json.loads(record["answers"]):
        if out and out[-1][0] == step and out[-1][1] == [SELECT_PIXEL]:
            out[-1][1].append(text)  # action_pixel_seq's second round, at the same pose
        else:
            out.append((int(step), [text]))
    return out


def episode_video_frames(record, episode, sim, reference: np.ndarray, icfg: InputConfig, strategy,
                         history_name: str) -> list[np.ndarray]:
    """The video's frames ``(HEIGHT, WIDTH, 3) uint8`` of one record (a row of ``records.parquet``)."""
    path = np.asarray(record["trajectory"], dtype=np.float64).reshape(-1, 3)
    headings = np.asarray(record["headings"], dtype=np.float64)
    calls = decisions(record)
    oracle = OraclePixel("pixel", icfg.canvas)
    oracle.reset(episode, sim)
    top = TopDown(*floor_map(sim, np.vstack([path, reference, episode.goal[None]])), MAP)
    obs = sim.reset(path[0], headings[0])
    traj = Trajectory(sim.config.camera, obs, keep_frames=True)
    frames = []
    for i, (step, texts) in enumerate(calls):  # calls come in step order: the trajectory grows to each
        while len(traj.positions) <= step:  # the last reset is the call's pose, where the oracle's follower starts
            obs = sim.reset(path[len(traj.positions)], headings[len(traj.positions)])
            traj.add(obs)
        track = traj.track()
        picked = [int(k) for k in strategy.select(track, step)]
        c = chat(icfg, episode.instruction.text, obs.rgb, [traj.rgb[k] for k in picked],
                 [trajectory_dots(track, k, step) for k in picked], generate=True, steps=step,
                 headings=track.headings[:step + 1])
        decision = parse_output(icfg.paradigm, texts[-1], len(texts))
        oracle_coord = oracle.coord(View(episode, obs, traj, "pixel"))
        final = i == len(calls) - 1
        img = Image.new("RGB", (WIDTH, HEIGHT), "white")
        d = ImageDraw.Draw(img)
        title = f"{record['episode_id']}: {textwrap.shorten(episode.instruction.text, 170)}"
        d.text((6, 4), title, fill="black", font=_font(12))
        if final:
            d.text((6, 20), f"SR {record['success']:.0f}, NE {record['ne']:.2f} m, "
                            f"{'stopped' if record['called_stop'] else 'out of steps'}", fill="black", font=_font(12))
        # the RGB frame and the canvas with the predicted (red) and the oracle (green) pixel
        x0, y0 = 6, BODY_TOP + 16
        img.paste(Image.fromarray(obs.rgb), (x0, y0))
        d.text((x0, BODY_TOP), f"RGB, step {step}", fill="black", font=_font(11))
        x1 = x0 + obs.rgb.shape[1] + 10
        img.paste(Image.fromarray(c.images[0]), (x1, y0))
        d.text((x1, BODY_TOP), f"{' / '.join(texts)} -> {_directive(decision, icfg.canvas)}", fill="black",
               font=_font(11))
        for coord, colour in ((oracle_coord, (0, 200, 0)), (decision.coord, (230, 0, 0))):
            if coord is not None:
                px, py = icfg.canvas.normalized_to_canvas(np.asarray(coord))
                d.ellipse([x1 + px - 5, y0 + py - 5, x1 + px + 5, y0 + py + 5], fill=colour, outline="white")
        d.text((x1, y0 + c.images[0].shape[0] + 4), f"red: predicted; green: oracle {oracle_coord[0]:03d}, "
                                                    f"{oracle_coord[1]:03d}", fill="black", font=_font(10))
        # the history strip, latest first, 4 frames a row
        x2 = x1 + c.images[0].shape[1] + 10
        d.text((x2, BODY_TOP), f"history ({history_name}): {len(picked)} frame(s), latest first", fill="black",
               font=_font(11))
        if not picked:
            d.text((x2 + 10, y0 + 60), "no history images", fill="grey", font=_font(11))
        for k, (frame, t) in enumerate(zip(c.images[1:], picked)):
            fx, fy = x2 + (k % 4) * (THUMB + 6), y0 + (k // 4) * (THUMB + 6)
            img.paste(Image.fromarray(frame).resize((THUMB, THUMB), Image.BILINEAR), (fx, fy))
            if history_name in KEYFRAME_STRATEGIES:
                d.rectangle([fx - 2, fy - 2, fx + THUMB + 1, fy + THUMB + 1], outline=(255, 140, 0), width=2)
            d.text((fx + 3, fy + 2), f"t={t}", fill="white", font=_font(10), stroke_width=1, stroke_fill="black")
        # the top-down map
        x3 = WIDTH - MAP - 6
        d.text((x3, BODY_TOP), "map: reference (green), walked (blue), goal radius", fill="black", font=_font(10))
        img.paste(top.draw(reference, path[: step + 1], episode.goal, path[-1] if final else None), (x3, y0))
        frames.append(np.asarray(img))
    return frames


class TopDown:
    """A top-down map panel: the navigable floor (:func:`g2p.qualitative.floor_map`) scaled into
    a ``size`` square, world ``(x, z)`` mapped to its pixels."""

    def __init__(self, free: np.ndarray, extent: tuple[float, ...], size: int) -> None:
        self.extent = extent
        self.scale = size / max(extent[1] - extent[0], extent[3] - extent[2])
        w, h = int((extent[1] - extent[0]) * self.scale), int((extent[3] - extent[2]) * self.scale)
        floor = np.where(np.flipud(free)[..., None], 250, 150).astype(np.uint8).repeat(3, axis=2)  # z up
        self.base = Image.new("RGB", (size, size), (255, 255, 255))
        self.base.paste(Image.fromarray(floor).resize((max(w, 1), max(h, 1)), Image.NEAREST), (0, 0))
        self.height = h

    def px(self, points: np.ndarray) -> list[tuple[float, float]]:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        u = (p[:, 0] - self.extent[0]) * self.scale
        v = self.height - (p[:, 2] - self.extent[2]) * self.scale
        return list(zip(u.tolist(), v.tolist()))

    def draw(self, reference: np.ndarray, walked: np.ndarray, goal: np.ndarray, stop: np.ndarray | None) -> Image.Image:
        img = self.base.copy()
        d = ImageDraw.Draw(img)
        d.line(self.px(reference), fill=(0, 160, 0), width=2)
        (gx, gy), r = self.px(goal)[0], SUCCESS_DISTANCE_M * self.scale
        d.ellipse([gx - r, gy - r, gx + r, gy + r], outline=(230, 0, 0), width=1)
        d.line(self.px(walked) if len(walked) > 1 else self.px(walked) * 2, fill=(30, 90, 220), width=2)
        (ax, ay) = self.px(walked[-1])[0]
        d.ellipse([ax - 3, ay - 3, ax + 3, ay + 3], fill=(30, 90, 220))
        if stop is not None:
            (sx, sy) = self.px(stop)[0]
            d.line([sx - 5, sy - 5, sx + 5, sy + 5], fill="black", width=2)
            d.line([sx - 5, sy + 5, sx + 5, sy - 5], fill="black", width=2)
        return img


def _directive(decision, canvas) -> str:
    if not decision.ok:
        return f"unparsable ({decision.failure}): forward fallback"
    if decision.coord is not None:
        return canvas.region_of(decision.coord).name.replace("RGB", "FORWARD")
    return ", ".join(ACTION_WORDS[a] for a in decision.actions)


@lru_cache(maxsize=None)
def _font(size: int):
    return ImageFont.load_default(size=size)


def write_video(frames: list[np.ndarray], out: Path, fps: int = FPS) -> Path:
    """``out`` (MP4, H.264 by imageio's ffmpeg) and its first frame as ``out.png``, both atomically."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError(f"{out}: no frames (the record has no policy call)")
    atomic_write(out, lambda p: imageio.mimwrite(p, frames, fps=fps, codec="libx264", macro_block_size=16,
                                                 format="FFMPEG"))
    atomic_write(out.with_suffix(".png"), lambda p: Image.fromarray(frames[0]).save(p))
    return out


def episode_videos(eval_out: str | Path, episode_ids: list[str], out: str | Path | None = None, cfg=None,
                   episodes=None) -> list[Path]:
    """Render the videos of these episodes of a finished (or partly finished) evaluation folder
    (``out``: the path of the one video when there is one episode); the split, its controls
    and the simulator are loaded once for all of them. ``cfg`` and ``episodes`` (the
    evaluation's :class:`g2p.config.EvalConfig` and its episodes, controls applied): what the
    evaluation itself passes, so nothing is read back (the stored config alone takes ~0.5 s)."""
    from g2p.config import stored_eval_config
    from g2p.controls import control_instructions
    from g2p.records import open_split, record_files
    from g2p.sim import SceneSimulators

    eval_out = Path(eval_out)
    for episode_id in episode_ids:
        if not (eval_out / "records" / f"{episode_id}.parquet").exists():
            have = [p.stem for p in record_files(eval_out)][:5]
            raise FileNotFoundError(f"{eval_out}/records/{episode_id}.parquet does not exist: episode {episode_id!r} "
                                    f"is not recorded in {eval_out} (recorded: {', '.join(have) or 'none'}"
                                    f"{', ...' if len(have) == 5 else ''})")
    if out is not None and len(episode_ids) != 1:
        raise ValueError(f"out={out} names one video, for {len(episode_ids)} episodes")
    if cfg is None:
        cfg = stored_eval_config(eval_out)
    if episodes is None:
        _, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
        episodes = control_instructions(episodes, cfg.instructions)  # the instruction the policy was given
    icfg = cfg.model.input_config(paradigm=cfg.paradigm.name, overlay=cfg.history.overlay)
    strategy = cfg.history.build(cfg.max_images)
    sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
    made = []
    try:
        for episode_id in sorted(episode_ids, key=lambda i: (episodes[i].scene_id, i)):  # one scene after another
            record = pd.read_parquet(eval_out / "records" / f"{episode_id}.parquet").iloc[0]
            e = episodes[episode_id]
            frames = episode_video_frames(record, e, sims.get(e.scene_id), np.asarray(episodes.reference(episode_id),
                                          dtype=np.float64), icfg, strategy, cfg.history.name)
            made.append(write_video(frames, Path(out) if out else eval_out / "videos" / f"{episode_id}.mp4"))
    finally:
        sims.close()
    return made


def chosen_videos(eval_out: str | Path, spec) -> tuple[list[str], list[str]]:
    """The episodes ``videos=spec`` asks of a complete evaluation, and those of them without a video yet."""
    eval_out = Path(eval_out)
    if check_spec(spec) == "none":
        return [], []
    ids = choose(pd.read_parquet(eval_out / "records.parquet", columns=["episode_id", "success"]), spec)
    return ids, [i for i in ids if not (eval_out / "videos" / f"{i}.png").exists()]


def evaluation_videos(eval_out: str | Path, spec, cfg=None, episodes=None) -> list[Path]:
    """Make the videos ``videos=spec`` asks of a complete evaluation that do not exist yet; return
    every chosen one (``cfg``, ``episodes``: as :func:`episode_videos` takes them)."""
    ids, missing = chosen_videos(eval_out, spec)
    if missing:
        episode_videos(eval_out, missing, cfg=cfg, episodes=episodes)
    return [Path(eval_out) / "videos" / f"{i}.mp4" for i in ids]
