"""The numbers the research log (docs/cpu_instrument.md sections 27-31) quotes, read from the research
folders ($R, default runs/research):

    python scripts/research/read_runs.py summary EVAL...   # per evaluation: SR [95 %], SPL, NE, OS, nDTW, ...
    python scripts/research/read_runs.py paired A B        # paired p of success, episodes aligned by id
    python scripts/research/read_runs.py pooled A0,A1 B0,B1  # the same over seeds: A0 paired with B0, A1 with B1
                                                           # (one B: paired with every A, as a reference policy's)
    python scripts/research/read_runs.py heldout MODEL...  # each model's last held-out point (AUCs, coord err)
    python scripts/research/read_runs.py turns EVAL...     # the region rule's turn answers and their reversals
    python scripts/research/read_runs.py start SPLIT EVAL...  # the turns before the first forward pixel, by the
                                                           # instruction's first sentence (RUNS: the data, runs/fixed)
    python scripts/research/read_runs.py ends SPLIT EVAL...   # where the walks end: the angle at the start between
                                                           # the end and the goal, and the moves of each group

``turns`` and ``start`` read the answers of evaluations decided by the region rule, whose directives are
the exact codes (TURN_LEFT 000, 500; TURN_RIGHT 999, 500; STOP 500, 999); any other answer is a forward pixel.
"""
import gzip
import json
import os
import re
import sys
from pathlib import Path

import numpy as np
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


def pooled(a: str, b: str) -> None:
    """Paired p of success, episodes aligned by id; over several seeds' evaluations (``paired``: one a side),
    each seed's episodes paired within it."""
    a_runs, b_runs = a.split(","), b.split(",")
    b_runs = b_runs * len(a_runs) if len(b_runs) == 1 else b_runs
    x, y = [], []
    for ra, rb in zip(a_runs, b_runs, strict=True):
        sa, sb = (pd.read_parquet(R / d / "records.parquet").set_index("episode_id")["success"] for d in (ra, rb))
        j = pd.concat([sa.rename("a"), sb.rename("b")], axis=1, join="inner")
        x.append(j.a.to_numpy()), y.append(j.b.to_numpy())
    x, y = np.concatenate(x), np.concatenate(y)
    print(f"{a} {x.mean():.3f} vs {b} {y.mean():.3f} on {len(x)} pairs: p {paired_p_value(x, y):.4f}")


def heldout(models: list[str]) -> None:
    for m, path in _found(models, "heldout.jsonl"):
        r = json.loads(path.read_text().splitlines()[-1])
        print(f"{m} step {r['step']}: STOP {r['stop_auc']:.3f} turn {r['turn_auc']:.3f} side {r['side_auc']:.3f} "
              f"coord {r['mean_coord_err']:.1f}")


CODES = {"000, 500": "L", "999, 500": "R", "500, 999": "S"}


def _letters(run: str) -> pd.DataFrame:
    """An evaluation's records with ``seq``: its answers as letters (L, R, S, f: a forward pixel)."""
    r = pd.read_parquet(R / run / "records.parquet")
    r["seq"] = ["".join(CODES.get(t, "f") for _, t in json.loads(a)) for a in r.answers]
    return r


def turns(runs: list[str]) -> None:
    for run in runs:
        r = _letters(run)
        rev = r.seq.apply(lambda s: len(re.findall("(?=LR|RL)", s)))
        many = rev >= 5
        osc = r.fallbacks.apply(lambda f: json.loads(f).get("oscillation", 0))
        circle = r.seq.str.contains("L{24,}|R{24,}")  # 24 turns of 15 degrees one way in a row: a full circle
        print(f"{run}: calls {r.calls.mean():.1f}, turn answers {r.seq.str.count('[LR]').mean():.1f}, forward "
              f"{r.seq.str.count('f').mean():.1f}, reversals {rev.mean():.1f} per episode; >= 5 reversals in "
              f"{many.mean():.3f} of the episodes (SR {r.success[many].mean():.3f}, the rest {r.success[~many].mean():.3f}); "
              f"oscillation fallbacks {osc.mean():.2f} per episode; a full circle without a forward pixel in "
              f"{circle.mean():.3f} (SR {r.success[circle].mean():.3f})")


def _episodes(split: str) -> dict[str, dict]:
    data = Path(os.environ.get("RUNS", "runs/fixed")) / "data/embedded_r2r/cpu" / split / f"{split}.json.gz"
    return {str(e["episode_id"]): e for e in json.loads(gzip.open(data).read())["episodes"]}


def start(split: str, runs: list[str]) -> None:
    first = {i: e["instruction"]["instruction_text"].split(".")[0] for i, e in _episodes(split).items()}
    for run in runs:
        r = _letters(run)
        r["start"] = [first[i] if first[i].startswith("Turn") else "none" for i in r.episode_id]
        before = r.seq.apply(lambda s: s[:s.find("f")] if "f" in s else s)
        r["calls_before"], r["net_left"] = before.str.len(), before.str.count("L") - before.str.count("R")
        print(run)
        print(r.groupby("start").agg(episodes=("success", "size"), SR=("success", "mean"),
                                     calls_before=("calls_before", "median"), net_left=("net_left", "median")).round(3))
        lr = r[r.start.isin(["Turn left", "Turn right"])]
        worded = np.sign(lr.net_left) == np.where(lr.start == "Turn left", 1, -1)
        print(f"  'Turn left' / 'Turn right' episodes ({len(lr)}): the net turn before the first forward pixel goes "
              f"the worded way in {worded.mean():.3f}")


def ends(split: str, runs: list[str]) -> None:
    """Failed walks by where they end (floor plane): "right direction" if the angle at the start between
    start->end and start->goal is under 30 degrees; per group the median actions, forward moves and
    the end's distance from the start over the goal's (straight lines)."""
    episodes = _episodes(split)
    for run in runs:
        r = pd.read_parquet(R / run / "records.parquet")
        ang, reach = [], []
        for e_id, traj in zip(r.episode_id, r.trajectory):
            e, t = episodes[str(e_id)], np.asarray(traj, dtype=float).reshape(-1, 3)[:, [0, 2]]
            a, b = t[-1] - t[0], np.asarray(e["goals"][0]["position"], dtype=float)[[0, 2]] - t[0]
            ang.append(np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-9), -1, 1))))
            reach.append(np.linalg.norm(a) / (np.linalg.norm(b) + 1e-9))
        ang, reach, ok = np.array(ang), np.array(reach), r.success.to_numpy() == 1
        forward = np.array([np.sum(np.asarray(a) == 1) for a in r.actions])
        print(f"{run}: end within 30 degrees of the goal's direction in {np.mean(ang < 30):.3f} of the episodes")
        right = ~ok & (ang < 30)
        for name, m in (("success", ok), ("failed, right direction", right), ("failed, other", ~ok & ~right)):
            if m.any():
                print(f"  {name:24s} {m.sum():3d}: actions {np.median(r.steps[m]):.0f}, forward {np.median(forward[m]):.0f}, "
                      f"end/goal distance {np.median(reach[m]):.2f}, called STOP {r.called_stop[m].mean():.3f}")


if __name__ == "__main__":
    what, args = sys.argv[1], sys.argv[2:]
    if what in ("paired", "pooled") and len(args) == 2:
        pooled(*args)  # paired: one evaluation a side
    elif what in ("summary", "heldout", "turns") and args:
        {"summary": summary, "heldout": heldout, "turns": turns}[what](args)
    elif what in ("start", "ends") and len(args) >= 2:
        {"start": start, "ends": ends}[what](args[0], args[1:])
    else:
        sys.exit(__doc__)
