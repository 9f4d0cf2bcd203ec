"""The execution pipeline, the reference policies and the evaluation entry point."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from g2p.agent import AgentConfig, oscillating, run_episode, waypoint_from_pixel
from g2p.canvas import Canvas
from g2p.config import DatasetConfig, EvalConfig, PolicyConfig
from g2p.data.episodes import load_split, split_path
from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
from g2p.evaluate import evaluate
from g2p.records import merge, shard_ids
from g2p.geometry import Camera, project, world_to_camera
from g2p.labels import Action
from g2p.metrics import episode_metrics
from g2p.paradigms import PARADIGMS, output_forms, parse_output
from g2p.policies import make_policy
from g2p.sim import make_simulator
from g2p.sim.planar import WallWorld
from g2p.sim.protocol import Obs, SimConfig


@pytest.fixture(scope="module")
def unseen(tmp_path_factory) -> Path:
    spec = DatasetSpec(train_scenes=1, episodes_per_scene=1, val_seen_episodes=1, unseen_scenes=2,
                       unseen_episodes_per_scene=10)
    return build_dataset(spec, tmp_path_factory.mktemp("unseen"), progress=False)


@pytest.fixture(scope="module")
def episodes(unseen):
    return load_split(split_path(unseen, "val_unseen"))


def _sim(root, episode):
    return make_simulator("embedded", episode.scene_id, scenes_dir(root), SimConfig())


def _eval(root, out, **kw) -> EvalConfig:
    cfg = EvalConfig(policy=PolicyConfig(name=kw.pop("policy", "oracle_pixel")), dataset=DatasetConfig.embedded_at(root), out=str(out),
                     progress=False, **kw)
    cfg.paradigm.name = cfg.paradigm.name if cfg.paradigm.name != "???" else "pixel"
    cfg.history.name = "vikeymem"
    return cfg


class Scripted:
    """A policy answering from a fixed cycle of strings."""

    name, needs_frames = "scripted", False

    def __init__(self, answers):
        self.answers, self.i = list(answers), 0

    def reset(self, episode, sim):
        self.i = 0

    def answer(self, view):
        self.i += 1
        return self.answers[(self.i - 1) % len(self.answers)]


# --- reference policies ------------------------------------------------------------------------
@pytest.mark.parametrize("policy,paradigm", [("oracle_pixel", "pixel"), ("oracle_action", "one_action")])
def test_oracles_succeed_on_unseen_episodes(unseen, tmp_path, policy, paradigm, capsys):
    cfg = _eval(unseen, tmp_path, policy=policy)
    cfg.paradigm.name = paradigm
    summary = evaluate(cfg)
    sr = summary["success"]["mean"]
    with capsys.disabled():
        print(f"\n{policy} ({paradigm}) SR on {summary['episodes']} embedded val_unseen episodes: {sr:.3f}")
    assert summary["complete"] and summary["episodes"] == 20
    assert sr >= 0.95 and summary["parse_failure_rate"] == 0


def test_calls_fall_as_the_horizon_grows(unseen, episodes):
    calls = {}
    for horizon in (1, 2, 5, 10, None):
        total = 0
        for e in episodes.episodes[:6]:
            r = run_episode(_sim(unseen, e), e, make_policy("oracle_pixel", "pixel"), AgentConfig(horizon=horizon))
            total += sum(r.calls.values())
        calls[horizon] = total / 6
    print("oracle_pixel calls per episode by horizon:", calls)
    assert calls[1] > calls[2] > calls[5] > calls[10] >= calls[None]


def test_an_episode_renders_only_the_frames_its_policy_and_agent_read(unseen, episodes, monkeypatch):
    """Frames are rendered on first read: the oracle reads one depth frame per decision (the
    depth alone, no colour), and the render time is simulator time (sim_s), whoever reads the frame."""
    from g2p.sim.embedded.render import Renderer

    renders, frames = [], Renderer._frames

    def counted(self, position, heading, with_rgb):
        renders.append(with_rgb)
        time.sleep(0.002)
        return frames(self, position, heading, with_rgb)

    monkeypatch.setattr(Renderer, "_frames", counted)
    e = episodes.episodes[0]
    r = run_episode(_sim(unseen, e), e, make_policy("oracle_pixel", "pixel"), AgentConfig())
    assert len(renders) == r.decisions < r.steps / 2  # one frame per decision (33 of 96 steps here), none between
    assert not any(renders)  # depth only
    assert r.sim_s > 0.002 * len(renders) and r.policy_s < r.sim_s


def test_one_action_needs_one_call_per_low_level_action(unseen, episodes):
    for e in episodes.episodes[:4]:
        r = run_episode(_sim(unseen, e), e, make_policy("oracle_action", "one_action"), AgentConfig(paradigm="one_action"))
        assert r.called_stop and sum(r.calls.values()) == r.steps + 1  # the last call is the STOP


@pytest.mark.parametrize("paradigm", ["action_pixel_par", "action_pixel_seq"])
def test_action_pixel_paradigms_with_the_pixel_oracle(unseen, episodes, paradigm):
    e = episodes.episodes[0]
    r = run_episode(_sim(unseen, e), e, make_policy("oracle_pixel", paradigm), AgentConfig(paradigm=paradigm))
    assert r.called_stop and not r.failures
    if paradigm == "action_pixel_seq":  # every forward pixel took two calls
        assert r.calls["select"] == r.calls["forward"] > 0


def test_four_actions_oracle_peeks_without_moving_the_agent(unseen, episodes):
    e = episodes.episodes[1]
    sim = _sim(unseen, e)
    r = run_episode(sim, e, make_policy("oracle_action", "four_actions"), AgentConfig(paradigm="four_actions"))
    assert r.called_stop and sum(r.calls.values()) <= r.steps // 4 + 2
    path = sim.geodesic_distance(r.positions[-1:], e.goal)[0]
    assert path < 0.5


# --- fallbacks and robustness ------------------------------------------------------------------
def test_oscillation_rule():
    L, R, F = Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD
    assert oscillating([L, R] * 10, 20, 5)
    assert not oscillating([L] * 20, 20, 5)  # turning one way
    assert not oscillating([L, R] * 9 + [F, L], 20, 5)
    assert not oscillating([L, R] * 9, 20, 5)  # fewer than 20 actions
    assert oscillating([F] + [L] * 24, 24, 0) and oscillating([L, R] * 12, 24, 0)  # switches 0: 24 turns in a row
    assert not oscillating([F] + [L] * 23, 24, 0) and not oscillating([L] * 12 + [F] + [L] * 11, 24, 0)


def test_oscillation_fallback_in_episodes(unseen, episodes):
    e = episodes.episodes[2]
    cfg = AgentConfig(max_steps=80)
    alternating = run_episode(_sim(unseen, e), e, Scripted(["000, 500", "999, 500"]), cfg)
    assert alternating.fallbacks["oscillation"] >= 1
    assert Action.MOVE_FORWARD in alternating.actions  # the forward pixel (500, 970) moved the agent
    one_way = run_episode(_sim(unseen, e), e, Scripted(["000, 500"]), cfg)
    assert one_way.fallbacks["oscillation"] == 0 and set(one_way.actions) == {Action.TURN_LEFT}
    assert one_way.steps == 80 and not one_way.called_stop  # never stops: ends at max_steps, unsuccessful
    circle = run_episode(_sim(unseen, e), e, Scripted(["000, 500"]),
                         AgentConfig(max_steps=80, oscillation_window=24, oscillation_switches=0))
    # 24 turns one way, then the decision at step 24 is overridden: the forward pixel's t = 5 actions walk
    assert circle.actions[:24] == [Action.TURN_LEFT] * 24 and Action.MOVE_FORWARD in circle.actions[24:29]
    assert [s for s, _ in circle.answers[:26]] == list(range(25)) + [29]
    assert circle.fallbacks["oscillation"] >= 1


def test_oscillation_window_and_switches_are_settings_with_app_cs_defaults(unseen, episodes, tmp_path):
    """oscillation.window=2 oscillation.switches=1 (a research setting): the decision after the first
    reversal goes forward; App. C's 20 and 5 wait for 20 turns; a window that cannot switch that often fails
    at the start of an evaluation, before anything is written."""
    from g2p.config import OscillationConfig, identity

    L, R, MOVE = Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD
    e = episodes.episodes[2]
    early = run_episode(_sim(unseen, e), e, Scripted(["000, 500", "999, 500"]),
                        AgentConfig(max_steps=80, oscillation_window=2, oscillation_switches=1))
    # (steps before each decision): one turn each, until the override's forward pixel is followed for t = 5 actions
    assert [s for s, _ in early.answers[:4]] == [0, 1, 2, 7] and MOVE in early.actions[2:7]
    paper = run_episode(_sim(unseen, e), e, Scripted(["000, 500", "999, 500"]), AgentConfig(max_steps=80))
    assert [s for s, _ in paper.answers[:22]] == list(range(21)) + [25] and paper.actions[:20] == [L, R] * 10
    assert early.fallbacks["oscillation"] > paper.fallbacks["oscillation"] >= 1
    for window, switches in ((2, 2), (20, -1)):
        with pytest.raises(ValueError, match=f"oscillation.switches={switches} must be >= 0 and below "
                                             f"oscillation.window={window}"):
            AgentConfig(oscillation_window=window, oscillation_switches=switches)
    bad = _eval(unseen, tmp_path / "bad", oscillation=OscillationConfig(window=3, switches=3))
    with pytest.raises(ValueError, match="oscillation.switches=3"):
        evaluate(bad)
    assert not (tmp_path / "bad").exists()
    assert "oscillation" not in identity(EvalConfig())
    assert identity(EvalConfig(oscillation=OscillationConfig(2, 1)))["oscillation"] == {"window": 2, "switches": 1}


def test_garbage_answers_complete_every_episode_with_failures_counted(unseen, episodes):
    garbage = ["", "   ", "(12, 34", "Forward,", "turn left please", "1234, 5", "Select_Pixel", "Stop,Stop",
               "\x00\xff", "NaN, inf", "-5, 10"]
    for paradigm in PARADIGMS:
        e = episodes.episodes[3]
        r = run_episode(_sim(unseen, e), e, Scripted(garbage), AgentConfig(paradigm=paradigm, max_steps=40))
        assert r.steps <= 40 and sum(r.failures.values()) > 0
        assert r.fallbacks["parse"] == sum(r.failures.values()) == r.calls["failed"]


def test_fuzzed_answers_never_raise():
    rng = np.random.default_rng(0)
    alphabet = list("0123456789, ()FLRSforwadlefrighstp_XY-.\n\t") + ["Forward", "Left", "Select_Pixel", "999"]
    for paradigm in PARADIGMS:
        for r in (1, 2) if paradigm == "action_pixel_seq" else (1,):
            forms = output_forms(paradigm, r)
            for i in range(2000):
                text = "".join(rng.choice(alphabet, size=int(rng.integers(0, 12)))) if i % 2 else \
                    forms[i % len(forms)].replace("0", str(i % 10))
                d = parse_output(paradigm, text, r)
                assert d.ok or d.failure in ("empty", "malformed")
                assert i % 2 or d.ok  # every well-formed answer parses


def test_waypoint_back_projects_the_pixel_of_a_floor_point():
    cam, canvas = Camera(), Canvas()
    position, heading = np.zeros(3), 0.3
    depth = WallWorld(np.zeros((0, 4))).render_depth(cam, position[None], np.array([heading]))[0]  # open floor
    obs = Obs(np.zeros((256, 256, 3), np.uint8), depth, position, heading)
    ahead = 2.0 * np.array([-np.sin(heading), 0.0, -np.cos(heading)])  # 2 m straight ahead, on the floor
    uv = project(world_to_camera(ahead[None], position[None], np.array([heading]), cam), cam)[0, 0]
    coord = tuple(canvas.rgb_to_normalized(uv[None])[0])
    point, fallback = waypoint_from_pixel(coord, obs, cam, canvas)
    assert fallback is None and np.linalg.norm(point - ahead) < 0.03  # 000-999 quantisation + window median
    r, c = int(uv[1]), int(uv[0])
    obs.depth[r - 3:r + 4, c - 3:c + 4] = 0  # a hole: the first valid depth towards the bottom centre
    near, fallback = waypoint_from_pixel(coord, obs, cam, canvas)
    assert fallback == "depth_hole" and 1.25 < np.linalg.norm(near) < 2.0
    obs.depth[:] = 0
    assert waypoint_from_pixel(coord, obs, cam, canvas) == (None, "no_depth")


# --- evaluation records ------------------------------------------------------------------------
def test_record_metrics_equal_the_recomputed_ones(unseen, episodes, tmp_path):
    summary = evaluate(_eval(unseen, tmp_path, qualitative=1))
    figures = list((tmp_path / "qualitative").glob("*.png"))
    assert len(figures) == 1 and figures[0].stat().st_size > 10_000  # frames with the red dot + top-down map
    assert figures[0].with_suffix(".pdf").stat().st_size > 0
    table = pd.read_parquet(tmp_path / "records.parquet")
    assert len(table) == summary["episodes"] == len(episodes)
    for _, row in table.iterrows():
        e = episodes[row.episode_id]
        sim = _sim(unseen, e)
        path = np.asarray(row.trajectory).reshape(-1, 3)
        assert len(path) == row.steps + 1 == len(row.headings)
        m = episode_metrics(path, episodes.gt[e.episode_id].locations, row.called_stop,
                            lambda q: sim.geodesic_distance(q, e.goal))
        assert (m.success, m.spl, m.ne, m.ndtw, m.oracle_success) == (row.success, row.spl, row["ne"], row.ndtw,
                                                                       row.oracle_success)
    assert summary["success"]["ci95"][0] <= summary["success"]["mean"] <= summary["success"]["ci95"][1]
    # the run merged its records from memory; merged again from their files, the table is the same
    (tmp_path / "records.parquet").unlink()
    again = merge(tmp_path, episodes, {}, "val_unseen")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "records.parquet"), table)
    assert again["success"] == summary["success"]


def test_shards_merge_and_reruns_skip(unseen, episodes, tmp_path):
    ids = [e.episode_id for e in episodes.episodes]
    assert sorted(sum((shard_ids(ids, 3, i) for i in range(3)), [])) == sorted(ids)
    first = evaluate(_eval(unseen, tmp_path, shards=2, shard=0))
    assert not first["complete"] and first["episodes"] == 10
    half = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "records").iterdir()}
    full = evaluate(_eval(unseen, tmp_path, shards=3, shard=1))  # another layout: only the missing ones run
    assert not full["complete"]
    for i in (0, 2):
        full = evaluate(_eval(unseen, tmp_path, shards=3, shard=i))
    assert full["complete"] and full["episodes"] == 20
    assert {f.name: f.stat().st_mtime_ns for f in (tmp_path / "records").iterdir() if f.name in half} == half
    assert len(pd.read_parquet(tmp_path / "records.parquet").episode_id.unique()) == 20  # each episode once
    stamp = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "records").iterdir()}
    again = evaluate(_eval(unseen, tmp_path))
    assert again["success"] == full["success"]
    assert {f.name: f.stat().st_mtime_ns for f in (tmp_path / "records").iterdir()} == stamp  # nothing re-run
    with pytest.raises(ValueError, match="another configuration"):
        evaluate(_eval(unseen, tmp_path, max_steps=100))


def test_a_shard_neither_merges_nor_removes_a_record_another_shard_is_writing(unseen, tmp_path):
    """Two shards write one records folder. A record being written is a hidden temp file
    (atomic_write) until its rename: a shard that starts, or finishes and merges, meanwhile must
    leave it alone; once every episode is recorded, a killed writer's temp file is removed."""
    cfg = _eval(unseen, tmp_path, shards=2, shard=0)
    records = tmp_path / "records"
    records.mkdir(parents=True)
    writing = records / ".1234.parquet.99999-1.tmp.parquet"  # another shard's record in flight
    writing.write_bytes(b"half a parquet file")
    first = evaluate(cfg)
    assert not first["complete"] and writing.exists()  # not removed by a shard that starts beside it
    cfg.shard = 1
    assert evaluate(cfg)["complete"]  # the merge lists records only, not the temp file
    assert not writing.exists()  # complete: no shard writes there any more
    assert len(pd.read_parquet(tmp_path / "records.parquet")) == 20


@pytest.mark.parametrize("batch", [1, 4])
def test_killed_evaluation_resumes_without_duplicates(unseen, tmp_path, batch):
    cmd = [sys.executable, "-m", "g2p.evaluate", f"dataset.root={unseen}", f"out={tmp_path}", "progress=false",
           "policy=oracle_action", "paradigm=one_action", f"batch={batch}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 60
    while len(list((tmp_path / "records").glob("*.parquet"))) < 3 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "summary.json").exists(), "the evaluation finished before it could be killed"
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-1500:]
    table = pd.read_parquet(tmp_path / "records.parquet")
    assert len(table) == table.episode_id.nunique() == 20
    assert json.loads((tmp_path / "summary.json").read_text())["complete"]


@pytest.mark.parametrize("policy,paradigm", [("oracle_pixel", "pixel"), ("noisy_oracle", "action_pixel_seq"),
                                             ("random", "four_actions"), ("vlm", "pixel")])
def test_an_episode_record_is_the_same_whatever_the_batch(unseen, tmp_path, policy, paradigm):
    """batch=N runs episodes in lock-step with their calls batched; each episode's record is
    the one it gets alone (everything but timings)."""
    if policy == "vlm":
        from g2p.model.vlm import ModelConfig, load_model

        load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    tables = []
    for batch in (1, 3):
        cfg = _eval(unseen, tmp_path / f"b{batch}", policy=policy, batch=batch, max_steps=8 if policy == "vlm" else 24)
        cfg.paradigm.name = paradigm
        if policy == "vlm":
            cfg.policy.params["checkpoint"] = str(tmp_path / "model")
        assert evaluate(cfg)["complete"]
        tables.append(pd.read_parquet(tmp_path / f"b{batch}" / "records.parquet").sort_values("episode_id"))
    one, three = (t.drop(columns=[c for c in t.columns if c.endswith("_s")]).reset_index(drop=True) for t in tables)
    assert list(one.columns) == list(three.columns) and len(one) == 20
    for c in one.columns:
        assert one[c].astype(str).tolist() == three[c].astype(str).tolist(), c
    assert (tables[1].calls > 0).all()
    with pytest.raises(ValueError, match="choose one of them above 1"):
        evaluate(_eval(unseen, tmp_path / "both", policy=policy, batch=2, workers=2))


def test_vlm_policy_drives_episodes_end_to_end(unseen, tmp_path):
    """The model path: history from the agent's own trajectory, encoding, constrained decoding."""
    from g2p.model.vlm import ModelConfig, load_model

    load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    cfg = _eval(unseen, tmp_path / "eval", policy="vlm", max_steps=8)
    cfg.policy.params["checkpoint"] = str(tmp_path / "model")
    summary = evaluate(cfg)
    table = pd.read_parquet(tmp_path / "eval" / "records.parquet")
    assert summary["complete"] and summary["parse_failure_rate"] == 0  # constrained: always parses
    assert (table.steps <= 8).all() and (table.calls > 0).all() and (table.policy_s > 0).all()
    cfg.policy.params["checkpoint"] = str(tmp_path / "nothing")
    cfg.out = str(tmp_path / "eval2")
    with pytest.raises(FileNotFoundError, match="train it first"):
        evaluate(cfg)


def test_an_ensemble_of_one_model_twice_drives_the_episodes_that_model_drives(unseen, tmp_path):
    """policy=vlm_ensemble with the same checkpoint twice: the members' mean is the model's own
    probability and pixel, so every record is vlm's at the same region rule (but timings)."""
    from g2p.model.vlm import ModelConfig, load_model

    load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    rule = dict(decode="region", stop_threshold=0.05, turn_threshold=0.4, turns="pooled", digits="mean")
    tables = []
    for policy, params in (("vlm", {"checkpoint": str(tmp_path / "model")}),
                           ("vlm_ensemble", {"checkpoints": [str(tmp_path / "model")] * 2})):
        cfg = _eval(unseen, tmp_path / policy, policy=policy, max_steps=8, episodes_subset=4, batch=2)
        cfg.policy.params.update(params, **rule)
        assert evaluate(cfg)["complete"]
        t = pd.read_parquet(tmp_path / policy / "records.parquet").sort_values("episode_id").reset_index(drop=True)
        tables.append(t.drop(columns=[c for c in t.columns if c.endswith("_s")]))
    vlm, ensemble = tables
    assert len(vlm) == 4 and (vlm.calls > 0).all()
    for c in vlm.columns:
        assert vlm[c].astype(str).tolist() == ensemble[c].astype(str).tolist(), c
    provenance = json.loads((tmp_path / "vlm_ensemble" / "provenance.json").read_text())
    assert [c["path"] for c in provenance["checkpoints"]] == [str(tmp_path / "model")] * 2  # both members named
    assert provenance["checkpoints"][0]["sha256"] == json.loads((tmp_path / "vlm" / "provenance.json").read_text())[
        "checkpoint"]["sha256"]
    for bad, match in (({"checkpoints": str(tmp_path / "model")}, "two or more"),
                       ({"checkpoints": [str(tmp_path / "model"), str(tmp_path / "nothing")]}, "train it first"),
                       ({"checkpoints": [str(tmp_path / "model")] * 2, "decode": "greedy", "digits": "argmax",
                        "turns": "each"}, "an ensemble decides by the region rule")):
        cfg = _eval(unseen, tmp_path / "bad", policy="vlm_ensemble", max_steps=8, episodes_subset=1)
        cfg.policy.params.update({**rule, **bad})
        with pytest.raises((ValueError, FileNotFoundError), match=match):
            evaluate(cfg)


def test_rescoring_stored_trajectories_reproduces_the_stored_metrics(unseen, tmp_path):
    from g2p.rescore import rescore

    summary = evaluate(_eval(unseen, tmp_path, policy="noisy_oracle"))
    before = pd.read_parquet(tmp_path / "records.parquet")
    record = rescore(tmp_path)
    assert record["episodes"] == 20 and set(record["changed"].values()) == {0} and record["commit"]
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "records.parquet"), before)
    victim = tmp_path / "records" / f"{before.episode_id.iloc[3]}.parquet"
    broken = pd.read_parquet(victim).assign(spl=0.123, ne=99.0)  # as if scored by a buggy metric
    broken.to_parquet(victim, index=False)
    record = rescore(tmp_path)
    assert record["changed"]["spl"] == record["changed"]["ne"] == 1 and record["changed"]["success"] == 0
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "records.parquet"), before)
    assert json.loads((tmp_path / "summary.json").read_text())["spl"] == summary["spl"]
    assert json.loads((tmp_path / "rescored.json").read_text())["changed"]["spl"] == 1


# --- instruction controls ----------------------------------------------------------------------
def test_controls_replace_instructions_but_not_episodes(episodes):
    from dataclasses import replace

    from g2p.controls import control_instructions

    two_per_path = replace(episodes, episodes=[replace(e, trajectory_id=i // 2) for i, e in enumerate(episodes.episodes)])
    shuffled = control_instructions(two_per_path, "shuffled", seed=3)
    path_texts = {}
    for e in two_per_path.episodes:
        path_texts.setdefault(e.trajectory_id, set()).add(e.instruction.text)
    for before, after in zip(two_per_path.episodes, shuffled.episodes):
        assert after.instruction.text not in path_texts[before.trajectory_id]  # never a valid description of its path
        assert np.array_equal(after.goal, before.goal) and after.episode_id == before.episode_id
    assert sorted(e.instruction.text for e in shuffled.episodes) == sorted(e.instruction.text for e in episodes.episodes)
    assert [e.instruction.text for e in control_instructions(two_per_path, "shuffled", seed=3).episodes] == \
        [e.instruction.text for e in shuffled.episodes]  # deterministic
    assert {e.instruction.text for e in control_instructions(episodes, "blank").episodes} == {""}
    assert control_instructions(episodes, "original") is episodes
    with pytest.raises(ValueError, match="instructions='scrambled' is not a control"):
        control_instructions(episodes, "scrambled")
    with pytest.raises(ValueError, match="at least two trajectories"):
        control_instructions(replace(episodes, episodes=episodes.episodes[:1]), "shuffled")


def test_a_policy_blind_to_the_text_scores_the_same_under_the_controls(unseen, tmp_path):
    """oracle_pixel never reads the instruction: its records are identical under shuffled."""
    a = evaluate(_eval(unseen, tmp_path / "a", max_steps=60))
    b = evaluate(_eval(unseen, tmp_path / "b", max_steps=60, instructions="shuffled"))
    assert a["complete"] and b["complete"]
    ra, rb = (pd.read_parquet(tmp_path / r / "records.parquet") for r in ("a", "b"))
    assert ra.success.tolist() == rb.success.tolist() and ra.steps.tolist() == rb.steps.tolist()
    assert json.loads((tmp_path / "b" / "provenance.json").read_text())["config"]["instructions"] == "shuffled"


def test_noisy_oracle_window_keeps_a_jittered_forward_pixel_in_the_image():
    """A forward pixel at the image's bottom edge (v 976, the last RGB cell; STOP's pad starts
    at 977): jittered on the canvas, about half the draws land on the pad and would answer
    STOP; with window=rgb every one stays in the image and answers forward."""
    canvas = Canvas()
    lo, hi = canvas.rgb_cells
    assert (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])) == (100, 0, 899, 976)
    edge = (500, 976)
    drawn = {}
    for window in ("canvas", "rgb"):
        p = make_policy("noisy_oracle", "pixel", pixel_sigma=30.0, flip_rate=0.0, window=window)
        p.rng = np.random.default_rng(0)
        drawn[window] = np.array([p._jitter(edge) for _ in range(400)])
    on_pad = drawn["canvas"][:, 1] > 976
    assert 0.3 < on_pad.mean() < 0.7
    assert {canvas.region_of(tuple(c)) for c in drawn["canvas"][on_pad]} == {canvas.region_of((500, 999))}
    assert (drawn["rgb"] >= lo).all() and (drawn["rgb"] <= hi).all()
    with pytest.raises(ValueError, match="window='image'"):
        make_policy("noisy_oracle", "pixel", window="image")


class _FixedOracle:
    def __init__(self, coord):
        self.c = coord

    def coord(self, view):
        return self.c


@pytest.mark.parametrize("oracle,gt,learned,answer", [
    ("region", (0, 500), "500, 700", "000, 500"),  # the oracle's directive, whatever the model says
    ("region", (400, 600), "500, 700", "500, 700"),  # the oracle says forward: the model's pixel
    ("region", (400, 600), "500, 999", "500, 976"),  # ... kept inside the image (976: the last RGB row)
    ("region", (400, 600), "050, 500", "100, 500"),  # ... (100: the first RGB column)
    ("pixel", (400, 600), "500, 700", "400, 600"),  # both forward: the oracle's pixel
    ("pixel", (400, 600), "500, 999", "500, 999"),  # the model's STOP stands
    ("pixel", (999, 500), "500, 700", "500, 700"),  # the oracle turns, the model goes forward: the model's
    ("stop", (999, 500), "500, 999", "500, 999"),  # the model's STOP stands
    ("stop", (999, 500), "500, 700", "999, 500"),  # else the oracle's turn ...
    ("stop", (400, 600), "000, 500", "400, 600"),  # ... or pixel, whatever the model's other answer
    ("stop", (500, 999), "500, 700", "500, 970"),  # the oracle alone would stop: walk on
    ("move", (500, 999), "000, 500", "500, 999"),  # the oracle's STOP, whatever the model says
    ("move", (999, 500), "000, 500", "000, 500"),  # else the model's turn ...
    ("move", (400, 600), "500, 700", "500, 700"),  # ... or its pixel
])
def test_half_oracle_takes_one_half_of_the_decision_from_each(oracle, gt, learned, answer):
    from g2p.agent import View
    from g2p.policies import HalfOracle

    p = HalfOracle("pixel", learned=None, oracle=oracle)
    p.gt = _FixedOracle(gt)
    view = View(episode=None, obs=None, trajectory=None, paradigm="pixel")
    assert p.combine(view, learned) == answer


def test_clock_stop_step_is_the_step_that_ends_the_most_rollouts_near_the_goal():
    from g2p.policies import clock_stop_step

    # three GT rollouts, distance to the goal per step; a rollout shorter than k fails at k
    dists = {"a": [9, 6, 4, 2.5, 1], "b": [7, 5, 2.9], "c": [8, 6, 4, 3.5, 2, 1, 0.5]}
    index = pd.DataFrame([(e, t, d) for e, ds in dists.items() for t, d in enumerate(ds)],
                         columns=["episode_id", "step", "dist_to_goal"]).sample(frac=1, random_state=0)
    # within 3 m at step k: k=2 {b}, k=3 {a}, k=4 {a, c}, k=5 {c}, k=6 {c}
    assert clock_stop_step(index) == 4
    assert clock_stop_step(index, success_distance=2.0) == 4  # k=4 {a}, 5 {c}, 6 {c}: the smallest of the ties
    assert clock_stop_step(index, success_distance=1.0) == 6  # only c's last step
    with pytest.raises(ValueError, match="no rows"):
        clock_stop_step(index.iloc[:0])


def test_clock_oracle_stops_by_its_clock_alone(unseen, tmp_path, monkeypatch):
    """The oracle's turns and pixels, STOP by the clock only; end to end, every episode ends with
    STOP at the first call after stop_at actions (or at max_steps), and no earlier STOP."""
    from g2p.agent import View
    from g2p.canvas import FORWARD_FALLBACK
    from g2p.policies import ClockOracle, OraclePixel

    p = ClockOracle("pixel", stop_at=3)

    class Walked:  # a trajectory of n low-level actions
        def __init__(self, n):
            self.positions = [None] * (n + 1)

    def view(n):
        return View(episode=None, obs=None, trajectory=Walked(n), paradigm="pixel")

    monkeypatch.setattr(OraclePixel, "coord", lambda self, view: (500, 999))  # the oracle would stop
    assert p.coord(view(2)) == FORWARD_FALLBACK  # arrived, but a clock cannot tell: it walks on
    assert p.coord(view(3)) == (500, 999) == p.coord(view(7))  # the clock's STOP
    monkeypatch.setattr(OraclePixel, "coord", lambda self, view: (999, 500))
    assert p.coord(view(0)) == (999, 500) and p.coord(view(3)) == (500, 999)  # the oracle's turn, then the clock
    monkeypatch.undo()
    stop_at = 12
    cfg = _eval(unseen, tmp_path / "clock", policy="clock_oracle", max_steps=80, episodes_subset=4)
    cfg.policy.params.update(corpus=str(tmp_path / "nowhere"), stop_at=stop_at)
    evaluate(cfg)
    records = pd.read_parquet(tmp_path / "clock" / "records.parquet")
    for rec in records.itertuples():
        answers = [text for _, text in json.loads(rec.answers)]
        assert "500, 999" not in answers[:-1]
        if rec.called_stop:
            assert answers[-1] == "500, 999" and rec.steps >= stop_at
    assert records.called_stop.any()
    cfg.policy.params["stop_at"] = None
    with pytest.raises(FileNotFoundError, match="policy.params.stop_at"):
        evaluate(cfg)


def test_half_oracle_drives_episodes_with_the_oracles_region(unseen, tmp_path):
    """End to end with a random-weight model. oracle=region: every answer is a directive code or
    a pixel inside the RGB image, and the agent stops only where the oracle does (at the goal);
    oracle=pixel: the model decides the region."""
    from g2p.model.vlm import ModelConfig, load_model

    load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    canvas = Canvas()
    lo, hi = canvas.rgb_cells
    codes = {"000, 500", "999, 500", "500, 999"}
    out = {}
    for oracle in ("region", "pixel", "move"):
        cfg = _eval(unseen, tmp_path / oracle, policy="half_oracle", max_steps=40, episodes_subset=3)
        cfg.policy.params.update(checkpoint=str(tmp_path / "model"), oracle=oracle)
        summary = evaluate(cfg)
        assert summary["complete"] and summary["parse_failure_rate"] == 0
        out[oracle] = pd.read_parquet(tmp_path / oracle / "records.parquet")
    region = out["region"]
    for answers in region.answers:
        for _, text in json.loads(answers):
            xy = np.array([int(x) for x in text.split(", ")])
            assert text in codes or ((xy >= lo) & (xy <= hi)).all(), text
    assert (region.success >= region.called_stop).all() and (out["pixel"].calls > 0).all()
    move = out["move"]  # the model never says STOP there: every STOP is the oracle's, at the goal
    assert (move.success >= move.called_stop).all()
    with pytest.raises(ValueError, match="policy.params.oracle='both'"):
        cfg.policy.params["oracle"] = "both"
        evaluate(cfg)


@pytest.mark.parametrize("policy", ["forward_only", "vlm"])
def test_a_stuck_deterministic_episode_is_completed_unasked_with_the_same_record(unseen, tmp_path, monkeypatch, policy):
    """A deterministic policy whose decision executed nothing is asked the same view again until
    max_steps decisions: the agent writes those repeats without asking. The record is the one
    the loop makes when it does ask (everything but timings and calls_repeated)."""
    import g2p.policies as policies

    if policy == "vlm":
        from g2p.model.vlm import ModelConfig, load_model

        load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    tables = {}
    for deterministic in (True, False):
        cls = policies.POLICIES.get(policy)
        monkeypatch.setattr(cls, "deterministic", deterministic)
        cfg = _eval(unseen, tmp_path / str(deterministic), policy=policy, max_steps=40, episodes_subset=6)
        if policy == "vlm":
            cfg.policy.params["checkpoint"] = str(tmp_path / "model")
        assert evaluate(cfg)["complete"]
        tables[deterministic] = pd.read_parquet(tmp_path / str(deterministic) / "records.parquet").sort_values("episode_id")
    fast, slow = tables[True], tables[False]
    assert (slow.calls_repeated == 0).all() and fast.calls_repeated.sum() > 0
    assert (fast.calls_repeated <= fast.calls).all() and (fast.decisions == 40).any()
    unasked = ["calls_repeated", "calls_remembered"]
    keep = [c for c in fast.columns if not c.endswith("_s") and c not in unasked]
    for c in keep:
        assert fast[c].astype(str).tolist() == slow[c].astype(str).tolist(), c
    summary = json.loads((tmp_path / "True" / "summary.json").read_text())
    made = fast.calls.sum() - fast[[c for c in unasked if c in fast]].to_numpy().sum()
    assert summary["policy_s_per_call"] == pytest.approx(fast.policy_s.sum() / made)


@pytest.mark.parametrize("history", ["none", "vikeymem"])
def test_a_vlm_answers_an_input_seen_before_in_the_episode_from_memory(unseen, tmp_path, monkeypatch, history):
    """The trained VLM's rules are argmax decisions of the encoded input: an input the episode has
    been answered before gets the same answer without the model (``calls_remembered``), and the
    record is the one it gets asking every time (everything but timings and that count). A model
    turning right at every call (15-degree turns) with no history images sees its first view again
    at the 25th call: of 60 calls, at least 36 are remembered; with ViKeyMem's frames some are."""
    import g2p.policies as policies
    from g2p.model.vlm import ModelConfig, load_model

    load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    asked = []

    def turn_right(self, samples, round_):  # the model's decision, made constant: the right-turn code
        asked.append(len(samples))
        return ["999, 500"] * len(samples)

    monkeypatch.setattr(policies.VLMPolicy, "decide", turn_right)
    tables = {}
    for deterministic in (False, True):
        monkeypatch.setattr(policies.VLMPolicy, "deterministic", deterministic)
        asked.clear()
        cfg = _eval(unseen, tmp_path / str(deterministic), policy="vlm", max_steps=60, episodes_subset=3)
        cfg.history.name = cfg.history.strategy = history
        cfg.policy.params["checkpoint"] = str(tmp_path / "model")
        assert evaluate(cfg)["complete"]
        t = pd.read_parquet(tmp_path / str(deterministic) / "records.parquet").sort_values("episode_id")
        assert sum(asked) == t.calls.sum() - t.calls_remembered.sum()  # the model was asked the rest
        tables[deterministic], made = t, sum(asked)
    fast, slow = tables[True], tables[False]
    assert (fast.calls == 60).all() and all(set(a) == {int(Action.TURN_RIGHT)} for a in fast.actions)
    assert (slow.calls_remembered == 0).all() and (fast.calls_repeated == 0).all()
    if history == "none":  # the circle's 36, and more where two headings see the same (e.g. one plain wall)
        assert (fast.calls_remembered >= 60 - 24).all() and (fast.calls_remembered == 60 - 24).any()
    else:
        assert (fast.calls_remembered > 0).all()
    for c in (c for c in fast.columns if not c.endswith("_s") and c != "calls_remembered"):
        assert fast[c].astype(str).tolist() == slow[c].astype(str).tolist(), c
    summary = json.loads((tmp_path / "True" / "summary.json").read_text())
    assert summary["policy_s_per_call"] == pytest.approx(fast.policy_s.sum() / made)


def test_blocked_turn_turns_a_forward_pixel_that_moves_nothing_towards_open_space(unseen, tmp_path):
    """blocked=turn (a research option): where forward_only's pixel executes nothing, the agent turns once
    towards the more open half of its depth frame instead of being asked the same view again."""
    from g2p.agent import open_side
    from g2p.config import identity

    depth = np.ones((4, 6), np.float32)
    depth[:, 3:] = 3.0
    assert open_side(depth) == Action.TURN_RIGHT and open_side(depth[:, ::-1]) == Action.TURN_LEFT
    assert open_side(np.zeros((4, 6))) == Action.TURN_LEFT  # no valid depth: left
    with pytest.raises(ValueError, match="blocked='wait'"):
        AgentConfig(blocked="wait")
    runs = {}
    for rule in ("none", "turn"):
        cfg = _eval(unseen, tmp_path / rule, policy="forward_only", max_steps=40, episodes_subset=6)
        cfg.blocked = rule
        assert evaluate(cfg)["complete"]
        runs[rule] = pd.read_parquet(tmp_path / rule / "records.parquet").sort_values("episode_id").reset_index(drop=True)
    plain, turning = runs["none"], runs["turn"]
    fallbacks = lambda t: [json.loads(f) if isinstance(f, str) else f for f in t.fallbacks]
    stuck = plain.calls_repeated > 0
    assert stuck.any() and not any("blocked_turn" in f for f in fallbacks(plain))
    assert all(f.get("blocked_turn", 0) > 0 for f, s in zip(fallbacks(turning), stuck) if s)
    assert all({Action.TURN_LEFT, Action.TURN_RIGHT} & set(a) for a, s in zip(turning.actions, stuck) if s)
    assert (turning.calls_repeated == 0).all()  # a blocked decision now turns: the view never repeats
    plain_cfg, set_cfg = EvalConfig(), EvalConfig(blocked="turn")
    assert "blocked" not in identity(plain_cfg) and identity(set_cfg)["blocked"] == "turn"


# --- a setting chosen on val_seen (g2p.tune) -----------------------------------------------------
def _noisy(root, out, flip_rate, **kw) -> EvalConfig:
    cfg = _eval(root, out, policy="noisy_oracle", **kw)
    cfg.policy.params = {"pixel_sigma": 0.0, "flip_rate": flip_rate, "window": "canvas"}
    return cfg


@pytest.fixture(scope="module")
def seen(tmp_path_factory) -> Path:
    spec = DatasetSpec(train_scenes=2, episodes_per_scene=1, val_seen_episodes=6, unseen_scenes=1,
                       unseen_episodes_per_scene=4)
    return build_dataset(spec, tmp_path_factory.mktemp("seen"), progress=False)


def test_a_tuned_setting_is_chosen_on_val_seen_then_run_on_the_reported_split(seen, tmp_path):
    from g2p.config import TuneConfig, stage_key

    # flip_rate 1.0 turns every directive into another one (a STOP where the oracle turns, a turn where it
    # stops); 0.0 is the oracle, which reaches every goal: the second value wins though listed second
    cfg = _noisy(seen, tmp_path / "tuned", 0.5, tune=TuneConfig(key="policy.params.flip_rate", values=[1.0, 0.0]))
    summary = evaluate(cfg)
    assert summary["complete"] and summary["episodes"] == 4
    prov = json.loads((tmp_path / "tuned" / "provenance.json").read_text())
    tuning = prov["tuning"]
    assert (tuning["key"], tuning["split"], tuning["chosen"]) == ("policy.params.flip_rate", "val_seen", 0.0)
    (flipped, oracle) = tuning["candidates"]
    assert (flipped["value"], oracle["value"], oracle["score"], oracle["episodes"]) == (1.0, 0.0, 1.0, 6)
    assert flipped["score"] < 1.0 and flipped["episodes"] == 6
    for c in tuning["candidates"]:  # each candidate a whole evaluation of val_seen, in the tuned one's folder
        assert json.loads((Path(c["out"]) / "eval.json").read_text())["config"]["split"] == "val_seen"
        assert Path(c["out"]) == tmp_path / "tuned" / f"tune-flip_rate={c['value']}"
    claim = json.loads((tmp_path / "tuned" / "eval.json").read_text())
    assert claim["config_hash"] == stage_key(cfg)  # its identity: the config as asked
    assert claim["config"]["policy"]["params"]["flip_rate"] == 0.0 and claim["config"]["tune"]["values"] == []
    direct = evaluate(_noisy(seen, tmp_path / "direct", 0.0))  # the chosen value, run by hand: the same episodes
    cols = ["episode_id", "success", "spl", "steps"]
    a, b = (pd.read_parquet(tmp_path / d / "records.parquet")[cols] for d in ("tuned", "direct"))
    pd.testing.assert_frame_equal(a, b)
    assert summary["success"] == direct["success"]
    stamp = {f: f.stat().st_mtime_ns for f in (tmp_path / "tuned").rglob("records/*.parquet")}
    assert len(stamp) == 4 + 2 * 6
    evaluate(cfg)  # a rerun runs no episode, candidates included
    assert {f: f.stat().st_mtime_ns for f in (tmp_path / "tuned").rglob("records/*.parquet")} == stamp


@pytest.mark.parametrize("tune,match", [
    ({"key": "policy.params.flip_rate", "values": [0.0], "split": "val_unseen"}, "never on the reported split"),
    ({"key": "policy.parms.flip_rate", "values": [0.0]}, "no field 'parms'"),
    ({"values": [0.0]}, "without tune.key"),
    ({"key": "shards", "values": [2]}, "not a policy setting"),
    ({"key": "policy.params.flip_rate", "values": [0.1, 0.1]}, "twice"),
])
def test_a_tuning_spec_that_cannot_work_fails_before_anything_runs(seen, tmp_path, tune, match):
    from g2p.config import TuneConfig

    with pytest.raises(ValueError, match=match):
        evaluate(_noisy(seen, tmp_path, 0.0, tune=TuneConfig(**tune)))
    assert not list(tmp_path.rglob("*.json"))


def test_tuned_shards_side_by_side_each_do_their_share_of_every_candidate_then_choose(seen, tmp_path):
    from g2p.config import TuneConfig

    def shard(i: int) -> EvalConfig:
        return _noisy(seen, tmp_path, 0.5, shards=2, shard=i,
                      tune=TuneConfig(key="policy.params.flip_rate", values=[1.0, 0.0]))
    with pytest.raises(RuntimeError, match="other shard"):  # the first shard: its half of both candidates
        evaluate(shard(0))
    halves = [len(list((tmp_path / f"tune-flip_rate={v}" / "records").glob("*.parquet"))) for v in (1.0, 0.0)]
    assert halves == [3, 3] and not (tmp_path / "records").exists()
    assert not evaluate(shard(1))["complete"]  # the second finds both candidates whole: chooses, runs its half
    assert evaluate(shard(0))["complete"]  # the first again: its half of the chosen run
    assert json.loads((tmp_path / "provenance.json").read_text())["tuning"]["chosen"] == 0.0
