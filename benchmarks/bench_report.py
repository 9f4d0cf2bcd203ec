"""Report regeneration (``make report``) from stored records of paper size: the five tables
with every row complete on 1,839 R2R-CE and 3,669 RxR-CE val-unseen episodes (synthetic
records with the stored schema), rendered to Markdown, LaTeX and HTML with bootstrap CIs
and paired tests. Goal: <= 10 s."""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.__main__ import main as report
from experiments import CATALOGUE
from g2p.experiment import manifest, write_manifests

EPISODES = {"embedded_r2r": 1839, "embedded_rxr": 3669}


def _write(runs: Path, rng: np.random.Generator) -> int:
    rows = 0
    for exp in (e for e in CATALOGUE if e.table):
        rows_of = []
        for row in exp.rows:
            for dataset, n in EPISODES.items():
                ev, tr = runs / "eval" / exp.name / f"{dataset}-{row}", runs / "train" / exp.name / f"{dataset}-{row}"
                ev.mkdir(parents=True), tr.mkdir(parents=True)
                success = rng.random(n) < 0.5
                pd.DataFrame({"episode_id": [f"{i:05d}" for i in range(n)], "success": success.astype(float),
                              "spl": success * rng.random(n), "ne": rng.exponential(4.0, n),
                              "oracle_success": (success | (rng.random(n) < 0.2)).astype(float), "ndtw": rng.random(n),
                              "calls": rng.poisson(10, n).astype(float), "calls_forward": rng.poisson(7, n).astype(float),
                              "policy_s": rng.random(n)}).to_parquet(ev / "records.parquet", index=False)
                (ev / "summary.json").write_text(json.dumps({"complete": True, "episodes": n, "expected": n,
                                                             "parse_failure_rate": 0.0}))
                (tr / "train_record.json").write_text(json.dumps({"device_hours": 70.0}))
                rows_of.append({"dataset": dataset, "row": row, "model": "internvl3_2b", "train_out": str(tr),
                                "eval_out": str(ev)})
                rows += 1
        write_manifests({exp.name: manifest(exp, "paper", [], list(EPISODES), [0], rows_of)}, runs)
    return rows


def run() -> dict[str, tuple[float, str]]:
    with tempfile.TemporaryDirectory() as tmp:
        rows = _write(Path(tmp) / "runs", np.random.default_rng(0))
        t0 = time.perf_counter()
        report(["--runs", str(Path(tmp) / "runs"), "--out", str(Path(tmp) / "reports")])
        wall = time.perf_counter() - t0
    return {"report_regeneration_s": (wall, "s"), "report_rows": (rows, "rows")}
