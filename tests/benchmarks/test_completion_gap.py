"""``benchmarks/completion_gap.py``: the three kinds of second view, and errors that tell them apart."""

import torch

import geoadapt
from geoadapt.plugins.objectives import CrossViewCompletion


def test_partner_images_swap_only_the_second_view(load_benchmark):
    gap = load_benchmark("completion_gap")
    images = torch.rand(3, 2, 3, 32, 32)
    pairs = gap.partner_images(images)
    assert list(pairs) == list(gap.PARTNERS)
    assert torch.equal(pairs["true partner"], images)
    for name in ("another scene", "grey image"):
        assert torch.equal(pairs[name][:, 0], images[:, 0])
    assert torch.equal(pairs["another scene"][1, 1], images[0, 1])  # the previous pair's second view
    assert torch.all(pairs["grey image"][:, 1] == 0.5)


def test_completion_errors_use_one_mask_for_every_partner(load_benchmark):
    gap = load_benchmark("completion_gap")
    torch.manual_seed(0)
    model = geoadapt.create_backbone("dust3r_tiny").eval()
    objective = CrossViewCompletion(decoder_dim=64, patch_size=16)
    view = torch.rand(2, 1, 3, 64, 64)
    same = torch.cat((view, view), 1)  # view 2 = view 1: every partner differs only in view 2
    errors = gap.completion_errors(model, objective, same, seed=3)
    assert errors == gap.completion_errors(model, objective, same, seed=3)  # the masks come from the seed
    assert len(set(errors.values())) == 3
    first_only = gap.completion_errors(model, objective, torch.cat((view, view.flip(0)), 1), seed=3)
    assert first_only["grey image"] == errors["grey image"]  # view 1 and the mask alone decide it
