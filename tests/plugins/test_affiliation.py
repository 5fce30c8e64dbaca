"""The affiliation networks: interfaces, initial behaviour, registry, local weights, and a few training steps."""

import pytest
import timm
import torch
from safetensors.torch import save_file

from geoadapt.geometry import depth_to_points, se3_inverse
from geoadapt.plugins.affiliation import (
    AppearanceNet,
    AppearanceNetConfig,
    FlowNet,
    FlowNetConfig,
    PairEncoderConfig,
    PoseNet,
    PoseNetConfig,
)
from geoadapt.plugins.affiliation.registration import register
from geoadapt.plugins.losses import flow_registration_loss, masked_mean, photometric_error, photometric_loss
from geoadapt.registry import NETWORKS


def test_default_nets_are_resnet18_with_the_documented_outputs():
    first, second = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    flows = FlowNet()(first, second)
    assert len(flows) == 4 and all(f.shape == (2, 2, 64, 96) for f in flows)
    assert max(float(f.abs().max()) for f in flows) < 1e-2  # N(0, 1e-5) heads: the flow starts at about zero
    changes = AppearanceNet()(first, second)
    assert len(changes) == 4 and all(c.shape == (2, 3, 64, 96) and float(c.abs().max()) <= 1 for c in changes)
    pose = PoseNet()
    assert pose.encoder.body.conv1.weight.shape[1] == 6
    transform = pose(first, second)
    assert transform.shape == (2, 4, 4)
    assert torch.allclose(transform, torch.eye(4).expand(2, 4, 4), atol=1e-2)  # x0.001: starts near identity


@pytest.mark.parametrize("size", [(48, 80), (70, 50), (32, 32)])
def test_any_image_size_works(size, tiny_encoder):
    images = torch.rand(2, 3, *size)  # batch 2: BatchNorm cannot train on one 1x1 feature map
    assert FlowNet(FlowNetConfig(encoder=tiny_encoder, scales=3))(images, images)[2].shape == (2, 2, *size)


def test_registered_with_config_classes(tiny_encoder):
    for name, config_class in (("affiliation_flow", FlowNetConfig), ("affiliation_appearance", AppearanceNetConfig),
                               ("affiliation_pose", PoseNetConfig)):
        network_class = NETWORKS.get(name)
        assert network_class.config_class is config_class
        assert isinstance(network_class(config_class(encoder=tiny_encoder)), torch.nn.Module)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="resnet18"):
        PairEncoderConfig(encoder="resnet_eighteen")
    with pytest.raises(ValueError, match="FlowNetConfig.scales"):
        FlowNetConfig(scales=0)
    with pytest.raises(ValueError, match="output_scale"):
        PoseNetConfig(output_scale=0.0)
    with pytest.raises(ValueError, match="target"):
        FlowNet(FlowNetConfig(encoder={"encoder": "test_resnet"}))(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 16))


def test_imagenet_weights_come_from_a_local_file_and_are_adapted_to_six_channels(tmp_path):
    reference = timm.create_model("resnet18")
    path = tmp_path / "resnet18.safetensors"
    save_file(reference.state_dict(), str(path))
    net = PoseNet(PoseNetConfig(encoder=PairEncoderConfig(pretrained=str(path))))
    conv1 = net.encoder.body.conv1.weight
    assert torch.allclose(conv1[:, :3], reference.conv1.weight * 0.5)  # timm tiles the RGB filters, scaled 3/6
    assert torch.equal(net.encoder.body.layer4[1].conv2.weight, reference.layer4[1].conv2.weight)
    with pytest.raises(ValueError, match="does not exist"):
        PoseNet(PoseNetConfig(encoder={"pretrained": str(tmp_path / "missing.pth")}))


def test_registration_flows_point_from_the_target_into_the_source(tiny_encoder):
    class ShiftBy2(torch.nn.Module):  # a user's own flow net: a constant flow of +2 px in x
        def forward(self, source, target):
            flow = torch.zeros(source.shape[0], 2, *source.shape[-2:])
            flow[:, 0] = 2.0
            return [flow]

    source = torch.rand(1, 3, 16, 24)
    registration = register(ShiftBy2(), source, source, scales=2)
    assert len(registration.registered) == 2  # a single-output net serves every scale
    assert torch.allclose(registration.registered[0][..., :-2], source[..., 2:], atol=1e-5)
    assert float(registration.visible[0][..., -2:].sum()) == 0  # lands outside the source: not visible


def _pose_error(pair, transform):
    """Pose error as the mean image displacement error it causes under the true depth (the observable part)."""
    from geoadapt.geometry import pixel_grid, project, transform_points

    points = depth_to_points(pair.depth0, pair.K)
    predicted, _ = project(transform_points(transform, points), pair.K)
    true, _ = project(transform_points(pair.cam1_from_cam0, points), pair.K)
    return float((predicted - true).norm(dim=-1).mean())


def test_a_few_steps_of_the_pose_net_on_true_depth_reduce_the_pose_error(plane_pair, tiny_encoder):
    pair = plane_pair()
    net = PoseNet(PoseNetConfig(encoder=tiny_encoder))
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = _pose_error(pair, net(pair.image0, pair.image1).detach())
    for _ in range(15):
        transform = net(pair.image0, pair.image1)
        loss, _ = photometric_loss(pair.image0, pair.image1, pair.depth0, pair.K, transform)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    after = _pose_error(pair, net(pair.image0, pair.image1).detach())
    assert after < 0.7 * before


def test_a_few_steps_of_the_flow_net_reduce_the_photometric_error(plane_pair, tiny_encoder):
    pair = plane_pair()
    net = FlowNet(FlowNetConfig(encoder=tiny_encoder))
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)

    def step():
        registration = register(net, pair.image0, pair.image1, scales=4)
        loss = torch.stack([flow_registration_loss(registration.registered[s], pair.image1, registration.visible[s],
                                                   registration.flows[s], scale=s)[0] for s in range(4)]).mean()
        error = masked_mean(photometric_error(registration.registered[0], pair.image1), registration.visible[0])
        return loss, float(error)

    _, before = step()
    for _ in range(10):
        loss, _ = step()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert step()[1] < 0.8 * before


@pytest.mark.parametrize("occlusion", ["forward_backward", "both"])
def test_forward_backward_consistency_option(occlusion):
    class Constant(torch.nn.Module):
        def __init__(self, dx):
            super().__init__()
            self.dx = dx

        def forward(self, source, target):
            flow = torch.zeros(source.shape[0], 2, *source.shape[-2:])
            flow[:, 0] = self.dx
            return [flow]

    source = torch.rand(1, 3, 16, 24)
    consistent = register(Constant(0.0), source, source, scales=1, occlusion=occlusion)
    assert bool(consistent.visible[0].bool().all())
    # +2 px both ways: the round trip is 4 px, so nothing is consistent.
    inconsistent = register(Constant(2.0), source, source, scales=1, occlusion=occlusion)
    assert float(inconsistent.visible[0].sum()) == 0
    with pytest.raises(ValueError, match="occlusion"):
        register(Constant(0.0), source, source, scales=1, occlusion="raft")
