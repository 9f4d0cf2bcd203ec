# Table 3a: history image representation (Sec. 3.1, App. D).
artefact: "Table 3a: history image representation"
report: table3a
rows:
  none: [history=none]
  fixed_1: [history=fixed_1]
  fixed_5: [history=fixed_5]
  uniform: [history=uniform]
  multi_frequency: [history=multi_frequency]
  vikeymem: []
  vikeymem_no_overlay: [history=vikeymem_no_overlay]
eval: [policy=vlm]
languages: [en-US]  # RxR-CE columns: the US-English subset, as the paper's table
