"""Command-line overrides: values typed by the schema field they set, adapters named by index or by name."""

import pytest

import geoadapt
from geoadapt.recipe import RecipeError


def test_overrides_are_typed_by_the_schema():
    recipe = geoadapt.load_recipe("colonadapter_tiny", [
        "train.lr=3e-4", "data.root=123", "backbone.pretrained=null", "adapters.lora.rank=8", "adapters.1.layers=3",
        "objective.beta=0.3", "train.warmup_stage=null", "data.split=[S1, S2]"])
    assert recipe.train.lr == 3e-4 and recipe.data.root == "123" and recipe.backbone.pretrained is None
    assert recipe.adapters[0].options["rank"] == 8 and recipe.adapters[1].options["layers"] == 3
    assert recipe.objective.options["beta"] == 0.3 and recipe.train.warmup_stage is None
    assert recipe.data.split == ["S1", "S2"]
    with pytest.raises(RecipeError, match="no adapter 'dora'.*lora, drm"):
        geoadapt.load_recipe("colonadapter_tiny", ["adapters.dora.rank=8"])
    with pytest.raises(RecipeError, match="key.sub=value"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.lr"])
