# Hours on one machine: one epoch over the cpu-scale corpus, full-length episodes.
name: cpu
train_max_steps: -1
eval_max_steps: 500
eval_shards: 2
models: [tiny]
