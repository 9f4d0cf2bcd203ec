# Table 1: Goal2Pixel next to the published VLN-CE methods (their numbers: analysis/paper_numbers.csv).
# One row per model of the scale (conf/scale: tiny on a laptop, InternVL3-2B / -8B on the cluster),
# and two controls of it.
artefact: "Table 1: comparison with published methods, R2R-CE / RxR-CE val-unseen"
report: table
table:
  name: table1
  title: Comparison with published methods
  source: Table 1 (tab:r2r_rxr)
  first_column: Method
  columns: [r2r.ne, r2r.oracle_success, r2r.success, r2r.spl, rxr.ne, rxr.success, rxr.spl, rxr.ndtw]
per_model: true
rows:
  goal2pixel: {label: Goal2Pixel (ours)}
  # controls (g2p/controls.py): the same model, each episode's instruction replaced; a model
  # that reads the instruction drops under both (the Claims section tests it)
  shuffled_instructions: {label: "Goal2Pixel, instructions shuffled (control)", overrides: [instructions=shuffled]}
  blank_instructions: {label: "Goal2Pixel, instructions blank (control)", overrides: [instructions=blank]}
eval: [policy=vlm]
