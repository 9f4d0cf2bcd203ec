"""The thin entry points: make ablations never pretends, make bench keeps its contract."""
import json
import os
import subprocess
import sys
from pathlib import Path

import benchmarks.run as bench_run
from benchmarks import bench_memory

ROOT = Path(__file__).resolve().parent.parent


SMALL_DATA = ('+overrides=["scale.data.train_scenes=1","scale.data.episodes_per_scene=2","scale.data.val_seen_episodes=1",'
              '"scale.data.unseen_scenes=1","scale.data.unseen_episodes_per_scene=1"]')


def test_data_only_experiments_run_and_report_with_provenance(tmp_path):
    """The figures that need only the data stage, through the same entry point as make ablations."""
    runs, reports = tmp_path / "runs", tmp_path / "reports"
    out = subprocess.run([sys.executable, "-m", "experiments", "experiments=[gt_pixel_heatmaps,vikeymem_visualisation]",
                          f"runs={runs}", "report=false", "progress=false", SMALL_DATA], cwd=ROOT, capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert "2 experiments -> 2 stages (2 data, 0 train, 0 eval)" in lines[0]
    assert lines[-1].startswith("ablations_wall_s: ")
    for name in ("embedded_r2r", "embedded_rxr"):
        assert (runs / "data" / name / "smoke" / "corpus" / "train" / "index.parquet").exists()
        job = json.loads((runs / "data" / name / "smoke" / "jobs" / "data-0.json").read_text())
        assert job["launcher"] == "local" and job["result"]["samples"] > 0
    subprocess.run([sys.executable, "-m", "analysis", "--runs", str(runs), "--out", str(reports)], cwd=ROOT, check=True,
                   capture_output=True)
    prov = json.loads((reports / "gt_pixel_heatmap_embedded_r2r_smoke.json").read_text())
    manifest = json.loads((runs / "data" / "embedded_r2r" / "smoke" / "corpus" / "train" / "corpus.json").read_text())
    assert prov["fingerprint"] == manifest["fingerprint"] and prov["samples"] > 0
    for figure in ("gt_pixel_heatmap_embedded_r2r_smoke", "vikeymem_embedded_rxr_smoke"):
        assert (reports / f"{figure}.png").stat().st_size > 0 and (reports / f"{figure}.pdf").exists()
    index = (reports / "index.html").read_text()
    assert "gt_pixel_heatmap_embedded_rxr_smoke.png" in index and "vikeymem_embedded_r2r_smoke.png" in index
    assert "data/embedded_r2r/smoke" in index  # which runs made them
    assert index.count("Pipeline check, not a finding") == 2  # smoke artefacts say their numbers are no findings


def test_the_data_command_builds_the_sweeps_data_stage_with_the_sim_group(tmp_path):
    tiny = [f"scale.data.{k}=1" for k in ("train_scenes", "episodes_per_scene", "val_seen_episodes", "unseen_scenes",
                                          "unseen_episodes_per_scene")]
    out = subprocess.run([sys.executable, "-m", "g2p.data", "datasets=[embedded_r2r]", f"runs={tmp_path}",
                          "sim.turn_deg=30", "progress=false", *tiny], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    root = tmp_path / "data" / "embedded_r2r" / "smoke"
    assert json.loads((root / "dataset.json").read_text())["episodes"] == {"train": 1, "val_seen": 1, "val_unseen": 1}
    corpus = json.loads((root / "corpus" / "train" / "corpus.json").read_text())
    assert corpus["config"]["sim"]["turn_deg"] == 30.0 and "1 episodes" in out.stdout
    assert json.loads((root / "provenance.json").read_text())["config"]["sim"]["turn_deg"] == 30.0


def test_bench_prints_name_value_unit_and_writes_json(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench_run, "OUT", tmp_path / "bench.json")
    assert bench_run.main(["bench_labels"]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("#")]
    figures = json.loads((tmp_path / "bench.json").read_text())
    assert set(figures) == {"labels_per_s_per_core", "vikeymem_per_s_per_core", "label_history_samples_per_s_per_core"}
    for line in printed:
        name, rest = line.split(": ")
        value, unit = rest.split(" ")
        assert float(value) == float(f"{figures[name]:.6g}") and float(value) > 0 and unit == "samples/s"
    assert bench_run.main(["bench_nope"]) == 2


def test_the_memory_bench_measures_the_childs_own_peak_not_its_parents():
    """getrusage's ru_maxrss in a child started by a large process reports the parent's RSS on Linux (the
    bench runner's ~1 GB made every memory figure 1011.46 MB); the bench reads the child's own VmHWM."""
    parent = bytearray(600 * 2**20)
    parent[::4096] = b"x" * len(parent[::4096])  # 600 MB resident here, in the parent
    allocate = "import sys\nx = bytearray(int(sys.argv[1]) * 2**20)\nx[::4096] = b'x' * len(x[::4096])"
    child = bench_memory._peak(allocate, "100")  # an interpreter (~10 MB) and 100 MB of its own
    assert 100 <= child < 300, child


def _install_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("install", Path(__file__).parents[1] / "scripts" / "install.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_installer_hands_uv_the_package_sources_pip_would_use():
    install = _install_script()
    listing = "\n".join([
        "global.cert='/etc/ssl/certs/ca.crt'",
        "global.constraint='/etc/xdg/pip/constraints.txt'",
        "global.extra-index-url='file:///opt/a/simple file:///opt/b/simple'",
        "global.find-links='/opt/wheels'",
        "user.index-url='https://mirror.example/simple'",
        ":env:.find-links='/opt/env-wheels /opt/more'",  # the environment overrides the file
        ":env:.default-timeout='180'",
        "not a config line",
    ])
    config = install.parse_pip_config(listing)
    assert config["find-links"] == ["/opt/env-wheels", "/opt/more"]
    assert config["extra-index-url"] == ["file:///opt/a/simple", "file:///opt/b/simple"]
    cmd, env = install.uv_command(config)
    pairs = list(zip(cmd, cmd[1:]))
    assert ("--index-url", "https://mirror.example/simple") in pairs and ("--constraint", "/etc/xdg/pip/constraints.txt") in pairs
    assert [v for f, v in pairs if f == "--extra-index-url"] == ["file:///opt/a/simple", "file:///opt/b/simple"]
    assert [v for f, v in pairs if f == "--find-links"] == ["/opt/env-wheels", "/opt/more"]
    assert ("--index-strategy", "unsafe-best-match") in pairs and cmd[-2:] == ["-e", ".[dev]"]
    assert "--compile-bytecode" in cmd  # imports read compiled torch even where PYTHONDONTWRITEBYTECODE is set
    assert "180" not in cmd and env["SSL_CERT_FILE"] in (os.environ.get("SSL_CERT_FILE"), "/etc/ssl/certs/ca.crt")
