"""``benchmarks/brightness_cue.py``: the brightness-depth correlation, the dark-far-end split and the colon check."""

from pathlib import Path

import numpy as np
import pytest

import geoadapt
from geoadapt.demo import render_demo_data


@pytest.fixture(scope="module")
def cue(load_benchmark):
    return load_benchmark("brightness_cue")


@pytest.fixture(scope="module")
def bundled():
    return geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()


def test_a_view_dark_where_it_is_deep_correlates_minus_one_and_pixels_without_depth_are_left_out(cue):
    depth = np.linspace(100.0, 900.0, 64).reshape(8, 8)
    image = np.repeat((1 - depth / 1000)[..., None], 3, axis=-1)
    assert cue.brightness_depth_correlation(image, depth) == pytest.approx(-1)
    assert cue.brightness_depth_correlation(1 - image, depth) == pytest.approx(1)
    image[0, :4] = 1.0  # bright where there is no surface: must not count
    depth[0, :4] = 0.0
    assert cue.brightness_depth_correlation(image, depth) == pytest.approx(-1)


def test_the_scene_check_reports_each_layout_drawn(cue):
    scenes = cue.scene_brightness_depth_correlation(seeds=range(300000, 300006), side=16)
    assert sum(row["views"] for row in scenes.values()) == 6
    assert set(scenes) <= {"room", "corridor", "tunnel"}
    for row in scenes.values():
        assert -1 <= row["mean_rank_correlation"] <= 1 and 0 <= row["fraction_positive"] <= 1


def test_the_dark_far_end_quarter_is_the_most_negative_and_a_constant_is_scored_beside_it(cue, bundled):
    tunnels = cue.dark_far_end_check(bundled, seeds=range(600000, 600004), side=64)
    assert tunnels["pairs"] == 4
    assert tunnels["dark far end correlation"] < tunnels["other pairs correlation"]
    for group in ("dark far end", "other pairs"):
        assert 0 < tunnels[f"{group} abs_rel"] and 0 < tunnels[f"{group} constant"]


def test_the_colon_check_scores_frames_as_rendered_and_inverted(cue, bundled, tmp_path: Path):
    root = render_demo_data(tmp_path, {"S4": 2001}, 5, 128, progress=False)
    colon = cue.colon_inversion_check(root, bundled)
    assert colon["pairs"] == 2
    assert colon["as rendered"] != colon["brightness inverted"]
    assert colon["constant depth"] > 0
