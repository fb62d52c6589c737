"""Train a stage: python train.py stage=classifier data=synthetic model=tiny"""

import hydra
from omegaconf import DictConfig

from posegpt.cli.train import train_main


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    return train_main(cfg)


if __name__ == "__main__":
    main()
