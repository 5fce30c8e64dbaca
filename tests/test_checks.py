import pytest
import torch

from geoadapt.checks import ShapeError, check_choice, check_images, check_in_range, check_multiple_of, check_shape


def test_check_shape_binds_names():
    dims = check_shape(torch.zeros(2, 3, 4, 5, 3), "points", "[B, S, H, W, 3]")
    assert dims == {"B": 2, "S": 3, "H": 4, "W": 5}
    check_shape(torch.zeros(2, 3, 4, 5), "conf", "B S H W", dims)


def test_check_shape_errors_name_argument_and_shapes():
    with pytest.raises(ShapeError, match=r"points must have shape \[B, H, W, 3\] \(4 dims\), got \[2, 4, 5\]"):
        check_shape(torch.zeros(2, 4, 5), "points", "B H W 3")
    with pytest.raises(ShapeError, match=r"conf must have shape \[B, H\] with B=2, got \[3, 4\]"):
        check_shape(torch.zeros(3, 4), "conf", "B H", {"B": 2})
    with pytest.raises(TypeError, match="must be a torch.Tensor"):
        check_shape([1, 2], "x", "N")


def test_check_shape_ellipsis():
    assert check_shape(torch.zeros(7, 2, 4, 4), "pose", "... 4 4") == {}
    with pytest.raises(ShapeError, match=r"pose must have shape \[\.\.\., 4, 4\], got \[4\]"):
        check_shape(torch.zeros(4), "pose", "... 4 4")


def test_check_images_accepts_valid_input():
    assert check_images(torch.rand(1, 2, 3, 32, 48), views=2, patch_size=16) == {"B": 1, "S": 2, "H": 32, "W": 48}


@pytest.mark.parametrize("images, kwargs, match", [
    (torch.rand(1, 3, 3, 32, 32), {"views": 2}, r"exactly 2 views"),
    (torch.rand(1, 2, 4, 32, 32), {}, r"3 \(RGB\) channels"),
    (torch.rand(1, 2, 3, 30, 32), {"patch_size": 16}, r"multiple of 16, got 30"),
    (torch.randint(0, 255, (1, 2, 3, 32, 32), dtype=torch.uint8), {}, r"floating-point"),
    (torch.rand(1, 2, 3, 32, 32) * 255, {}, r"in \[0, 1\].*divide 0..255"),
    (torch.rand(1, 2, 3, 32, 32) * 2 - 1, {}, r"in \[0, 1\]"),
    (torch.rand(0, 0, 3, 32, 32), {}, r"at least 1 view"),
    (torch.rand(2, 3, 32, 32), {}, r"\[B, S, C, H, W\]"),
])
def test_check_images_rejects_bad_input(images, kwargs, match):
    with pytest.raises((ShapeError, TypeError, ValueError), match=match):
        check_images(images, **kwargs)


def test_scalar_checks():
    check_multiple_of(32, 16, "H")
    with pytest.raises(ValueError, match="H must be a positive multiple of 16, got 33"):
        check_multiple_of(33, 16, "H")
    check_in_range(0.5, "alpha", 0, 1)
    with pytest.raises(ValueError, match=r"alpha must be in \(0, 1\], got 0"):
        check_in_range(0, "alpha", 0, 1, low_inclusive=False)
    with pytest.raises(ValueError, match="mode must be one of 'a', 'b'"):
        check_choice("c", "mode", ["a", "b"])
