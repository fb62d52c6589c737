"""Serve the demo page over a trained prior: python demo.py [ckpt=<prior ckpt> | run=<run dir>]"""

import hydra
from omegaconf import DictConfig

from posegpt.cli.demo import demo


@hydra.main(version_base="1.3", config_path="conf", config_name="demo")
def main(cfg: DictConfig) -> None:
    demo(cfg)


if __name__ == "__main__":
    main()
