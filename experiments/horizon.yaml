# Appendix table: max low-level execution steps t per VLM call. Evaluation-only overrides:
# every row evaluates the one full-model checkpoint.
artefact: "Appendix table: max low-level execution steps t per VLM call"
report: horizon
rows:
  t1: [horizon=t1]
  t2: [horizon=t2]
  t5: []
  t10: [horizon=t10]
  unlimited: [horizon=unlimited]
eval: [policy=vlm]
