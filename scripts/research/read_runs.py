"""The numbers the research log (docs/cpu_instrument.md sections 27-30) quotes, read from the research
folders ($R, default runs/research):

    python scripts/research/read_runs.py summary EVAL...   # per evaluation: SR [95 %], SPL, NE, OS, nDTW, ...
    python scripts/research/read_runs.py paired A B        # paired p of success, episodes aligned by id
    python scripts/research/read_runs.py heldout MODEL...  # each model's last held-out point (AUCs, coord err)
"""
import json
import os
import sys
from pathlib import Path

import pandas as pd

from g2p.metrics import paired_p_value

R = Path(os.environ.get("R", "runs/research"))


def _found(names: list[str], file: str):
    """(name, its R/name/file) for each name whose file exists; the others are said missing."""
    for name in names:
        if (R / name / file).exists():
            yield name, R / name / file
        else:
            print(f"{name}: no {file} yet")


def summary(folders: list[str]) -> None:
    for d, path in _found(folders, "summary.json"):
        s = json.loads(path.read_text())
        lo, hi = s["success"]["ci95"]
        parts = [f"{d}: SR {s['success']['mean']:.3f} [{lo:.3f}, {hi:.3f}]"]
        parts += [f"{name} {s[k]['mean']:.3f}" for k, name in (("spl", "SPL"), ("ne", "NE"), ("oracle_success", "OS"),
                                                               ("ndtw", "nDTW"), ("steps", "actions"), ("calls", "calls"))
                  if k in s]
        if (R / d / "records.parquet").exists():
            parts.append(f"called STOP {pd.read_parquet(R / d / 'records.parquet').called_stop.mean():.3f}")
        print(" ".join(parts + [f"n {s['episodes']}/{s['expected']}"]))


def paired(a: str, b: str) -> None:
    x, y = (pd.read_parquet(R / d / "records.parquet").set_index("episode_id")["success"] for d in (a, b))
    j = pd.concat([x.rename("a"), y.rename("b")], axis=1, join="inner")
    print(f"{a} {j.a.mean():.3f} vs {b} {j.b.mean():.3f} on {len(j)}: p {paired_p_value(j.a.values, j.b.values):.4f}")


def heldout(models: list[str]) -> None:
    for m, path in _found(models, "heldout.jsonl"):
        r = json.loads(path.read_text().splitlines()[-1])
        print(f"{m} step {r['step']}: STOP {r['stop_auc']:.3f} turn {r['turn_auc']:.3f} side {r['side_auc']:.3f} "
              f"coord {r['mean_coord_err']:.1f}")


if __name__ == "__main__":
    what, args = sys.argv[1], sys.argv[2:]
    if what == "paired" and len(args) == 2:
        paired(*args)
    elif what in ("summary", "heldout") and args:
        {"summary": summary, "heldout": heldout}[what](args)
    else:
        sys.exit(__doc__)
