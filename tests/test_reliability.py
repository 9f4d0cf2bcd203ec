"""Reliability under failure: writes that a kill cannot tear, launcher presets that compose."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from g2p.sweep import make_executor

ROOT = Path(__file__).resolve().parent.parent
WRITER = """
import json, sys
from g2p.store import atomic_write
path = sys.argv[1]
for i in range(10**6):
    atomic_write(path, lambda p: p.write_text(json.dumps({"i": i, "pad": "x" * 3_000_000})))
"""


def test_killed_writer_leaves_the_old_or_the_new_record_never_a_partial_one(tmp_path):
    path, rng = tmp_path / "record.json", np.random.default_rng(0)
    last = -1
    for _ in range(6):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT)
        while not path.exists():
            time.sleep(0.01)
        time.sleep(float(rng.uniform(0.05, 0.4)))  # somewhere in the middle of a write
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        record = json.loads(path.read_text())  # whole: it parses, with all of its payload
        assert len(record["pad"]) == 3_000_000 and record["i"] >= 0
        last = record["i"]
    assert last >= 0 and len(list(tmp_path.glob(".record.json.*"))) <= 6  # at most one temp per killed writer


def test_site_launcher_preset_composes_into_a_slurm_executor(tmp_path, monkeypatch):
    """Composition only: submitit builds a slurm executor where ``srun`` is on the PATH (a
    login node), so an ``srun`` that is never run stands in for it on a machine without slurm."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from g2p.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("sweep", overrides=["hydra/launcher=slurm_gpu", "hydra.launcher.account=vln"], return_hydra_config=True)
    launcher = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    assert launcher["partition"] == "gpu" and launcher["account"] == "vln" and launcher["gpus_per_node"] == 1
    assert launcher["setup"][0] == "module load cuda/12.4" and launcher["setup"][1].endswith("/venvs/g2p/bin/activate")
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\nexit 1\n")
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}:{os.environ['PATH']}")
    executor, parallel = make_executor(launcher, tmp_path)
    assert parallel == 32 and type(executor).__name__ == "AutoExecutor" and executor.cluster == "slurm"
    params = executor._executor.parameters
    assert params["partition"] == "gpu" and params["account"] == "vln" and params["cpus_per_task"] == 8
    assert params["setup"] == launcher["setup"] and params["gpus_per_node"] == 1
