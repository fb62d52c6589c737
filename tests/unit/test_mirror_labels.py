"""Mirror augmentation with labels: a mirrored crop of a sided class gets its twin's label,
in motion crops, joints-only crops, multi-hot labels and the prior's token cache; a
config that would mirror a sided class under its own label is refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from posegpt.data.clips import Clip
from posegpt.data.datamodule import MotionDataModule, MotionDataset, mirror_label_map
from posegpt.data.tokens import copy_seed, encode_dataset
from posegpt.errors import ConfigError

NAMES = ["walk", "turn-left", "turn-right", "wave_Left_hand", "wave_right_hand"]
PAIRS = {"turn-left": "turn-right", "wave_right_hand": "wave_Left_hand"}
TWIN = [0, 2, 1, 4, 3]


def make_clip(label: int | np.ndarray, frames: int = 30, seed: int = 0) -> Clip:
    rng = np.random.default_rng(seed)
    poses = (0.2 * rng.standard_normal((frames, 72))).astype(np.float32)
    trans = np.cumsum(0.01 * rng.standard_normal((frames, 3)), 0).astype(np.float32)
    return Clip(f"clip{seed}", poses, trans, label, 20.0)


def test_the_map_is_made_symmetric_and_checked():
    assert mirror_label_map(PAIRS, NAMES, 0.5) == TWIN
    assert mirror_label_map({**PAIRS, "turn-right": "turn-left"}, NAMES, 0.5) == TWIN
    assert mirror_label_map(None, NAMES, 0.0) == list(range(5))  # no mirroring: no map needed
    # a class that is its own mirror image despite its name maps to itself
    names = ["walk", "upright"]
    assert mirror_label_map({"upright": "upright"}, names, 0.5) == [0, 1]
    with pytest.raises(ConfigError, match=r"data.augment.mirror_labels: unknown class 'jump'"):
        mirror_label_map({"walk": "jump"}, NAMES, 0.0)
    with pytest.raises(
        ConfigError, match="'turn-left' is paired with both 'turn-right' and 'walk'"
    ):
        mirror_label_map({**PAIRS, "walk": "turn-left"}, NAMES, 0.0)
    with pytest.raises(ConfigError, match="must map class names to class names"):
        mirror_label_map(["turn-left"], NAMES, 0.0)
    with pytest.raises(ConfigError, match=r"\['walk'\] is not a class name"):
        mirror_label_map({"turn-left": ["walk"]}, NAMES, 0.0)


def test_mirroring_a_sided_class_without_the_map_is_refused():
    message = (
        r"data.augment.mirror_prob=0.5 .* classes 'wave_Left_hand', 'wave_right_hand' name a "
        r"side and are not in data.augment.mirror_labels"
    )
    with pytest.raises(ConfigError, match=message):
        mirror_label_map({"turn-left": "turn-right"}, NAMES, 0.5)
    with pytest.raises(ConfigError, match="data.augment.mirror_labels"):
        MotionDataModule(
            num_classes=5, class_names=NAMES, fps=20.0, seq_len=16, augment={"mirror_prob": 0.5}
        )
    module = MotionDataModule(
        num_classes=5,
        class_names=NAMES,
        fps=20.0,
        seq_len=16,
        augment={"mirror_prob": 0.5, "mirror_labels": PAIRS},
    )
    assert module.mirror_labels == TWIN


@pytest.mark.parametrize("joints_only", [False, True])
def test_a_mirrored_crop_of_a_left_class_is_labelled_right(joints_only):
    clip = make_clip(1)
    if joints_only:
        joints = np.random.default_rng(0).standard_normal((30, 24, 3)).astype(np.float32)
        clip = Clip("j", None, None, 1, 20.0, joints)
    mirrored = MotionDataset([clip], 16, mirror_prob=1.0, mirror_labels=TWIN)
    assert mirrored[(0, 3)]["action"] == 2  # turn-left mirrored: turn-right
    assert mirrored[0]["action"] == 1  # evaluation crops are never mirrored
    never = MotionDataset([clip], 16, mirror_prob=0.0, mirror_labels=TWIN)
    assert never[(0, 3)]["action"] == 1
    # the same crop and mirror as without the label map: only the label changes
    plain = MotionDataset([clip], 16, mirror_prob=1.0)
    key = "joints" if joints_only else "rot6d"
    assert torch.equal(mirrored[(0, 3)][key], plain[(0, 3)][key])
    assert plain[(0, 3)]["action"] == 1


def test_a_mirrored_multi_hot_label_swaps_its_sided_classes():
    label = np.array([1, 1, 0, 0, 1])  # walk, turn-left, wave_right_hand
    item = MotionDataset([make_clip(label)], 16, mirror_prob=1.0, mirror_labels=TWIN)[(0, 1)]
    assert item["action"].tolist() == [1, 0, 1, 1, 0]


def fake_encode(batch):
    """Index grids of a crop's length (a stand-in for a VQ's encoder)."""
    steps = batch.mask[:, ::4]
    return torch.zeros(*steps.shape, 2, dtype=torch.long), steps


def test_the_token_cache_keeps_each_copy_s_mirrored_label():
    clips = [make_clip(label, seed=label) for label in range(5)]
    dataset = MotionDataset(clips, 16, mirror_prob=0.5, mirror_labels=TWIN)
    tokens = encode_dataset(dataset, fake_encode, copies=6, seed=3, batch_size=7)
    assert len(tokens) == 5
    relabelled = 0
    for index, clip in enumerate(clips):
        for copy in range(6):
            crop = dataset[(index, copy_seed(3, copy, index))]
            served = tokens[(index, copy)]  # the sampler's seed picks copy seed % copies
            assert served["action"] == crop["action"] in (clip.label, TWIN[clip.label])
            relabelled += served["action"] != clip.label
    assert relabelled > 0
