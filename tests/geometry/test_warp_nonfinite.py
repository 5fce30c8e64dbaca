"""sample_pixels with non-finite coordinates: outside the image, finite gradients, and no crash in the backward
(torch's CPU grid_sample backward reads out of bounds on NaN grids; the training objective meets them)."""

import torch

from geoadapt.geometry.warp import sample_pixels


def test_non_finite_coordinates_are_outside_and_backward_is_safe():
    image = torch.rand(2, 3, 16, 16, requires_grad=True)
    uv = (torch.rand(2, 16, 16, 2) * 15).requires_grad_(True)
    for _ in range(20):  # the unguarded crash is intermittent
        poisoned = uv.clone()
        poisoned[:, :4] = float("nan")
        poisoned[:, 4:6] = float("inf")
        sampled, inside = sample_pixels(image, poisoned, "border")
        sampled.sum().backward()
    assert not inside[:, :6].any() and inside[:, 6:].all()
    assert torch.isfinite(sampled).all() and torch.isfinite(image.grad).all() and torch.isfinite(uv.grad).all()
    reference, _ = sample_pixels(image, uv, "border")
    torch.testing.assert_close(sampled[..., 6:, :], reference[..., 6:, :])
