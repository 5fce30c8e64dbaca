"""Camera and geometry utilities against golden_vggt_utils (official pose encoding, rotations, unprojection)."""

import json

import pytest
import torch
from safetensors.torch import load_file

from geoadapt.backbones.vggt.pose_encoding import (closed_form_inverse_se3, extri_intri_to_pose_encoding,
                                                   mat_to_quat, pose_encoding_to_extri_intri,
                                                   pose_encoding_to_world_from_cam, quat_to_mat)
from geoadapt.backbones.vggt.unproject import (depth_to_cam_points, depth_to_world_points,
                                               project_world_points_to_cam, unproject_depth_map_to_point_map)

TOL = {"rtol": 1e-5, "atol": 1e-5}


@pytest.fixture(scope="module")
def utils(reference_dir):
    folder = reference_dir / "vggt"
    return load_file(str(folder / "golden_vggt_utils.safetensors")), json.loads(
        (folder / "golden_vggt_utils.json").read_text())["cases"]


def _close(actual, expected):
    torch.testing.assert_close(actual.to(expected.dtype), expected, **TOL)


@pytest.mark.parametrize("case", ["random", "special", "model"])
def test_pose_encoding_to_extrinsics_and_intrinsics(utils, case):
    tensors, cases = utils
    size = tuple(cases[f"pose_enc_to_cam.{case}"]["args"]["image_size_hw"])
    extrinsics, intrinsics = pose_encoding_to_extri_intri(tensors[f"pose_enc_to_cam.{case}.pose_enc"], size)
    _close(extrinsics, tensors[f"pose_enc_to_cam.{case}.extrinsics"])
    _close(intrinsics, tensors[f"pose_enc_to_cam.{case}.intrinsics"])
    assert intrinsics.dtype == torch.float32


def test_extrinsics_and_intrinsics_to_pose_encoding(utils):
    tensors, cases = utils
    size = tuple(cases["cam_to_pose_enc"]["args"]["image_size_hw"])
    encoding = extri_intri_to_pose_encoding(tensors["cam_to_pose_enc.extrinsics"], tensors["cam_to_pose_enc.intrinsics"],
                                            size)
    _close(encoding, tensors["cam_to_pose_enc.pose_enc"])
    assert (encoding[..., 6] >= 0).all()


def test_quaternion_conversions(utils):
    tensors, _ = utils
    _close(quat_to_mat(tensors["quat_to_mat.quat"]), tensors["quat_to_mat.mat"])
    _close(mat_to_quat(tensors["mat_to_quat.mat"]), tensors["mat_to_quat.quat"])


def test_mat_to_quat_inverts_quat_to_mat_up_to_norm_and_sign():
    quaternions = torch.randn(64, 4, dtype=torch.float64)
    recovered = mat_to_quat(quat_to_mat(quaternions))
    unit = quaternions / quaternions.norm(dim=-1, keepdim=True)
    unit = torch.where(unit[..., 3:] < 0, -unit, unit)
    torch.testing.assert_close(recovered, unit)


def test_closed_form_se3_inverse(utils):
    tensors, _ = utils
    _close(closed_form_inverse_se3(tensors["se3_inverse.numpy.input"]), tensors["se3_inverse.numpy.output"])
    _close(closed_form_inverse_se3(tensors["se3_inverse.torch.input"]), tensors["se3_inverse.torch.output"])


def test_world_from_cam_is_the_inverse_of_the_official_extrinsics(utils):
    tensors, _ = utils
    encoding = tensors["pose_enc_to_cam.special.pose_enc"]
    world_from_cam, _ = pose_encoding_to_world_from_cam(encoding, (392, 518))
    extrinsics = tensors["pose_enc_to_cam.special.extrinsics"]
    homogeneous = torch.cat([extrinsics, torch.tensor([0.0, 0, 0, 1]).expand(1, 6, 1, 4)], dim=-2)
    torch.testing.assert_close(world_from_cam @ homogeneous, torch.eye(4).expand(1, 6, 4, 4), rtol=0, atol=1e-5)


def test_depth_to_camera_and_world_points(utils):
    tensors, _ = utils
    depth, extrinsics, intrinsics = (tensors[f"unproject.{k}"] for k in ("depth", "extrinsics", "intrinsics"))
    _close(depth_to_cam_points(depth[0, :, :, 0], intrinsics[0]), tensors["depth_to_cam.frame0.cam_points"])
    world, cam, mask = depth_to_world_points(depth[0, :, :, 0], extrinsics[0], intrinsics[0])
    _close(world, tensors["depth_to_world.frame0.world_points"])
    _close(cam, tensors["depth_to_world.frame0.cam_points"])
    assert torch.equal(mask, tensors["depth_to_world.frame0.mask"]) and not mask.all()
    _close(unproject_depth_map_to_point_map(depth, extrinsics, intrinsics), tensors["unproject.world_points"])


def test_unprojection_of_the_golden_model_depth(utils, reference_dir):
    tensors, _ = utils
    outputs = load_file(str(reference_dir / "vggt" / "golden_vggt_tiny.outputs.safetensors"))
    points = unproject_depth_map_to_point_map(outputs["depth"][0], tensors["pose_enc_to_cam.model.extrinsics"][0],
                                              tensors["pose_enc_to_cam.model.intrinsics"][0])
    _close(points, tensors["unproject.model.world_points"])


def test_projection_of_world_points(utils):
    tensors, _ = utils
    pixels, cam_points = project_world_points_to_cam(tensors["project.world_points"], tensors["project.extrinsics"],
                                                     tensors["project.intrinsics"])
    _close(pixels, tensors["project.image_points"])
    _close(cam_points, tensors["project.cam_points"])
