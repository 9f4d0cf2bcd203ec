# Table 3b: coordinate-aware losses and visual semantic embeddings (Sec. 3.3, App. E).
artefact: "Table 3b: losses and semantic embeddings"
report: table3b
rows:
  full: []
  no_angular: [loss=no_angular]
  no_numeric: [loss=no_numeric]
  no_directive: [embedding=no_directive]
  no_trajectory: [embedding=no_trajectory]
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
