"""What the cpu sweep is estimated to cost on this laptop (g2p/estimate.py), as the sweep prints it.

  cpu_sweep_hours      `make ablations SCALE=cpu` (every default experiment, both embedded datasets) on
                       2 task slots, from nothing: wall hours by the plan's estimate (goal <= 8)
  cpu_table2_hours     `python -m experiments experiments=[table2_paradigm] scale=cpu`, likewise (goal <= 1.5)
  cpu_table1_hours     `experiments=[table1_main] scale=cpu` (goal <= 1.5)
  cpu_sweep_r2r_hours  cpu_sweep_hours on the R2R-like dataset only (`datasets=[embedded_r2r]`): the reduction
                       the issue-14 note proposes if both datasets cannot fit 8 hours
  cpu_sweep_answer_vocab_hours  cpu_sweep_hours with `overrides=[loss.vocab=answer]` (the cross-entropy over
                       the answer tokens: a research deviation of App. B's loss, docs/cpu_instrument.md section 35)
"""
from __future__ import annotations

import tempfile
from dataclasses import replace

from experiments.__main__ import select
from g2p import sweep
from g2p.estimate import Rates, plan_seconds, stage_seconds


def hours(names: list[str], runs: str, rates: Rates, common: list[str] = (),
          datasets: tuple[str, ...] = sweep.EMBEDDED) -> float:
    p = sweep.plan(select(names), "cpu", runs, common, datasets)
    estimates = {k: stage_seconds(s.kind, s.cfg, rates) for k, s in p.stages.items()}
    return plan_seconds(p.stages, estimates, parallel=2) / 3600


def run() -> dict[str, tuple[float, str]]:
    rates = Rates()  # the rates measured on the reference laptop (not this runs folder's)
    rates = replace(rates, stage_start_s=rates.warm_stage_start_s)  # the default local sweep: warm workers
    with tempfile.TemporaryDirectory() as runs:
        return {"cpu_sweep_hours": (hours(["all"], runs, rates), "h"),
                "cpu_sweep_r2r_hours": (hours(["all"], runs, rates, datasets=("embedded_r2r",)), "h"),
                "cpu_table2_hours": (hours(["table2_paradigm"], runs, rates), "h"),
                "cpu_table1_hours": (hours(["table1_main"], runs, rates), "h"),
                "cpu_sweep_answer_vocab_hours": (hours(["all"], runs, rates, ["loss.vocab=answer"]), "h")}
