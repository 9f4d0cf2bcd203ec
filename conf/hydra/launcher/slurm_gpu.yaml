# A site preset for a GPU SLURM cluster: `python -m experiments scale=paper hydra/launcher=slurm_gpu`.
# Copy it to conf/hydra/launcher/<your_site>.yaml and edit; any field can still be overridden on
# the command line (hydra.launcher.partition=...). Fields: the hydra-submitit-launcher plugin's.
defaults:
  - submitit_slurm

partition: gpu
account: null  # your allocation, e.g. vln-lab
qos: null
gpus_per_node: 1
cpus_per_task: 8  # also the torch threads of each task
mem_gb: 64
timeout_min: 1440
max_num_timeout: 3  # requeues after hitting the time limit (tasks resume from their checkpoints)
array_parallelism: 32  # also how many tasks the sweep keeps in flight
setup:
  - module load cuda/12.4
  - source ${oc.env:HOME}/venvs/g2p/bin/activate
