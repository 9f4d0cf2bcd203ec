# Appendix figure: SR vs training device-hours (log x), marker size = model size; Table 1's runs.
artefact: "Appendix figure: SR vs training device-hours"
report: training_efficiency
per_model: true
rows:
  goal2pixel: {label: Goal2Pixel (ours)}
eval: [policy=vlm]
