# Hours on one machine: one epoch over the cpu-scale corpus, full-length episodes.
name: cpu
# embedded datasets (g2p/data/generate.py Sizes): scenes and episodes per split
data: {train_scenes: 24, episodes_per_scene: 20, val_seen_episodes: 60, unseen_scenes: 8, unseen_episodes_per_scene: 20}
train_max_steps: -1
eval_max_steps: 500
eval_shards: 2
models: [tiny]
