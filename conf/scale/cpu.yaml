# Hours on one machine: one epoch over the cpu-scale corpus, full-length episodes.
name: cpu
# embedded datasets (g2p/data/generate.py Sizes): scenes and episodes per split
# 400 val_unseen episodes: a 95 % interval of about +-5 SR points (issue 14); 400 val_seen episodes, the split
# settings are chosen on (tune.*, g2p/tune.py): 60 proved too few to choose a rule by (docs/cpu_instrument.md
# section 23; the train and val_unseen episodes are the same whatever the val_seen count)
data: {train_scenes: 24, episodes_per_scene: 20, val_seen_episodes: 400, unseen_scenes: 10, unseen_episodes_per_scene: 40}
train_max_steps: -1
eval_max_steps: 500
eval_batch: 8  # episodes in lock-step per evaluation task, their VLM calls batched
eval_shards: 2
models: [tiny]
videos: failures:3  # the first three failed episodes of each evaluation get a video
