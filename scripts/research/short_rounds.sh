#!/bin/bash
# docs/cpu_instrument.md section 34: a fixed chain (fixed_chain.sh) with shorter DAgger rounds. NAME1..NAME3 (NAME
# default Q) train STEPS (default 1000) steps each instead of 3,000, each rollout at STOP 0.05 and beta 0.5, train.seed
# SEED (default 2, T's). FROM (default T) names a chain whose first model and first corpus this one shares: FROM0 and
# corpus-FROM1 (linked rather than rolled out again: the same model, rule and seed); run it beside FROM's chain, it
# waits until that chain has labelled corpus-FROM1. FROM=- trains the chain's own first model, NAME0: 3,000 steps on
# the fixed data's GT corpus, as fixed_chain.sh does. Evaluations: NAME=Q scripts/research/fixed_evals.sh
#   scripts/research/short_rounds.sh >> runs/research/Q-chain.log                    # Q beside T's chain, sharing T0
#   FROM=- SEED=2 NAME=Q scripts/research/short_rounds.sh >> runs/research/Q-chain.log  # Q alone: Q0 is T0 trained again
#   FROM=- SEED=1 NAME=U scripts/research/short_rounds.sh >> runs/research/U-chain.log  # U: S's seed (section 29)
# Needs the data (fixed_chain.sh's); 58 min on 2 cores for Q alone (section 34).
set -e
cd "$(dirname "$0")/../.."
F=${FROM:-T} N=${NAME:-Q} STEPS=${STEPS:-1000} SEED=${SEED:-2}
export OMP_NUM_THREADS=1 RUNS=${RUNS:-runs/fixed} ONLY_TRAIN=1 R=${R:-runs/research}
[ "$SEED" = 0 ] || export TRAIN_EXTRA="${TRAIN_EXTRA:-} train.seed=$SEED"
BASE=$RUNS/data/embedded_r2r/cpu/corpus/train
if [ "$F" = - ]; then
  scripts/research/chain_round.sh - $BASE ${N}0 - 3000 -
  scripts/research/chain_round.sh ${N}0 $BASE ${N}1 r1 $STEPS 0.05
else
  until [ -f $R/${F}1.log ]; do sleep 30; done  # FROM's chain starts training FROM1 once corpus-FROM1 is labelled
  ln -sfn corpus-${F}1 $R/corpus-${N}1
  scripts/research/chain_round.sh ${F}0 - ${N}1 r1 $STEPS 0.05
fi
scripts/research/chain_round.sh ${N}1 $R/corpus-${N}1 ${N}2 r2 $STEPS 0.05
scripts/research/chain_round.sh ${N}2 $R/corpus-${N}2 ${N}3 r3 $STEPS 0.05
echo "$(date +%T) done"
