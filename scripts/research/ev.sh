#!/bin/bash
# One evaluation of a research model at the chains' rule (rule.sh), the command chain_round.sh runs:
#   ev.sh MODEL SPLIT STOP OUT [more overrides ...]
# evaluates $R/MODEL/model (R default runs/research) on SPLIT of the cpu data whose data stage is in RUNS (default
# runs/fixed) at P(STOP) threshold STOP, batch 8, into $R/OUT (its log $R/OUT$LOG.log); PROMPT (default short_steps)
# is model.prompt. A rerun resumes from the recorded episodes; two shards into one OUT (shards=2 shard=0|1, LOG=.s0|.s1)
# then a run without them merges the records into one summary. E.g. section 29's S3:
#   scripts/research/ev.sh S3 val_seen 0.05 eval-S3-vs-s0.05-blocked blocked=turn
# MODEL A+B (section 37) evaluates the two models deciding together (policy=vlm_ensemble, the same rule):
#   scripts/research/ev.sh T3+S3 val_seen 0.05 eval-T3+S3-vs-s0.05-blocked blocked=turn
set -e
cd "$(dirname "$0")/../.."
source scripts/research/rule.sh
R=${R:-runs/research}
MODEL=$1 SPLIT=$2 STOP=$3 OUT=$4
shift 4
POLICY="policy=vlm policy.params.checkpoint=$R/$MODEL/model"
case $MODEL in *+*) POLICY="policy=vlm_ensemble policy.params.checkpoints=[$(echo $MODEL | sed "s|[^+]*|$R/&/model|g; s|+|,|g")]";; esac
OMP_NUM_THREADS=1 ${PY:-.venv/bin/python} -m g2p.evaluate $POLICY \
    scale=cpu runs=${RUNS:-runs/fixed} model.prompt=${PROMPT:-short_steps} $RULE policy.params.stop_threshold=$STOP \
    split=$SPLIT batch=8 out=$R/$OUT "$@" > $R/$OUT${LOG:-}.log 2>&1
