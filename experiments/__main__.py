"""``python -m experiments``: run the paper's experiments as one sweep, then write the report.

    python -m experiments                                  # all of them, scale=smoke, local jobs
    python -m experiments experiments=[table2_paradigm] scale=cpu
    python -m experiments scale=paper hydra/launcher=submitit_slurm hydra.launcher.partition=gpu \\
        hydra.launcher.gpus_per_node=1 hydra.launcher.array_parallelism=64

Stages shared by several experiments run once; complete ones are skipped, so a rerun (or a
rerun after a kill) launches only what is missing. The last line is ``ablations_wall_s: N``.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from experiments import CATALOGUE
from g2p import sweep
from g2p.config import SweepConfig, register_configs
from g2p.estimate import Rates, format_duration, plan_seconds, stage_seconds
from g2p.experiment import write_manifests
from g2p.warm import WarmPool

register_configs()


def select(names: list[str]) -> list:
    known = {e.name: e for e in CATALOGUE}
    if names == ["all"]:
        return [e for e in CATALOGUE if e.default]
    if unknown := [n for n in names if n not in known]:
        raise SystemExit(f"unknown experiment(s) {unknown}; choose from {sorted(known)} or all")
    return [known[n] for n in names]


def _shown(by_kind: dict) -> dict:
    """A figure per stage kind as printed: data, train and eval always, a DAgger row's onpolicy stages where
    the plan has them."""
    return {k: v for k, v in by_kind.items() if v or k != "onpolicy"}


def print_plan(p: sweep.Plan, rates: Rates, parallel: int) -> dict[str, float]:
    """Print each stage still to run with its estimated time (:mod:`g2p.estimate`) and the
    sweep's estimated wall time; return the estimates (stage key -> seconds)."""
    todo = {k: s for k, s in p.stages.items() if not sweep.complete(s)}
    estimates = {k: stage_seconds(s.kind, s.cfg, rates) for k, s in todo.items()}
    for k, s in todo.items():
        print(f"  {s.label:<96} ~{format_duration(estimates[k])}")
    known = {k: v for k, v in estimates.items() if not math.isnan(v)}  # published datasets' sizes are unknown here
    by_kind = _shown({kind: sum(v for k, v in known.items() if todo[k].kind == kind) for kind in sweep.KINDS})
    work = ", ".join(f"{kind} {format_duration(v)}" for kind, v in by_kind.items())
    unknown = len(estimates) - len(known)
    print(f"estimated: {format_duration(plan_seconds(todo, estimates, parallel))} for {len(todo)} stages to run on "
          f"{parallel} task slot(s) (work: {work}"
          f"{f'; {unknown} of unknown size' if unknown else ''}; rates from g2p/estimate.py and finished runs)")
    return estimates


@hydra.main(config_path="../conf", config_name="sweep", version_base="1.3")
def main(raw) -> int:
    t0 = time.perf_counter()
    cfg: SweepConfig = OmegaConf.to_object(raw)
    cfg.runs = str(Path(cfg.runs).resolve())  # stage configs name absolute folders: any later cwd reads them
    chosen = select(cfg.experiments)
    p = sweep.plan(chosen, cfg.scale.name, cfg.runs, cfg.overrides, tuple(cfg.datasets), tuple(cfg.seeds))
    write_manifests(p.manifests, cfg.runs)
    launcher = OmegaConf.to_container(HydraConfig.get().launcher, resolve=True)
    executor, parallel = sweep.make_executor(launcher, Path(cfg.runs) / "submitit")
    parallel = cfg.parallel or parallel
    threads = cfg.threads or launcher.get("cpus_per_task") or max((os.cpu_count() or 1) // parallel, 1)
    kinds = _shown({k: sum(s.kind == k for s in p.stages.values()) for k in sweep.KINDS})
    warm = cfg.warm and not cfg.inline and launcher["_target_"].endswith("LocalLauncher")
    print(f"scale={cfg.scale.name}: {len(chosen)} experiments -> {len(p.stages)} stages "
          f"({', '.join(f'{n} {k}' for k, n in kinds.items())}); "
          f"{'inline' if cfg.inline else launcher['_target_'].rsplit('.', 1)[-1]}{' (warm workers)' if warm else ''}, "
          f"{parallel} at a time")
    rates = Rates.measured(cfg.runs)
    if warm:
        rates = replace(rates, stage_start_s=rates.warm_stage_start_s)
    estimates = print_plan(p, rates, parallel)
    if cfg.inline:
        executor = None
    elif warm:  # one long-lived worker per task slot instead of a new process per task (g2p/warm.py)
        executor = WarmPool(parallel, Path(cfg.runs) / "submitit", preload=sweep.STAGE_MODULES)
    try:
        out = sweep.run(p, executor, parallel, threads, cfg.progress, estimates=estimates)
    finally:
        if isinstance(executor, WarmPool):
            executor.shutdown()
    print(f"stages: {len(out.skipped)} already complete, {len(out.ran)} ran ({out.jobs} tasks), "
          f"{len(out.failed)} failed, {len(out.blocked)} not run (needed a failed stage)")
    for key, reason in out.failed.items():
        print(f"  FAILED  {p.stages[key].label}: {reason}")
    for key, need in out.blocked.items():
        print(f"  NOT RUN {p.stages[key].label}: needs {p.stages[need].label}")
    if cfg.report:  # the report is its own program (analysis reads what is on disk, never the sweep)
        subprocess.run([sys.executable, "-m", "analysis", "--runs", cfg.runs], check=False)
    print(f"ablations_wall_s: {time.perf_counter() - t0:.1f}")
    if out.failed or out.blocked:
        raise SystemExit(1)
    return 0


if __name__ == "__main__":
    main()
