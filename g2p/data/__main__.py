"""``python -m g2p.data [datasets=[...]] [scale=S] [sim=...] [workers=N]`` (Hydra)

Builds each dataset's data stage exactly as the sweep does (:mod:`g2p.data.stage`): the
embedded benchmark datasets (R2R-CE / RxR-CE format) generated at the scale's sizes
(``scale.data``) and their training corpora, resuming whatever is already built, then prints
the corpus statistics the paper reports. Layout: ``{runs}/data/{dataset}/{scale}/`` (scenes,
splits) and ``.../corpus/train/``. Published datasets (``r2r_ce``, ``rxr_ce``) get their
corpus built from the files on disk.
"""
from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from g2p.config import DataConfig, register_configs
from g2p.data.corpus import format_stats
from g2p.data.stage import compose_data_job, run_data

OWN = ("datasets", "workers", "progress")  # this command's own keys; every other override goes to the stage


def stage_overrides(task: list[str]) -> list[str]:
    """The command line's overrides that configure a data stage (all but this command's own)."""
    return [o for o in task if o.lstrip("+~").split("=", 1)[0] not in OWN]


register_configs()


@hydra.main(config_path="../../conf", config_name="data", version_base="1.3")
def main(raw) -> None:
    cfg: DataConfig = OmegaConf.to_object(raw)
    common = stage_overrides(list(HydraConfig.get().overrides.task))
    for name in cfg.datasets:
        job = compose_data_job(name, common)
        summary = run_data(job, workers=cfg.workers, progress=cfg.progress)
        print(f"{name} ({cfg.scale.name}) at {job.root}; corpus {summary.root}: built {summary.built_now} episodes "
              f"now ({summary.samples_per_s:.0f} samples/s)\n" + format_stats(summary.stats))


if __name__ == "__main__":
    main()
