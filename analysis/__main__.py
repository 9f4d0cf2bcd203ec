"""``python -m analysis [--runs DIR]``: regenerate ``reports/`` from what is on disk.

* GT-pixel heatmaps (App. F) of every train corpus under ``runs/data/{dataset}/{scale}``,
  each with a ``.json`` naming the corpus (path, fingerprint, episode-file hash) it came from;
* the benchmark figures of ``make bench`` (``reports/bench.json``);
* ``reports/index.html`` listing all of it with the commit that generated the page.
"""
from __future__ import annotations

import argparse
import html
import json
import subprocess
from datetime import datetime, timezone
from pathlib import Path

from analysis.heatmaps import write_heatmaps
from g2p.results import atomic_write

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports"


def git_commit() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def figures(runs: Path) -> str:
    """Write every figure the stored runs support; return their HTML section."""
    parts = []
    for corpus in sorted(runs.glob("data/*/*/corpus/train")):
        if not (corpus / "index.parquet").exists():
            continue
        dataset, scale = corpus.parts[-4], corpus.parts[-3]
        stem = REPORTS / f"gt_pixel_heatmap_{dataset}_{scale}"
        prov = write_heatmaps(corpus, stem, f"{dataset} ({scale}) train corpus")
        parts.append(f"<h3>GT-pixel distribution: {html.escape(dataset)} ({html.escape(scale)})</h3>"
                     f"<img src='{stem.name}.png' width='900'><p>From corpus <code>{html.escape(prov['corpus'])}</code> "
                     f"(fingerprint {prov['fingerprint']}, episodes file sha256 {prov['episodes_sha256'][:12]}): "
                     f"{prov['samples']:,} samples, {prov['forward_samples']:,} forward targets on "
                     f"{prov['pixels_with_labels']:,} distinct pixels.</p>")
        print(f"wrote {stem}.png/.pdf")
    if not parts:
        return "<p>No stored runs yet: run <code>make ablations</code>.</p>"
    return "".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=Path, default=ROOT / "runs")
    args = ap.parse_args(argv)
    REPORTS.mkdir(exist_ok=True)
    figure_html = figures(args.runs)
    bench_file = REPORTS / "bench.json"
    if bench_file.exists():
        bench = json.loads(bench_file.read_text())
        stamp = datetime.fromtimestamp(bench_file.stat().st_mtime, timezone.utc).isoformat(timespec="seconds")
        rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.6g}</td></tr>" for k, v in sorted(bench.items()))
        bench_html = f"<p>From <code>make bench</code>, written {stamp}.</p><table>{rows}</table>"
    else:
        bench_html = "<p>No benchmark figures yet: run <code>make bench</code>.</p>"
    page = f"""<!doctype html><meta charset="utf-8"><title>g2p reports</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}td{{padding:2px 12px}}</style>
<h1>g2p reports</h1>
<p>Generated from commit <code>{git_commit()}</code>.</p>
<h2>Paper tables and figures</h2>
<p>Tables need the train and evaluate stages (not built yet); <code>make ablations</code> lists what each
artefact still needs.</p>
{figure_html}
<h2>Benchmarks</h2>
{bench_html}
"""
    atomic_write(REPORTS / "index.html", lambda p: p.write_text(page))
    print(f"wrote {REPORTS / 'index.html'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
