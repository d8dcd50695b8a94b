"""Train DDPG + HER, HGG or DiCuRL on FetchPush / FetchPickAndPlace (paper Supp. E, Fig. 16).

    python examples/train_fetch.py                                       # DDPG + HER on FetchPush
    python examples/train_fetch.py learner=hgg env=FetchPickAndPlace seed=1
    python examples/train_fetch.py learner=dicurl total_steps=500000 output_dir=runs/push-dicurl
    python examples/train_fetch.py -m learner=ddpg_her,hgg,dicurl seed=0,1,2,3,4   # Fig. 16 sweep

Every setting of :class:`torchrl_dicurl.trainers.FetchConfig` is an override. Interrupt it
with Ctrl-C (or ``kill``) and run the same command again: it resumes from its checkpoint.
The output dir gets ``metrics.csv`` (test success over env steps) and ``summary.json``.
"""
from __future__ import annotations

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig

from torchrl_dicurl.trainers import FetchConfig, train_fetch
from torchrl_dicurl.trainers.dicurl import config_from_hydra, main_from_cli

ConfigStore.instance().store(name="fetch_schema", node=FetchConfig)


@hydra.main(version_base=None, config_path="config", config_name="train_fetch")
def main(cfg: DictConfig) -> None:
    main_from_cli(train_fetch, config_from_hydra(FetchConfig, cfg))


if __name__ == "__main__":
    main()
