#!/bin/bash
# docs/cpu_instrument.md section 27: section 23's chain (C0 -> C3) on the fixed data (FORMAT_VERSION 3). F0 is C0's
# recipe (chain_round.sh's loss), 3,000 steps on the GT corpus; then three DAgger rounds of 3,000 steps (chain_round.sh with ONLY_TRAIN=1),
# each rollout at beta 0.5 with the region rule, pooled turns at 0.4 and STOP 0.05. Evaluations run separately:
# fixed_evals.sh (F's rule, sections 27 and 29), or chain_round.sh without ONLY_TRAIN (the rule chosen on val_seen).
# Needs the data: python -m g2p.data scale=cpu datasets=[embedded_r2r] workers=2 runs=runs/fixed
# Each step is skipped when its output exists, so a rerun resumes. 1 h 55 min on 2 cores (section 27).
# SEED (default 0) is train.seed for every model of the chain (its initialisation and data order) and NAME (default F)
# the models' prefix: SEED=1 NAME=S is section 29's second chain (S0 -> S3). BASE (default the fixed data's GT train
# corpus) is the corpus F0 trains on and every round's on-policy rows are added to, labelled by its label config:
# REF (section 31; unset: every rollout at 0.05) names a reference chain: each rollout then stops at the threshold
# carried from REF's model of the same round at 0.05, by the share of val_seen's non-STOP GT states stopped at
# (stop_calibration.py, 512 held-out samples): a model trained on other STOP labels scores STOP on another scale (K0
# passes 0.05 on 0.727 of those states, T0 on 0.279). Each model's threshold is written to $R/NAMEi.stop before its
# rollout, the last model's for its evaluations (fixed_evals.sh's STOP):
#   SEED=2 NAME=K REF=T BASE=runs/research/relabel-2m/train scripts/research/fixed_chain.sh   # on STOP labels within 2 m
# ROUND_STEPS (default 3000) is each DAgger round's training steps (the first model always trains 3,000):
#   SEED=2 NAME=Q ROUND_STEPS=1000 scripts/research/fixed_chain.sh   # section 34: T's chain, rounds of 1,000 (58 min)
set -e
cd "$(dirname "$0")/../.."
SEED=${SEED:-0} N=${NAME:-F} K=${ROUND_STEPS:-3000}
export OMP_NUM_THREADS=1 RUNS=${RUNS:-runs/fixed} ONLY_TRAIN=1
[ "$SEED" = 0 ] || export TRAIN_EXTRA="${TRAIN_EXTRA:-} train.seed=$SEED"
R=${R:-runs/research} BASE=${BASE:-$RUNS/data/embedded_r2r/cpu/corpus/train}
mkdir -p $R
export R
stop() {  # the rollout threshold of model $1 of round $2: 0.05, or carried from $REF$2's 0.05
  [ -z "${REF:-}" ] && { echo 0.05; return; }
  [ -s $R/$1.stop ] || PYTHONPATH=. .venv/bin/python scripts/research/stop_calibration.py 512 $R/$REF$2 $R/$1 \
      --threshold-only 2>/dev/null | tail -1 > $R/$1.stop
  cat $R/$1.stop
}
scripts/research/chain_round.sh - $BASE ${N}0 - 3000 -
scripts/research/chain_round.sh ${N}0 $BASE ${N}1 r1 $K $(stop ${N}0 0)
scripts/research/chain_round.sh ${N}1 $R/corpus-${N}1 ${N}2 r2 $K $(stop ${N}1 1)
scripts/research/chain_round.sh ${N}2 $R/corpus-${N}2 ${N}3 r3 $K $(stop ${N}2 2)
stop ${N}3 3 > /dev/null
echo "$(date +%T) done"
