# Hours on one machine: 3,000 training steps of batch 4, full-length episodes.
name: cpu
# embedded datasets (g2p/data/generate.py Sizes): scenes and episodes per split
# 400 val_unseen episodes: a 95 % interval of about +-5 SR points (issue 14); 400 val_seen episodes, the split
# settings are chosen on (tune.*, g2p/tune.py): 60 proved too few to choose a rule by (docs/cpu_instrument.md
# section 23; the train and val_unseen episodes are the same whatever the val_seen count)
data: {train_scenes: 24, episodes_per_scene: 20, val_seen_episodes: 400, unseen_scenes: 10, unseen_episodes_per_scene: 40}
# 3,000 steps: 0.32 epoch of the R2R-like corpus (37,746 samples), 0.15 of the RxR-like one (77,819). A full epoch
# buys no better region decision (docs/cpu_instrument.md section 18: STOP AUC 0.75 at 4,000 steps and after 9,437)
# and every research model trains 3,000-step rounds; one epoch of both datasets' rows would take 37 h (section 32).
# train_max_steps=-1 trains the epoch.
train_max_steps: 3000
eval_max_steps: 500
eval_batch: 8  # episodes in lock-step per evaluation task, their VLM calls batched
eval_shards: 2
models: [tiny]
videos: failures:3  # the first three failed episodes of each evaluation get a video
