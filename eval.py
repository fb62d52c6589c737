"""Score a checkpoint: python eval.py ckpt=<path> [split=test]"""

import hydra
from omegaconf import DictConfig

from posegpt.cli.eval import evaluate


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
