import kornia
import pytest
import torch
import torch.nn.functional as F

from geoadapt.checks import ShapeError
from geoadapt.geometry import SSIM, ssim, ssim_dissimilarity


def test_identical_images_have_ssim_one():
    image = torch.rand(2, 3, 8, 9)
    for window in ("gaussian", "box"):
        assert torch.allclose(ssim(image, image, window=window), torch.ones_like(image), atol=1e-5)


def test_gaussian_window_is_kornias_ssim():
    x, y = torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8)
    assert torch.equal(ssim(x, y, 5), kornia.metrics.ssim(x, y, 5))


def test_box_window_matches_the_monodepth2_formula_at_one_pixel():
    x, y = torch.rand(1, 1, 6, 6, dtype=torch.float64), torch.rand(1, 1, 6, 6, dtype=torch.float64)
    patch_x, patch_y = x[0, 0, 1:4, 2:5], y[0, 0, 1:4, 2:5]
    mu_x, mu_y = patch_x.mean(), patch_y.mean()
    var_x = (patch_x ** 2).mean() - mu_x ** 2
    var_y = (patch_y ** 2).mean() - mu_y ** 2
    cov = (patch_x * patch_y).mean() - mu_x * mu_y
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    expected = (2 * mu_x * mu_y + c1) * (2 * cov + c2) / ((mu_x ** 2 + mu_y ** 2 + c1) * (var_x + var_y + c2))
    assert ssim(x, y, window="box")[0, 0, 2, 3].item() == pytest.approx(expected.item(), rel=1e-12)
    # Reflection padding at the border: the window around (0, 0) mirrors row/column 1.
    padded_x, padded_y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    assert torch.allclose(ssim(x, y, window="box")[..., 0, 0],
                          ssim(padded_x, padded_y, window="box")[..., 1, 1])


def test_dissimilarity_grows_with_noise_and_stays_in_unit_range():
    image = torch.rand(1, 3, 16, 16)
    small = ssim_dissimilarity(image, (image + 0.05 * torch.randn_like(image)).clamp(0, 1)).mean()
    large = ssim_dissimilarity(image, torch.rand_like(image)).mean()
    assert 0 < small < large <= 1
    module = SSIM(window="box", dissimilarity=True)
    assert torch.equal(module(image, image * 0.5), ssim_dissimilarity(image, image * 0.5, window="box"))


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match=r"y must have shape \[B, C, H, W\] with W=4, got \[1, 3, 4, 5\]"):
        ssim(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 5))
    with pytest.raises(ValueError, match="window_size must be odd"):
        ssim(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 4), 4)
    with pytest.raises(ValueError, match="window must be one of"):
        SSIM(window="disk")
