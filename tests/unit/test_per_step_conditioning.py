"""Per-step actions in the prior's conditioning: a constant per-step label equals the
clip label, a switch changes only the positions after it, and each strategy says what it
does with them."""

from __future__ import annotations

import pytest
import torch

from posegpt.models.conditioning import per_step
from posegpt.models.gpt import MotionGPT


def tiny(conditioning: str, head: str = "autoregressive") -> MotionGPT:
    torch.manual_seed(0)
    return MotionGPT(
        2,
        16,
        4,
        width=32,
        num_layers=2,
        heads=2,
        head_dim=8,
        ff_dim=64,
        dropout=0.0,
        conditioning=conditioning,
        head=head,
        max_steps=16,
        max_frames=64,
    ).eval()


def test_which_actions_are_per_step():
    assert per_step(torch.zeros(2, 5, dtype=torch.long))
    assert per_step(torch.zeros(2, 5, 4))
    assert not per_step(torch.zeros(2, dtype=torch.long)) and not per_step(torch.zeros(2, 4))


@pytest.mark.parametrize("conditioning", ["token", "sum", "concat"])
@pytest.mark.parametrize("head", ["autoregressive", "flattened"])
def test_per_step_labels_equal_the_clip_label_when_constant(conditioning, head):
    gpt = tiny(conditioning, head)
    grid = torch.randint(0, 16, (2, 6, 2))
    action, length = torch.tensor([1, 3]), torch.tensor([24, 20])
    clip = gpt(grid, action, length)
    steps = gpt(grid, action[:, None].expand(-1, 6), length)
    torch.testing.assert_close(steps, clip)
    hot = torch.nn.functional.one_hot(action, 4).float()
    torch.testing.assert_close(gpt(grid, hot[:, None].expand(-1, 6, -1), length), clip)


@pytest.mark.parametrize("conditioning", ["sum", "concat"])
def test_a_switch_changes_the_logits_from_its_step_on(conditioning):
    gpt = tiny(conditioning)
    grid = torch.randint(0, 16, (1, 6, 2))
    length = torch.tensor([24])
    before = gpt(grid, torch.tensor([[1] * 6]), length)
    after = gpt(grid, torch.tensor([[1, 1, 1, 2, 2, 2]]), length)
    torch.testing.assert_close(after[:, :3], before[:, :3])  # causal: earlier steps unchanged
    assert not torch.allclose(after[:, 3:], before[:, 3:])


def test_token_conditioning_takes_the_first_steps_action():
    gpt = tiny("token")
    grid = torch.randint(0, 16, (1, 6, 2))
    length = torch.tensor([24])
    switched = gpt(grid, torch.tensor([[1, 1, 1, 2, 2, 2]]), length)
    torch.testing.assert_close(switched, gpt(grid, torch.tensor([1]), length))


def test_too_few_per_step_labels_are_refused():
    gpt = tiny("sum")
    with pytest.raises(ValueError, match="per-step actions cover 4 steps"):
        gpt(torch.randint(0, 16, (1, 6, 2)), torch.tensor([[1] * 4]), torch.tensor([24]))
