# Appendix table: max low-level execution steps t per VLM call. Evaluation-only overrides:
# every row evaluates the one full-model checkpoint.
artefact: "Appendix table: max low-level execution steps t per VLM call"
report: table
table:
  name: horizon
  title: Max low-level execution steps t per VLM call
  source: Appendix table (tab:ablation_execution_steps)
  first_column: Max Exec. Steps t
  columns: [r2r.ne, r2r.oracle_success, r2r.success, r2r.spl, r2r.calls, rxr.ne, rxr.success, rxr.spl, rxr.ndtw, rxr.calls]
  reference: t5
rows:
  t1: {label: t=1, overrides: [horizon=t1]}
  t2: {label: t=2, overrides: [horizon=t2]}
  t5: {label: t=5}
  t10: {label: t=10, overrides: [horizon=t10]}
  unlimited: {label: Unlimited, overrides: [horizon=unlimited]}
eval: [policy=vlm]
