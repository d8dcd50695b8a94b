"""Train DiCuRL (or one of its variants) on a point maze.

    python examples/train_dicurl.py                                  # DiCuRL on PointUMaze
    python examples/train_dicurl.py env=PointNMaze seed=3 total_steps=200000 output_dir=runs/n3
    python examples/train_dicurl.py method=dicurl_st                 # s_T strategy (Supp. B)
    python examples/train_dicurl.py curriculum.xi_q=0                # ablation without Q (Fig. 4)
    python examples/train_dicurl.py method=sac_random_start          # SAC baseline (Fig. 5)

Every setting of :class:`torchrl_dicurl.trainers.TrainConfig` is an override (``agent.*``,
``curriculum.*``, ``env.*`` and the run's own); ``env=`` selects a maze's config group
(``torchrl_dicurl/configs/env/``). Interrupt it with Ctrl-C (or ``kill``) and run the same
command again: it resumes from its checkpoint.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from torchrl_dicurl.trainers import train
from torchrl_dicurl.trainers.config import register_schema
from torchrl_dicurl.trainers.runner import config_from_hydra, main_from_cli

register_schema()


@hydra.main(version_base=None, config_path="pkg://torchrl_dicurl.configs", config_name="train_dicurl")
def main(cfg: DictConfig) -> None:
    main_from_cli(train, config_from_hydra(cfg))


if __name__ == "__main__":
    main()
