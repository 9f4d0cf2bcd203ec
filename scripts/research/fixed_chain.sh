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
# SEED=2 NAME=K BASE=runs/research/relabel-2m/train is section 31's chain on STOP labels within 2 m.
set -e
cd "$(dirname "$0")/../.."
SEED=${SEED:-0} N=${NAME:-F}
export OMP_NUM_THREADS=1 RUNS=${RUNS:-runs/fixed} ONLY_TRAIN=1
[ "$SEED" = 0 ] || export TRAIN_EXTRA="${TRAIN_EXTRA:-} train.seed=$SEED"
R=${R:-runs/research} BASE=${BASE:-$RUNS/data/embedded_r2r/cpu/corpus/train}
mkdir -p $R
export R
scripts/research/chain_round.sh - $BASE ${N}0 - 3000 -
scripts/research/chain_round.sh ${N}0 $BASE ${N}1 r1 3000 0.05
scripts/research/chain_round.sh ${N}1 $R/corpus-${N}1 ${N}2 r2 3000 0.05
scripts/research/chain_round.sh ${N}2 $R/corpus-${N}2 ${N}3 r3 3000 0.05
echo "$(date +%T) done"
