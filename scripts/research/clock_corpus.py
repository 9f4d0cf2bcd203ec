"""A copy of the cpu corpus whose instructions also state how many steps the agent has taken
(section 18): ``"<instruction> Steps taken: <t>."`` with ``t`` the sample's GT step index, the
clock an agent has and the paper's prompt does not give. The same rows, labels and frames (the
episode files are linked, not copied). A research deviation of the prompt, offline only: an
evaluation's instructions carry no step count, so a model trained on it is scored with
``region_aucs.py`` / ``progress_probe.py`` on the copy's val_seen, never in the agent.

Does a tiny VLM told the step count reach the STOP ranking of a blind clock
(``text_clock_probe.py``: STOP AUC 0.84)? If not, it is the language model that cannot use a
progress signal, whichever input carries it.

    PYTHONPATH=. python scripts/research/clock_corpus.py OUT
    python -m g2p.train ... corpus=OUT/train heldout_corpus=OUT/val_seen out=runs/research/C1
"""
import shutil
import sys
from pathlib import Path

import pandas as pd

ROOT = Path("runs/data/embedded_r2r/cpu/corpus")
out = Path(sys.argv[1])
for split in ("train", "val_seen"):
    src, dst = ROOT / split, out / split
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("corpus.json", "stats.json"):
        shutil.copy(src / name, dst / name)
    if not (dst / "episodes").exists():
        (dst / "episodes").symlink_to((src / "episodes").resolve())
    index = pd.read_parquet(src / "index.parquet")
    index["instruction"] = [f"{text.strip()} Steps taken: {int(t)}." for text, t in zip(index.instruction, index.step)]
    index.to_parquet(dst / "index.parquet")
    print(f"{split}: {len(index)} rows, e.g. {index.instruction.iloc[len(index) // 2][-60:]!r}", flush=True)
