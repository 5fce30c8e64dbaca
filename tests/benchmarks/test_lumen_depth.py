"""``benchmarks/lumen_depth.py``: the far-part scores of a frame, and the scores of a model on a rendered sequence."""

from pathlib import Path

import numpy as np
import pytest

import geoadapt
from geoadapt.demo import render_demo_data


@pytest.fixture(scope="module")
def lumen(load_benchmark):
    return load_benchmark("lumen_depth")


def tube_depth(size: int = 32) -> np.ndarray:
    """A frame deep in its centre, as a lumen is: 40 at the border up to 200."""
    v, u = np.mgrid[:size, :size] - (size - 1) / 2
    return 40 + 160 * np.exp(-(u ** 2 + v ** 2) / 20)


def test_the_truth_scores_right_and_a_flat_map_shows_the_far_part_too_near(lumen):
    gt = tube_depth()
    truth = lumen.far_region_scores(2.5 * gt, gt)  # any scale: the median scaling removes it
    assert truth["far_abs_rel"] == pytest.approx(0, abs=1e-9)
    assert truth["far_ratio"] == pytest.approx(1)
    assert truth["contrast"] == pytest.approx(truth["true_contrast"]) and truth["true_contrast"] > 2
    flat = lumen.far_region_scores(np.ones_like(gt), gt)
    assert flat["contrast"] == pytest.approx(1) and flat["far_ratio"] < 0.5 < flat["far_abs_rel"]
    halfway = lumen.far_region_scores(np.sqrt(gt), gt)
    assert flat["far_ratio"] < halfway["far_ratio"] < 1 and 1 < halfway["contrast"] < truth["contrast"]


def test_the_cap_leaves_out_depth_beyond_it(lumen):
    gt = tube_depth()
    capped = lumen.far_region_scores(gt, gt, cap=150.0)
    assert capped["true_contrast"] < lumen.far_region_scores(gt, gt)["true_contrast"]
    with pytest.raises(ValueError, match="at least 2 pixels"):
        lumen.far_region_scores(gt, gt, cap=10.0)


def test_a_model_is_scored_on_every_other_pair_beside_a_constant_depth(lumen, tmp_path: Path):
    root = render_demo_data(tmp_path, {"S4": 2001}, 5, 128, progress=False)
    pairs = list(lumen.colon_pairs(root, ["S4"]))
    assert [frame for _, frame, _, _ in pairs] == [1, 3]
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled").eval()
    scores = lumen.score_models({"zero-shot": model}, pairs, cap=150.0)
    assert set(scores) == {"zero-shot", "constant depth"}
    assert scores["constant depth"]["contrast"] == pytest.approx(1)
    assert scores["zero-shot"]["true_contrast"] == scores["constant depth"]["true_contrast"] > 1
    lumen.draw(tmp_path / "figure.png", {"zero-shot": model}, pairs, 2)
    assert (tmp_path / "figure.png").stat().st_size > 0


def test_a_run_is_named_by_its_folders(lumen):
    assert lumen.run_label(Path("runs/align8/full/run")) == "align8/full"
    assert lumen.run_label(Path("runs/demo")) == "runs/demo"
