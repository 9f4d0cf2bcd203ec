# python -m g2p.serve [group=option ...] [port=8000 max_batch=8 batch_wait_ms=5]; see g2p/serve.py.
defaults:
  - serve_schema
  - policy: vlm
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

hydra:
  run:
    dir: ${runs}/serve/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
