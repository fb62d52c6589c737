"""Train a stage: python train.py stage=classifier data=synthetic model=tiny
(``stage=pipeline``: every stage in sequence, :mod:`posegpt.cli.pipeline`)."""

import hydra
from omegaconf import DictConfig

from posegpt.cli.pipeline import run_pipeline
from posegpt.cli.train import train, train_main


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    return train_main(cfg, run_pipeline if cfg.stage.get("name") == "pipeline" else train)


if __name__ == "__main__":
    main()
