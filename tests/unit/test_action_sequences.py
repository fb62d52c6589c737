"""sample.py's action sequences: parsing `actions=[walk:60,turn:2s]` and its refusals."""

from __future__ import annotations

import pytest
import torch
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from posegpt.errors import ConfigError
from posegpt.sampling.actions import ActionSegment, frame_actions, parse_action_sequence

NAMES = ["walk", "turn", "wave", "sit down"]


def test_frames_seconds_names_and_ids_from_a_hydra_list():
    (override,) = OverridesParser.create().parse_overrides(
        ["actions=[walk:60,turn:30,wave:2s,'sit down:1.5s',1:3]"]
    )
    assert not override.is_sweep_override()  # the commas start no sweep
    items = OmegaConf.create({"actions": override.value()}).actions
    segments = parse_action_sequence(items, NAMES, fps=20.0, max_frames=1200)
    assert segments == [
        ActionSegment(0, 60),
        ActionSegment(1, 30),
        ActionSegment(2, 40),
        ActionSegment(3, 30),
        ActionSegment(1, 3),
    ]
    per_frame = frame_actions(segments)
    assert per_frame.shape == (163,) and per_frame.dtype == torch.long
    assert per_frame[59] == 0 and per_frame[60] == 1 and per_frame[90] == 2 and per_frame[-1] == 1


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["fly:60"], r"actions: 'fly:60': action='fly': unknown; actions: walk, turn"),
        (["walk:0"], r"'walk:0': the duration must be at least one frame"),
        (["walk:-5"], r"'walk:-5': the duration must be at least one frame"),
        (["walk:0.01s"], r"at least one frame"),
        (["walk:fast"], r"'walk:fast': the duration 'fast' is neither frames"),
        (["walk:1.5"], r"neither frames \(60\) nor seconds"),
        (["walk"], r"'walk' is not action:duration"),
        ([":60"], r"':60' is not action:duration"),
        (["walk:"], r"'walk:' is not action:duration"),
        (["walk:60", "turn:61s"], r"1280 frames in all \(64.0 s at 20 fps\) exceed the maximum"),
        ([], r"give a list of action:duration"),
        ("walk:60", r"give a list of action:duration"),
        (["9:10"], r"ids are 0..3"),
    ],
)
def test_bad_sequences_are_refused_with_one_line_naming_the_problem(items, message):
    with pytest.raises(ConfigError, match=message) as err:
        parse_action_sequence(items, NAMES, fps=20.0, max_frames=1200)
    assert "\n" not in str(err.value)
