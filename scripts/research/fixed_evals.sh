#!/bin/bash
# docs/cpu_instrument.md sections 27 and 29: a fixed chain's last model (NAME3, fixed_chain.sh) at F's rule, fixed
# before any number of it: STOP 0.05 with blocked=turn. val_seen-400 (what a model is chosen by), val_unseen-400
# (reported) and val_unseen with the instructions shuffled (point 4's control), each in two shards side by side and
# then merged. A rerun skips a finished evaluation and resumes an unfinished one.
#   NAME=S scripts/research/fixed_evals.sh        # S3's (section 29)
set -e
cd "$(dirname "$0")/../.."
M=${NAME:-F}3 R=${R:-runs/research}
export R
rule() { scripts/research/ev.sh $M $1 0.05 $2 blocked=turn $3; }
for run in "val_seen eval-$M-vs-s0.05-blocked" "val_unseen eval-$M-vu-s0.05-blocked" \
           "val_unseen eval-$M-vu-s0.05-blocked-shuf instructions=shuffled"; do
  set -- $run
  grep -q '"complete": true' $R/$2/summary.json 2>/dev/null && continue
  echo "$(date +%T) $2"
  LOG=.s0 rule $1 $2 "$3 shards=2 shard=0" &
  LOG=.s1 rule $1 $2 "$3 shards=2 shard=1"
  wait
  rule $1 $2 "$3"  # the two shards' records merged into one summary
done
echo "$(date +%T) done"
