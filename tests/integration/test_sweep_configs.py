"""The ablation experiments expand, with Hydra's own sweeper, into the jobs they name, on
every dataset."""

import pytest
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException
from hydra.types import RunMode
from omegaconf import OmegaConf

import posegpt.cli  # noqa: F401  (registers the resolvers)
from posegpt.utils.config import build_module
from tests.conftest import CONF, compose_config

DATASETS = ["synthetic", "babel", "humanact12", "grab"]
# experiment -> (the stage its jobs train, the swept key, its values)
ABLATIONS = {
    "ablation_codebooks": ("vq", "model.vq.quantizer.num_codebooks", [1, 2, 4]),
    "ablation_codebook_size": ("vq", "model.vq.quantizer.codebook_size", [64, 128, 256, 512]),
    "ablation_downsampling": ("vq", "model.vq.downsample", [2, 4, 8]),
    "ablation_conditioning": ("prior", "model.prior.conditioning", ["token", "sum", "concat"]),
    "ablation_prediction_head": (
        "prior",
        "model.prior.head",
        ["autoregressive", "independent", "flattened"],
    ),
}
# a prior built without a VQ checkpoint: an untrained VQ of the model's size
PRIOR_WITHOUT_CKPT = ["+stage.module.vq_net=${model.vq}", "+stage.module.vq_data.fps=20.0"]


def expand(config_name: str, argv: list[str]) -> list[list[str]]:
    """The jobs Hydra's basic sweeper makes of a ``-m`` command line: the sweep params of
    the composed config, then the command line (which wins), as a cartesian product."""
    parser = OverridesParser.create()
    fixed = [o.input_line for o in parser.parse_overrides(argv) if not o.is_sweep_override()]
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=fixed, return_hydra_config=True)
    GlobalHydra.instance().clear()
    assert cfg.hydra.mode == RunMode.MULTIRUN  # the experiment sweeps without -m too
    params = [f"{k}={v}" for k, v in (cfg.hydra.sweeper.params or {}).items()]
    return BasicSweeper.split_arguments(parser.parse_overrides(params + argv), None)[0]


@pytest.mark.parametrize("experiment", sorted(ABLATIONS))
def test_ablation_expands_into_one_job_per_value_on_any_dataset(tmp_path, cache_dir, experiment):
    stage, key, values = ABLATIONS[experiment]
    extra = PRIOR_WITHOUT_CKPT if stage == "prior" else []
    jobs = expand("train", [f"experiment={experiment}", "model=tiny", *extra])
    assert len(jobs) == len(values)
    for job, value in zip(jobs, values, strict=True):
        cfg = compose_config(tmp_path, cache_dir, "train", job)  # as the sweeper checks it
        assert OmegaConf.select(cfg, key) == value and cfg.stage.name == stage
        assert cfg.run_name == experiment
        module = build_module(cfg.stage.module)  # the knob reaches the model
        net = module.gpt if stage == "prior" else module.net
        if key.endswith("num_codebooks"):
            assert net.quantizer.num_codebooks == value
        elif key.endswith("downsample"):
            assert net.downsample == value
        elif key.endswith("head"):
            assert net.flattened == (value == "flattened")
        elif key.endswith("conditioning"):
            assert net.cond.strategy == value
    for data in DATASETS[1:]:
        cfg = compose_config(tmp_path, cache_dir, "train", [*jobs[-1], f"data={data}"])
        assert cfg.data._target_.startswith(f"posegpt.data.{data}.")
        OmegaConf.to_container(cfg, resolve=True)
    GlobalHydra.instance().clear()


def test_swept_values_can_be_replaced_and_f8_fits_every_size(tmp_path, cache_dir):
    jobs = expand(
        "train", ["experiment=ablation_codebooks", "model.vq.quantizer.num_codebooks=1,8"]
    )
    assert [j[0] for j in jobs] == [
        "model.vq.quantizer.num_codebooks=1",
        "model.vq.quantizer.num_codebooks=8",
    ]
    # stage=pipeline on the command line runs classifier, VQ, prior and evaluation per value
    cfg = compose_config(
        tmp_path, cache_dir, "train", ["experiment=ablation_codebooks", "stage=pipeline"]
    )
    assert cfg.stage.name == "pipeline"
    # f = 8 needs 3 blocks: model=paper has them, model=official as its comment says
    for overrides in (
        ["model=paper"],
        ["model=official", "model.vq.num_blocks=3", "model.vq.layers_per_block=[0,3,3]"],
    ):
        cfg = compose_config(
            tmp_path,
            cache_dir,
            "train",
            ["experiment=ablation_downsampling", "model.vq.downsample=8", *overrides],
        )
        assert build_module(cfg.stage.module).net.downsample == 8
    GlobalHydra.instance().clear()


def test_observed_frames_ablation_is_an_eval_sweep(tmp_path, cache_dir):
    jobs = expand("eval", ["experiment=ablation_observed_frames", "ckpt=prior.ckpt", "data=babel"])
    assert [j[0] for j in jobs] == [f"eval.observed_frames={k}" for k in (5, 10, 20, 30)]
    cfg = compose_config(tmp_path, cache_dir, "eval", jobs[1])
    assert cfg.eval.task == "forecast" and cfg.eval.observed_frames == 10
    assert cfg.run_name == "forecast_observed_frames" and cfg.get("evaluator") is None
    with pytest.raises(ConfigCompositionException, match="ablation_observed_frames.*evaluator"):
        compose_config(tmp_path, cache_dir, "train", ["experiment=ablation_observed_frames"])
    GlobalHydra.instance().clear()
