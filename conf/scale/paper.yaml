# The cluster: the paper's models on the full data, evaluation sharded over an array.
name: paper
train_max_steps: -1
eval_max_steps: 500
eval_shards: 8
models: [internvl3_2b, internvl3_8b]
