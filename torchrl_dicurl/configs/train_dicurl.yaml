# DiCuRL on the paper's point mazes (the defaults are TrainConfig's: the authors' settings).
# The env group comes after agent and curriculum so that a maze's own settings (PointSpiralMaze's
# AIM) win; a preset (preset=paper | preset=authors, docs/fidelity.md) comes after that.
defaults:
  - train_schema
  - agent: sac
  - curriculum: maze
  - env: PointUMaze
  - preset: null
  - _self_

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
