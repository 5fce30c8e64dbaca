"""``benchmarks/cross_view_overfit.py``: a few supervised steps on two rendered pairs."""

import math

import geoadapt
from geoadapt.data.scenes_io import write_scene
from geoadapt.data.synthetic import render_scene
from geoadapt.eval.evaluate import open_eval_dataset


def test_overfitting_lowers_view_2s_loss_and_reports_both_frames(load_benchmark, tmp_path):
    overfit = load_benchmark("cross_view_overfit")
    for seed in (300100, 300101):
        write_scene(tmp_path / f"scene_{seed}", render_scene(seed, 64, 64, num_views=2))
    dataset = open_eval_dataset("synthetic_scenes", str(tmp_path))
    samples = [dataset[index] for index in range(len(dataset))]
    model = geoadapt.create_backbone("dust3r_mini", pretrained="bundled")
    history = overfit.overfit_cross_view(model, samples, steps=6, lr=1e-4, every=3)
    assert [step for step, _, _ in history] == [0, 3, 6]
    for _, _, errors in history:
        assert sorted(errors) == sorted([overfit.IN_FIRST_FRAME, overfit.IN_OWN_FRAME])
        assert all(math.isfinite(value) for value in errors.values())
    assert history[-1][1] < history[1][1]  # one fixed batch: Adam lowers view 2's loss
    assert history[-1][2][overfit.IN_FIRST_FRAME] < history[0][2][overfit.IN_FIRST_FRAME]
