# Table 3b: coordinate-aware losses and visual semantic embeddings (Sec. 3.3, App. E).
artefact: "Table 3b: losses and semantic embeddings"
report: table
table:
  name: table3b
  title: Losses and visual semantic embeddings
  source: Table 3b (tab:ablation_component)
  columns: [r2r.success, r2r.spl, rxr.success, rxr.spl]
  reference: full
rows:
  full: {label: Full Model}
  no_angular: {label: w/o Angular Loss, overrides: [loss=no_angular]}
  no_numeric: {label: w/o Numeric Loss, overrides: [loss=no_numeric]}
  no_directive: {label: w/o Directive Embedding, overrides: [embedding=no_directive]}
  no_trajectory: {label: w/o Trajectory Embedding, overrides: [embedding=no_trajectory]}
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
