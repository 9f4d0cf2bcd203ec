#!/bin/bash
# docs/cpu_instrument.md section 31: fixed_chain.sh's chain (NAME0 -> NAME3, train.seed SEED, from BASE) whose every
# rollout stops at the threshold carried from a reference chain's model of the same round (REF, default T: its
# rounds' 0.05) by the share of val_seen's non-STOP GT states stopped at (stop_calibration.py, 512 held-out samples):
# a model trained on other STOP labels scores STOP on another scale, and a threshold fixed for the reference chain
# would stop it at once (K0 at 0.05 on 0.727 of those states, T0 on 0.279). A model's carried threshold is written
# to $R/NAMEi.stop before its rollout; a rerun resumes.
#   SEED=2 NAME=K BASE=runs/research/relabel-2m/train scripts/research/carried_chain.sh
set -e
cd "$(dirname "$0")/../.."
SEED=${SEED:-0} N=${NAME:?NAME} REF=${REF:-T}
export OMP_NUM_THREADS=1 RUNS=${RUNS:-runs/fixed} ONLY_TRAIN=1
[ "$SEED" = 0 ] || export TRAIN_EXTRA="${TRAIN_EXTRA:-} train.seed=$SEED"
R=${R:-runs/research} BASE=${BASE:?BASE}
export R
carried() {  # the threshold for model $1 of round $2, carried from $REF$2 at 0.05
  [ -s $R/$1.stop ] || PYTHONPATH=. .venv/bin/python scripts/research/stop_calibration.py 512 $R/$REF$2 $R/$1 \
      --threshold-only 2>/dev/null | tail -1 > $R/$1.stop
  cat $R/$1.stop
}
scripts/research/chain_round.sh - $BASE ${N}0 - 3000 -
scripts/research/chain_round.sh ${N}0 $BASE ${N}1 r1 3000 $(carried ${N}0 0)
scripts/research/chain_round.sh ${N}1 $R/corpus-${N}1 ${N}2 r2 3000 $(carried ${N}1 1)
scripts/research/chain_round.sh ${N}2 $R/corpus-${N}2 ${N}3 r3 3000 $(carried ${N}2 2)
carried ${N}3 3 > /dev/null
echo "$(date +%T) done"
