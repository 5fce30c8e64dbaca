"""The recipe schema: every shipped recipe parses; unknown keys, bad types and out-of-range values give the
promised errors; base inheritance, overrides and ${ENV} references."""

import pytest
import yaml

import geoadapt
from geoadapt.recipe import list_recipes
from geoadapt.train.build import check_components
from geoadapt.train.config import RecipeError, parse_recipe

ENV = {"GEOADAPT_DUST3R_WEIGHTS": "/weights/dust3r.pth", "GEOADAPT_VGGT_WEIGHTS": "/weights/vggt",
       "GEOADAPT_PI3_WEIGHTS": "/weights/pi3", "GEOADAPT_MAST3R_WEIGHTS": "/weights/mast3r.pth",
       "GEOADAPT_SIMCOL3D_ROOT": "/data/simcol3d", "GEOADAPT_SYNTH_COLON_ROOT": "/data/synthetic_colon",
       "GEOADAPT_SCENES_ROOT": "/data/scenes", "GEOADAPT_DEMO_COLON_ROOT": "/data/demo_colon"}


@pytest.mark.parametrize("name", list_recipes())
def test_every_shipped_recipe_parses_and_round_trips(name):
    recipe = geoadapt.load_recipe(name, environ=ENV)
    assert recipe.name == name and recipe.unset_env == {}
    again = parse_recipe(yaml.safe_load(yaml.safe_dump(recipe.to_dict())), name=name)
    assert again.to_dict() == recipe.to_dict()


def test_paper_settings_of_colonadapter():
    recipe = geoadapt.load_recipe("colonadapter", environ=ENV)
    assert recipe.backbone.name == "dust3r_vitl_512_dpt" and recipe.backbone.pretrained == "/weights/dust3r.pth"
    assert [a.name for a in recipe.adapters] == ["lora", "drm"]
    assert recipe.adapters[0].options == {"rank": 16, "alpha": 1.0, "dropout": 0.1, "targets": "colonadapter"}
    assert recipe.adapters[1].options["layers"] == 5
    train = recipe.train
    assert (train.optimizer, train.lr, train.phase_lr, train.epochs, train.batch_size) == ("adam", 1e-4,
                                                                                             {"flow": 1e-4}, 40, 8)
    assert (train.schedule.name, train.schedule.step_size, train.schedule.unit, train.schedule.gamma) == (
        "step", 20, "epoch", 0.5)
    assert recipe.data.options["size"] == [224, 224] and recipe.data.options["flip_probability"] == 0.5
    assert train.warmup_stage.phases == ["flow"]


def test_misspelled_key_names_place_and_close_names():
    with pytest.raises(RecipeError, match=r"train\.optimiser.*Did you mean 'optimizer'"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.optimiser=adam"])
    with pytest.raises(RecipeError, match=r"'adapter'.*Did you mean 'adapters'"):
        parse_recipe({"adapter": [], "backbone": {}, "objective": {}, "data": {}, "train": {}})
    with pytest.raises(RecipeError, match=r"train\.schedule\.gama.*'gamma'"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.schedule.gama=0.1"])


@pytest.mark.parametrize("override, message", [
    ("train.lr=-1", r"train\.lr must be in \(0\.0, inf\], got -1"),
    ("train.batch_size=0", r"train\.batch_size must be in \[1, inf\], got 0"),
    ("train.schedule.gamma=1.5", r"train\.schedule\.gamma must be in \(0\.0, 1\.0\], got 1\.5"),
    ("train.batch_size=two", r"train\.batch_size must be an integer, got 'two'"),
    ("train.precision=fp8", r"train\.precision must be one of 'auto', 'fp32', 'bf16', 'fp16'; got 'fp8'"),
    ("train.epochs=3", r"exactly one of train\.epochs and train\.steps"),
])
def test_bad_values_are_refused_before_building(override, message):
    with pytest.raises(RecipeError, match=message):
        geoadapt.load_recipe("colonadapter_tiny", [override])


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


def test_component_options_checked_against_the_registry(write_recipe):
    path = write_recipe()
    check_components(geoadapt.load_recipe(path))
    with pytest.raises(RecipeError, match=r"objective\.depth_wieght.*'depth_weight'"):
        check_components(geoadapt.load_recipe(path, ["objective.depth_wieght=2"]))
    with pytest.raises(RecipeError, match=r"data\.lenght.*'length'"):
        check_components(geoadapt.load_recipe(path, ["data.lenght=4"]))
    with pytest.raises(RecipeError, match=r"unknown backbone 'toy_bakbone'.*'toy_backbone'"):
        check_components(geoadapt.load_recipe(path, ["backbone.name=toy_bakbone"]))
