# DDPG + HER, HGG and DiCuRL on the Fetch tasks (Supp. E): HER / HGG's settings.
defaults:
  - train_schema
  - agent: ddpg_her
  - curriculum: fetch
  - env: FetchPush
  - preset: null  # preset=authors_fetch: the authors' Fetch code's settings; preset=pickandplace_lift: PickAndPlace to 1.0
  - _self_

method: ddpg_her
output_dir: outputs/fetch
checkpoint_every_steps: 10000
eval_every_steps: 2500
batched_eval: true  # the test episodes all at once (TrainConfig's default keeps older runs' one-by-one)

hydra:
  run:
    dir: ${output_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
