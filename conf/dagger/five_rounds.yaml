# Five DAgger rounds at the research chains' fixed rollout rule (docs/cpu_instrument.md sections 27-39: T0 -> T5a,
# the best val_unseen row of sections 37-39): each rollout at beta 0.5 with the region rule, mean digits, turns
# pooled at 0.4 and STOP 0.05 (no per-round tuning: section 39 found the STOP scale moves with each round, so the
# last model's thresholds are set at its evaluation, experiments/cpu_recipe.yaml), 3,000 steps per round.
# A research deviation of the paper's data: a row trained with it says so. g2p/sweep.py expands it into stages.
name: five_rounds
rounds: 5
beta: 0.5
steps: 3000
rollout: [policy.params.decode=region, policy.params.digits=mean, policy.params.turns=pooled,
          policy.params.turn_threshold=0.4, policy.params.stop_threshold=0.05]
