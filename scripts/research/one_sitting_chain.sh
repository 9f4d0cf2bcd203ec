#!/bin/bash
# docs/cpu_instrument.md section 22: a DAgger chain that fits one sitting, both readouts from the start.
#   C0: 3,000 steps on the GT corpus; then chain_round.sh: one round (policy=dagger beta=0.5 on train with A2's
#   rollout rule, g2p onpolicy), C1 = C0 + 2,000 steps on the aggregate, C1 on val_seen at three STOP thresholds
#   and on val_unseen at the best of them (section 22's choice: 0.05).
# Needs the cpu data (python -m g2p.data scale=cpu datasets=[embedded_r2r]). Each step is skipped when its output
# exists, so a rerun resumes. ~61 min of training and rollouts on one core, ~20 min of evaluations on two.
set -e
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
R=${R:-runs/research}
mkdir -p $R
export R PY
ONLY_TRAIN=1 scripts/research/chain_round.sh - runs/data/embedded_r2r/cpu/corpus/train C0 - 3000 -
ROLL_RULE="paradigm=pixel policy.params.decode=region policy.params.digits=mean videos=none progress=false" \
    scripts/research/chain_round.sh C0 runs/data/embedded_r2r/cpu/corpus/train C1 onpolicy 2000 0.08
