"""watch=true (g2p/watch.py): each checkpoint of a training run evaluated as it appears."""
import json
import shutil

import pytest

from g2p.config import DatasetConfig, EvalConfig, PolicyConfig, TrainConfig
from g2p.evaluate import evaluate as real
from g2p.watch import checkpoints, curve, watch, watch_folder


@pytest.fixture(scope="module")
def finished(corpus, tmp_path_factory):
    """A tiny training run of 5 steps with a checkpoint every 2 (all kept): checkpoints 2, 4, the model at 5."""
    from g2p.train import train

    out = tmp_path_factory.mktemp("trained")
    cfg = TrainConfig(corpus=str(corpus.root), heldout_corpus=str(corpus.root), out=str(out))
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    s = cfg.train
    s.max_steps, s.save_steps, s.save_total_limit, s.batch_size = 5, 2, 10, 2
    s.workers, s.wandb, s.progress, s.heldout_samples = 0, "disabled", False, 0
    train(cfg)
    return out


def _cfg(r2r, run, **kw) -> EvalConfig:
    cfg = EvalConfig(policy=PolicyConfig(name="vlm", params={"checkpoint": str(run / "model")}),
                     dataset=DatasetConfig.embedded_at(r2r), progress=False, max_steps=6, watch=True, watch_episodes=1,
                     watch_poll_s=0.0, out=str(run / "unused"), **kw)
    cfg.paradigm.name, cfg.history.name = "pixel", "vikeymem"
    return cfg


def test_checkpoints_are_evaluated_as_they_appear_until_the_final_model(r2r, finished, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copytree(finished / "checkpoint-2", run / "checkpoint-2")
    (run / "checkpoint-3").mkdir()  # a checkpoint being saved (no trainer_state.json yet): not a candidate
    arrivals = [  # what the trainer writes while the watcher waits
        lambda: shutil.copytree(finished / "checkpoint-2", run / "checkpoint-3", dirs_exist_ok=True),
        lambda: shutil.copytree(finished / "checkpoint-4", run / "checkpoint-4"),
        lambda: [shutil.copytree(finished / "model", run / "model"),
                 shutil.copy(finished / "train_record.json", run / "train_record.json")],
    ]
    waits = []

    def sleep(_):
        waits.append(len(waits))
        arrivals.pop(0)()

    def evaluate(cfg):  # the trainer's rotation removes checkpoint-3 just before it is loaded
        if cfg.policy.params["checkpoint"].endswith("checkpoint-3"):
            shutil.rmtree(run / "checkpoint-3")
        return real(cfg)

    points = watch(_cfg(r2r, run), evaluate, sleep=sleep)
    assert [p["step"] for p in points] == [2, 4, 5] and {p["episodes"] for p in points} == {1}
    assert len(waits) == 3 and not arrivals
    log = capsys.readouterr().out
    assert "step 3: checkpoint-3 was removed by the trainer before it was evaluated; skipped" in log
    assert "the final model is evaluated: 3 checkpoint(s) on the curve, 1 skipped" in log
    folder = watch_folder(_cfg(r2r, run))
    assert folder == run / "watch" / "val_unseen-t5-original"
    prov = json.loads((folder / "step-0000005" / "provenance.json").read_text())
    assert prov["checkpoint"]["path"].endswith("model") and prov["episodes"] == 1
    assert not (folder / "step-0000003").exists()
    # a watcher started again on the finished run evaluates nothing more
    again = watch(_cfg(r2r, run), lambda cfg: pytest.fail(f"re-evaluated {cfg.out}"), sleep=lambda _: pytest.fail("waited"))
    assert again == points == curve(folder)


def test_the_final_model_counts_once_and_an_idle_run_is_an_error(r2r, finished, tmp_path):
    assert [s for s, _ in checkpoints(finished)] == [2, 4, 5]
    run = tmp_path / "idle"
    run.mkdir()
    clock = iter(range(0, 100, 10))
    with pytest.raises(TimeoutError, match="no new checkpoint in .* for 25 s"):
        watch(_cfg(r2r, run, watch_idle_s=25.0), real, sleep=lambda _: None, clock=lambda: next(clock))
    with pytest.raises(ValueError, match="needs policy=vlm, not policy=random"):
        watch(EvalConfig(policy=PolicyConfig(name="random"), watch=True), real)


def test_a_finished_run_keeps_the_checkpoints_on_its_grid_and_one_copy_of_the_final_weights(finished):
    assert sorted(p.name for p in finished.glob("checkpoint-*")) == ["checkpoint-2", "checkpoint-4"]
    assert (finished / "model" / "model.safetensors").exists()  # step 5: saved once, without optimizer state
    assert not list((finished / "model").glob("optimizer*"))
