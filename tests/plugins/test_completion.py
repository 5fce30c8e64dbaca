"""Cross-view completion (CroCo's pretext task): masks, patch order, the loss, and the objective on a real preset."""

import pytest
import torch

import geoadapt
from geoadapt.plugins.losses import completion_loss, hide_patches, patchify, random_patch_mask
from geoadapt.plugins.objectives import CrossViewCompletion
from geoadapt.registry import OBJECTIVES

TINY = dict(decoder_dim=64, patch_size=16)  # dust3r_tiny's decoder width and patch size


def test_random_patch_mask_hides_exactly_the_share_and_keeps_one():
    mask = random_patch_mask(5, 64, 0.9, generator=torch.Generator().manual_seed(0))
    assert mask.shape == (5, 64) and mask.dtype == torch.bool
    assert mask.sum(1).tolist() == [58] * 5
    assert len({tuple(row.tolist()) for row in mask}) == 5  # each pair its own mask
    assert random_patch_mask(2, 16, 1.0).sum(1).tolist() == [15, 15]  # something must stay visible


def test_patchify_follows_the_token_order():
    images = torch.rand(2, 3, 32, 48)
    patches = patchify(images, 16)
    assert patches.shape == (2, 6, 16 * 16 * 3)
    row, col = 1, 2  # token 1 * 3 + 2 of a 2 x 3 grid
    expected = images[:, :, 16 * row:16 * (row + 1), 16 * col:16 * (col + 1)].permute(0, 2, 3, 1).reshape(2, -1)
    assert torch.equal(patches[:, row * 3 + col], expected)
    with pytest.raises(ValueError, match="33x48 px do not split into 16x16"):
        patchify(torch.rand(1, 3, 33, 48), 16)


def test_hide_patches_greys_only_the_hidden_patches():
    images = torch.rand(1, 3, 32, 32)
    mask = torch.tensor([[True, False, False, True]])
    hidden = hide_patches(images, mask, 16)
    assert torch.all(hidden[..., :16, :16] == 0.5) and torch.all(hidden[..., 16:, 16:] == 0.5)
    assert torch.equal(hidden[..., :16, 16:], images[..., :16, 16:])
    assert torch.equal(hidden[..., 16:, :16], images[..., 16:, :16])


def test_completion_loss_scores_only_the_hidden_patches():
    images = torch.rand(2, 3, 32, 32)
    mask = torch.tensor([[True, False, True, False], [False, False, False, True]])
    target = patchify(images, 16)
    normalised = (target - target.mean(-1, keepdim=True)) / (target.var(-1, keepdim=True) + 1e-6).sqrt()
    assert completion_loss(normalised, images, mask, 16)[0] < 1e-10
    assert completion_loss(target, images, mask, 16, normalise_targets=False)[0] < 1e-10
    changed = normalised.clone()
    changed[~mask] += 3.0  # wrong only where nothing is hidden
    assert completion_loss(changed, images, mask, 16)[0] < 1e-10
    changed[0, 0] += 1.0  # one hidden patch off by 1 at every value: 1 of 3 hidden patches
    loss, terms = completion_loss(changed, images, mask, 16)
    assert loss == pytest.approx(1 / 3, rel=1e-5) and terms["hidden_share"] == pytest.approx(3 / 8)


def test_objective_is_registered_and_checks_its_model():
    objective = OBJECTIVES.get("cross_view_completion")(**TINY)
    images = torch.rand(1, 2, 3, 64, 64)
    with pytest.raises(TypeError, match="decode_pair"):
        objective({"images": images}, torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="objective.patch_size is 8"):
        CrossViewCompletion(decoder_dim=64, patch_size=8)({"images": images}, geoadapt.create_backbone("dust3r_tiny"))
    with pytest.raises(ValueError, match="objective.decoder_dim is 128 but .* 64 wide"):
        CrossViewCompletion(patch_size=16)({"images": images}, geoadapt.create_backbone("dust3r_tiny"))
    with pytest.raises(KeyError, match="batch\\['images'\\]"):
        objective({"depth": images}, geoadapt.create_backbone("dust3r_tiny"))


def test_the_hidden_patches_are_predicted_from_the_second_view():
    torch.manual_seed(0)
    model, objective = geoadapt.create_backbone("dust3r_tiny"), CrossViewCompletion(**TINY)
    images = torch.rand(2, 2, 3, 64, 64)
    other = images.clone()
    other[:, 1] = torch.rand(2, 3, 64, 64)
    losses = []
    for batch in (images, other):
        torch.manual_seed(1)  # the same mask for both
        losses.append(objective({"images": batch}, model)[0])
    assert not torch.isclose(losses[0], losses[1])  # view 2 changes the prediction of view 1's hidden patches
    losses[0].backward()
    cross = model.dec_blocks[0].cross_attn.projk.weight.grad
    assert cross is not None and cross.abs().sum() > 0  # through the decoder's cross-attention
    assert model.patch_embed.proj.weight.grad.abs().sum() > 0 and objective.pixel_head.weight.grad.abs().sum() > 0
    groups = objective.parameter_groups(model)["main"]
    assert {id(p) for p in objective.pixel_head.parameters()} <= {id(p) for p in groups}


def test_a_few_steps_lower_the_completion_loss():
    """Training wiring: 30 Adam steps on one batch (one mask) lower the loss by more than a fifth."""
    torch.manual_seed(0)
    model, objective = geoadapt.create_backbone("dust3r_tiny"), CrossViewCompletion(**TINY)
    view = torch.rand(2, 1, 3, 64, 64)
    batch = {"images": torch.cat((view, view), 1)}
    optimizer = torch.optim.Adam(list(model.parameters()) + list(objective.parameters()), lr=1e-3)
    losses = []
    for _ in range(30):
        torch.manual_seed(2)
        loss = objective(batch, model)[0]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.8 * losses[0]
