# Not in the paper: DAgger rounds after the paper's training (conf/dagger, g2p/sweep.py; docs/cpu_instrument.md
# sections 20-22). A row with dagger=one_round trains the same model as the row without it, rolls it out on train
# with half the calls the oracle's, labels the visited poses by the oracle onto the GT corpus and trains on; its
# evaluation reads the last model. A deviation of the paper's data (Sec. 3.2 trains on GT rollouts only).
# The readouts rows are section 22's chain (C0, C1) at the scale's training length: the step count stated in the
# prompt, the progress and heading readouts, and the region rule (its thresholds chosen on val_seen for C1);
# readouts_chain is section 23's chain (C0 of 3,000 steps, three rounds: C3), each rollout's and the last model's
# STOP threshold chosen on val_seen by stages of the sweep (tune.*, g2p/tune.py), as the research chain chose them
# by hand (it differs in C1's 2,000 steps and C0's rollout rule, turns decided each).
# Not part of experiments=[all]; run it by name: python -m experiments experiments=[dagger] scale=cpu
artefact: "DAgger (not in the paper): the model's own states, labelled by the oracle"
report: table
default: false
table:
  name: dagger
  title: "The paper's training and DAgger rounds after it (research deviations, not in the paper)"
  source: "none: docs/cpu_instrument.md sections 20-22"
  first_column: Method
  columns: [r2r.success, r2r.spl, r2r.ne, r2r.oracle_success, rxr.success, rxr.spl, rxr.ne, rxr.oracle_success]
  reference: readouts_chain
rows:
  goal2pixel: {label: "Goal2Pixel (GT rollouts, Sec. 3.2)"}
  dagger: {label: "Goal2Pixel + one DAgger round (dagger=one_round)", overrides: [dagger=one_round]}
  readouts:
    label: "stated step, progress and heading readouts, region rule (section 22's C0)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                policy.params.decode=region, policy.params.digits=mean, policy.params.turns=pooled,
                policy.params.turn_threshold=0.4, policy.params.stop_threshold=0.05]
  readouts_dagger:
    label: "the same + one DAgger round (section 22's C1)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                policy.params.decode=region, policy.params.digits=mean, policy.params.turns=pooled,
                policy.params.turn_threshold=0.4, policy.params.stop_threshold=0.05, dagger=one_round]
  readouts_chain:
    label: "the same + three rounds, every STOP threshold chosen on val_seen (section 23's C3, dagger=chain)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                policy.params.decode=region, policy.params.digits=mean, policy.params.turns=pooled,
                policy.params.turn_threshold=0.4, tune.key=policy.params.stop_threshold,
                "tune.values=[0.08,0.05,0.03]", train.max_steps=3000, dagger=chain]
eval: [policy=vlm]
