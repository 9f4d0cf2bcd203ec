# python -m g2p.data [datasets=[embedded_r2r,...]] [scale=smoke|cpu|paper] [sim=...] [workers=N]
# The data stage of each dataset, as the sweep runs it: every other override (sim.*, dataset.root=...)
# reaches it as it reaches the sweep's.
defaults:
  - data_schema
  - scale: smoke
  - sim: embedded
  - _self_

hydra:
  run:
    dir: ${runs}/data/hydra/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
