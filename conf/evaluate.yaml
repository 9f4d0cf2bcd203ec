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
  - dataset: embedded_r2r
  - scale: smoke
  - sim: embedded
  - _self_

max_steps: ${scale.eval_max_steps}
batch: ${scale.eval_batch}
videos: ${scale.videos}

hydra:
  run:
    dir: ${out}/hydra
  job:
    chdir: false
