"""DUSt3R's supervised regression losses against the official values (tests/reference/dust3r goldens)."""

import json

import pytest
import torch
from safetensors.torch import load_file

from geoadapt.geometry import se3_inverse, transform_points
from geoadapt.plugins.losses import ConfRegr3DLoss, conf_regr3d_loss, regr3d_loss, regr3d_scale_shift_inv_loss

CONF = "ConfLoss(Regr3D(L21, norm_mode='avg_dis'), alpha=0.2)"
REGR = "Regr3D(L21, norm_mode='avg_dis')"
SSI = "Regr3D_ScaleShiftInv(L21, gt_scale=True)"


@pytest.fixture(scope="module")
def golden(reference_dir):
    folder = reference_dir / "dust3r"
    tensors = load_file(str(folder / "golden_postprocess.safetensors"))
    outputs = load_file(str(folder / "golden_linear_tiny.outputs.safetensors"))
    values = json.loads((folder / "golden_postprocess.json").read_text())["loss"]["values"]
    return tensors, outputs, values


def _inputs(golden, precision):
    tensors, outputs, _ = golden
    prefix = "f64." if precision == "float64" else ""
    dtype = torch.float64 if precision == "float64" else torch.float32
    pred = torch.stack([outputs[prefix + "view1.pts3d"], outputs[prefix + "view2.pts3d_in_other_view"]], 1).to(dtype)
    conf = torch.stack([outputs[prefix + "view1.conf"], outputs[prefix + "view2.conf"]], 1).to(dtype)
    # Ground truth comes in world coordinates: bring both views into camera 1's frame, as the official criterion.
    in_camera1 = se3_inverse(tensors["loss.gt1.camera_pose"].to(dtype))
    gt = torch.stack([transform_points(in_camera1, tensors[f"loss.gt{v}.pts3d"].to(dtype)) for v in (1, 2)], 1)
    valid = torch.stack([tensors["loss.gt1.valid_mask"], tensors["loss.gt2.valid_mask"]], 1)
    return pred, conf, gt, valid


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_conf_regr3d_matches_official(golden, precision):
    pred, conf, gt, valid = _inputs(golden, precision)
    expected = golden[2][f"{CONF} [{precision}]"]
    loss, terms = conf_regr3d_loss(pred, conf, gt, valid, alpha=0.2)
    tolerance = dict(rel=1e-5) if precision == "float32" else dict(rel=1e-6)
    assert float(loss) == pytest.approx(expected["loss"], **tolerance)
    assert float(terms["conf_loss_1"]) == pytest.approx(expected["details"]["conf_loss_1"], **tolerance)
    assert float(terms["conf_loss_2"]) == pytest.approx(expected["details"]["conf_loss2"], **tolerance)
    assert float(terms["regr3d_1"]) == pytest.approx(expected["details"]["Regr3D_pts3d_1"], **tolerance)
    assert float(terms["regr3d_2"]) == pytest.approx(expected["details"]["Regr3D_pts3d_2"], **tolerance)
    assert float(ConfRegr3DLoss(alpha=0.2)(pred, conf, gt, valid)[0]) == pytest.approx(float(loss))


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_regr3d_matches_official(golden, precision):
    pred, _, gt, valid = _inputs(golden, precision)
    expected = golden[2][f"{REGR} [{precision}]"]
    loss, terms = regr3d_loss(pred, gt, valid)
    tolerance = dict(rel=1e-5) if precision == "float32" else dict(rel=1e-6)
    assert float(loss) == pytest.approx(expected["loss"], **tolerance)
    assert float(terms["regr3d_1"]) == pytest.approx(expected["details"]["Regr3D_pts3d_1"], **tolerance)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_regr3d_scale_shift_inv_matches_official(golden, precision):
    pred, _, gt, valid = _inputs(golden, precision)
    expected = golden[2][f"{SSI} [{precision}]"]
    loss, terms = regr3d_scale_shift_inv_loss(pred, gt, valid, gt_scale=True)
    tolerance = dict(rel=1e-5) if precision == "float32" else dict(rel=1e-6)
    assert float(loss) == pytest.approx(expected["loss"], **tolerance)
    for view in (1, 2):
        assert float(terms[f"regr3d_scale_shift_inv_{view}"]) == pytest.approx(
            expected["details"][f"Regr3D_ScaleShiftInv_pts3d_{view}"], **tolerance)


def test_perfect_prediction_up_to_scale_gives_zero_regression():
    gt = torch.randn(2, 2, 8, 8, 3) + torch.tensor([0.0, 0.0, 5.0])
    valid = torch.rand(2, 2, 8, 8) > 0.2
    loss, _ = regr3d_loss(gt * 3.7, gt, valid)
    assert float(loss) < 1e-6
    shifted = gt.clone()
    shifted[..., 2] += 2.0
    assert float(regr3d_scale_shift_inv_loss(shifted * 0.5, gt, valid)[0]) < 1e-5
    assert float(regr3d_loss(shifted, gt, valid)[0]) > 0.1


def test_no_valid_pixel_gives_zero_and_finite_gradients():
    pred = torch.randn(1, 2, 4, 4, 3, requires_grad=True)
    conf = torch.ones(1, 2, 4, 4)
    loss, _ = conf_regr3d_loss(pred, conf, torch.randn(1, 2, 4, 4, 3), torch.zeros(1, 2, 4, 4, dtype=torch.bool))
    loss.backward()
    assert float(loss) == 0.0 and torch.isfinite(pred.grad).all()
