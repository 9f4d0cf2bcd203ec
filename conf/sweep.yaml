# python -m experiments [experiments=[name,...]] [scale=smoke|cpu|paper] [hydra/launcher=submitit_slurm ...]
defaults:
  - sweep_schema
  - scale: smoke
  - override hydra/launcher: submitit_local
  - _self_

hydra:
  run:
    dir: ${runs}/sweeps/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
  launcher:
    submitit_folder: ${runs}/submitit/%j
    timeout_min: 600
