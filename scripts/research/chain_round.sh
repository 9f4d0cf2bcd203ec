#!/bin/bash
# docs/cpu_instrument.md section 23: one more DAgger round on top of a chain model, then its STOP rule chosen on
# val_seen and its val_unseen run at that rule.
#   chain_round.sh PREV CORPUS NEXT TAG STEPS ROLL_STOP [BETA]
# rolls PREV (policy=dagger, BETA default 0.5, PREV's val_seen rule: region, STOP ROLL_STOP, turns pooled at 0.4)
# on train, labels its poses (`g2p onpolicy`, tag TAG) onto CORPUS into corpus-NEXT, trains NEXT = PREV + STEPS
# steps there (the readouts' loss of section 22), evaluates NEXT on val_seen at STOP 0.08, 0.05 and 0.03 and on
# val_unseen at the best of them (ties: the higher threshold). Each step is skipped when its output exists, the
# rollout and its labelling also when NEXT is trained (a model trained by hand on CORPUS: only its evaluations run).
# PROMPT (default short_steps) is model.prompt for NEXT's training and evaluations, PREV_PROMPT for PREV's rollout,
# ROLL_RULE the rollout's decoding rule (default NEXT's evaluation rule), ROLL_OUT its folder (default roll-PREV),
# TRAIN_EXTRA more training overrides (e.g. loss.words_weight=5, section 25). VS_ROOT (e.g. runs/research/vs400, from
# scripts/research/val_seen_large.py) chooses the rule on that dataset's val_seen instead (outputs eval-NEXT-vs400-s*).
# PER_CALL (default 1) is `g2p onpolicy --per-call`: a pose's row once per call the rollout made there, at most
# PER_CALL times (section 28: the walls weighed by the calls spent at them).
# RUNS (default runs) is the runs folder whose data stage built the datasets. ONLY_TRAIN=1 stops after NEXT's training.
# PREV "-" makes NEXT a chain's first model (section 22's C0): trained from scratch on CORPUS, nothing rolled out.
set -e
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
PY=${PY:-.venv/bin/python}
R=${R:-runs/research}
PREV=$1 CORPUS=$2 NEXT=$3 TAG=$4 STEPS=$5 ROLL_STOP=$6 BETA=${7:-0.5}
PROMPT=${PROMPT:-short_steps}
DATA="scale=cpu runs=${RUNS:-runs}"  # RUNS: where the data stage's datasets are (e.g. runs/fixed, section 26)
ROLL="$DATA model.prompt=${PREV_PROMPT:-short_steps}"  # PREV's
RO=${ROLL_OUT:-roll-$PREV}  # the rollout's folder (another name for a second rollout of PREV, e.g. at another BETA)
COMMON="$DATA model.prompt=$PROMPT"
TRAIN="$COMMON loss.num_weight=3.0 loss.progress_weight=5 loss.heading_weight=5 train.heldout_points=8 train.progress=false
       ${TRAIN_EXTRA:-}"
source scripts/research/rule.sh  # RULE: the chains' decoding rule
ROLL_RULE=${ROLL_RULE:-$RULE}  # section 22's first rollout took A2's rule: turns each (one_sitting_chain.sh)
step() { echo "$(date +%T) $*"; }
FROM="model.path=$R/$PREV/model" ON=$R/corpus-$NEXT  # NEXT's start and its training corpus
[ "$PREV" = - ] && FROM= ON=$CORPUS
if [ "$PREV" != - ] && [ ! -f $R/corpus-$NEXT/index.parquet ] && [ ! -f $R/$NEXT/model/config.json ]; then
  step roll $PREV
  $PY -m g2p.evaluate policy=dagger policy.params.beta=$BETA policy.params.checkpoint=$R/$PREV/model $ROLL $ROLL_RULE \
      policy.params.stop_threshold=$ROLL_STOP split=train batch=1 workers=2 out=$R/$RO > $R/$RO.log 2>&1
  $PY -m g2p onpolicy $R/$RO --base $CORPUS --out $R/corpus-$NEXT --tag $TAG --workers 2 \
      --per-call ${PER_CALL:-1} \
      > $R/corpus-$NEXT.log 2>&1
fi
[ -f $R/$NEXT/model/config.json ] || { step $NEXT; $PY -m g2p.train $TRAIN $FROM \
    corpus=$ON train.max_steps=$STEPS out=$R/$NEXT > $R/$NEXT.log 2>&1; }
[ -n "$ONLY_TRAIN" ] && exit 0
VS=vs VS_DATA=  # where the rule is chosen: the cpu val_seen, or VS_ROOT's larger one
[ -n "$VS_ROOT" ] && VS=vs$(basename $VS_ROOT | tr -dc 0-9) VS_DATA="dataset.root=$VS_ROOT"
evaluate() {  # split stop out [more overrides] [log suffix]; skipped once every episode is recorded
  grep -q '"complete": true' $R/$3/summary.json 2>/dev/null && return
  step "$3 $4"
  R=$R RUNS=${RUNS:-runs} PY=$PY PROMPT=$PROMPT LOG=$5 scripts/research/ev.sh $NEXT $1 $2 $3 $4
}
evaluate val_seen 0.08 eval-$NEXT-$VS-s0.08 "$VS_DATA shards=2 shard=0" .s0 &
evaluate val_seen 0.05 eval-$NEXT-$VS-s0.05 "$VS_DATA"; wait
evaluate val_seen 0.08 eval-$NEXT-$VS-s0.08 "$VS_DATA shards=2 shard=1" .s1 &
evaluate val_seen 0.03 eval-$NEXT-$VS-s0.03 "$VS_DATA"; wait
evaluate val_seen 0.08 eval-$NEXT-$VS-s0.08 "$VS_DATA"
STOP=$($PY - "$R" "$NEXT" "$VS" <<'PY'
import json, sys
r, nxt, vs = sys.argv[1:]
sr = {s: json.load(open(f"{r}/eval-{nxt}-{vs}-s{s}/summary.json"))["success"]["mean"] for s in ("0.08", "0.05", "0.03")}
print(max(sr, key=lambda s: (sr[s], float(s))))
PY
)
step "val_seen rule: STOP $STOP"
evaluate val_unseen $STOP eval-$NEXT-vu-s$STOP "shards=2 shard=0" .s0 &
evaluate val_unseen $STOP eval-$NEXT-vu-s$STOP "shards=2 shard=1" .s1
wait
evaluate val_unseen $STOP eval-$NEXT-vu-s$STOP  # the two shards' records merged into one summary
step done
