# python -m g2p.train [group=option ...] [key=value ...]; see g2p/train.py.
defaults:
  - train_schema
  - model: tiny
  - loss: full
  - embedding: both
  - paradigm: pixel
  - history: vikeymem
  - _self_

hydra:
  run:
    dir: ${out}/hydra
  job:
    chdir: false
