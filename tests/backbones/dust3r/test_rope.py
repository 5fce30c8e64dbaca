"""RoPE2D against a direct transcription of the reference description, its cache, and its gradient."""

import pytest
import torch

from geoadapt.backbones.dust3r.rope import RoPE2D, grid_positions


def _reference(tokens, positions, base):
    """Loop-free but literal: halves for y and x, frequencies 1/base^(2j/h), table [angles, angles], rotate-half."""
    def rope1d(t, pos):
        h = t.shape[-1]
        inv_freq = 1.0 / (base ** (torch.arange(0, h, 2).float() / h))
        angles = (pos.float()[:, None] * inv_freq[None]).to(t.dtype)
        table = torch.cat((angles, angles), dim=-1)
        rotated = torch.cat((-t[..., h // 2:], t[..., : h // 2]), dim=-1)
        return t * table.cos() + rotated * table.sin()

    y, x = tokens.chunk(2, dim=-1)
    return torch.cat((rope1d(y, positions[:, 0]), rope1d(x, positions[:, 1])), dim=-1)


@pytest.mark.parametrize("grid", [(3, 5), (4, 4), (1, 7)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_matches_the_reference_formula(grid, dtype):
    tokens = torch.randn(2, 3, grid[0] * grid[1], 16, dtype=dtype)
    got = RoPE2D(100.0)(tokens, grid)
    want = _reference(tokens, grid_positions(*grid), 100.0)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-6 if dtype == torch.float32 else 1e-14)


def test_positions_are_row_major_y_then_x():
    assert grid_positions(2, 3).tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]


def test_tables_are_cached_per_grid_and_usable_after_inference_mode():
    rope = RoPE2D(100.0)
    with torch.inference_mode():
        rope(torch.randn(1, 1, 6, 8), (2, 3))
    tokens = torch.randn(1, 1, 6, 8, requires_grad=True)
    rope(tokens, (2, 3)).sum().backward()  # cached tables made under inference_mode must not break autograd
    assert len(rope._cache) == 1
    rope(torch.randn(1, 1, 6, 8), (3, 2))
    assert len(rope._cache) == 2


def test_gradient_is_the_inverse_rotation():
    tokens = torch.randn(1, 2, 6, 8, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: RoPE2D(100.0)(t, (2, 3)), (tokens,))


def test_rotation_preserves_norms_and_relative_scores():
    rope = RoPE2D(100.0)
    q, k = torch.randn(1, 1, 12, 8, dtype=torch.float64), torch.randn(1, 1, 12, 8, dtype=torch.float64)
    torch.testing.assert_close(rope(q, (3, 4)).norm(dim=-1), q.norm(dim=-1))
    # The same vector at every position: scores depend only on the offset between positions.
    same_q, same_k = q[:, :, :1].expand(-1, -1, 12, -1), k[:, :, :1].expand(-1, -1, 12, -1)
    scores = rope(same_q, (3, 4)) @ rope(same_k, (3, 4)).transpose(-1, -2)
    torch.testing.assert_close(scores[0, 0, 0, 1], scores[0, 0, 4, 5])
