# Defaults live in torchrl_dicurl.trainers.FetchConfig (HER / HGG settings, Supp. E); this
# file only puts Hydra's own files (.hydra/, the job log) into the run's output_dir.
defaults:
  - fetch_schema
  - _self_

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
