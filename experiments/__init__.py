"""The paper's tables and figures, one ``{name}.yaml`` each: the grid of overrides it runs
(rows of overrides of the full model, overrides every evaluation takes) and the analysis
renderer that turns the runs into the artefact. :mod:`g2p.sweep` turns them into stages."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import yaml

from g2p.sweep import Experiment

HERE = Path(__file__).resolve().parent
ORDER = (  # the paper's order; a new file goes after these
    "table1_main", "table2_paradigm", "table3a_history", "table3b_components", "horizon",
         "training_efficiency", "gt_pixel_heatmaps", "qualitative", "vikeymem_visualisation")


def load(path: Path) -> Experiment:
    body = yaml.safe_load(path.read_text()) or {}
    known = {f.name for f in fields(Experiment)} - {"name"}
    if unknown := sorted(set(body) - known):
        raise ValueError(f"{path}: unknown key(s) {unknown}; an experiment has {sorted(known)}")
    rows = body.get("rows") or {}
    if not all(isinstance(v, list) for v in rows.values()):
        raise ValueError(f"{path}: every row must be a list of overrides, e.g. `pixel: [paradigm=pixel]`")
    return Experiment(name=path.stem, **{**body, "rows": rows})


CATALOGUE = tuple(load(p) for p in sorted(HERE.glob("*.yaml"), key=lambda p: (ORDER.index(p.stem) if p.stem in ORDER
                                                                                 else len(ORDER), p.stem)))
