"""Where a model's P(STOP) sits: the region rule's STOP threshold carried from one model to
another by the share of states it stops at (docs/cpu_instrument.md section 28).

The region rule (``policy.params.decode=region``) answers STOP where P(STOP), the whole answer
"500, 999" (scored as the agent scores it: ``VLMPolicy.directive_logprobs``), exceeds
``stop_threshold``. A round trained on rows with fewer STOP labels scores
STOP lower everywhere, and a threshold fixed for the chain (0.05) may never be crossed. For a
held-out sample of val_seen's GT states (the training run's curve sample, ``N`` rows), this
prints per model P(STOP)'s AUC (STOP samples against the rest), the share of STOP and of other
samples over a grid of thresholds, and the threshold at which the model stops at the same share
of the non-STOP samples as the first model does at ``REF`` (0.05 by default): a rule set on
val_seen's states only, before any episode at it.

    OMP_NUM_THREADS=1 PYTHONPATH=. python scripts/research/stop_calibration.py N REFERENCE_RUN RUN [RUN ...] [--ref 0.05]

``--threshold-only`` prints the last run's carried threshold alone (what ``fixed_chain.sh`` reads with ``REF``).
"""
import argparse
from pathlib import Path

import numpy as np
import torch

from g2p.calibrate import stop_probabilities, threshold_at_share
from g2p.heldout import roc_auc

GRID = (0.1, 0.08, 0.05, 0.03, 0.02, 0.01, 0.005)


def p_stop(run: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
    """P(STOP) at the ``n`` held-out samples of ``run``'s curve, as the region rule scores it in
    the agent, and which samples are STOP-labelled (:func:`g2p.calibrate.stop_probabilities`, cached)."""
    scored = stop_probabilities(run / "model", n)
    return np.array(scored["p_stop"]), np.array(scored["is_stop"], dtype=bool)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", type=int)
    ap.add_argument("runs", type=Path, nargs="+", help="training folders; the first is the reference")
    ap.add_argument("--ref", type=float, default=0.05, help="the reference model's threshold")
    ap.add_argument("--threshold-only", action="store_true", help="print the last run's carried threshold alone")
    args = ap.parse_args()
    torch.set_num_threads(1)
    share = None
    for run in args.runs:
        p, stop = p_stop(run, args.n)
        if share is None:
            share = float(np.mean(p[~stop] > args.ref))
            if not args.threshold_only:
                print(f"reference {run.name} at {args.ref}: STOP at {share:.4f} of the non-STOP samples")
        t = threshold_at_share(p, stop, share)
        if args.threshold_only:
            continue
        print(f"{run.name}: n {len(p)} ({stop.sum()} STOP) AUC {roc_auc(p, stop):.3f}; median P(STOP) at STOP "
              f"{np.median(p[stop]):.4f}, elsewhere {np.median(p[~stop]):.4f}\n  over t, STOP / other samples: "
              + "  ".join(f"{g}: {np.mean(p[stop] > g):.2f}/{np.mean(p[~stop] > g):.3f}" for g in GRID)
              + f"\n  the threshold at the reference's share: {t:.4f} (STOP samples over it {np.mean(p[stop] > t):.2f})",
              flush=True)
    if args.threshold_only:
        print(f"{t:.4f}")


if __name__ == "__main__":
    main()
