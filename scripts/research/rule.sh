# The research chains' decoding rule (docs/cpu_instrument.md sections 22-29): region decoding, mean digits, turns
# pooled at 0.4; the STOP threshold is each command's. Sourced by chain_round.sh (its rollouts and evaluations) and ev.sh.
RULE="paradigm=pixel policy.params.decode=region policy.params.digits=mean policy.params.turns=pooled
      policy.params.turn_threshold=0.4 videos=none progress=false"
