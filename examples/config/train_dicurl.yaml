# Defaults live in torchrl_dicurl.trainers.DiCuRLConfig (the authors' settings); this file
# only puts Hydra's own files (.hydra/, the job log) into the run's output_dir.
defaults:
  - dicurl_schema
  - _self_

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
