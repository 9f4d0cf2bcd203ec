"""The paper's tables and figures, one ``{name}.yaml`` each (:mod:`g2p.experiment` says what a
file holds): the rows it runs, the overrides every evaluation takes, the renderer that turns
its runs into the artefact and, for a table, its columns. :mod:`g2p.sweep` turns them into
stages; ``python -m experiments`` runs them."""
from __future__ import annotations

from pathlib import Path

from g2p.experiment import load_catalogue

HERE = Path(__file__).resolve().parent
ORDER = (  # the paper's order; a new file goes after these
    "table1_main", "table1_zero_shot", "table2_paradigm", "table3a_history", "table3b_components", "horizon",
    "training_efficiency", "gt_pixel_heatmaps", "qualitative", "vikeymem_visualisation")
CATALOGUE = load_catalogue(HERE, ORDER)
