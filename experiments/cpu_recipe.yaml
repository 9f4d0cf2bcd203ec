# The best cpu recipe of the research log (docs/cpu_instrument.md sections 37-39, T0 -> T5a) as sweep stages, so a
# fresh clone rebuilds it unattended: section 22's readouts (the step count stated in the prompt, the progress and
# heading readouts, lambda_num 3), five DAgger rounds of 3,000 steps at the chains' fixed rollout rule
# (conf/dagger/five_rounds.yaml), and the last model's region rule set per model before any val_unseen episode:
# its STOP threshold at the share of held-out non-STOP states T3's val_seen choice (0.05) stopped at (0.1087,
# g2p/calibrate.py), its turn threshold 0.5 (T5a's choice on val_seen-400, section 39), a blocked forward pixel
# answered by a turn (blocked=turn). Both values come from val_seen; nothing is chosen on the reported split.
# The controls run at the same rule; the reference policies on the same episodes. Research deviations of the
# paper's training and decoding, not the paper's method. 1 h 33 min on 2 cores at scale=cpu, one dataset (measured,
# section 40; val_unseen SR 0.122 [0.092, 0.155] from seed 0, random 0.060; seed 1: 0.140, section 41, `seeds=[0,1]`):
#   python -m experiments experiments=[cpu_recipe] scale=cpu datasets=[embedded_r2r] threads=2
# Not part of experiments=[all].
artefact: "The cpu recipe (not in the paper): readouts, five DAgger rounds, the region rule set per model"
report: table
default: false
table:
  name: cpu_recipe
  title: "The research log's cpu recipe and its controls (research deviations, not in the paper)"
  source: "none: docs/cpu_instrument.md sections 37-39"
  first_column: Method
  columns: [r2r.success, r2r.spl, r2r.ne, r2r.oracle_success, rxr.success, rxr.spl, rxr.ne, rxr.oracle_success]
  reference: recipe
rows:
  recipe:
    label: "readouts + five DAgger rounds, STOP share 0.1087, turns at 0.5 (section 39's T5a recipe)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                        train.max_steps=3000, dagger=five_rounds, policy=vlm, policy.params.decode=region,
                        policy.params.digits=mean, policy.params.turns=pooled, policy.params.turn_threshold=0.5,
                        +policy.params.stop_share=0.1087, blocked=turn]
  shuffled_instructions:
    label: "the same, instructions shuffled (control)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                train.max_steps=3000, dagger=five_rounds, policy=vlm, policy.params.decode=region,
                policy.params.digits=mean, policy.params.turns=pooled, policy.params.turn_threshold=0.5,
                +policy.params.stop_share=0.1087, blocked=turn, instructions=shuffled]
  blank_instructions:
    label: "the same, instructions blank (control)"
    overrides: [model.prompt=short_steps, loss.num_weight=3.0, loss.progress_weight=5, loss.heading_weight=5,
                train.max_steps=3000, dagger=five_rounds, policy=vlm, policy.params.decode=region,
                policy.params.digits=mean, policy.params.turns=pooled, policy.params.turn_threshold=0.5,
                +policy.params.stop_share=0.1087, blocked=turn, instructions=blank]
  random: {label: "random, a blocked forward pixel turned (blocked=turn)", overrides: [policy=random, blocked=turn]}
  forward_only: {label: forward_only, overrides: [policy=forward_only]}
  oracle_pixel: {label: "oracle_pixel (upper bound)", overrides: [policy=oracle_pixel]}
