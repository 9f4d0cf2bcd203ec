"""Against a real single-node SLURM cluster (scripts/slurm-up; `make test` brings one up where
it can): the sweep's stages as SLURM jobs, evaluation shards as a job array, a preempted
training job resuming to the same weights, and cancelled / failing jobs reported and rerun."""
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from safetensors.torch import load_file

from experiments import CATALOGUE
from g2p import sweep
from g2p.config import register_configs, stage_key

pytestmark = pytest.mark.slurm
ROOT = Path(__file__).resolve().parent.parent
QUICK = ["scale.train_max_steps=2", "scale.eval_max_steps=10", "scale.data.train_scenes=1",  # short runs, a small
         "scale.data.episodes_per_scene=2", "scale.data.val_seen_episodes=2"]  # training split; smoke's val_unseen
LAUNCHER = ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=debug", "hydra.launcher.cpus_per_task=1",
            "hydra.launcher.mem_gb=4", "hydra.launcher.timeout_min=30"]
# the smallest experiment with a trained row: one evaluation of the full model per dataset
QUALITATIVE = next(e for e in CATALOGUE if e.name == "qualitative")


@pytest.fixture(scope="module")
def cluster():
    try:
        up = subprocess.run(["sinfo", "-h", "-o", "%a"], capture_output=True, text=True, timeout=10)
        acct = subprocess.run(["sacct", "-n", "-X", "-S", "now"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        pytest.skip(f"no SLURM cluster ({e}); bring one up with scripts/slurm-up")
    if up.returncode or "up" not in up.stdout or acct.returncode:
        pytest.skip(f"no SLURM cluster with accounting ({up.stderr.strip() or acct.stderr.strip()}); scripts/slurm-up")
    try:  # a cluster that cannot run a job would leave every test below waiting for its timeout
        ran = subprocess.run(["srun", "-t", "1", "-n", "1", "true"], capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.skip("the SLURM cluster did not run a 1-task job within 60 s (sinfo -N shows the node state)")
    if ran.returncode:
        pytest.skip(f"the SLURM cluster cannot run a job: {ran.stderr.strip()[:200]}")


def _sweep(runs: Path, *args: str, overrides=QUICK, **popen) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "experiments", "experiments=[qualitative]", f"runs={runs}", "report=false",
           "progress=false", "+overrides=[" + ",".join(f'"{o}"' for o in overrides) + "]", *LAUNCHER, *args]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **popen)


def _sacct(job_id: str) -> list[str]:
    out = subprocess.run(["sacct", "-n", "-X", "-P", "-j", job_id, "-o", "State"], capture_output=True, text=True)
    return out.stdout.split()


def test_sweep_runs_every_stage_as_a_slurm_job_and_merges_array_shards(cluster, tmp_path):
    runs = tmp_path / "runs"
    proc = _sweep(runs, "datasets=[embedded_r2r]", overrides=QUICK + ["scale.eval_shards=2"])
    log = proc.communicate(timeout=900)[0]
    assert proc.returncode == 0, log[-3000:]
    assert "1 data, 1 train, 1 eval" in log and "3 ran (4 tasks)" in log
    data_job = json.loads((runs / "data" / "embedded_r2r" / "smoke" / "jobs" / "data-0.json").read_text())
    train_job = json.loads(next(runs.glob("train/*/*/jobs/train-0.json")).read_text())
    assert data_job["launcher"] == train_job["launcher"] == "slurm" and _sacct(train_job["job_id"]) == ["COMPLETED"]
    (summary,) = runs.glob("eval/*/*/summary.json")
    out = summary.parent
    shards = [json.loads((out / "jobs" / f"eval-{i}.json").read_text()) for i in (0, 1)]
    array = {s["job_id"].split("_")[0] for s in shards}
    assert len(array) == 1 and [s["job_id"].split("_")[1] for s in shards] == ["0", "1"]  # one job array
    assert _sacct(next(iter(array))) == ["COMPLETED", "COMPLETED"]
    assert [s["result"]["episodes"] for s in shards] == [8, 8] or shards[0]["result"]["complete"] or \
        shards[1]["result"]["complete"]
    assert json.loads(summary.read_text())["complete"] and len(list((out / "records").glob("*.parquet"))) == 8
    assert len(list((out / "qualitative").glob("*.png"))) == 3  # the merge's finishing steps ran once, after both
    reports = tmp_path / "reports"
    subprocess.run([sys.executable, "-m", "analysis", "--runs", str(runs), "--out", str(reports)], cwd=ROOT, check=True,
                   capture_output=True)
    figures = sorted(reports.glob("qualitative_embedded_r2r_smoke_*.png"))
    assert len(figures) == 3 and all(f.name in (reports / "index.html").read_text() for f in figures)


def _train_cfg(corpus, out: Path):
    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("train", overrides=[
            f"corpus={corpus.root}", f"out={out}", "train.max_steps=24", "train.save_steps=4", "train.workers=0",
            "train.progress=false", "train.wandb=disabled", "train.batch_size=2", "train.heldout_samples=0"]))


def test_preempted_training_requeues_and_resumes_to_the_same_weights(cluster, corpus, tmp_path):
    from hydra_plugins.hydra_submitit_launcher.config import SlurmQueueConf

    launcher = OmegaConf.to_container(OmegaConf.structured(SlurmQueueConf(partition="debug", cpus_per_task=1, mem_gb=4,
                                                                           timeout_min=30)))
    executor, _ = sweep.make_executor(launcher, tmp_path / "submitit")

    def submit(out: Path):
        cfg = _train_cfg(corpus, out)
        return cfg, executor.submit(sweep.StageTask(), sweep.Stage("train", stage_key(cfg), cfg.out, cfg), 0, 1)

    _, uninterrupted = submit(tmp_path / "reference")  # the same job, left alone
    cfg, job = submit(tmp_path / "preempted")
    first = Path(cfg.out) / "checkpoint-4" / "trainer_state.json"
    deadline = time.time() + 300
    while not first.exists() and time.time() < deadline:
        assert not job.done(), job.stderr()
        time.sleep(0.2)
    subprocess.run(["scancel", "--signal=USR2", job.job_id], check=True)  # what SLURM sends before preempting
    record = job.result()
    assert record["result"]["steps"] == 24
    done = json.loads((Path(cfg.out) / "train_record.json").read_text())
    assert done["resumed_from"] is not None and "preempted" in (job.paths.stderr.read_text() + job.paths.stdout.read_text())
    assert uninterrupted.result()["result"]["steps"] == 24
    reference = json.loads((tmp_path / "reference" / "train_record.json").read_text())
    assert reference["resumed_from"] is None
    a, b = load_file(Path(reference["checkpoint"]) / "model.safetensors"), load_file(Path(done["checkpoint"]) /
                                                                                    "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_cancelled_and_failing_jobs_are_reported_kept_apart_and_rerun(cluster, tmp_path):
    runs = tmp_path / "runs"
    p = sweep.plan([QUALITATIVE], "smoke", str(runs), QUICK)
    trains = {s.cfg.dataset.name: s for s in p.stages.values() if s.kind == "train"}
    blocker = Path(trains["embedded_r2r"].out) / "train.json"  # another configuration's claim: this training fails
    blocker.parent.mkdir(parents=True)
    blocker.write_text(json.dumps({"config_hash": "0" * 16, "config": {}}))
    proc = _sweep(runs)
    name = f"g2p-train-{trains['embedded_rxr'].key[:8]}"
    deadline, cancelled = time.time() + 300, None
    while cancelled is None and time.time() < deadline and proc.poll() is None:
        q = subprocess.run(["squeue", "-h", "-n", name, "-o", "%i %T"], capture_output=True, text=True).stdout.split()
        if len(q) == 2 and q[1] == "RUNNING":
            subprocess.run(["scancel", q[0]], check=True)
            cancelled = q[0]
        time.sleep(0.2)
    log = proc.communicate(timeout=600)[0]
    assert cancelled and proc.returncode == 1, log[-3000:]
    assert "2 failed, 2 not run" in log
    r2r_line = next(line for line in log.splitlines() if line.startswith("  FAILED") and "embedded_r2r" in line)
    rxr_line = next(line for line in log.splitlines() if line.startswith("  FAILED") and "embedded_rxr" in line)
    assert "another configuration" in r2r_line and "CANCELLED" in rxr_line.upper() and cancelled in rxr_line
    kept = {f: f.stat().st_mtime_ns for f in runs.glob("data/*/smoke/jobs/*.json")}
    assert len(kept) == 2  # the data stages' results stay
    shutil.rmtree(blocker.parent)
    again = _sweep(runs)
    log = again.communicate(timeout=900)[0]
    assert again.returncode == 0, log[-3000:]
    assert "2 already complete, 4 ran (4 tasks), 0 failed" in log
    assert {f: f.stat().st_mtime_ns for f in runs.glob("data/*/smoke/jobs/*.json")} == kept  # not redone
