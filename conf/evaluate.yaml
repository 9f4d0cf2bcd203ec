# python -m g2p.evaluate [group=option ...] [key=value ...]; see g2p/evaluate.py.
defaults:
  - evaluate_schema
  - policy: oracle_pixel
  - paradigm: pixel
  - history: vikeymem
  - horizon: t5
  - model: tiny
  - loss: full
  - embedding: both
  - _self_

hydra:
  run:
    dir: ${out}/hydra
  job:
    chdir: false
