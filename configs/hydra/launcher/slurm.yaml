# SLURM through submitit: pip install "slam-ann[cluster]", then
#   slam-ann-train -m data.path=<csv> model.hidden='range(5,65,5)' hydra/launcher=slurm out=<dir>
# One single-CPU job per width (the fit is seconds; LM is full batch on one core).
# Options: https://hydra.cc/docs/plugins/submitit_launcher/ ; adapt partition/account to your site.
defaults:
  - submitit_slurm
timeout_min: 30
cpus_per_task: 1
tasks_per_node: 1
mem_gb: 4
nodes: 1
array_parallelism: 64
partition: null
