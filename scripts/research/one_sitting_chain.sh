#!/bin/bash
# docs/cpu_instrument.md section 22: a DAgger chain that fits one sitting, both readouts from the start.
#   C0: 3,000 steps on the GT corpus; one round (policy=dagger beta=0.5 on train, g2p onpolicy); C1: C0 + 2,000
#   steps on the aggregate; then C1 on val_seen at three STOP thresholds, and on val_unseen at the one chosen
#   there (STOP, the best val_seen SR; pass it as $1, default 0.05, section 22's choice).
# Needs the cpu data (python -m g2p.data scale=cpu datasets=[embedded_r2r]). Each step is skipped when its output
# exists, so a rerun resumes. ~61 min of training and rollouts on one core, ~20 min of evaluations on two.
set -e
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
R=${R:-runs/research}
STOP=${1:-0.05}
COMMON="scale=cpu model.prompt=short_steps"
TRAIN="$COMMON loss.num_weight=3.0 loss.progress_weight=5 loss.heading_weight=5 train.heldout_points=8 train.progress=false"
RULE="paradigm=pixel policy.params.decode=region policy.params.digits=mean videos=none progress=false"
mkdir -p $R
step() { echo "$(date +%T) $*"; }
[ -f $R/C0/model/config.json ] || { step C0; $PY -m g2p.train $TRAIN train.max_steps=3000 out=$R/C0 > $R/C0.log 2>&1; }
if [ ! -f $R/corpus-C1/index.parquet ]; then
  step roll C0
  $PY -m g2p.evaluate policy=dagger policy.params.beta=0.5 policy.params.checkpoint=$R/C0/model $COMMON $RULE \
      policy.params.stop_threshold=0.08 split=train batch=1 workers=2 out=$R/roll-C0 > $R/roll-C0.log 2>&1
  $PY -m g2p onpolicy $R/roll-C0 --base runs/data/embedded_r2r/cpu/corpus/train --out $R/corpus-C1 --tag onpolicy \
      --workers 2 > $R/corpus-C1.log 2>&1
fi
[ -f $R/C1/model/config.json ] || { step C1; $PY -m g2p.train $TRAIN model.path=$R/C0/model corpus=$R/corpus-C1 \
    train.max_steps=2000 out=$R/C1 > $R/C1.log 2>&1; }
evaluate() {  # split stop out [more overrides] [log suffix]; skipped once every episode is recorded
  grep -q '"complete": true' $R/$3/summary.json 2>/dev/null && return
  step "$3 $4"
  $PY -m g2p.evaluate policy=vlm policy.params.checkpoint=$R/C1/model $COMMON $RULE policy.params.turns=pooled \
      policy.params.turn_threshold=0.4 policy.params.stop_threshold=$2 split=$1 batch=8 out=$R/$3 $4 > $R/$3$5.log 2>&1
}
for s in 0.08 0.05 0.03; do evaluate val_seen $s eval-C1-vs-s$s; done
evaluate val_unseen $STOP eval-C1-vu-s$STOP "shards=2 shard=0" .s0 &
evaluate val_unseen $STOP eval-C1-vu-s$STOP "shards=2 shard=1" .s1
wait
evaluate val_unseen $STOP eval-C1-vu-s$STOP  # the two shards' records merged into one summary
step done
