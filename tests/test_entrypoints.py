"""The thin entry points: make ablations never pretends, make bench keeps its contract."""
import json
import subprocess
import sys
from pathlib import Path

import benchmarks.run as bench_run
from experiments import CATALOGUE

ROOT = Path(__file__).resolve().parent.parent


def test_ablations_runs_what_it_can_and_reports_the_rest(tmp_path):
    runs = tmp_path / "runs"
    out = subprocess.run([sys.executable, "-m", "experiments", "--runs", str(runs), "--workers", "1"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    lines = out.strip().splitlines()
    runnable = [e for e in CATALOGUE if e.run is not None]
    assert f"scale=smoke: ran {len(runnable)} of {len(CATALOGUE)} experiments" in lines
    assert sum(line.lstrip().startswith("RAN ") for line in lines) == len(runnable) == 1
    assert sum("NOT RUN" in line for line in lines) == len(CATALOGUE) - len(runnable)
    assert lines[-1].startswith("ablations_wall_s: ")
    for name in ("embedded_r2r", "embedded_rxr"):
        assert (runs / "data" / name / "smoke" / "corpus" / "train" / "index.parquet").exists()
    # the report's figures come from those runs and say which corpus made them
    subprocess.run([sys.executable, "-m", "analysis", "--runs", str(runs)], cwd=ROOT, check=True, capture_output=True)
    prov = json.loads((ROOT / "reports" / "gt_pixel_heatmap_embedded_r2r_smoke.json").read_text())
    manifest = json.loads((runs / "data" / "embedded_r2r" / "smoke" / "corpus" / "train" / "corpus.json").read_text())
    assert prov["fingerprint"] == manifest["fingerprint"] and prov["samples"] > 0
    assert (ROOT / "reports" / "gt_pixel_heatmap_embedded_r2r_smoke.png").stat().st_size > 0
    assert "gt_pixel_heatmap_embedded_rxr_smoke.png" in (ROOT / "reports" / "index.html").read_text()


def test_ablations_rejects_unknown_experiment():
    r = subprocess.run([sys.executable, "-m", "experiments", "table9"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "unknown experiment(s) ['table9']" in r.stderr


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
