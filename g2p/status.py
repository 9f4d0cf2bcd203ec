"""The state of every experiment, rebuilt from disk alone (``g2p status``), and what
``g2p resume`` relaunches.

Each manifest the sweep wrote (``{runs}/experiments/{name}-{scale}.json``) carries the
experiment as it ran and the sweep's settings (scale, overrides, datasets); re-planning from
them gives the exact stages
(:func:`g2p.sweep.plan`), and each stage is then

* ``complete``   -- its results and provenance are on disk for this very configuration;
* ``running``    -- a live task holds its lock;
* ``failed``     -- a task's last attempt left ``jobs/{kind}-{task}.failed.json`` (the reason);
* ``incomplete`` -- started, not finished (episodes recorded, checkpoints), nothing running;
* ``missing``    -- nothing there.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from g2p import sweep
from g2p.experiment import read_manifest


@dataclass(frozen=True)
class StageState:
    experiment: str
    scale: str
    label: str
    state: str
    detail: str = ""


def stage_state(stage: sweep.Stage) -> tuple[str, str]:
    out = Path(stage.out)
    if sweep.complete(stage):
        return "complete", ""
    if sweep.running(stage):
        return "running", ""
    failures = sorted((out / "jobs").glob("*.failed.json")) if (out / "jobs").exists() else []
    if failures:
        f = json.loads(failures[-1].read_text())
        return "failed", f"{f['reason'][:200]} (job {f.get('job_id')})"
    if stage.kind == "eval" and (out / "records").exists():
        return "incomplete", f"{len(list((out / 'records').glob('*.parquet')))} episodes recorded"
    checkpoints = sorted(out.glob("checkpoint-*"), key=lambda p: int(p.name.split("-")[1])) if stage.kind == "train" else []
    if checkpoints:
        return "incomplete", f"newest checkpoint {checkpoints[-1].name}"
    return ("incomplete", "started") if out.exists() else ("missing", "")


def manifests(runs: str | Path) -> list[dict]:
    return [read_manifest(p) for p in sorted(Path(runs).glob("experiments/*.json"))]


def status(runs: str | Path) -> list[StageState]:
    """Every stage of every stored experiment with its state (shared stages once per
    experiment), replanned from the experiment as its manifest stored it."""
    states = []
    for m in manifests(runs):
        p = sweep.plan([m["exp"]], m["scale"], str(Path(runs).resolve()), m["overrides"],
                       tuple(m["datasets"]), tuple(m["seeds"]))
        states += [StageState(m["experiment"], m["scale"], s.label, *stage_state(s)) for s in p.stages.values()]
    return states


def to_resume(runs: str | Path) -> list[list[str]]:
    """The ``python -m experiments`` argument lists that relaunch what is missing or failed:
    one per distinct sweep setting, naming only the experiments that need it."""
    todo: dict[tuple, list[str]] = {}
    by_name = {(m["experiment"], m["scale"]): m for m in manifests(runs)}
    for s in status(runs):
        if s.state in ("failed", "incomplete", "missing"):
            m = by_name[(s.experiment, s.scale)]
            key = (m["scale"], tuple(m["overrides"]), tuple(m["datasets"]),
                   tuple(m["seeds"]))
            if s.experiment not in todo.setdefault(key, []):
                todo[key].append(s.experiment)
    args = []
    for (scale, overrides, datasets, seeds), names in todo.items():
        args.append([f"experiments=[{','.join(names)}]", f"scale={scale}", f"runs={runs}",
                     f"datasets=[{','.join(datasets)}]", f"seeds=[{','.join(map(str, seeds))}]"]
                    + (["overrides=[" + ",".join(f'"{o}"' for o in overrides) + "]"] if overrides else []))
    return args
