# Table 1: Goal2Pixel next to the published VLN-CE methods (their numbers: analysis/paper_numbers.csv).
# One row per model of the scale (conf/scale: tiny on a laptop, InternVL3-2B / -8B on the cluster).
artefact: "Table 1: comparison with published methods, R2R-CE / RxR-CE val-unseen"
report: table1
per_model: true
rows:
  goal2pixel: []
eval: [policy=vlm]
