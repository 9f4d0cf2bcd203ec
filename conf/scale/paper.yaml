# The cluster: the paper's models on the full data, evaluation sharded over an array.
name: paper
# embedded datasets (g2p/data/generate.py Sizes): scenes and episodes per split
data: {train_scenes: 200, episodes_per_scene: 50, val_seen_episodes: 500, unseen_scenes: 30, unseen_episodes_per_scene: 60}
train_max_steps: -1
eval_max_steps: 500
eval_batch: 8  # episodes in lock-step per evaluation task, their VLM calls batched
eval_shards: 8
models: [internvl3_2b, internvl3_8b]
videos: failures:5
