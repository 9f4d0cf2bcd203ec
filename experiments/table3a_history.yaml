# Table 3a: history image representation (Sec. 3.1, App. D).
artefact: "Table 3a: history image representation"
report: table
table:
  name: table3a
  title: History image representation
  source: Table 3a (tab:ablation_history)
  columns: [r2r.success, r2r.spl, rxr.success, rxr.spl, r2r.policy_s, r2r.device_hours]
  reference: vikeymem
rows:
  none: {label: w/o History Images, overrides: [history=none]}
  fixed_1: {label: Fixed-Interval (1-step), overrides: [history=fixed_1]}
  fixed_5: {label: Fixed-Interval (5-step), overrides: [history=fixed_5]}
  uniform: {label: Uniform History, overrides: [history=uniform]}
  multi_frequency: {label: Different Frequency, overrides: [history=multi_frequency]}
  vikeymem: {label: ViKeyMem}
  vikeymem_no_overlay: {label: w/o Trajectory Overlay, overrides: [history=vikeymem_no_overlay]}
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
