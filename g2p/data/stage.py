"""The data stage of one dataset at one scale: generate it (embedded datasets) and build its
train corpus, with the simulator settings of the ``sim`` group. The sweep runs it as a stage
(:mod:`g2p.sweep`) and ``python -m g2p.data`` by hand; both compose the same :class:`DataJob`
from the same config groups (:func:`compose_data_job`)."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from g2p.config import DataConfig, EvalConfig, TrainConfig, compose_config, route
from g2p.data.corpus import CorpusConfig, CorpusSummary, build_corpus
from g2p.data.episodes import find_split
from g2p.data.generate import Sizes, build_dataset, spec_for
from g2p.provenance import write as write_provenance
from g2p.sim.protocol import SimConfig
from g2p.store import config_hash


@dataclass(frozen=True)
class DataJob:
    dataset: str
    embedded: bool
    scale: str
    sizes: Sizes  # embedded datasets: scenes and episodes per split (scale.data)
    root: str
    scenes: str
    role: str | None
    backend: str  # the simulator (sim.name)
    sim: SimConfig  # its settings (sim.*, with the dataset's sliding rule)
    corpus: str
    heldout: str  # the val_seen corpus of the held-out curve (g2p/heldout.py)

    @property
    def key(self) -> str:
        """The stage's identity: where an embedded dataset is written does not change it."""
        body = asdict(self)
        return config_hash({**body, "root": None, "scenes": None, "corpus": None, "heldout": None} if self.embedded else body)


def compose_data_job(dataset: str, overrides: list[str]) -> DataJob:
    """The data stage of ``dataset`` under ``overrides`` (``scale=...``, ``sim.*``, ``dataset.root=...``):
    the dataset, scale and sim groups as evaluation composes them, the corpus where training reads it."""
    mine = [o for o in overrides if route([o], DataConfig)] + [f"dataset={dataset}"]  # not policy=..., train.*
    cfg = compose_config("evaluate", route(mine, EvalConfig))
    train = compose_config("train", route(mine, TrainConfig))
    d = cfg.dataset
    return DataJob(d.name, d.embedded, cfg.scale.name, cfg.scale.data, d.root, d.scenes, d.role, cfg.sim.name,
                   cfg.sim.sim_config(d), train.corpus, train.heldout_corpus)


def run_data(job: DataJob, workers: int = 1, progress: bool = False) -> CorpusSummary:
    """Generate (embedded) or check (published) the dataset, then build or resume its corpus."""
    if job.embedded:
        build_dataset(spec_for(job.dataset, job.sizes, sim=job.sim), job.root, progress=progress, workers=workers)
    elif not Path(job.root).exists():
        raise FileNotFoundError(f"dataset {job.dataset}: {job.root} does not exist; put the published episode files "
                                f"there or set dataset.root=... (see conf/dataset/{job.dataset}.yaml)")
    config = CorpusConfig(backend=job.backend, sim=job.sim, workers=workers)
    summary = build_corpus(find_split(Path(job.root), "train", job.role), job.scenes, job.corpus, config,
                           progress=progress)
    # the held-out curve's corpus (g2p/heldout.py): oracle rollouts of val_seen, next to train's
    build_corpus(find_split(Path(job.root), "val_seen", job.role), job.scenes, job.heldout, config,
                 progress=progress)
    write_provenance(Path(job.corpus).parent.parent, "data", job,
                     corpus=json.loads((Path(job.corpus) / "corpus.json").read_text()))
    return summary
