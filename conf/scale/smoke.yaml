# Minutes on a laptop: the pipeline end to end, numbers not meaningful (8 training steps,
# episodes cut off after 40 actions).
name: smoke
train_max_steps: 8
eval_max_steps: 40
eval_shards: 1
models: [tiny]
