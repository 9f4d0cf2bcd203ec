"""policy.params.stop_share (g2p/calibrate.py): the region rule's STOP threshold set per checkpoint
from its training run's held-out states, before any episode."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from g2p.calibrate import applied, stop_probabilities, threshold_at_share
from g2p.config import DatasetConfig, EvalConfig, PolicyConfig, TrainConfig
from g2p.evaluate import evaluate


def test_the_threshold_stops_at_the_share_of_non_stop_states():
    p = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.9])
    stop = np.array([False] * 5 + [True])
    # the non-STOP states' 0.6 quantile: 0.03 + 0.4 * (0.04 - 0.03); the STOP state's 0.9 plays no part
    assert threshold_at_share(p, stop, 0.4) == pytest.approx(0.034)
    assert np.mean(p[~stop] >= threshold_at_share(p, stop, 0.4)) == 0.4
    assert threshold_at_share(p, stop, 0.2) == pytest.approx(0.042)
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match=f"stop_share={bad} must be a share in"):
            threshold_at_share(p, stop, bad)
    with pytest.raises(ValueError, match="no non-STOP state"):
        threshold_at_share(p[stop], stop[stop], 0.4)


@pytest.fixture(scope="module")
def trained(corpus, tmp_path_factory) -> Path:
    """A tiny training run of 3 steps whose held-out corpus is the train corpus (what it scores)."""
    from g2p.train import train

    out = tmp_path_factory.mktemp("calibrated")
    cfg = TrainConfig(corpus=str(corpus.root), heldout_corpus=str(corpus.root), out=str(out))
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    s = cfg.train
    s.max_steps, s.batch_size, s.workers, s.wandb, s.progress, s.heldout_samples = 3, 2, 0, "disabled", False, 0
    train(cfg)
    return out


def _cfg(r2r, run: Path, out: Path, **params) -> EvalConfig:
    params = {"checkpoint": str(run / "model"), "decode": "region", "turn_threshold": 0.5, **params}
    cfg = EvalConfig(policy=PolicyConfig(name="vlm", params=params), dataset=DatasetConfig.embedded_at(r2r),
                     progress=False, max_steps=6, episodes_subset=2, out=str(out))
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    return cfg


def test_an_evaluation_sets_its_stop_threshold_from_the_share_and_keeps_how(r2r, trained, tmp_path, monkeypatch):
    from g2p.config import stage_key

    cfg = _cfg(r2r, trained, tmp_path / "shared", stop_share=0.25, stop_share_samples=24)
    summary = evaluate(cfg)
    assert summary["complete"] and summary["episodes"] == 2
    cached = list((trained / "calibration").glob("*-n24.json"))
    assert len(cached) == 1
    scored = json.loads(cached[0].read_text())
    p, stop = np.array(scored["p_stop"]), np.array(scored["is_stop"], dtype=bool)
    assert scored["samples"] == len(p) == 24 and ((0 < p) & (p < 1)).all()
    expected = float(np.quantile(p[~stop], 0.75))  # by hand: the non-STOP states' upper quarter
    claim = json.loads((tmp_path / "shared" / "eval.json").read_text())
    assert claim["config_hash"] == stage_key(cfg)  # its identity: the config as asked
    params = claim["config"]["policy"]["params"]
    assert params["stop_threshold"] == pytest.approx(expected) and "stop_share" not in params
    prov = json.loads((tmp_path / "shared" / "provenance.json").read_text())["calibration"]
    assert prov["stop_share"] == 0.25 and prov["samples"] == 24 and prov["stop_threshold"] == pytest.approx(expected)
    # the same checkpoint again is read from the cache, and it decides as the threshold set by hand does
    monkeypatch.setattr("g2p.heldout.HeldOut.of_run", lambda *a, **k: pytest.fail("scored the held-out states again"))
    again, record = applied(cfg)
    assert record["stop_threshold"] == pytest.approx(expected)
    direct = evaluate(_cfg(r2r, trained, tmp_path / "direct", stop_threshold=expected))
    cols = ["episode_id", "success", "steps", "calls"]
    a, b = (pd.read_parquet(tmp_path / d / "records.parquet")[cols] for d in ("shared", "direct"))
    pd.testing.assert_frame_equal(a, b)
    assert summary["success"] == direct["success"]


def test_a_share_without_its_inputs_is_a_clear_error(r2r, trained, tmp_path):
    with pytest.raises(ValueError, match="needs policy.params.decode=region"):
        applied(_cfg(r2r, trained, tmp_path / "g", stop_share=0.1, decode="greedy"))
    with pytest.raises(ValueError, match="stop_share=2.0 must be a share in"):
        applied(_cfg(r2r, trained, tmp_path / "b", stop_share=2.0))
    lone = tmp_path / "lone"  # a model folder with no training run around it
    (lone / "model").mkdir(parents=True)
    (lone / "model" / "config.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="has no train.json: set policy.params.stop_threshold instead"):
        stop_probabilities(lone / "model")
    plain = _cfg(r2r, trained, tmp_path / "p", stop_threshold=0.3)
    assert applied(plain) == (plain, None)  # no share: the config as it is
