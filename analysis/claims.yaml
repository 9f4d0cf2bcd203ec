# The paper's qualitative claims, each tested on our rows (analysis/claims.py). `a` is claimed
# better than `b` (relation: greater / less in `metric`), or comparable (relation: equal).
# Metrics: a per-episode record metric (paired sign-flip test on the shared episodes), or
# `train.images_per_sample` (one number per training run: compared, not tested).
- {experiment: table2_paradigm, a: pixel, b: one_action, metric: success, relation: greater, paper: "Pixel improves R2R-CE SR over One Action by +21.2 points (Table 2)"}
- {experiment: table2_paradigm, a: pixel, b: one_action, metric: calls, relation: less, paper: "Pixel needs ~6x fewer VLM calls than One Action (7.55 vs 46.62)"}
- {experiment: table2_paradigm, a: pixel, b: four_actions, metric: success, relation: greater, paper: "Pixel improves SR over Four Actions by +17.1 points"}
- {experiment: table2_paradigm, a: pixel, b: four_actions, metric: calls, relation: less, paper: "Pixel needs ~2x fewer calls than Four Actions (7.55 vs 15.77)"}
- {experiment: table2_paradigm, a: pixel, b: action_pixel_seq, metric: success, relation: greater, paper: "Pixel improves SR over Action-Pixel (Seq) by +10.4 points"}
- {experiment: table2_paradigm, a: pixel, b: action_pixel_par, metric: success, relation: greater, paper: "Pixel outperforms Action-Pixel (Par)"}
- {experiment: table3a_history, a: vikeymem, b: fixed_5, metric: success, relation: greater, paper: "ViKeyMem improves SR over 5-step fixed interval by 8.0 points (Table 3a)"}
- {experiment: table3a_history, a: vikeymem, b: none, metric: success, relation: greater, paper: "ViKeyMem improves SR over no history images"}
- {experiment: table3a_history, a: vikeymem, b: uniform, metric: success, relation: equal, paper: "Uniform sampling is comparable to ViKeyMem (slightly better on R2R-CE)"}
- {experiment: table3a_history, a: vikeymem, b: uniform, metric: train.images_per_sample, relation: less, paper: "ViKeyMem uses fewer images per sample than uniform (training 70 vs 156 GPU-hours)"}
- {experiment: table3a_history, a: vikeymem, b: fixed_5, metric: train.images_per_sample, relation: less, paper: "ViKeyMem keeps fewer images than fixed-interval sampling"}
- {experiment: horizon, a: t5, b: t1, metric: success, relation: greater, paper: "t=5 improves SR over t=1 (54.09 vs 36.08, App. C)"}
- {experiment: horizon, a: t5, b: t1, metric: calls, relation: less, paper: "t=5 needs fewer calls than t=1 (7.75 vs 31.90)"}
- {experiment: horizon, a: t5, b: t10, metric: success, relation: greater, paper: "t=10 drops SR below t=5 (53.57 vs 54.09)"}
- {experiment: horizon, a: t5, b: unlimited, metric: success, relation: greater, paper: "Unlimited execution drops SR below t=5 (40.54 vs 54.09)"}
- {experiment: table3b_components, a: full, b: no_angular, metric: success, relation: greater, paper: "Removing the angular loss reduces SR (54.1 -> 53.4, Table 3b)"}
- {experiment: table3b_components, a: full, b: no_numeric, metric: success, relation: greater, paper: "Removing the numeric loss reduces SR (54.1 -> 52.3)"}
- {experiment: table3b_components, a: full, b: no_directive, metric: success, relation: greater, paper: "Removing the directive embedding slightly degrades SR"}
- {experiment: table3b_components, a: full, b: no_trajectory, metric: success, relation: greater, paper: "Removing the trajectory embedding slightly degrades SR"}
- {experiment: table1_main, a: goal2pixel, b: shuffled_instructions, metric: success, relation: greater, paper: "(control, not a claim of the paper) the model reads the instruction: shuffled instructions lower SR"}
- {experiment: table1_main, a: goal2pixel, b: blank_instructions, metric: success, relation: greater, paper: "(control) blank instructions lower SR"}
