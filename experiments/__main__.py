"""``python -m experiments [--scale S] [names...]``: run the paper's experiments that the
installed stages can run, and say plainly which ones did not run and why."""
from __future__ import annotations

import argparse
import importlib.util
import os
import time
from pathlib import Path

from experiments import CATALOGUE

SCALES = ("smoke", "cpu", "paper")


def missing_stages(stages: tuple[str, ...]) -> list[str]:
    out = []
    for mod in stages:
        try:
            found = importlib.util.find_spec(mod) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            out.append(mod)
    return out


def main() -> int:
    t0 = time.perf_counter()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scale", default="smoke", choices=SCALES)
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="where stored results go (default: runs/)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("names", nargs="*", help=f"experiments to run (default: all): {[e.name for e in CATALOGUE]}")
    args = ap.parse_args()
    known = {e.name for e in CATALOGUE}
    unknown = sorted(set(args.names) - known)
    if unknown:
        ap.error(f"unknown experiment(s) {unknown}; choose from {sorted(known)}")
    chosen = [e for e in CATALOGUE if not args.names or e.name in args.names]
    runnable = [e for e in chosen if e.run is not None and not missing_stages(e.stages)]
    lines = []
    for exp in runnable:
        t = time.perf_counter()
        exp.run(args.scale, args.runs, args.workers)
        lines.append(f"  RAN      {exp.name:24s} {exp.artefact}  ({time.perf_counter() - t:.1f} s)")
    print(f"scale={args.scale}: ran {len(runnable)} of {len(chosen)} experiments")
    for line in lines:
        print(line)
    for exp in chosen:
        if exp in runnable:
            continue
        missing = missing_stages(exp.stages)
        reason = f"missing stage: {', '.join(missing)}" if missing else "stages exist, no sweep runner yet"
        print(f"  NOT RUN  {exp.name:24s} {exp.artefact}  ({reason})")
    print(f"ablations_wall_s: {time.perf_counter() - t0:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
