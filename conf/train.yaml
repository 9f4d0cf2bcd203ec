# python -m g2p.train [group=option ...] [key=value ...]; see g2p/train.py.
defaults:
  - train_schema
  - model: tiny
  - loss: full
  - embedding: both
  - dataset: embedded_r2r
  - scale: smoke
  - paradigm: pixel
  - history: vikeymem
  - dagger: none
  - _self_

train:
  max_steps: ${scale.train_max_steps}
  heldout_samples: ${scale.heldout_samples}
  heldout_points: ${scale.heldout_points}
  workers: ${scale.train_workers}
  wandb: ${scale.train_wandb}

hydra:
  run:
    dir: ${out}/hydra
  job:
    chdir: false
