"""``python -m analysis``: regenerate ``reports/index.html`` from what is on disk.

Today the only stored results are the benchmark figures of ``make bench``
(``reports/bench.json``); the page lists them with the commit that measured them and says
that no experiment records exist yet.
"""
from __future__ import annotations

import html
import json
import subprocess
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports"


def git_commit() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> int:
    REPORTS.mkdir(exist_ok=True)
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
<p>No experiment run records exist yet; <code>make ablations</code> lists what each artefact still needs.</p>
<h2>Benchmarks</h2>
{bench_html}
"""
    tmp = REPORTS / "index.html.tmp"
    tmp.write_text(page)
    tmp.replace(REPORTS / "index.html")
    print(f"wrote {REPORTS / 'index.html'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
