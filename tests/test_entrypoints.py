"""The thin entry points: make ablations never pretends, make bench keeps its contract."""
import json
import subprocess
import sys
from pathlib import Path

import benchmarks.run as bench_run
from experiments import CATALOGUE

ROOT = Path(__file__).resolve().parent.parent


def test_ablations_reports_what_it_did_not_run():
    out = subprocess.run([sys.executable, "-m", "experiments"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    lines = out.strip().splitlines()
    assert lines[0] == f"scale=smoke: ran 0 of {len(CATALOGUE)} experiments"
    assert sum("NOT RUN" in line for line in lines) == len(CATALOGUE)
    assert lines[-1].startswith("ablations_wall_s: ")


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
