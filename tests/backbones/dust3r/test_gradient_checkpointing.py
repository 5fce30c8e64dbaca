"""Gradient checkpointing of the DUSt3R blocks: the same gradients, with the blocks recomputed in backward."""

import torch

import geoadapt


def _gradients_and_block_calls(checkpointing: bool):
    torch.manual_seed(0)
    model = geoadapt.create_backbone("dust3r_tiny").train().set_gradient_checkpointing(checkpointing)
    calls = []
    model.enc_blocks[0].register_forward_pre_hook(lambda *_: calls.append(1))  # pre: recompute stops early
    images = torch.rand(1, 2, 3, 32, 48, generator=torch.Generator().manual_seed(1))
    output = model(images)
    (output.points.square().mean() + output.conf.mean()).backward()
    return {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}, len(calls)


def test_checkpointing_gives_the_same_gradients_and_recomputes():
    plain, plain_calls = _gradients_and_block_calls(False)
    checkpointed, checkpointed_calls = _gradients_and_block_calls(True)
    assert plain.keys() == checkpointed.keys() and len(plain) > 10
    for name in plain:
        torch.testing.assert_close(checkpointed[name], plain[name], rtol=1e-5, atol=1e-6, msg=name)
    assert checkpointed_calls == 2 * plain_calls  # forward once, again in backward


def test_checkpointing_is_off_in_eval_mode():
    model = geoadapt.create_backbone("dust3r_tiny").set_gradient_checkpointing(True)
    with torch.no_grad():
        reference = model.set_gradient_checkpointing(False)(torch.full((1, 2, 3, 32, 32), 0.5)).points
        assert torch.equal(model.set_gradient_checkpointing(True)(torch.full((1, 2, 3, 32, 32), 0.5)).points,
                           reference)
