# Table 2: output paradigms; each row trains and evaluates its own model.
artefact: "Table 2: output paradigms (one/four actions, action-pixel par/seq, pixel)"
report: table
table:
  name: table2
  title: Output paradigms
  source: Table 2 (tab:ablation_output)
  columns: [r2r.success, r2r.spl, r2r.calls_forward, r2r.policy_s, rxr.success, rxr.spl, rxr.calls_forward, rxr.policy_s]
  reference: pixel
rows:
  one_action: {label: One Action, overrides: [paradigm=one_action]}
  four_actions: {label: Four Actions, overrides: [paradigm=four_actions]}
  action_pixel_par: {label: Action-Pixel (Par), overrides: [paradigm=action_pixel_par]}
  action_pixel_seq: {label: Action-Pixel (Seq), overrides: [paradigm=action_pixel_seq]}
  pixel: {label: Pixel}
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
