# DiCuRL on the paper's point mazes: TrainConfig's settings with the maze groups' sizes (3 x 256 SAC,
# 50 Eq. 11 steps at batch 256; preset=authors for the authors' 3 x 512 and 300 at 700).
# The env group comes after agent and curriculum so that a maze's own settings (PointSpiralMaze's
# AIM) win; a preset (preset=paper | preset=authors, docs/fidelity.md) comes after that.
defaults:
  - train_schema
  - agent: sac
  - curriculum: maze
  - env: PointUMaze
  - preset: null
  - _self_

batched_eval: true  # the test episodes all at once (TrainConfig's default keeps older runs' one-by-one)

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
