"""The paper's tables and figures, one entry each: what it shows and which pipeline stages
it needs (scenes -> corpus -> train -> evaluate, Sec. 4 and the appendices).

An experiment with a ``run`` builds its stored results under ``runs/`` (``analysis``
turns them into the figure); the others are reported with the stage they still lack, and
nothing is run that cannot be.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

DATASETS = ("embedded_r2r", "embedded_rxr")  # each artefact is made on R2R-like and RxR-like data


def build_corpora(scale: str, runs: Path, workers: int) -> None:
    """The data stage: embedded datasets and their train corpora (``runs/data/{dataset}/{scale}``)."""
    from g2p.data.__main__ import main as data_main

    data_main(["--scale", scale, "--out", str(runs / "data"), "--workers", str(workers), "--datasets", *DATASETS])


@dataclass(frozen=True)
class Experiment:
    name: str
    artefact: str
    stages: tuple[str, ...]  # g2p modules (entry points) the experiment runs
    run: Callable[[str, Path, int], None] | None = None  # (scale, runs dir, workers)


_TRAIN_EVAL = ("g2p.data.corpus", "g2p.train", "g2p.evaluate")

CATALOGUE = (
    Experiment("table1_main", "Table 1: comparison with published methods, R2R-CE / RxR-CE val-unseen", _TRAIN_EVAL),
    Experiment("table2_paradigm", "Table 2: output paradigms (one/four actions, action-pixel par/seq, pixel)", _TRAIN_EVAL),
    Experiment("table3a_history", "Table 3a: history image representation", _TRAIN_EVAL),
    Experiment("table3b_components", "Table 3b: losses and semantic embeddings", _TRAIN_EVAL),
    Experiment("horizon", "Appendix: max low-level execution steps t per VLM call", _TRAIN_EVAL),
    Experiment("training_efficiency", "Appendix figure: SR vs training device-hours", _TRAIN_EVAL),
    Experiment("gt_pixel_heatmaps", "Appendix figure: GT-pixel distribution (raw, p99.5, p98)", ("g2p.data.corpus",),
               run=build_corpora),
    Experiment("qualitative", "Appendix figures: qualitative R2R / RxR episodes", _TRAIN_EVAL),
    Experiment("vikeymem_visualisation", "Appendix figure: ViKeyMem keyframes with BEV map", ("g2p.data.corpus",)),
)
