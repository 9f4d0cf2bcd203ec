"""The sweep: experiments -> shared stages -> submitit jobs; resumable, killable, validated."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from experiments import CATALOGUE
from g2p.experiment import load_experiment, read_manifest, write_manifests
from g2p import sweep

ROOT = Path(__file__).resolve().parent.parent
# short runs on a smaller training split (the 8 val_unseen episodes of smoke stay)
QUICK = ('+overrides=["scale.train_max_steps=2","scale.eval_max_steps=10","scale.data.train_scenes=1",'
         '"scale.data.episodes_per_scene=2","scale.data.val_seen_episodes=2"]')


def test_plan_builds_shared_stages_once(tmp_path):
    p = sweep.plan([e for e in CATALOGUE if e.default], "smoke", str(tmp_path))
    kinds = [s.kind for s in p.stages.values()]
    # per dataset: 15 trained models (Table 2's 5, Table 3a's 6 more, Table 3b's 4 more; the full model is in all
    # three and Table 1), 21 evaluations (those 15, 4 more horizons of the full model and Table 1's two
    # instruction controls); on the RxR-like data Tables 2 and 3 evaluate the en-US subset, so the full model
    # there has one more evaluation
    assert (kinds.count("data"), kinds.count("train"), kinds.count("eval")) == (2, 30, 43)
    def subsets(experiment):
        langs = {(r["dataset"], tuple(p.stages[r["eval"]].cfg.languages or ())) for r in p.manifests[experiment]["rows"]}
        return sorted(langs)

    for table in ("table2_paradigm", "table3a_history", "table3b_components"):
        assert subsets(table) == [("embedded_r2r", ()), ("embedded_rxr", ("en-US",))]  # RxR: the US subset
    assert subsets("table1_main") == subsets("horizon")[:2] == [("embedded_r2r", ()), ("embedded_rxr", ())]
    assert kinds == sorted(kinds, key=["data", "train", "eval"].index)  # dependency order
    full = {m["experiment"]: {r["train"] for r in m["rows"] if r.get("row") in ("goal2pixel", "pixel", "vikeymem", "full")
                              or m["experiment"] == "horizon"} for m in p.manifests.values() if m["rows"][0]["row"]}
    assert all(len(keys) == 2 for keys in full.values()), full  # one full model per dataset, everywhere
    assert len(set.union(*full.values())) == 2
    horizon = [r for r in p.manifests["horizon"]["rows"] if r["dataset"] == "embedded_r2r"]
    assert len({r["eval"] for r in horizon}) == 5 and len({r["train"] for r in horizon}) == 1
    qual = next(r for r in p.manifests["qualitative"]["rows"] if r["dataset"] == "embedded_r2r")
    assert p.stages[qual["eval"]].cfg.qualitative == 3
    assert qual["eval"] == next(r["eval"] for r in horizon if r["row"] == "t5")  # figures from the shared evaluation
    train = p.stages[horizon[0]["train"]]
    assert train.out.endswith(f"tiny-pixel-vikeymem-full-both-{train.key[:8]}") and train.needs == (p.stages[
        train.needs[0]].key,)
    assert train.cfg.train.wandb == "disabled"  # smoke: a pipeline check opens no wandb run per training
    cpu = sweep.plan(list(CATALOGUE[:1]), "cpu", str(tmp_path))
    assert {s.cfg.train.wandb for s in cpu.stages.values() if s.kind == "train"} == {"offline"}
    # the paper's cross-entropy over the whole vocabulary, unless a sweep asks for the answer tokens (section 35)
    assert {s.cfg.loss.vocab for s in cpu.stages.values() if s.kind == "train"} == {"full"}
    answer = sweep.plan(list(CATALOGUE[:1]), "cpu", str(tmp_path), common=["loss.vocab=answer"])
    assert {s.cfg.loss.vocab for s in answer.stages.values() if s.kind == "train"} == {"answer"}
    ev = p.stages[horizon[0]["eval"]]
    assert ev.cfg.policy.params["checkpoint"] == f"{train.out}/model" and ev.needs == (train.needs[0], train.key)
    # seeds replicate every stage after the data; seed 0 is the default run itself
    seeded = sweep.plan([next(e for e in CATALOGUE if e.name == "horizon")], "smoke", str(tmp_path), seeds=(0, 1))
    kinds = [s.kind for s in seeded.stages.values()]
    assert (kinds.count("data"), kinds.count("train"), kinds.count("eval")) == (2, 4, 20)
    assert train.key in seeded.stages and {r["seed"] for r in seeded.manifests["horizon"]["rows"]} == {0, 1}
    # the key ignores where runs/ is
    assert sweep.plan(list(CATALOGUE[:1]), "smoke", str(tmp_path / "elsewhere")).manifests["table1_main"]["rows"][0][
        "train"] == p.manifests["table1_main"]["rows"][0]["train"]


def test_a_plan_composes_each_distinct_config_once_and_hands_out_copies(tmp_path, monkeypatch):
    real, asked = sweep.compose_config, []
    monkeypatch.setattr(sweep, "compose_config", lambda name, overrides: asked.append((name, tuple(overrides)))
                        or real(name, overrides))
    exps = [e for e in CATALOGUE if e.name in ("table1_main", "horizon")]  # both evaluate the full model at t5
    p = sweep.plan(exps, "smoke", str(tmp_path), datasets=("embedded_r2r",))
    memoised = list(asked)
    assert len(memoised) == len(set(memoised))  # nothing composed twice
    asked.clear()
    monkeypatch.setattr(sweep, "_composed_once", lambda: sweep.compose_config)  # every row composes its own
    plain = sweep.plan(exps, "smoke", str(tmp_path), datasets=("embedded_r2r",))
    assert set(asked) == set(memoised) and len(asked) > len(memoised)
    assert {k: (s.kind, s.out, s.needs) for k, s in p.stages.items()} == {
        k: (s.kind, s.out, s.needs) for k, s in plain.stages.items()}
    assert p.manifests == plain.manifests
    monkeypatch.undo()
    compose = sweep._composed_once()
    first = compose("evaluate", ["scale=smoke"])
    first.policy.params["checkpoint"] = "runs/one/model"  # as the plan sets a trained row's
    assert "checkpoint" not in compose("evaluate", ["scale=smoke"]).policy.params


def test_zero_shot_rows_train_nothing_and_say_which_endpoint_model(tmp_path):
    zero = next(e for e in CATALOGUE if e.name == "table1_zero_shot")
    assert not zero.default  # experiments=[all] leaves out rows that need an endpoint
    p = sweep.plan([zero], "smoke", str(tmp_path), ["policy.params.model=some/vlm"], datasets=("embedded_r2r",))
    assert [s.kind for s in p.stages.values()] == ["data", "eval"]
    (row,) = p.manifests["table1_zero_shot"]["rows"]
    assert row["train"] is None and row["model"] == "some/vlm"
    ev = p.stages[row["eval"]]
    assert ev.needs == (row["eval"] and p.stages[ev.needs[0]].key,) and ev.cfg.policy.target == "g2p.remote.OpenAIPolicy"


def test_the_data_stage_reads_the_scale_sizes_and_the_sim_group(tmp_path):
    from g2p.data.stage import compose_data_job

    before = compose_data_job("embedded_r2r", ["scale=smoke", f"runs={tmp_path}"])
    after = compose_data_job("embedded_r2r", ["scale=smoke", f"runs={tmp_path}", "sim.turn_deg=30",
                                              "scale.data.train_scenes=5", "train.batch_size=2", "horizon=t1"])
    assert before.sim.turn_deg == 15.0 and before.sizes.train_scenes == 3  # conf/scale/smoke.yaml
    assert after.sim.turn_deg == 30.0 and after.sizes.train_scenes == 5 and after.key != before.key
    assert compose_data_job("embedded_r2r", ["scale=cpu", f"runs={tmp_path}"]).sizes.episodes_per_scene == 20
    with pytest.raises(ValueError, match=r"override\(s\) \['smi\.turn_deg=30'\] name no key"):
        sweep.plan(list(CATALOGUE[:1]), "smoke", str(tmp_path), ["smi.turn_deg=30"])


def test_bad_values_fail_at_composition_naming_them(tmp_path):
    with pytest.raises(Exception, match="lr"):
        sweep.plan(list(CATALOGUE[:1]), "smoke", str(tmp_path), ["train.lr=3"])
    bad = subprocess.run([sys.executable, "-m", "experiments", "scale=smok", f"runs={tmp_path}"], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "scale/smok" in bad.stderr
    unknown = subprocess.run([sys.executable, "-m", "experiments", "experiments=[table9]", f"runs={tmp_path}"], cwd=ROOT,
                             capture_output=True, text=True)
    assert unknown.returncode != 0 and "unknown experiment(s) ['table9']" in unknown.stderr
    (tmp_path / "x.yaml").write_text("artefact: a\nrow: {}\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['row'\]"):
        load_experiment(tmp_path / "x.yaml")


def _sweep(runs: Path, reports: Path, **popen):
    cmd = [sys.executable, "-m", "experiments", "experiments=[horizon]", "datasets=[embedded_r2r]", f"runs={runs}",
           QUICK, "parallel=2", "report=false", "progress=false"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"}, **popen)


@pytest.mark.slow
def test_sweep_killed_midway_resumes_then_launches_nothing(tmp_path):
    runs, reports = tmp_path / "runs", tmp_path / "reports"
    first = _sweep(runs, reports, start_new_session=True)
    deadline = time.time() + 300
    while not list(runs.glob("eval/*/*/records/*.parquet")) and first.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    os.killpg(first.pid, signal.SIGKILL)  # the sweep and whatever it started in its session
    first.wait()
    assert len(list(runs.glob("eval/*/*/summary.json"))) < 5
    second = _sweep(runs, reports)
    log = second.communicate(timeout=600)[0]
    assert second.returncode == 0, log[-3000:]
    assert "0 failed" in log and log.strip().splitlines()[-1].startswith("ablations_wall_s: ")
    evals = sorted(runs.glob("eval/*/*/summary.json"))
    assert len(evals) == 5  # 5 horizons, each complete, records unique, nothing partial
    for summary in evals:
        out = summary.parent
        table = pd.read_parquet(out / "records.parquet")
        assert json.loads(summary.read_text())["complete"] and len(table) == table.episode_id.nunique() == 8
        assert len(list((out / "records").glob("*.parquet"))) == 8 and not list((out / "records").glob(".*"))
        job = json.loads((out / "jobs" / "eval-0.json").read_text())
        assert job["launcher"] == "local" and job["job_id"] and job["commit"]
    assert len(list(runs.glob("train/*/*/train_record.json"))) == 1  # one checkpoint serves 5 horizons
    third = _sweep(runs, reports)
    log = third.communicate(timeout=300)[0]
    assert third.returncode == 0 and "0 ran (0 tasks)" in log and "7 already complete" in log
    # the report: the horizon table with the paper's rows and ours, in all three formats
    subprocess.run([sys.executable, "-m", "analysis", "--runs", str(runs), "--out", str(reports)], cwd=ROOT, check=True,
                   capture_output=True)
    md = (reports / "horizon_smoke.md").read_text().splitlines()
    assert md[2] == ("| Max Exec. Steps t | R2R NE↓ | R2R OS↑ | R2R SR↑ | R2R SPL↑ | R2R Calls↓ | RxR NE↓ | RxR SR↑ | "
                     "RxR SPL↑ | RxR nDTW↑ | RxR Calls↓ | Parse failures / fallbacks / unreachable |")
    labels = [line.split(" | ")[0].lstrip("| ") for line in md[5:]]
    assert labels[:12] == ["t=1", "t=2", "t=5", "t=10", "Unlimited", "*ours (scale=smoke)*", "t=1 [tiny]", "t=2 [tiny]",
                           "t=5 [tiny]", "t=10 [tiny]", "Unlimited [tiny]", ""]
    ours = md[11:16]  # the R2R columns from the runs; RxR was not in this sweep
    assert all("not run" not in line.split(" | ")[1] and line.count("not run") == 5 for line in ours), ours
    assert (reports / "horizon_smoke.tex").exists()
    index = (reports / "index.html").read_text()
    assert "horizon_smoke.md" in index and "scale <b>smoke</b>" in index
    assert "estimated: 0 s for 0 stages to run" in log  # the plan is printed with its estimate
    assert (reports / "learning_horizon_smoke.png").exists() and "Learning curves (held-out val_seen)" in index
    assert "<h2 id='claims'>Claims</h2>" in index and "a pipeline check; no verdicts" in index
    videos = sorted((reports / "videos").glob("*.mp4"))  # scale.videos=1: each evaluation's first episode
    assert len(videos) == 5 and all(v.with_suffix(".png").exists() and f"videos/{v.name}" in index for v in videos)
    record = json.loads(next(runs.glob("train/*/*/train_record.json")).read_text())
    assert [p["step"] for p in record["heldout"]] == [0, 2] and record["heldout_baseline"]["region_acc"] > 0
    # the same report rendered in one process: the same page and files (the sections were made in two)
    serial = tmp_path / "serial"
    subprocess.run([sys.executable, "-m", "analysis", "--runs", str(runs), "--out", str(serial), "--jobs", "1"],
                   cwd=ROOT, check=True, capture_output=True)
    def page(folder):  # without the line that says when it was generated
        return [line for line in (folder / "index.html").read_text().splitlines() if not line.startswith("<p>Generated")]

    assert page(serial) == page(reports)
    files = sorted(p.relative_to(serial) for p in serial.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(reports) for p in reports.rglob("*") if p.is_file())
    assert all((serial / f).read_bytes() == (reports / f).read_bytes() for f in files if f.suffix in (".md", ".tex", ".mp4"))


def test_status_rebuilt_from_disk_and_resume_relaunches_only_the_failed(tmp_path):
    from g2p.__main__ import main as g2p_main
    from g2p.status import status, to_resume

    runs = tmp_path / "runs"
    qualitative = next(e for e in CATALOGUE if e.name == "qualitative")  # one trained row, one evaluation
    quick = ["scale.train_max_steps=2", "scale.eval_max_steps=6", "scale.data.train_scenes=1"]
    p = sweep.plan([qualitative], "smoke", str(runs), quick, ("embedded_r2r",))
    train = next(s for s in p.stages.values() if s.kind == "train")
    blocker = Path(train.out) / "train.json"  # another configuration's claim: this training fails
    blocker.parent.mkdir(parents=True)
    blocker.write_text(json.dumps({"config_hash": "0" * 16, "config": {}}))
    write_manifests(p.manifests, runs)
    out = sweep.run(p, None, parallel=1, progress=False)
    assert list(out.failed) == [train.key] and len(out.blocked) == 1 and len(out.ran) == 1
    states = {s.label: s for s in status(runs)}
    assert [s.state for s in states.values()].count("complete") == 1  # the data stage
    assert states[train.label].state == "failed" and "another configuration" in states[train.label].detail
    assert sum(s.state == "missing" for s in states.values()) == 1
    assert to_resume(runs) == [["experiments=[qualitative]", "scale=smoke", f"runs={runs}", "datasets=[embedded_r2r]",
                                "seeds=[0]", 'overrides=["scale.train_max_steps=2","scale.eval_max_steps=6","scale.data.train_scenes=1"]']]
    blocker.unlink()
    assert g2p_main(["resume", "--runs", str(runs), "--", "inline=true", "progress=false", "report=false"]) == 0
    assert {s.state for s in status(runs)} == {"complete"} and to_resume(runs) == []
    stored = json.loads((runs / "experiments" / "qualitative-smoke.json").read_text())["rows"][0]
    assert not Path(stored["eval_out"]).is_absolute()  # the manifest moves with runs/
    read = read_manifest(runs / "experiments" / "qualitative-smoke.json")["rows"][0]
    assert Path(read["eval_out"], "summary.json").exists() and read["eval"] == stored["eval"]
    assert not list(Path(train.out).glob("jobs/*.failed.json"))  # the success cleared the failure record


# --- the plan's estimates ------------------------------------------------------------------------
def test_stage_estimates_follow_the_rates(tmp_path):
    import json as _json
    from types import SimpleNamespace

    from g2p.config import EvalConfig, TrainConfig
    from dataclasses import replace

    from g2p.estimate import Rates, format_duration, plan_seconds, stage_seconds

    rates = Rates(train_samples_per_s={"tiny": 4.0}, heldout_sample_s=0.5, sim_action_s=0.01, call_s={"vlm": 0.1},
                  stage_start_s=0.0)
    t = TrainConfig(corpus=str(tmp_path / "none"))
    t.train.max_steps, t.train.batch_size, t.train.heldout_samples, t.train.heldout_points = 100, 4, 10, 2
    assert stage_seconds("train", t, rates) == pytest.approx(100 * 4 / 4.0 + 3 * 10 * 0.5)  # points at 0, 50, 100
    t.loss.vocab = "answer"  # the cross-entropy over the answer tokens: a rate of its own
    assert stage_seconds("train", t, replace(rates, train_samples_per_s={"tiny": 4.0, "tiny/answer": 8.0})) == \
        pytest.approx(100 * 4 / 8.0 + 3 * 10 * 0.5)
    t.loss.vocab = "full"
    e = EvalConfig(max_steps=40)
    e.policy.name, e.paradigm.name = "vlm", "pixel"
    episodes = e.scale.data.unseen_scenes * e.scale.data.unseen_episodes_per_scene
    assert stage_seconds("eval", e, rates) == pytest.approx(episodes * (40 * 0.01 + 40 / 5 * 0.1))  # t5: a call per 5
    e.split = "train"  # a DAgger rollout runs every train episode
    train_episodes = e.scale.data.train_scenes * e.scale.data.episodes_per_scene
    assert stage_seconds("eval", e, rates) == pytest.approx(train_episodes * (40 * 0.01 + 40 / 5 * 0.1))
    from g2p.data.onpolicy import OnpolicyJob

    job = OnpolicyJob("roll", "base", "out", "r1", "k", episodes=train_episodes)
    assert stage_seconds("onpolicy", job, replace(rates, onpolicy_episode_s=0.5)) == pytest.approx(0.5 * train_episodes)
    from g2p.data.generate import Sizes

    z = Sizes(train_scenes=2, episodes_per_scene=5, val_seen_episodes=4, unseen_scenes=1, unseen_episodes_per_scene=6)
    data = replace(rates, generate_step_s=0.01, corpus_sample_s=0.1)
    for name, steps in (("embedded_r2r", 78.6), ("embedded_rxr", 162.1)):  # the RxR-like paths are twice as long
        job = SimpleNamespace(dataset=name, embedded=True, sizes=z)
        # 20 episodes generated, the 14 of train and val_seen rolled into the corpora, each of `steps` actions
        assert stage_seconds("data", job, data) == pytest.approx(steps * (20 * 0.01 + 14 * 0.1))
    t.dataset.name = "embedded_rxr"
    t.train.max_steps = -1  # one epoch of the corpus the scale's episodes give, before the corpus exists
    epoch = t.scale.data.train_scenes * t.scale.data.episodes_per_scene * 162.1
    assert stage_seconds("train", t, rates) == pytest.approx(math.ceil(epoch / 4) * 4 / 4.0 + 3 * 10 * 0.5)
    stages = {"d": SimpleNamespace(needs=(), tasks=1), "t": SimpleNamespace(needs=("d",), tasks=1),
              "e": SimpleNamespace(needs=("t",), tasks=2), "f": SimpleNamespace(needs=("d",), tasks=1)}
    est = {"d": 10.0, "t": 100.0, "e": 40.0, "f": 20.0}
    assert plan_seconds(stages, est, parallel=1) == 170.0  # all the work on one slot
    assert plan_seconds(stages, est, parallel=8) == 10 + 100 + 20  # the longest chain (eval in 2 shards)
    assert format_duration(float("nan")) == "?" and format_duration(7200) == "2.0 h"
    run = tmp_path / "runs" / "train" / "embedded_r2r-cpu" / "x"
    run.mkdir(parents=True)
    (run / "train_record.json").write_text(_json.dumps({"config": {"model": {"name": "tiny"}}, "samples_seen": 600,
                                                         "wall_s": 100.0}))
    answer = tmp_path / "runs" / "train" / "embedded_r2r-cpu" / "y"
    answer.mkdir()
    (answer / "train_record.json").write_text(_json.dumps({"config": {"model": {"name": "tiny"}, "loss": {"vocab": "answer"}},
                                                            "samples_seen": 900, "wall_s": 100.0}))
    measured = Rates.measured(tmp_path / "runs", rates).train_samples_per_s
    assert measured["tiny"] == 6.0 and measured["tiny/answer"] == 9.0  # this machine's, measured, each by its loss
    import pandas as pd

    def finished_eval(name, policy, batch, rows):
        out = tmp_path / "runs" / "eval" / "embedded_r2r-cpu-val_unseen" / name
        out.mkdir(parents=True)
        (out / "eval.json").write_text(_json.dumps({"config": {"policy": {"name": policy}, "batch": batch}}))
        pd.DataFrame(rows, columns=["steps", "calls", "calls_remembered", "policy_s", "sim_s", "harness_s"]).to_parquet(
            out / "records.parquet")

    # 0.2 s a call the model was asked (half the calls were answered from the episode's memory), 2 ms an action
    finished_eval("a", "vlm", 1, [(100, 20, 10, 2.0, 0.1, 0.1), (300, 60, 30, 6.0, 0.5, 0.1)])
    finished_eval("b", "vlm", 8, [(100, 40, 20, 1.6, 0.3, 0.1)])  # 0.08 s in a batch of 8 = 0.2 alone at share 0.4
    finished_eval("c", "random", 1, [(200, 0, 0, 0.0, 0.7, 0.1)])  # no calls (4 ms an action)
    (tmp_path / "runs" / "eval" / "embedded_r2r-cpu-val_unseen" / "d").mkdir()  # unfinished: no records
    m = Rates.measured(tmp_path / "runs", replace(rates, batched_call_share=0.4))
    assert m.call_s == pytest.approx({"vlm": 0.2}) and m.sim_action_s == pytest.approx(0.004)  # median of 2, 4, 4 ms


def _warm_task(x):
    """A task for the warm pool: output on both streams (Python and the raw descriptor), then its identity."""
    from g2p.provenance import job_identity

    print(f"task {x} says hello", flush=True)
    os.write(2, b"written to descriptor 2\n")
    if x == 2:
        raise ValueError("task 2 fails")
    return job_identity()


def test_warm_workers_run_tasks_in_long_lived_processes_each_with_its_log(tmp_path):
    from g2p.warm import WarmPool

    pool = WarmPool(2, tmp_path, preload=("g2p.store",))
    try:
        jobs = pool.map_array(_warm_task, [0, 1, 2, 3])
        deadline = time.time() + 120
        while not all(j.done() for j in jobs) and time.time() < deadline:
            time.sleep(0.05)
        ok = [jobs[k].result() for k in (0, 1, 3)]
        assert [r["job_id"] for r in ok] == [jobs[k].job_id for k in (0, 1, 3)] and {r["launcher"] for r in ok} == {"local"}
        assert len({r["worker_pid"] for r in ok}) <= 2 and os.getpid() not in {r["worker_pid"] for r in ok}
        for k, job in enumerate(jobs):
            log = job.paths.stderr.read_text()
            assert f"task {k} says hello" in log and "written to descriptor 2" in log and log.count("hello") == 1
        reason = sweep._error(jobs[2])  # what the sweep prints for a failed task: the error and where its log is
        assert "task 2 fails" in reason and str(jobs[2].paths.stderr) in reason and jobs[2].job_id in reason
        assert sweep._error(jobs[0]) is None
    finally:
        pool.shutdown()


def test_diagnostic_rows_evaluate_the_model_the_main_row_trains(tmp_path):
    diag = next(e for e in CATALOGUE if e.name == "diagnostics")
    assert not diag.default  # experiments=[all] leaves it out
    p = sweep.plan([diag], "smoke", str(tmp_path), datasets=("embedded_r2r",))
    assert sorted(s.kind for s in p.stages.values()) == ["data"] + ["eval"] * 5 + ["train"]
    rows = {r["row"]: r for r in p.manifests["diagnostics"]["rows"]}
    assert set(rows) == {"goal2pixel", "gt_regions", "gt_pixels", "gt_turns", "clock"}
    clock = rows.pop("clock")
    (train,) = {r["train"] for r in rows.values()}  # one training, four evaluations of its model
    evals = {name: p.stages[r["eval"]].cfg for name, r in rows.items()}
    assert {cfg.policy.params["checkpoint"] for cfg in evals.values()} == {f"{p.stages[train].cfg.out}/model"}
    assert clock["train"] is None  # the clock row trains nothing; it chooses its step on the train corpus
    assert p.stages[clock["eval"]].cfg.policy.params["corpus"] == f"{tmp_path}/data/embedded_r2r/smoke/corpus/train"
    assert evals["goal2pixel"].policy.name == "vlm"
    assert (evals["gt_regions"].policy.name, evals["gt_regions"].policy.params["oracle"]) == ("half_oracle", "region")
    assert evals["gt_pixels"].policy.params["oracle"] == "pixel"
    assert evals["gt_turns"].policy.params["oracle"] == "stop"


def _dagger_experiment(path: Path, overrides: str):
    """A two-row experiment: the full model, and the same with ``overrides`` (a YAML list)."""
    path.write_text("artefact: a\nreport: table\ntable: {name: t, title: t, source: s, columns: [r2r.success]}\n"
                    f"rows:\n  goal2pixel: {{}}\n  dagger: {overrides}\neval: [policy=vlm]\n")
    return load_experiment(path)


def test_a_dagger_row_trains_a_chain_whose_first_model_is_the_rows_without_it(tmp_path):
    dagger = next(e for e in CATALOGUE if e.name == "dagger")
    assert not dagger.default  # experiments=[all] leaves it out
    main = next(e for e in CATALOGUE if e.name == "table1_main")
    plain = sweep.plan([main], "smoke", str(tmp_path), datasets=("embedded_r2r",))
    two = _dagger_experiment(tmp_path / "two_rounds.yaml", "[dagger=one_round, dagger.rounds=2, dagger.steps=7]")
    p = sweep.plan([two], "smoke", str(tmp_path), datasets=("embedded_r2r",))
    kinds = [s.kind for s in p.stages.values()]
    # the data, round 0's training, per round a rollout, a corpus and a training; an evaluation per row
    assert sorted(kinds) == sorted(["data"] + ["train"] * 3 + ["eval"] * 2 + ["onpolicy"] * 2 + ["eval"] * 2)
    order = list(p.stages)
    assert all(order.index(n) < order.index(k) for k, s in p.stages.items() for n in s.needs)  # dependency order
    rows = {r["row"]: r for r in p.manifests["two_rounds"]["rows"]}
    (main_model,) = {r["train"] for r in plain.manifests["table1_main"]["rows"]}
    assert rows["goal2pixel"]["train"] == main_model  # round 0 is the paper's training, shared
    (data,) = [s for s in p.stages.values() if s.kind == "data"]
    last, model = p.stages[rows["dagger"]["train"]], p.stages[main_model]
    assert p.stages[rows["dagger"]["eval"]].cfg.policy.params["checkpoint"] == f"{last.out}/model"
    chain, stage = [], last  # walk back from the last model: train <- onpolicy <- rollout <- train ...
    while stage.key != main_model:
        corpus = p.stages[stage.needs[1]]
        roll = p.stages[corpus.needs[1]]
        chain.append((stage, corpus, roll))
        stage = p.stages[stage.needs[2]]
    assert len(chain) == 2
    previous = model
    for r, (train, corpus, roll) in enumerate(reversed(chain), 1):
        ecfg = roll.cfg
        assert (ecfg.policy.name, ecfg.policy.params["beta"], ecfg.split) == ("dagger", 0.5, "train")
        assert ecfg.policy.params["checkpoint"] == f"{previous.out}/model" and roll.needs == (data.key, previous.key)
        assert ecfg.policy.params["decode"] == "region" and ecfg.policy.params["stop_threshold"] == 0.08  # the rule
        assert corpus.cfg.tag == f"r{r}" and corpus.cfg.rollout == roll.out
        assert corpus.cfg.base == (data.cfg.corpus if r == 1 else chain[-1][1].out)
        assert corpus.out.startswith(f"{tmp_path}/data/embedded_r2r/smoke/corpus/train-r{r}-")
        assert train.cfg.model.path == f"{previous.out}/model" and train.cfg.corpus == corpus.out
        assert train.cfg.train.max_steps == 7 and train.cfg.dagger.rounds == 0  # each round trains one model
        assert train.cfg.loss == model.cfg.loss and train.cfg.heldout_corpus == model.cfg.heldout_corpus
        previous = train
    # the row's evaluation overrides (an instruction control) do not reach the chain: both rows read one model
    ctl = sweep.plan([main], "smoke", str(tmp_path), ["dagger=one_round"], datasets=("embedded_r2r",))
    assert len({r["train"] for r in ctl.manifests["table1_main"]["rows"]}) == 1
    assert [s.cfg.instructions for s in ctl.stages.values() if s.kind == "eval" and s.cfg.split == "train"] == \
        ["original"]
    with pytest.raises(ValueError, match="paradigm is one_action"):
        sweep.plan([dagger], "smoke", str(tmp_path), ["paradigm=one_action"], datasets=("embedded_r2r",))


def test_a_tuned_row_and_its_rollouts_choose_their_rule_on_val_seen_stages(tmp_path):
    exp = _dagger_experiment(tmp_path / "tuned.yaml", "[dagger=chain, dagger.rounds=2, dagger.steps=7, "
                             "tune.key=policy.params.stop_threshold, 'tune.values=[0.05,0.03]']")
    p = sweep.plan([exp], "smoke", str(tmp_path), datasets=("embedded_r2r",))
    order = list(p.stages)
    assert all(order.index(n) < order.index(k) for k, s in p.stages.items() for n in s.needs)  # dependency order
    rows = {r["row"]: r for r in p.manifests["tuned"]["rows"]}
    (data,) = [s for s in p.stages.values() if s.kind == "data"]
    rollouts = [s for s in p.stages.values() if s.kind == "eval" and s.cfg.split == "train"]
    assert len(rollouts) == 2
    for roll in rollouts:  # each rollout needs the data, the last model and one val_seen stage per threshold
        model = roll.needs[1]
        candidates = [p.stages[k] for k in roll.needs[2:]]
        assert roll.needs[:2] == (data.key, model) and roll.cfg.tune.values == [0.08, 0.05, 0.03]
        for c, value in zip(candidates, [0.08, 0.05, 0.03]):
            params = c.cfg.policy.params
            assert (c.kind, c.cfg.split, c.cfg.policy.name, params["beta"], params["stop_threshold"]) == \
                ("eval", "val_seen", "dagger", 0.0, value)  # the learner alone, at each value
            assert params["checkpoint"] == roll.cfg.policy.params["checkpoint"] == f"{p.stages[model].out}/model"
            assert c.needs == (data.key, model) and c.out == f"{roll.out}/tune-stop_threshold={value}"
            assert not c.cfg.tune.values and c.tasks == roll.tasks
    ev = p.stages[rows["dagger"]["eval"]]  # the row's own evaluation: its threshold chosen by policy=vlm on val_seen
    candidates = [p.stages[k] for k in ev.needs[2:]]
    assert [(c.cfg.policy.name, c.cfg.split, c.cfg.policy.params["stop_threshold"]) for c in candidates] == \
        [("vlm", "val_seen", 0.05), ("vlm", "val_seen", 0.03)]
    assert ev.cfg.split == "val_unseen" and ev.needs[:2] == (data.key, rows["dagger"]["train"])
    plain = p.stages[rows["goal2pixel"]["eval"]]
    assert len(plain.needs) == 2 and not plain.cfg.tune.values  # the row without it tunes nothing
    assert sorted(s.kind for s in p.stages.values()) == sorted(
        ["data"] + ["train"] * 3 + ["onpolicy"] * 2 + ["eval"] * (2 + 2 * 3 + 2 + 2))
    with pytest.raises(ValueError, match="never on the reported split"):
        sweep.plan([exp], "smoke", str(tmp_path), ["tune.split=val_unseen"], datasets=("embedded_r2r",))


def test_a_pipeline_check_caps_every_training_whatever_a_row_asks(tmp_path):
    exp = _dagger_experiment(tmp_path / "long.yaml", "[dagger=chain, dagger.rounds=1, train.max_steps=2000]")
    steps = {scale: sorted(s.cfg.train.max_steps for s in sweep.plan([exp], scale, str(tmp_path), datasets=(
        "embedded_r2r",)).stages.values() if s.kind == "train") for scale in ("smoke", "cpu")}
    # cpu: the row's round 0, the scale's 3,000 steps (goal2pixel), the row's round; smoke: 8 each, so the capped
    # round 0 is goal2pixel's training (one stage) and the round trains 8 more
    assert steps == {"smoke": [8, 8], "cpu": [2000, 3000, 3000]}


def test_the_cpu_recipe_is_five_fixed_rule_rounds_and_one_rule_for_the_row_and_its_controls(tmp_path):
    """experiments/cpu_recipe.yaml (docs/cpu_instrument.md section 40): T5a's recipe as stages. Six trainings of
    3,000 steps, each rollout at the chains' fixed rule (STOP 0.05, turns pooled at 0.4) with none of the
    evaluation's rule in it; the row and its two controls read the last model at one rule set before any
    val_unseen episode (the STOP share, turns at 0.5, blocked=turn); the reference policies train nothing."""
    exp = next(e for e in CATALOGUE if e.name == "cpu_recipe")
    assert not exp.default
    p = sweep.plan([exp], "cpu", str(tmp_path), datasets=("embedded_r2r",))
    trains = [s for s in p.stages.values() if s.kind == "train"]
    assert [s.cfg.train.max_steps for s in trains] == [3000] * 6
    first = trains[0].cfg
    assert first.model.path is None and first.model.prompt == "short_steps" and first.train.seed == 0
    assert (first.loss.num_weight, first.loss.progress_weight, first.loss.heading_weight) == (3.0, 5.0, 5.0)
    rollouts = [s.cfg for s in p.stages.values() if s.kind == "eval" and s.cfg.split == "train"]
    assert len(rollouts) == 5 and len([s for s in p.stages.values() if s.kind == "onpolicy"]) == 5
    for roll, model in zip(rollouts, trains):
        params = roll.policy.params
        assert params["checkpoint"] == f"{model.out}/model" and params["beta"] == 0.5
        assert (params["stop_threshold"], params["turn_threshold"], params["turns"]) == (0.05, 0.4, "pooled")
        assert "stop_share" not in params and roll.blocked == "none" and not roll.tune.values
    rows = {r["row"]: r for r in p.manifests["cpu_recipe"]["rows"]}
    learned = ("recipe", "shuffled_instructions", "blank_instructions")
    assert {rows[r]["train"] for r in learned} == {trains[-1].key}
    for row, instructions in zip(learned, ("original", "shuffled", "blank")):
        ev = p.stages[rows[row]["eval"]].cfg
        assert (ev.split, ev.instructions, ev.blocked, ev.policy.name) == ("val_unseen", instructions, "turn", "vlm")
        assert ev.policy.params["stop_share"] == 0.1087 and ev.policy.params["turn_threshold"] == 0.5
        assert ev.policy.params["checkpoint"] == f"{trains[-1].out}/model" and not ev.tune.values
    assert all(rows[r]["train"] is None for r in ("random", "forward_only", "oracle_pixel"))
    assert p.stages[rows["random"]["eval"]].cfg.blocked == "turn"


def test_dagger_per_call_reaches_each_rounds_corpus_and_only_its_keys(tmp_path):
    """dagger.per_call=N builds each round's corpus with a pose's row once per call (at most N):
    the onpolicy stages carry it and are new stages; the rollouts and the first model are the
    same stages as without it, and per_call=1 (the default) plans exactly the stages of before."""
    def onpolicy(overrides):
        exp = _dagger_experiment(tmp_path / "pc.yaml", f"[dagger=one_round, dagger.rounds=2{overrides}]")
        p = sweep.plan([exp], "smoke", str(tmp_path), datasets=("embedded_r2r",))
        return p, {s.key: s.cfg for s in p.stages.values() if s.kind == "onpolicy"}

    plain, before = onpolicy("")
    same, once = onpolicy(", dagger.per_call=1")
    four, walls = onpolicy(", dagger.per_call=4")
    assert set(plain.stages) == set(same.stages) and once.keys() == before.keys()
    assert [j.per_call for j in before.values()] == [1, 1] and [j.per_call for j in walls.values()] == [4, 4]
    assert not walls.keys() & before.keys() and {j.out for j in walls.values()}.isdisjoint(j.out for j in before.values())
    first = [k for k, s in plain.stages.items() if s.kind == "eval" and s.cfg.split == "train"][0]
    assert first in four.stages  # round 1's rollout (of the first model) is shared


def test_train_refuses_dagger_rounds_and_names_the_sweep():
    from g2p.config import compose_config
    from g2p.train import train

    cfg = compose_config("train", ["dagger=one_round", "runs=/nonexistent"])
    with pytest.raises(ValueError, match="python -m experiments"):
        train(cfg)


@pytest.mark.slow
def test_a_dagger_sweep_runs_its_chain_end_to_end_then_launches_nothing(tmp_path):
    runs = tmp_path / "runs"
    # one round whose rollout chooses its STOP threshold among 3 on val_seen (dagger=chain's rule)
    one = _dagger_experiment(tmp_path / "one_round.yaml", "[dagger=chain, dagger.rounds=1]")
    quick = ["scale.train_max_steps=2", "scale.eval_max_steps=10", "scale.data.train_scenes=1",
             "scale.data.episodes_per_scene=2", "scale.data.val_seen_episodes=2", "dagger.steps=2"]
    p = sweep.plan([one], "smoke", str(runs), quick, datasets=("embedded_r2r",))
    assert sorted(s.kind for s in p.stages.values()) == ["data"] + ["eval"] * 6 + ["onpolicy", "train", "train"]
    first = sweep.run(p, None, 1, progress=False)  # inline, in dependency order
    assert not first.failed and len(first.ran) == 10
    (roll,) = [s for s in p.stages.values() if s.kind == "eval" and s.cfg.split == "train"]
    tuning = json.loads((Path(roll.out) / "provenance.json").read_text())["tuning"]
    scores = [c["score"] for c in tuning["candidates"]]
    assert tuning["chosen"] == [0.08, 0.05, 0.03][scores.index(max(scores))]  # the best, the first of ties
    ran = json.loads((Path(roll.out) / "eval.json").read_text())["config"]  # what the rollout ran with
    assert ran["policy"]["params"]["stop_threshold"] == tuning["chosen"] and ran["policy"]["params"]["beta"] == 0.5
    (corpus,) = runs.glob("data/embedded_r2r/smoke/corpus/train-r1-*")
    ids = set(pd.read_parquet(corpus / "index.parquet").episode_id)
    base = {i for i in ids if "~" not in i}
    assert len(base) == 2 and ids == base | {f"{i}~r1" for i in base}  # every train episode, rolled out once
    (r1,) = runs.glob("train/*/*-r1-*/train_record.json")
    record = json.loads(r1.read_text())
    (r0,) = [p for p in runs.glob("train/*/*") if "-r1-" not in p.name]
    assert record["config"]["model"]["path"] == f"{r0}/model" and record["config"]["corpus"] == str(corpus)
    assert record["steps"] == 2
    rows = {r["row"]: r for r in p.manifests["one_round"]["rows"]}
    assert (rows["goal2pixel"]["train_out"], rows["dagger"]["train_out"]) == (str(r0), str(r1.parent))
    again = sweep.run(sweep.plan([one], "smoke", str(runs), quick, datasets=("embedded_r2r",)), None, 1,
                      progress=False)
    assert not again.ran and len(again.skipped) == 10
