"""A larger tuning split without touching the benchmark (docs/cpu_instrument.md section 23): the cpu
embedded R2R-like dataset generated again at another root with ``val_seen_episodes`` raised; each (split,
scene) draws from its own seeded rng, so its train and val_unseen episodes are the cpu dataset's (checked
here, episode by episode: ids, paths, goals and instruction texts), and its val_seen has more new
episodes in the same train scenes. Evaluate on it with ``dataset.root=DIR split=val_seen``.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/val_seen_large.py DIR [EPISODES]
"""
import sys

import numpy as np

from g2p.data.episodes import load_split, split_path
from g2p.data.generate import build_dataset, spec_for
from g2p.data.stage import compose_data_job


def main() -> None:
    out, n = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 400
    job = compose_data_job("embedded_r2r", ["scale=cpu"])
    big = compose_data_job("embedded_r2r", ["scale=cpu", f"scale.data.val_seen_episodes={n}"])
    build_dataset(spec_for(big.dataset, big.sizes, sim=big.sim), out, workers=2)
    for split in ("train", "val_unseen"):
        a, b = (load_split(split_path(root, split)).episodes for root in (job.root, out))
        same = len(a) == len(b) and all(
            x.episode_id == y.episode_id and x.scene_id == y.scene_id and x.instruction.text == y.instruction.text and
            np.allclose(x.goal, y.goal) and np.allclose(x.reference_path, y.reference_path) for x, y in zip(a, b))
        print(f"{split}: {len(b)} episodes, the same as {job.root}'s: {same}")
        assert same, f"{split} differs: the larger val_seen would change the benchmark"
    seen = load_split(split_path(out, "val_seen")).episodes
    print(f"val_seen: {len(seen)} episodes in {len({e.scene_id for e in seen})} train scenes; the cpu split's 60: "
          f"{len({e.episode_id for e in seen} & {e.episode_id for e in load_split(split_path(job.root, 'val_seen')).episodes})} of them")


if __name__ == "__main__":  # the generator's worker processes import this file
    main()
