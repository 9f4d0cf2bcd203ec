"""Run every ``benchmarks/bench_*.py`` and print ``name: value unit`` lines.

All figures are also written to ``reports/bench.json`` as ``{name: value}``; a module's
``run()`` returns ``{name: (value, unit)}``. Usage: ``python -m benchmarks.run [names...]``.
"""
from __future__ import annotations

import importlib
import json
import os
import pkgutil
import sys
from pathlib import Path

from g2p.store import atomic_write

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "reports" / "bench.json"


def main(argv: list[str]) -> int:
    mods = sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]) if m.name.startswith("bench_"))
    if argv:
        unknown = set(argv) - set(mods)
        if unknown:
            print(f"unknown benchmark(s) {sorted(unknown)}; available: {mods}", file=sys.stderr)
            return 2
        mods = [m for m in mods if m in argv]
    figures = json.loads(OUT.read_text()) if OUT.exists() else {}
    print(f"# benchmarks on {os.cpu_count()} cores; BLAS threads {os.environ.get('OMP_NUM_THREADS', 'default')}")
    for name in mods:
        for key, (value, unit) in importlib.import_module(f"benchmarks.{name}").run().items():
            print(f"{key}: {value:.6g} {unit}", flush=True)
            figures[key] = value
    OUT.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(OUT, lambda p: p.write_text(json.dumps(figures, indent=2, sort_keys=True) + "\n"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
