#!/bin/bash
# docs/cpu_instrument.md sections 27 and 29: a fixed chain's last model (NAME3, fixed_chain.sh) at F's rule, fixed
# before any number of it: STOP 0.05 with blocked=turn. val_seen-400 (what a model is chosen by), val_unseen-400
# (reported) and val_unseen with the instructions shuffled and blank (point 3's controls), each in two shards side by side and
# then merged. A rerun skips a finished evaluation and resumes an unfinished one.
#   NAME=S scripts/research/fixed_evals.sh        # S3's (section 29)
# STOP (default 0.05, F's) is the threshold, e.g. STOP=$(cat runs/research/K3.stop) for a model whose threshold was
# carried from T3's 0.05 (fixed_chain.sh with REF, section 31); the folders are named by it.
set -e
cd "$(dirname "$0")/../.."
M=${NAME:-F}3 R=${R:-runs/research} S=${STOP:-0.05}
export R
rule() { scripts/research/ev.sh $M $1 $S $2 blocked=turn $3; }
for run in "val_seen eval-$M-vs-s$S-blocked" "val_unseen eval-$M-vu-s$S-blocked" \
           "val_unseen eval-$M-vu-s$S-blocked-shuf instructions=shuffled" \
           "val_unseen eval-$M-vu-s$S-blocked-blank instructions=blank"; do
  set -- $run
  grep -q '"complete": true' $R/$2/summary.json 2>/dev/null && continue
  echo "$(date +%T) $2"
  LOG=.s0 rule $1 $2 "$3 shards=2 shard=0" &
  LOG=.s1 rule $1 $2 "$3 shards=2 shard=1"
  wait
  rule $1 $2 "$3"  # the two shards' records merged into one summary
done
echo "$(date +%T) done"
