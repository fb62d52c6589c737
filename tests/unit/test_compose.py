"""posegpt.utils.compose: config values written as overrides read back as the same
values (so one config's settings reach another through Hydra's compose API), and a
command line split by config section."""

import math

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from posegpt.errors import ConfigError
from posegpt.utils.compose import force_override, merged_known, split_overrides

VALUES = [
    "plain",
    "it's",
    "C:\\runs\\",
    "\\'",
    "${model.prior_optim.seq_len}",
    "a,b=c {d} [e]",
    "",
    0,
    -3,
    3e-4,
    -1.5e-10,
    math.inf,
    None,
    True,
    False,
    [1, "a b", {"k": [None, 2.5]}],
    {"_target_": "posegpt.x.y", "nested": {"lr": 1e-5, "names": ["walk", "sit_down"]}},
    {},
]


@pytest.mark.parametrize("value", VALUES)
def test_an_override_reads_back_as_its_value(value):
    override = OverridesParser.create().parse_override(force_override("a.b", value))
    assert override.is_force_add() and override.key_or_group == "a.b"
    assert override.value() == value


def test_an_interpolation_resolves_in_the_config_it_is_applied_to():
    cfg = OmegaConf.create({"model": {"seq_len": 64}, "data": {"seq_len": 32}})
    value = OverridesParser.create().parse_override(
        force_override("data", {"seq_len": "${model.seq_len}"})
    )
    OmegaConf.update(cfg, "data", value.value(), merge=True)
    assert cfg.data.seq_len == 64


def test_a_command_line_splits_by_section():
    outside, inside = split_overrides(
        [
            "experiment=quickstart",
            "stage=pipeline",
            "stage.module.lr=1e-3",
            "trainer.max_epochs=1",
            "pipeline.vq.trainer.max_epochs=3",
            "+pipeline.prior.data.token_copies=2",
            "~pipeline.vq.callbacks",
            "evaluator@pipeline.evaluator=a2m_humanact12",
        ],
        "pipeline",
        drop=["stage"],
    )
    assert outside == ["experiment=quickstart", "stage.module.lr=1e-3", "trainer.max_epochs=1"]
    assert inside == [
        ["vq", "trainer", "max_epochs"],
        ["prior", "data", "token_copies"],
        ["evaluator"],
    ]


def test_a_misspelt_key_is_named():
    base = OmegaConf.create({"eval": {"num_samples": 10}})
    assert merged_known(base, {"eval": {"num_samples": 5}}, "section", "?").eval.num_samples == 5
    with pytest.raises(ConfigError, match="section.eval.num_sample: eval.py has no such key"):
        merged_known(base, {"eval": {"num_sample": 5}}, "section", "eval.py has no such key")
