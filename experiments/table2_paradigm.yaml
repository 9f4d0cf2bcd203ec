# Table 2: output paradigms; each row trains and evaluates its own model.
artefact: "Table 2: output paradigms (one/four actions, action-pixel par/seq, pixel)"
report: table2
rows:
  one_action: [paradigm=one_action]
  four_actions: [paradigm=four_actions]
  action_pixel_par: [paradigm=action_pixel_par]
  action_pixel_seq: [paradigm=action_pixel_seq]
  pixel: []
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
