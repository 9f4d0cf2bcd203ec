# Minutes on a laptop: the pipeline end to end, numbers not meaningful (8 training steps,
# episodes cut off after 40 actions).
name: smoke
# embedded datasets (g2p/data/generate.py Sizes): scenes and episodes per split
data: {train_scenes: 3, episodes_per_scene: 4, val_seen_episodes: 6, unseen_scenes: 2, unseen_episodes_per_scene: 4}
train_max_steps: 8
eval_max_steps: 40
eval_shards: 1
eval_batch: 8  # the 8 val_unseen episodes of an evaluation in lock-step, their VLM calls batched
models: [tiny]
heldout_samples: 8  # a curve of 2 points (steps 0 and 8): it runs, it says nothing
heldout_points: 1
train_wandb: disabled  # a pipeline check's curves are in its records and report; a wandb run per training costs ~3 s
train_workers: 0  # 8 steps: forked loader processes cost more (~1.5 s) than they feed, and take the other slot's core
pipeline_check: true  # the report says so above every artefact: these numbers are not findings
videos: "1"  # one episode video per evaluation (g2p/video.py)
