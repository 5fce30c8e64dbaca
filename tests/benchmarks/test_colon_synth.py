"""``benchmarks/colon_synth.py``: the training-sequence list and the recipes its rows build from
``colon_synth_rows.yaml`` (nothing is trained)."""

import pytest
import torch

import geoadapt

from geoadapt.demo import DEMO_SEQUENCES, DEMO_TEST, DEMO_TRAIN


@pytest.fixture(scope="module")
def colon_synth(load_benchmark):
    return load_benchmark("colon_synth")


def test_training_sequences_start_with_the_demo_ones_and_never_reuse_held_out_names_or_seeds(colon_synth):
    assert colon_synth.training_sequences(3) == {name: DEMO_SEQUENCES[name] for name in DEMO_TRAIN}
    sixteen = colon_synth.training_sequences(16)
    assert len(sixteen) == 16 and len(set(sixteen.values())) == 16
    held_out = {**{name: DEMO_SEQUENCES[name] for name in DEMO_TEST}, **colon_synth.VALIDATION_SEQUENCES}
    assert not set(sixteen) & set(held_out)
    assert not set(sixteen.values()) & set(held_out.values())
    assert list(sixteen)[:4] == ["S1", "S2", "S3", "S8"] and sixteen["S8"] == 1008
    with pytest.raises(ValueError, match="at least 1"):
        colon_synth.training_sequences(0)


def test_supervised_row_trains_pairs_with_the_pretraining_loss_and_no_flow_stage(colon_synth, tmp_path):
    recipe = colon_synth.build_recipe("supervised_ceiling", tmp_path, steps=5, device="cpu", seed=0,
                                      train=["S1", "S8"])
    assert recipe.objective.name == "conf_regr3d"
    assert recipe.objective.options == {"alpha": 0.5}  # recipes/pretrain_mini.yaml, what the bundled model learnt
    assert recipe.data.options["offsets"] == [0, 1] and recipe.data.split == ["S1", "S8"]
    assert recipe.train.warmup_stage is None and recipe.train.phase_lr == {}
    assert [adapter.name for adapter in recipe.adapters] == ["lora", "drm"]


def test_self_supervised_rows_keep_the_demo_recipe_but_what_they_name(colon_synth, tmp_path):
    full = colon_synth.build_recipe("full", tmp_path, steps=5, device="cpu", seed=0)
    assert full.objective.name == "colonadapter" and full.data.split == list(DEMO_TRAIN)
    assert full.train.warmup_stage is not None and full.train.steps == 5
    lora_only = colon_synth.build_recipe("photo_geometry", tmp_path, steps=5, device="cpu", seed=0)
    assert [adapter.name for adapter in lora_only.adapters] == ["lora"]
    assert lora_only.adapters[0].options == full.adapters[0].options  # the same LoRA as the demo's, DRM left out
    no_geometry = colon_synth.build_recipe("photo_only", tmp_path, steps=5, device="cpu", seed=0)
    assert no_geometry.objective.options["lambda_flow"] == 0.0 and no_geometry.objective.options["lambda_pose"] == 0.0


def test_overrides_apply_on_top_of_the_row_and_keep_the_rest_of_a_nested_option(colon_synth, tmp_path):
    recipe = colon_synth.build_recipe("photo_only", tmp_path, steps=5, device="cpu", seed=0,
                                      overrides=["objective.pose_net_options.output_scale=0.01"])
    assert recipe.objective.options["pose_net_options"] == {"encoder": {"encoder": "test_resnet"}, "output_scale": 0.01}
    assert recipe.objective.options["lambda_flow"] == 0.0


def test_every_row_of_the_file_builds_a_recipe_but_the_untrained_one(colon_synth, tmp_path):
    assert colon_synth.ROWS["no_adaptation"] is None
    with pytest.raises(ValueError, match="trains nothing"):
        colon_synth.build_recipe("no_adaptation", tmp_path, steps=5, device="cpu", seed=0)
    built = {row: colon_synth.build_recipe(row, tmp_path, steps=5, device="cpu", seed=0)
             for row, overrides in colon_synth.ROWS.items() if overrides is not None}
    assert len(built) == 9
    fusions = {row: recipe.adapters[-1].options.get("fusion") for row, recipe in built.items()
               if recipe.adapters[-1].name == "drm"}
    assert fusions["full"] == "zero_conv" and fusions["fusion_cbam"] == "cbam"
    assert fusions["fusion_feature_exchange"] == "feature_exchange"
    assert built["full_known_intrinsics"].objective.options["known_intrinsics"] is True
    no_confidence = built["drm_geometry_no_confidence"].objective.options
    assert no_confidence["lambda_conf"] == 0.0 and no_confidence["lambda_photo_centre"] == 1.0


def test_the_lora_only_rows_keep_the_demo_recipes_lora(colon_synth, tmp_path):
    """The LoRA-only rows replace the adapter list, so they must restate the demo's LoRA exactly."""
    full = colon_synth.build_recipe("full", tmp_path, steps=5, device="cpu", seed=0)
    for row in ("photo_only", "photo_geometry"):
        recipe = colon_synth.build_recipe(row, tmp_path, steps=5, device="cpu", seed=0)
        assert [(adapter.name, adapter.options) for adapter in recipe.adapters] == \
            [(full.adapters[0].name, full.adapters[0].options)]


def test_the_command_lines_overrides_apply_after_the_rows(colon_synth, tmp_path):
    recipe = colon_synth.build_recipe("fusion_cbam", tmp_path, steps=5, device="cpu", seed=0,
                                      overrides=["adapters.lora.alpha=16", "adapters.drm.fusion=zero_conv"])
    assert recipe.adapters[0].options["alpha"] == 16
    assert recipe.adapters[1].options["fusion"] == "zero_conv"


def test_the_zero_shot_row_starts_from_the_weights_the_overrides_give(colon_synth, tmp_path):
    from safetensors.torch import save_file

    other = geoadapt.create_backbone("dust3r_mini")  # random weights, not the bundled ones
    weights = tmp_path / "other.safetensors"
    save_file({name: tensor.clone() for name, tensor in other.state_dict().items()}, str(weights))
    moved = colon_synth.zero_shot_backbone(tmp_path, [f"backbone.pretrained={weights}"])
    bundled = colon_synth.zero_shot_backbone(tmp_path)
    name = "downstream_head1.dpt.head.4.weight"
    assert torch.equal(moved.state_dict()[name], other.state_dict()[name])
    assert not torch.equal(bundled.state_dict()[name], other.state_dict()[name])
    assert not any(p.requires_grad for p in moved.parameters())  # frozen, as the recipe's backbone
