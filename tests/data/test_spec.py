"""The data set registry: units and caps, option routing between reader and snippet sampler."""

import pytest

from geoadapt.data.simcol import write_simcol_sequence
from geoadapt.data.synthetic import render_colon_sequence
from geoadapt.registry import DATASETS


def test_registry_holds_units_and_caps():
    simcol, c3vd = DATASETS.get("simcol3d"), DATASETS.get("c3vd")
    assert (simcol.units, simcol.depth_range, simcol.depth_cap, simcol.eval_depth_cap) == ("mm", (0.0, 200.0),
                                                                                         200.0, 150.0)
    assert (c3vd.units, c3vd.depth_cap) == ("mm", 100.0)
    assert {"simcol3d", "c3vd", "frames", "synthetic_scenes"} <= set(DATASETS.names())
    assert "intrinsics" in simcol.loader_options() and "undistort" in c3vd.loader_options()


def test_open_routes_options_and_rejects_unknown_ones(tmp_path):
    sequence = render_colon_sequence(seed=2, num_frames=3, height=16, width=16)
    write_simcol_sequence(tmp_path / "SyntheticColon_1", "S1", sequence.images, sequence.depth,
                          sequence.world_from_cam, sequence.K[0])
    spec = DATASETS.get("simcol3d")
    dataset = spec.open(tmp_path, intrinsics="literal", offsets=(0, 1), size=(8, 8))
    sample = dataset[0]
    assert sample["images"].shape == (2, 3, 8, 8)
    assert sample["K"][0, 0, 2] == pytest.approx((sequence.K[0, 0, 0] + 0.5) * 0.5 - 0.5, rel=1e-5)  # literal cx
    with pytest.raises(TypeError, match="unknown option"):
        spec.open(tmp_path, offset=(0, 1))
