"""Held-out decisions of models deciding together (docs/cpu_instrument.md section 37): on one sample of
val_seen's GT states (the first run's curve corpus, ``N`` rows drawn with seed 0, so every model sees the
same states), each model's and the members' mean directive probabilities (as ``policy=vlm_ensemble``
scores them) ranked by STOP / turn / side AUC with episode-bootstrap intervals, and the forward pixel's
error (the mean-digits pixel inside the image, against the label, over the forward-labelled states).

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/ensemble_heldout.py N RUN RUN [RUN ...]
"""
import argparse
from pathlib import Path

import numpy as np
import torch

from g2p.canvas import Region
from g2p.heldout import HeldOut, directive_aucs
from g2p.model.tokenizer import load_tokenizer
from g2p.model.vlm import Goal2PixelVLM
from g2p.policies import VLMEnsemble, VLMPolicy

PIXEL = dict(decode="region", stop_threshold=1.0, turn_threshold=1.0, digits="mean")  # never a directive


def show(name: str, p: np.ndarray, held: HeldOut, err: float) -> None:
    a = directive_aucs(p, held.table["region"].to_numpy(), held.table["episode_id"].to_numpy())
    print(f"{name}: " + " ".join(f"{k} {a[f'{k}_auc']:.3f} [{a[f'{k}_auc_ci'][0]:.3f}, {a[f'{k}_auc_ci'][1]:.3f}]"
                                 for k in ("stop", "turn", "side")) + f"; pixel err {err:.1f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", type=int)
    ap.add_argument("runs", type=Path, nargs="+")
    args = ap.parse_args()
    torch.set_num_threads(1)
    tok = load_tokenizer()
    held, _, _ = HeldOut.of_run(args.runs[0], tok, samples=args.n, seed=0)
    cfg, strategy = held.dataset.cfg, held.dataset.strategy
    members = [VLMPolicy(Goal2PixelVLM.from_pretrained(r / "model").eval(), tok, cfg, strategy, **PIXEL)
               for r in args.runs]
    both = VLMEnsemble(members[0].model, tok, cfg, strategy, **PIXEL, members=tuple(members))
    forward = (held.table["region"] == Region.RGB).to_numpy()
    with torch.no_grad():
        for name, policy in [*zip((r.name for r in args.runs), members), ("+".join(r.name for r in args.runs), both)]:
            show(name, held.directive_probabilities(policy), held, held.pixel_error(policy, forward))
    print(f"{len(held.table)} samples, {int((held.table['region'] == Region.STOP).sum())} STOP, "
          f"{int(held.table['region'].isin([Region.LEFT, Region.RIGHT]).sum())} turns")


if __name__ == "__main__":
    main()
