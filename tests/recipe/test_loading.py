"""Reading recipes: ``base:`` inheritance (one level) and ``${ENV}`` references."""

import pytest

import geoadapt
from geoadapt.recipe import RecipeError

ENV = {"GEOADAPT_DUST3R_WEIGHTS": "/weights/dust3r.pth", "GEOADAPT_SIMCOL3D_ROOT": "/data/simcol3d"}


def test_base_inheritance_merges_one_level(tmp_path):
    child = tmp_path / "child.yaml"
    child.write_text("base: colonadapter_flow_warmup\n")
    with pytest.raises(RecipeError, match="one level only"):
        geoadapt.load_recipe(child, environ=ENV)
    child.write_text("base: colonadapter\ntrain: {batch_size: 4}\nadapters: [{lora: {rank: 2}}]\n")
    recipe = geoadapt.load_recipe(child, environ=ENV)
    assert recipe.train.batch_size == 4 and recipe.train.epochs == 40  # merged key by key
    assert [a.name for a in recipe.adapters] == ["lora"] and recipe.adapters[0].options == {"rank": 2}  # replaced


def test_environment_references(tmp_path):
    recipe = geoadapt.load_recipe("colonadapter", environ={"GEOADAPT_SIMCOL3D_ROOT": "/data"})
    assert recipe.data.root == "/data" and recipe.backbone.pretrained is None
    assert recipe.unset_env == {"backbone.pretrained": "GEOADAPT_DUST3R_WEIGHTS"}
    with pytest.raises(RecipeError, match=r"backbone\.pretrained: \$\{GEOADAPT_DUST3R_WEIGHTS\}"):
        recipe.require_env()
    path = tmp_path / "r.yaml"
    path.write_text("base: colonadapter\ndata: {root: '${MY_ROOT:-/fallback}/colon'}\n")
    assert geoadapt.load_recipe(path, environ={}).data.root == "/fallback/colon"
    assert geoadapt.load_recipe(path, environ={"MY_ROOT": "/mine"}).data.root == "/mine/colon"
    # An override replaces the reference, so nothing is missing any more.
    assert geoadapt.load_recipe("colonadapter", ["backbone.pretrained=/w.pth", "data.root=/d"], environ={}
                                ).unset_env == {}
