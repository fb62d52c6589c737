"""Write motions and their renderings: python sample.py num_samples=8 action=jump"""

import hydra
from omegaconf import DictConfig

from posegpt.cli.sample import sample


@hydra.main(version_base="1.3", config_path="conf", config_name="sample")
def main(cfg: DictConfig) -> None:
    sample(cfg)


if __name__ == "__main__":
    main()
