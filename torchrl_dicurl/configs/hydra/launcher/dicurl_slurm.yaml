# SLURM jobs through Hydra's submitit launcher, one training run per job:
#   python examples/train_dicurl.py -m hydra/launcher=dicurl_slurm seed=0,1,2 ...
#   python benchmarks/sample_efficiency.py run --launcher slurm ...
# Cluster specifics go on the command line: hydra.launcher.partition=<name>
# hydra.launcher.account=<name>; on a GPU node add device=cuda hydra.launcher.gpus_per_node=1.
defaults:
  - submitit_slurm

timeout_min: 1440     # one day; a job past it is requeued (max_num_timeout) and resumes from its checkpoint
max_num_timeout: 5
cpus_per_task: 2      # pass num_threads=<the same number> (benchmarks/sample_efficiency.py does)
mem_gb: 8
gpus_per_node: 0
