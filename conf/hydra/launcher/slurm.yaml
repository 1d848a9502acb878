# A Slurm cluster (hydra-submitit-launcher): skelbench -m hydra/launcher=slurm hydra.launcher.partition=...
defaults:
  - submitit_slurm
timeout_min: 60
cpus_per_task: 2
mem_gb: 16
nodes: 1
tasks_per_node: 1
