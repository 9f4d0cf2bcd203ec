# Section 23's chain (docs/cpu_instrument.md, C0 -> C3) as stages: three DAgger rounds of 3,000 steps; each
# rollout with the learner's region rule (pooled turns at 0.4) and the STOP threshold chosen on val_seen among
# 0.08, 0.05 and 0.03 by the learner's own SR there (tune.params: beta 0, no oracle answer mixed in; g2p/tune.py),
# as the chain chose each model's rule by hand. experiments/dagger.yaml's readouts_chain pairs it with the
# readouts' prompt and loss. A research deviation of the paper's data: a row trained with it says so.
name: chain
rounds: 3
beta: 0.5
steps: 3000
rollout: [policy.params.decode=region, policy.params.digits=mean, policy.params.turns=pooled,
          policy.params.turn_threshold=0.4, tune.key=policy.params.stop_threshold, "tune.values=[0.08,0.05,0.03]",
          +tune.params.beta=0.0]
