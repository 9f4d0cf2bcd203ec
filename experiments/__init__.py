"""The paper's tables and figures, one entry each: what it shows and which pipeline stages
it needs (scenes -> corpus -> train -> evaluate, Sec. 4 and the appendices).

The grids of overrides live with each experiment once the stages exist; until then
``python -m experiments`` reports, per artefact, which stage is still missing and runs
nothing it cannot run.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Experiment:
    name: str
    artefact: str
    stages: tuple[str, ...]  # g2p modules (entry points) the experiment runs


_TRAIN_EVAL = ("g2p.data.corpus", "g2p.train", "g2p.evaluate")

CATALOGUE = (
    Experiment("table1_main", "Table 1: comparison with published methods, R2R-CE / RxR-CE val-unseen", _TRAIN_EVAL),
    Experiment("table2_paradigm", "Table 2: output paradigms (one/four actions, action-pixel par/seq, pixel)", _TRAIN_EVAL),
    Experiment("table3a_history", "Table 3a: history image representation", _TRAIN_EVAL),
    Experiment("table3b_components", "Table 3b: losses and semantic embeddings", _TRAIN_EVAL),
    Experiment("horizon", "Appendix: max low-level execution steps t per VLM call", _TRAIN_EVAL),
    Experiment("training_efficiency", "Appendix figure: SR vs training device-hours", _TRAIN_EVAL),
    Experiment("gt_pixel_heatmaps", "Appendix figure: GT-pixel distribution (raw, p99.5, p98)", ("g2p.data.corpus",)),
    Experiment("qualitative", "Appendix figures: qualitative R2R / RxR episodes", _TRAIN_EVAL),
    Experiment("vikeymem_visualisation", "Appendix figure: ViKeyMem keyframes with BEV map", ("g2p.data.corpus",)),
)
