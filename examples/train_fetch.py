"""Train DDPG + HER, HGG or DiCuRL on FetchPush / FetchPickAndPlace (paper Supp. E, Fig. 16).

    python examples/train_fetch.py                                   # DDPG + HER on FetchPush
    python examples/train_fetch.py method=hgg env=FetchPickAndPlace seed=1
    python examples/train_fetch.py method=dicurl total_steps=200000 output_dir=runs/push_dicurl
    python examples/train_fetch.py env.goal_area=standard            # gymnasium-robotics' own goals

The same :class:`torchrl_dicurl.trainers.TrainConfig` and assembler as the mazes, with the
Fetch config groups (``agent=ddpg_her``, ``curriculum=fetch``, ``env=FetchPush``): HER / HGG's
settings. Interrupt it and run the same command again: it resumes from its checkpoint.
"""
from __future__ import annotations

import hydra
from omegaconf import DictConfig

from torchrl_dicurl.trainers import train
from torchrl_dicurl.trainers.config import register_schema
from torchrl_dicurl.trainers.runner import config_from_hydra, main_from_cli

register_schema()


@hydra.main(version_base=None, config_path="pkg://torchrl_dicurl.configs", config_name="train_fetch")
def main(cfg: DictConfig) -> None:
    main_from_cli(train, config_from_hydra(cfg))


if __name__ == "__main__":
    main()
