"""Score a checkpoint or motions: python eval.py ckpt=<path> | motions=<npz> evaluator=..."""

import hydra
from omegaconf import DictConfig

from posegpt.cli.eval import evaluate


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
