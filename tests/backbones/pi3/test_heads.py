"""π³'s branch pieces: the 9-number rotation, the pixel-shuffled linear head, the camera head's pose."""

import torch

from geoadapt.backbones.pi3.heads import CameraHead, LinearPts3d, rotation_from_9d


def test_rotation_from_9d_is_a_rotation_and_keeps_rotations():
    torch.manual_seed(0)
    rotation = rotation_from_9d(torch.randn(16, 9, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(16, 3, 3)
    torch.testing.assert_close(rotation @ rotation.transpose(-1, -2), eye)
    torch.testing.assert_close(torch.linalg.det(rotation), torch.ones(16, dtype=torch.float64))
    # A rotation (rows already unit length) comes back unchanged, a reflection does not.
    torch.testing.assert_close(rotation_from_9d(rotation.flatten(-2)), rotation)
    assert torch.linalg.det(rotation_from_9d(-eye.flatten(-2))).gt(0).all()


def test_linear_head_puts_channel_c_i_j_at_pixel_14y_plus_i():
    head = LinearPts3d(patch_size=2, dim=4, output_dim=3)
    with torch.no_grad():
        head.proj.weight.zero_()
        head.proj.bias.copy_(torch.arange(12.0))  # channel c*4 + i*2 + j
    out = head(torch.zeros(1, 6, 4), (2, 3))
    assert out.shape == (1, 4, 6, 3)
    assert out[0, 1, 0].tolist() == [2.0, 6.0, 10.0]  # i = 1, j = 0 for c = 0, 1, 2
    assert torch.equal(out[0, 2:4, 4:6], out[0, 0:2, 0:2])  # every patch the same


def test_camera_head_gives_rigid_poses_from_the_mean_token():
    torch.manual_seed(0)
    head = CameraHead(8)
    tokens = torch.randn(3, 10, 8)
    pose = head(tokens)
    assert pose.shape == (3, 4, 4)
    assert torch.equal(pose[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(3, 4))
    torch.testing.assert_close(pose[:, :3, :3] @ pose[:, :3, :3].transpose(-1, -2), torch.eye(3).expand(3, 3, 3),
                               rtol=0, atol=1e-5)
