"""Episode videos (g2p/video.py): one frame per decision, re-rendered from the records."""
import json

import imageio.v2 as imageio
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from g2p.__main__ import main as g2p_main
from g2p.config import DatasetConfig, EvalConfig, PolicyConfig, stored_eval_config
from g2p.evaluate import evaluate
from g2p.paradigms import SELECT_PIXEL
from g2p.records import open_split
from g2p.sim import make_simulator
from g2p.video import HEIGHT, WIDTH, check_spec, choose, decisions, episode_video_frames


@pytest.fixture(scope="module")
def run(r2r, tmp_path_factory):
    """A finished random-policy evaluation of the two val_unseen episodes, a video of each."""
    out = tmp_path_factory.mktemp("videos")
    cfg = EvalConfig(policy=PolicyConfig(name="random"), dataset=DatasetConfig.embedded_at(r2r), out=str(out),
                     progress=False, videos="all", max_steps=24)
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    evaluate(cfg)
    return out


def test_choose_and_check_spec():
    table = pd.DataFrame({"episode_id": ["b", "a", "c"], "success": [1.0, 0.0, 0.0]})
    assert choose(table, "1") == ["a"] and choose(table, 2) == ["a", "b"]
    assert choose(table, "failures") == ["a", "c"] and choose(table, "failures:1") == ["a"]
    assert choose(table, "all") == ["a", "b", "c"] and choose(table, "none") == [] == choose(table, "0")
    with pytest.raises(ValueError, match="videos='some'.*failures:N"):
        check_spec("some")


def test_decisions_group_the_two_rounds_of_a_select_pixel_call():
    answers = [(0, SELECT_PIXEL), (0, "500, 500"), (3, "Forward"), (3, SELECT_PIXEL), (3, "Stop")]
    assert decisions({"answers": json.dumps(answers)}) == [(0, [SELECT_PIXEL, "500, 500"]), (3, ["Forward"]),
                                                           (3, [SELECT_PIXEL, "Stop"])]


def test_a_video_has_one_frame_per_decision_with_the_predicted_pixel(run):
    table = pd.read_parquet(run / "records.parquet")
    assert sorted(p.stem for p in (run / "videos").glob("*.mp4")) == sorted(table.episode_id)
    cfg = stored_eval_config(run)
    _, split = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
    icfg = cfg.model.input_config(paradigm="pixel", overlay=cfg.history.overlay)
    for _, rec in table.iterrows():
        calls = json.loads(rec.answers)
        video = [f for f in imageio.get_reader(run / "videos" / f"{rec.episode_id}.mp4")]
        assert len(video) == len(calls) > 0 and video[0].shape == (HEIGHT, WIDTH, 3)
        e = split[rec.episode_id]
        sim = make_simulator("embedded", e.scene_id, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
        frames = episode_video_frames(rec, e, sim, np.asarray(split.reference(e.episode_id)), icfg,
                                      cfg.history.build(cfg.max_images), "vikeymem")
        thumb = np.asarray(Image.open(run / "videos" / f"{rec.episode_id}.png"))
        assert np.array_equal(thumb, frames[0])  # the re-render is deterministic; the PNG is the first frame
        assert np.abs(video[0].astype(int) - frames[0]).mean() < 8  # H.264 of the same frame
        # the first answer's pixel, red, on the canvas panel (left of it: the 6-pixel margin, the 256-pixel RGB
        # frame and a 10-pixel gap; below the 56-pixel header)
        x, y = (np.asarray([int(v) for v in calls[0][1].split(",")]) + 0.5) * [icfg.canvas.width, icfg.canvas.height] / 1000
        assert tuple(thumb[int(56 + y), int(272 + x)]) == (230, 0, 0)
        # the first frame shows the observation at the start pose as the RGB panel
        assert np.array_equal(thumb[56:56 + 256, 6:262], sim.reset(np.asarray(rec.trajectory).reshape(-1, 3)[0],
                                                                    rec.headings[0]).rgb)


def test_videos_are_kept_and_made_afterwards_from_the_cli(run, tmp_path, capsys):
    first = sorted((run / "videos").glob("*.mp4"))[0]
    stamp = first.stat().st_mtime_ns
    cfg = stored_eval_config(run)
    evaluate(cfg)  # complete already: nothing reruns, no video is remade
    assert first.stat().st_mtime_ns == stamp
    out = tmp_path / "one.mp4"
    assert g2p_main(["video", str(run), first.stem, "--out", str(out)]) == 0
    assert out.exists() and out.with_suffix(".png").exists() and str(out) in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="episode 'nope' is not recorded"):
        g2p_main(["video", str(run), "nope"])


def test_a_bad_videos_value_fails_before_anything_is_written(r2r, tmp_path):
    cfg = EvalConfig(dataset=DatasetConfig.embedded_at(r2r), out=str(tmp_path / "e"), progress=False, videos="most")
    cfg.paradigm.name = "pixel"
    with pytest.raises(ValueError, match="videos='most'"):
        evaluate(cfg)
    assert not (tmp_path / "e").exists()
