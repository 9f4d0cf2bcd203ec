"""On-policy corpus rows (DAgger): the mixture policy and the labelling of visited poses."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from g2p.config import DatasetConfig, EvalConfig, PolicyConfig
from g2p.data.onpolicy import build_onpolicy_corpus
from g2p.evaluate import evaluate


def _eval(root, out, split="train", **kw) -> EvalConfig:
    cfg = EvalConfig(policy=PolicyConfig(name=kw.pop("policy", "oracle_pixel")),
                     dataset=DatasetConfig.embedded_at(root), out=str(out), progress=False, split=split, videos="none", **kw)
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    return cfg


def test_onpolicy_rows_label_every_visited_pose_with_the_oracles_answer(r2r, corpus, tmp_path):
    """A train-split evaluation's poses become corpus rows: one per pose of each trajectory, the
    base corpus's rows unchanged beside them, the target at each pose where the policy was asked
    equal to oracle_pixel's answer there (here the policy is oracle_pixel itself, so the recorded
    answers are the expected labels), and the corpus trains as it is."""
    from g2p.model.dataset import CorpusDataset
    from g2p.model.tokenizer import load_tokenizer
    from g2p.model.vlm import ModelConfig

    run = tmp_path / "roll"
    evaluate(_eval(r2r, run, max_steps=60))
    out = tmp_path / "agg"
    summary = build_onpolicy_corpus(run, corpus.root, out, progress=False)
    records = pd.read_parquet(run / "records.parquet")
    base = pd.read_parquet(corpus.root / "index.parquet")
    index = pd.read_parquet(out / "index.parquet")
    assert summary.built_now == len(records) and len(index) == len(base) + sum(len(t) // 3 for t in records.trajectory)
    pd.testing.assert_frame_equal(index.iloc[:len(base)].reset_index(drop=True), base)
    for rec in records.itertuples():
        rows = index[index.episode_id == rec.episode_id + "~onpolicy"].set_index("step")
        positions = np.asarray(rec.trajectory).reshape(-1, 3)
        assert list(rows.index) == list(range(len(positions)))
        with np.load(out / "episodes" / f"{rec.episode_id}~onpolicy.npz") as z:
            np.testing.assert_allclose(z["positions"], positions)
            assert list(z["actions"]) == [*rec.actions, 0]  # the executed actions, then STOP
        asked = json.loads(rec.answers)
        assert asked, "the oracle was asked at least once"
        for step, answer in asked:
            assert rows.loc[step, "target_pixel"] == answer, (rec.episode_id, step)
        assert rows["instruction"].nunique() == 1
    assert summary.stats["onpolicy"]["samples"] == len(index) - len(base)
    again = build_onpolicy_corpus(run, corpus.root, out, progress=False)  # resumed: nothing rebuilt, same rows
    assert again.built_now == 0
    pd.testing.assert_frame_equal(pd.read_parquet(out / "index.parquet"), index)
    with pytest.raises(ValueError, match="another tag"):  # a second round onto this one needs its own tag
        build_onpolicy_corpus(run, out, tmp_path / "round2", progress=False)
    round2 = build_onpolicy_corpus(run, out, tmp_path / "round2", progress=False, tag="r2")
    assert round2.samples == len(index) + summary.stats["onpolicy"]["samples"]
    data = CorpusDataset(out, load_tokenizer(), ModelConfig().input_config())
    sample = data[len(base)]  # the first on-policy row, encoded as training reads it
    assert sample.input_ids.size > 0 and sample.progress[1] == 0.0


def test_onpolicy_rows_come_from_the_train_split_only(r2r, corpus, tmp_path, capsys):
    from g2p.__main__ import main

    run = tmp_path / "seen"
    evaluate(_eval(r2r, run, split="val_seen", max_steps=20))
    with pytest.raises(ValueError, match="split='val_seen'.*split=train"):
        build_onpolicy_corpus(run, corpus.root, tmp_path / "agg", progress=False)
    assert main(["onpolicy", str(run), "--base", str(corpus.root), "--out", str(tmp_path / "agg")]) == 2
    assert "split='val_seen'" in capsys.readouterr().err  # the command says why, without a traceback
    assert not (tmp_path / "agg").exists()


def test_dagger_takes_the_oracles_answer_with_probability_beta(r2r, tmp_path):
    """beta=1 is oracle_pixel (the same trajectories), beta=0 the VLM (the same as policy=vlm),
    and beta=0.5 asks the model at some calls and not at others, the same way on a rerun."""
    from g2p.model.vlm import ModelConfig, load_model

    load_model(ModelConfig()).save_pretrained(tmp_path / "model")
    trajectories = {}
    for name, policy, beta in (("oracle", "oracle_pixel", None), ("vlm", "vlm", None), ("b1", "dagger", 1.0),
                               ("b0", "dagger", 0.0), ("half", "dagger", 0.5), ("half2", "dagger", 0.5)):
        cfg = _eval(r2r, tmp_path / name, policy=policy, max_steps=30, episodes_subset=2)
        if policy != "oracle_pixel":
            cfg.policy.params.update(checkpoint=str(tmp_path / "model"))
        if beta is not None:
            cfg.policy.params["beta"] = beta
        evaluate(cfg)
        trajectories[name] = pd.read_parquet(tmp_path / name / "records.parquet").set_index("episode_id")
    for a, b in (("oracle", "b1"), ("vlm", "b0"), ("half", "half2")):
        assert trajectories[a].trajectory.map(list).equals(trajectories[b].trajectory.map(list)), (a, b)
        assert trajectories[a].answers.equals(trajectories[b].answers), (a, b)
    for other in ("oracle", "vlm"):  # a mixture of the two: neither one's answers
        assert not trajectories["half"].answers.equals(trajectories[other].answers), other
    cfg.policy.params["beta"] = 1.5
    with pytest.raises(ValueError, match="policy.params.beta=1.5"):
        evaluate(cfg)


def test_per_call_writes_a_pose_once_per_call_spent_there(r2r, corpus, tmp_path):
    """forward_only walks into a wall and asks the same view there until max_steps (the agent's
    repeats, written into the record's answers): with per_call=4 each pose's row appears once per
    call made at it, capped at 4 and at least once (poses walked through without a call); the
    wall's row 4 times, the rows themselves those of per_call=1, and another per_call is another
    corpus (it refuses the first's folder)."""
    from g2p.data.onpolicy import call_counts

    run = tmp_path / "roll"
    evaluate(_eval(r2r, run, policy="forward_only", max_steps=40))
    records = pd.read_parquet(run / "records.parquet")
    once = pd.read_parquet(build_onpolicy_corpus(run, corpus.root, tmp_path / "once", progress=False).root / "index.parquet")
    capped = pd.read_parquet(build_onpolicy_corpus(run, corpus.root, tmp_path / "four", progress=False,
                                                   per_call=4).root / "index.parquet")
    walls = 0
    for rec in records.itertuples():
        poses = len(rec.trajectory) // 3
        calls = call_counts(json.loads(rec.answers), poses)
        assert calls.sum() == len(json.loads(rec.answers)) and len(calls) == poses
        mine = capped[capped.episode_id == rec.episode_id + "~onpolicy"]
        times = mine.groupby("step").size().reindex(range(poses)).to_numpy()
        np.testing.assert_array_equal(times, np.clip(calls, 1, 4))
        walls += int((calls >= 4).sum())
        first = once[once.episode_id == rec.episode_id + "~onpolicy"]
        pd.testing.assert_frame_equal(mine.groupby("step").head(1).reset_index(drop=True), first.reset_index(drop=True))
    assert walls > 0, "forward_only met no wall within max_steps: the test shows nothing"
    with pytest.raises(ValueError, match="fingerprint"):
        build_onpolicy_corpus(run, corpus.root, tmp_path / "four", progress=False, per_call=2)
    with pytest.raises(ValueError, match="per_call=0"):
        build_onpolicy_corpus(run, corpus.root, tmp_path / "none", progress=False, per_call=0)
    assert call_counts([(0, "a"), (2, "b"), (2, "c")], 4).tolist() == [1, 0, 2, 0]
    with pytest.raises(ValueError, match="corrupt"):
        call_counts([(5, "a")], 4)
