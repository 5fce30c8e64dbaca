"""Validation during training measures what ``geoadapt eval`` measures: the same depth, cap and per-image metrics."""

import math

import torch

import geoadapt
from geoadapt.eval.depth_protocol import MIN_DEPTH, image_depth_metrics
from geoadapt.eval.evaluate import dataset_depth_cap
from geoadapt.output import GeometryOutput
from geoadapt.train.validation import _image_metrics, predict_depth, validation_depth_cap


class _TwoDepths(torch.nn.Module):
    """A pair model whose depth head disagrees with its point map's z (as VGGT's may)."""

    def forward(self, images):
        b, _, _, h, w = images.shape
        points = images.permute(0, 1, 3, 4, 2) + 1.0
        return GeometryOutput(points=points, conf=torch.ones(b, 2, h, w), depth=points[..., 2] * 3.0)


def test_validation_takes_the_point_map_z_as_the_evaluation_does():
    batch = {"images": torch.rand(2, 2, 3, 8, 8), "depth": torch.rand(2, 2, 8, 8) + 1.0}
    pred, gt = predict_depth(_TwoDepths(), batch)
    expected = _TwoDepths()(batch["images"][:, [0, 1]]).points[:, 0, ..., 2]
    assert torch.equal(pred, expected) and torch.equal(gt, batch["depth"][:, 0])


def test_validation_caps_depth_as_the_evaluation_does():
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused"])
    assert recipe.data.name == "simcol3d" and recipe.eval.max_depth is None
    assert validation_depth_cap(recipe) == dataset_depth_cap("simcol3d") == 150.0  # the protocol's, not 200 mm
    assert validation_depth_cap(geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused",
                                                                          "eval.max_depth=80"])) == 80.0


def test_validation_metrics_are_the_protocol_s_per_image_metrics():
    pred, gt = torch.rand(3, 8, 8) + 0.5, torch.rand(3, 8, 8) * 200
    gt[1] = 0.0  # an image without valid pixels is left out, as the protocol leaves it out
    rows = _image_metrics(pred, gt, 150.0)
    expected = [image_depth_metrics(pred[i].double(), gt[i].double(), MIN_DEPTH, 150.0) for i in (0, 2)]
    assert len(rows) == 2
    for row, reference in zip(rows, expected):
        assert all(math.isclose(row[key], float(reference[key])) for key in row)
