# One DAgger round after the configured training (docs/cpu_instrument.md section 22, the chain C0 -> C1):
# roll the model out on train (policy=dagger, half the calls the oracle's, the learner's region rule),
# label the visited poses by the oracle onto the GT corpus, train 2,000 more steps there. A research
# deviation of the paper's data: a row trained with it says so. g2p/sweep.py expands it into stages.
name: one_round
rounds: 1
beta: 0.5
steps: 2000
rollout: [policy.params.decode=region, policy.params.digits=mean, policy.params.stop_threshold=0.08]
